"""Calibration against the paper (Sec. 4.1, Fig. 10, Table 5): the bands of docs/sim_plant.md."""

from __future__ import annotations

import pytest

from sim_plant.calibration import acceptance, calibration_report
from sim_plant.experiments import PAPER_EXPERIMENTS, PAPER_TABLE5
from sim_plant.report import DetectorSettings, ExperimentResult, ratio, run_experiments

SEEDS = 3
IDS = ("1.1", "1.3", "1.5", "1.6", "2.1", "2.3", "3.1", "3.3", "3.4", "4.1", "4.3", "4.5")

#: (trend, low, high) — the paper's value is in the middle (docs/sim_plant.md)
BANDS = {
    "k2_weakest": (0.11, 0.20),  # paper 0.15 N/s (6 g, 1 mm/s)
    "mass_k2": (4.2, 7.0),  # paper ×5.6 for ×6 tissue mass
    "mass_kr": (0.10, 0.25),  # paper 15.7 %
    "angle_kr": (1.9, 3.6),  # paper ×2.7 from 30° to 90°
    "speed_kr": (0.50, 0.90),  # paper 70 % from 1 to 9 mm/s
    "area_kr": (0.70, 1.40),  # paper: little effect of the area (2.3 vs 2.1: 41.8 / 37.8)
}


@pytest.fixture(scope="module")
def results() -> dict[str, ExperimentResult]:
    settings = DetectorSettings(a=20, b=20, min_slope_n_s=0.1, threshold=10.0)
    res = run_experiments([PAPER_EXPERIMENTS[i] for i in IDS], seeds=SEEDS, settings=settings)
    return {r.id: r for r in res}


def _in(name: str, value: float) -> None:
    lo, hi = BANDS[name]
    assert lo <= value <= hi, f"{name} = {value:.3f} outside [{lo}, {hi}]"


@pytest.mark.slow
def test_fig10_trends(results):
    _in("k2_weakest", abs(results["1.1"].mean("k2")))
    _in("mass_k2", ratio(results, "1.6", "1.1", "k2"))
    _in("mass_kr", ratio(results, "1.6", "1.1"))
    _in("angle_kr", ratio(results, "3.4", "3.1"))
    _in("speed_kr", ratio(results, "4.5", "4.1"))
    _in("area_kr", ratio(results, "2.3", "2.1"))
    # monotone trends of Fig. 10 a, c, d
    kr = {i: results[i].mean("kr") for i in IDS}
    assert kr["1.1"] > kr["1.3"] > kr["1.5"] > kr["1.6"]
    assert kr["3.1"] < kr["3.3"] < kr["3.4"]
    assert kr["4.1"] > kr["4.3"] > kr["4.5"]
    # K1 grows with speed, K2 faster (Sec. 4.1)
    assert results["4.5"].mean("k1") < 5 * results["4.1"].mean("k1") < 0  # slopes are negative


@pytest.mark.slow
def test_issue13_acceptance_on_the_realistic_rig(results):
    """Issue 13's "done when" at a = b = 20 on seeds 0-2 of the ten Table 5 rows (the full check:
    ``fracture-teleop experiments --table all --seeds 3 --json``, key ``acceptance``)."""
    acc = acceptance(results)
    assert acc["rows"] == 10
    assert acc["before_rows_with_interference"] >= 7  # Eq. 10 shows interference, as in the paper
    assert acc["before_rows_mip_within_x5"] >= 6
    assert acc["after_at_most_one_peak_below_10"]  # Eq. 11 removes it
    assert acc["vtp_rows_within_0.8_1.25"] >= 8
    assert acc["ratios_met"], acc["uncalibrated_ratios"]


@pytest.mark.slow
def test_fitted_cells_are_reproduced_by_the_constants(results):
    """The seven constants of sim_plant.experiments.CALIBRATION reproduce the cells they were fitted to."""
    report = calibration_report(results)
    assert len(report["fitted"]) == 7
    for cell in report["fitted"]:
        assert 0.9 <= cell["ratio"] <= 1.1, cell
    assert {c["cell"] for c in report["fitted"]}.isdisjoint({c["cell"] for c in report["predicted"]})


@pytest.mark.slow
@pytest.mark.parametrize("pid", sorted(PAPER_TABLE5))
def test_table5_vtp_within_factor_two_and_detection(results, pid):
    r = results[pid]
    paper_vtp = PAPER_TABLE5[pid][1][2]
    vtp = r.mean("vtp")
    assert vtp is not None and paper_vtp / 2 <= vtp <= paper_vtp * 2, f"VTP {vtp} vs paper {paper_vtp}"
    for s in r.seeds:
        assert s.detected and s.false_alarms == 0  # threshold 10 finds every collision, no false alarm
        assert s.mip <= 10.0  # no interference peak above the threshold after optimisation
        assert s.min_force_n > -35.0 and not s.saturated  # 1 mm over-travel stays inside the Nano-17 range
        assert 0.0 <= s.delay_s < 0.25
