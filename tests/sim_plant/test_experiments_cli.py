"""Presets, protocol, Fig. 12 record, scenarios and the ``experiments`` command."""

from __future__ import annotations

import json

import numpy as np
import pytest

from detection.io import load_force_curve
from sim_plant import scenarios
from sim_plant.experiments import (PAPER_EXPERIMENTS, RECORD_LEAD_S, ExperimentPreset, irregular_motion_record,
                                   rig_params_for, run_protocol)
from sim_plant.report import DetectorSettings, evaluate_record
from teleop.cli import main
from teleop.core.errors import ConfigError, UserError

TABLES = {
    "1": [(m, 12, 90, 1) for m in (6, 12, 18, 24, 30, 36)],
    "2": [(24, a, 90, 1) for a in (12, 24, 36, 48)],
    "3": [(24, 12, g, 1) for g in (30, 50, 70, 90)],
    "4": [(24, 12, 90, v) for v in (1, 3, 5, 7, 9)],
}


def test_the_19_presets_are_tables_1_to_4():
    assert len(PAPER_EXPERIMENTS) == 19
    for table, rows in TABLES.items():
        for k, factors in enumerate(rows, start=1):
            p = PAPER_EXPERIMENTS[f"{table}.{k}"]
            assert (p.tissue_mass_g, p.collision_area_mm2, p.collision_angle_deg, p.speed_mm_s) == factors
            assert p.n_strips == p.tissue_mass_g // 6
    params = rig_params_for("1.6")
    assert params.tissue.n_strips == 6 and params.tissue.initial_tension_n == 0.8


def test_bad_presets_and_factors():
    with pytest.raises(UserError, match="unknown experiment '5.1'"):
        rig_params_for("5.1")
    with pytest.raises(ConfigError, match="tissue_mass_g = 7 g"):
        ExperimentPreset("x", 7, 12, 90, 1)
    with pytest.raises(ConfigError, match="collision_angle_deg = 120 degrees"):
        ExperimentPreset("x", 6, 12, 120, 1)
    with pytest.raises(ConfigError, match="speed_mm_s"):
        ExperimentPreset("x", 6, 12, 90, 0)


def test_protocol_starts_at_contact_pulls_4_mm_and_pushes_5_mm():
    rec = run_protocol("4.5", seed=0, include_pull=True)
    assert rec.pos_m.min() == pytest.approx(-0.004, abs=2e-5)
    assert rec.pos_m[-1] == pytest.approx(0.001, abs=5e-5)  # 1 mm over-travel against the bone
    assert rec.force_n[0] == pytest.approx(0.8 * 4, abs=0.05)  # tissue at its initial tension
    assert rec.contact_time_s > rec.push_start_s
    assert np.all(np.diff(rec.t_s) == pytest.approx(0.01))
    paper_view = run_protocol("4.5", seed=0)  # recorded from the end of the pull (the pause's end), as the paper did
    assert paper_view.t_s[0] == pytest.approx(paper_view.push_start_s - RECORD_LEAD_S, abs=0.011)
    assert paper_view.duration_s > paper_view.t_s[-1] - paper_view.t_s[0]


def test_irregular_motion_needs_the_optimisation(tmp_path):
    rec = irregular_motion_record(seed=0)
    s = evaluate_record(rec, DetectorSettings(a=20, b=20))
    assert s.nip_raw >= 3 and s.mip_raw > 10.0  # Eq. 10 spikes on the pauses
    assert s.nip == 0 and s.detected and s.false_alarms == 0  # Eq. 11 keeps only the collision
    assert s.vtp == pytest.approx(s.vtp_raw)


def test_scenarios():
    assert scenarios.rig_params("paper-4.5") == rig_params_for("4.5")
    assert scenarios.rig_params("irregular").tissue.n_strips == 4
    assert scenarios.rig_params("lossy-sensor").sensor.drop_probability > 0
    assert "paper-1.1" in scenarios.scenario_names()
    with pytest.raises(UserError, match="unknown scenario 'nope'"):
        scenarios.rig_params("nope")


def test_experiments_cli_json_and_csv(tmp_path, capsys):
    assert main(["experiments", "--experiment", "4.5", "--json", "--out", str(tmp_path)]) == 0
    doc = json.loads(capsys.readouterr().out)
    (e,) = doc["experiments"]
    assert e["id"] == "4.5" and e["speed_mm_s"] == 9 and e["tissue_mass_g"] == 24
    for key in ("k1", "k2", "kr", "vtp", "nip", "mip", "detected", "delay_s", "duration_s"):
        assert key in e
    assert 4.4 < e["duration_s"] < 5.0  # holds 0.2 + 0.3 s, pull 0.44 s, 3 s pause, push 0.56 s (simulated)
    assert doc["rig"] == "realistic" and doc["simulated_s"] == pytest.approx(e["duration_s"])
    cal = doc["calibration"]
    assert {c["cell"] for c in cal["fitted"]} == set()  # 4.5 alone: no fitted cell is computable
    assert [c["cell"] for c in cal["predicted"]] == ["VTP 4.5"] and cal["constants"]["k_tissue_n_per_m"] > 0
    assert e["k1"] < e["k2"] < 0 and e["kr"] > 1 and e["detected"] is True
    assert e["paper"]["after_optimisation"]["vtp"] == 14.16
    curve = load_force_curve(tmp_path / "experiment-4.5-seed0.csv")
    assert curve.t_s.size > 41 and np.all(np.diff(curve.t_s) > 0)
    # the same curve through the detect command
    assert main(["detect", str(tmp_path / "experiment-4.5-seed0.csv"), "--a", "20", "--b", "20",
                 "--collision-time", str(e["per_seed"][0]["contact_time_s"]), "--json"]) == 0
    det = json.loads(capsys.readouterr().out)
    assert det["peaks"]["optimized"]["vtp"] == pytest.approx(e["vtp"], rel=1e-6)


def test_experiments_cli_table_text(tmp_path, capsys):
    assert main(["experiments", "--table", "4", "--no-csv", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr()
    assert " 4.5 " in out.out and "speed_kr_ratio_9_over_1" in out.out
    assert "[5/5]" in out.err  # progress on stderr


@pytest.mark.parametrize("argv, message", [
    (["--experiment", "9.9"], "unknown experiment '9.9'"),
    (["--a", "1"], "a = 1 samples"),
    (["--sensor-rate", "0"], "--sensor-rate 0 Hz"),
    (["--experiment", "4.5", "--speed-mm-s", "25"], "speed_mm_s = 25.0 mm/s"),
    (["--experiment", "1.1", "--mass-g", "7"], "tissue_mass_g = 7.0 g"),
    (["--experiment", "3.1", "--angle-deg", "120"], "collision_angle_deg = 120.0 degrees"),
])
def test_experiments_cli_errors_are_one_line_exit_2(tmp_path, capsys, argv, message):
    assert main(["experiments", "--no-csv", "--out", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_experiments_cli_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["experiments", "--table", "5"])
    assert exc.value.code == 2


def test_experiments_cli_custom_factors(tmp_path, capsys):
    assert main(["experiments", "--experiment", "1.1", "--mass-g", "12", "--speed-mm-s", "2", "--json",
                 "--no-csv", "--out", str(tmp_path)]) == 0
    (e,) = json.loads(capsys.readouterr().out)["experiments"]
    assert e["id"] == "custom-1.1" and e["tissue_mass_g"] == 12 and e["speed_mm_s"] == 2
    assert e["paper"] is None and e["detected"]


def test_interrupted_run_keeps_every_finished_curve(tmp_path, capsys, monkeypatch):
    """Ctrl-C in a long run: the curves simulated so far are on disk, the exit status is 130."""
    import sim_plant.report as report

    real = report.run_protocol
    calls = []

    def interrupted_on_the_third(*args, **kwargs):
        calls.append(args)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(report, "run_protocol", interrupted_on_the_third)
    # --jobs 1: the patched run_protocol raises in this process (a pool worker ignores the real Ctrl-C,
    # which reaches the parent, and the pool is terminated there: tests/detection/test_eval_interrupt.py)
    assert main(["experiments", "--experiment", "1.1", "--seeds", "5", "--jobs", "1", "--out", str(tmp_path)]) == 130
    assert sorted(p.name for p in tmp_path.glob("*.csv")) == ["experiment-1.1-seed0.csv", "experiment-1.1-seed1.csv"]
    assert capsys.readouterr().err.strip().endswith("fracture-teleop experiments: interrupted")
