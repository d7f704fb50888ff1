"""analyse_curve / sweep_windows on the bundled example, and the example itself."""

from __future__ import annotations

import json
import runpy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from detection import SlopeRatioDetector, SlopeRatioParams
from detection.analysis import analyse_curve
from detection.example import EXAMPLE_CONTACT_TIME_S, example_path
from detection.io import load_force_curve
from detection.sweep import sweep_windows

REPO = Path(__file__).resolve().parents[2]
GENERATOR = REPO / "examples" / "make_example_curve.py"


@pytest.fixture(scope="module")
def example():
    return load_force_curve(example_path())


def test_example_analysis_reproduces_the_papers_findings(example):
    r = analyse_curve(example.t_s, example.force_n, SlopeRatioParams(), EXAMPLE_CONTACT_TIME_S, source="ex")
    assert r.n_samples == 551 and r.sample_rate_hz == pytest.approx(100.0, rel=1e-2)
    assert r.collision_time_source == "given"
    # detected once, shortly after the contact, on a clear main peak
    assert len(r.detections) == 1 and 0.0 < r.delay_s <= 0.06
    assert r.peaks_optimized.vtp > 20 and r.peaks_optimized.nip == 0 and r.di == 1.0
    assert 0.0 < r.peak_delay_s <= 0.08  # about a samples after the contact
    # Table 5: the pause makes interference peaks in KR that KR_opt filters out, same target peak
    assert r.peaks_unoptimized.nip >= 1 and r.peaks_unoptimized.mip > 10
    assert r.peaks_unoptimized.vtp == pytest.approx(r.peaks_optimized.vtp)
    doc = r.to_json_dict()
    json.dumps(doc, allow_nan=False)
    assert doc["file"] == "ex" and doc["first_detection"]["index"] == r.first_detection.index


def test_unoptimized_analysis_false_alarms_during_the_pause(example):
    p = SlopeRatioParams(optimized=False)
    r = analyse_curve(example.t_s, example.force_n, p, EXAMPLE_CONTACT_TIME_S)
    assert r.first_detection.t_s < 2.5 and r.delay_s < -1.0  # before the contact: a false alarm
    assert r.target_peak is r.peaks_unoptimized


def test_analysis_detections_agree_with_the_streaming_detector(example):
    r = analyse_curve(example.t_s, example.force_n, SlopeRatioParams(), EXAMPLE_CONTACT_TIME_S)
    det = SlopeRatioDetector()
    hits = [det.update(t, f).collision for t, f in zip(example.t_s.tolist(), example.force_n.tolist())]
    onsets = [i for i, h in enumerate(hits) if h and (i == 0 or not hits[i - 1])]
    assert onsets == [d.index for d in r.detections]


def test_estimated_collision_time_is_flagged(example):
    r = analyse_curve(example.t_s, example.force_n, SlopeRatioParams())
    assert r.collision_time_source == "estimated"
    assert abs(r.collision_time_s - EXAMPLE_CONTACT_TIME_S) <= 0.02


def test_sweep_windows(example):
    res = sweep_windows(example.t_s, example.force_n, [5, 20], [5, 40], collision_time_s=EXAMPLE_CONTACT_TIME_S)
    assert [(r.a, r.b) for r in res.rows] == [(5, 5), (5, 40), (20, 5), (20, 40)]
    by = {(r.a, r.b): r for r in res.rows}
    assert by[(20, 40)].peak_delay_s > by[(5, 40)].peak_delay_s  # Fig. 14
    assert by[(5, 40)].di == 1.0
    json.dumps(res.to_json_dict(), allow_nan=False)


def test_analysis_and_cli_modules_import_without_matplotlib():
    code = (
        "import sys; sys.modules['matplotlib'] = None\n"
        "import detection.cli_detect, detection.cli_sweep\n"
        "assert 'numpy' not in sys.modules, 'CLI modules must stay light'\n"
        "import detection.analysis, detection.sweep, detection.paper_metrics\n"
        "assert 'scipy' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_example_file_is_reproduced_by_its_generator(tmp_path):
    out = tmp_path / "again.csv"
    subprocess.run([sys.executable, str(GENERATOR), str(out)], check=True, timeout=60, capture_output=True)
    assert out.read_bytes() == example_path().read_bytes()
    generator = runpy.run_path(str(GENERATOR))
    assert generator["CONTACT_TIME_S"] == EXAMPLE_CONTACT_TIME_S


def test_generator_tissue_model_is_eq2_at_constant_speed():
    g = runpy.run_path(str(GENERATOR))
    t = np.linspace(0.0, g["PAUSE_S"][0] - 1e-6, 50)
    k, eta, v, f0 = g["K_T_N_M"], g["ETA_T_NS_M"], g["SPEED_M_S"], g["F0_N"]
    eq2 = f0 - k * v * t / 2 - eta * v / 4 * (1 - np.exp(-2 * k / eta * t))
    np.testing.assert_allclose(g["tissue_force"](t), eq2, rtol=1e-12)
    # force is continuous across the pause and the contact force is Eq. 5 (0 before the contact)
    tt = np.array([1.5 - 1e-9, 1.5, 2.0 - 1e-9, 2.0])
    assert np.ptp(g["tissue_force"](tt)[:2]) < 1e-9 and np.ptp(g["tissue_force"](tt)[2:]) < 1e-9
    assert g["contact_force"](np.array([0.0, 4.5]))[0] == 0.0
