"""``detect FILE --detector KEY``: recordings with the drive's motion, and one-line errors without it."""

from __future__ import annotations

import json

import pytest

from detection.datasets.other_tissue import cases
from teleop.cli import main


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """An out-of-model approach (Fung strips, drag, Hertz contact) as the CSV a user would have."""
    case = next(c for c in cases() if c.name == "other-tissue/protocol/5mm_s")
    d = tmp_path_factory.mktemp("rec")
    full = d / "with_motion.csv"
    renamed = d / "renamed.csv"
    bare = d / "force_only.csv"
    rows = list(zip(case.t_s.tolist(), case.force_n.tolist(), case.pos_m.tolist(), case.vel_mps.tolist()))
    full.write_text("t_s,force_n,pos_m,vel_mps\n" + "".join(f"{t!r},{f!r},{p!r},{v!r}\n" for t, f, p, v in rows))
    renamed.write_text("time,fz,encoder,speed\n" + "".join(f"{t!r},{f!r},{p!r},{v!r}\n" for t, f, p, v in rows))
    bare.write_text("t,force\n" + "".join(f"{t!r},{f!r}\n" for t, f, _, _ in rows))
    return case, full, renamed, bare


def test_json_keeps_detections_and_first_detection_with_t(recording, capsys):
    case, full, _, _ = recording
    assert main(["detect", str(full), "--detector", "default", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["uses_motion"] is True and doc["detector"] == "default"
    first = doc["first_detection"]
    assert first is not None and first == doc["detections"][0]
    assert case.contact_time_s <= first["t"] <= case.contact_time_s + 0.05


def test_other_column_names_with_pos_col_and_vel_col(recording, capsys):
    case, _, renamed, _ = recording
    assert main(["detect", str(renamed), "--detector", "stiffness-kalman", "--pos-col", "encoder", "--vel-col",
                 "speed", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["first_detection"]["t"] >= case.contact_time_s


@pytest.mark.parametrize("argv,needle", [
    (["--detector", "default"], "no position (pos_m, position_m, x_m) and velocity (vel_mps, velocity_mps, v_mps) columns"),
    (["--detector", "stiffness-kalman", "--pos-col", "encoder"], "no position (encoder)"),
])
def test_missing_motion_is_one_line_and_exit_2(recording, capsys, argv, needle):
    _, _, _, bare = recording
    assert main(["detect", str(bare), *argv]) == 2
    err = capsys.readouterr().err
    assert needle in err and "needs the drive's position and velocity" in err and len(err.strip().splitlines()) == 1


def test_a_force_only_detector_needs_no_motion_and_the_paper_stays_exact(recording, capsys):
    _, _, _, bare = recording
    assert main(["detect", str(bare), "--detector", "cusum", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["uses_motion"] is False and "first_detection" in doc
    assert main(["detect", str(bare), "--json"]) == 0  # --detector paper: the paper's analysis, its JSON
    paper = json.loads(capsys.readouterr().out)
    assert paper["params"] == {"a": 5, "b": 40, "min_slope_n_s": 0.1, "threshold": 10.0, "optimized": True}
    assert "first_detection" in paper and all("t" in d for d in paper["detections"])
