"""`fracture-teleop detect` / `sweep`: the CLI contract, outputs, and every bad input (exit 2, one line)."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from detection.example import EXAMPLE_CONTACT_TIME_S, example_path
from teleop.cli import main


def _run(capsys, argv):
    try:
        status = main(argv)
    except SystemExit as exc:  # argparse usage errors
        status = exc.code
    out, err = capsys.readouterr()
    return status, out, err


def _assert_one_line_error(status, out, err, *needles):
    assert status == 2, (status, out, err)
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and "internal error" not in err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


def _csv(tmp_path, text, name="curve.csv"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return str(path)


def _good_csv(tmp_path, n=100, name="good.csv"):
    t = np.arange(n) * 0.01
    f = 3.0 - 0.2 * t - 8.0 * np.maximum(0.0, t - 0.6)
    return _csv(tmp_path, "t,force\n" + "".join(f"{a!r},{b!r}\n" for a, b in zip(t.tolist(), f.tolist())), name)


BAD_FILES = {
    "empty": ("", ["empty file"]),
    "header_only": ("t,force\n", ["header only", "line 1"]),
    "unknown_column": ("time,load\n0,1\n", ["line 1", "no force column"]),
    "non_numeric": ("t,force\n0,1\n0.01,1,\n0.02,x\n", ["line 4", "column 'force' (2)", "'x' is not a number"]),
    "nan": ("t,force\n0,1\n0.01,NaN\n", ["line 3", "column 'force'", "not finite"]),
    "inf": ("t,force\n0,1\ninf,2\n", ["line 3", "column 't'", "not finite"]),
    "time_repeats": ("t,force\n0,1\n0.01,2\n0.01,3\n", ["line 4", "column 't'", "not after"]),
    "time_goes_back": ("t,force\n0,1\n0.02,2\n0.01,3\n", ["line 4", "column 't'", "not after"]),
    "too_few": ("t,force\n" + "".join(f"{0.01 * i},{i}\n" for i in range(45)), ["45 samples", "46 needed"]),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
@pytest.mark.parametrize("command", ["detect", "sweep"])
def test_bad_files(tmp_path, capsys, case, command):
    text, needles = BAD_FILES[case]
    path = _csv(tmp_path, text)
    argv = [command, path] + (["--a", "5", "--b", "40"] if command == "sweep" else [])
    status, out, err = _run(capsys, argv)
    _assert_one_line_error(status, out, err, path, *needles)
    assert out == ""


@pytest.mark.parametrize(
    "extra, needles",
    [
        (["--a", "1"], ["--a", "a = 1", "samples", ">= 2"]),
        (["--b", "0"], ["--b", "b = 0"]),
        (["--min-slope", "-0.1"], ["--min-slope", "N/s", ">= 0"]),
        (["--threshold", "-1"], ["--threshold", "> 0"]),
        (["--threshold", "0"], ["--threshold", "> 0"]),
        (["--a", "x"], ["--a", "invalid int value"]),
        (["--min-slope", "abc"], ["--min-slope"]),
        (["--collision-time", "nan"], ["--collision-time", "finite"]),
        (["--collision-time", "50"], ["--collision-time", "outside the record"]),
        (["--time-col", "stamp"], ["no time column 'stamp'", "columns: t, force"]),
        (["--force-col", "fx"], ["no force column 'fx'"]),
        (["--nosuch-option"], ["unrecognized arguments"]),
    ],
)
def test_bad_options_detect(tmp_path, capsys, extra, needles):
    status, out, err = _run(capsys, ["detect", _good_csv(tmp_path), *extra])
    _assert_one_line_error(status, out, err, *needles)


@pytest.mark.parametrize(
    "extra, needles",
    [
        (["--a", "5,x"], ["--a", "'x' is not an integer"]),
        (["--a", "1,5"], ["--a", "a = 1"]),
        (["--b", "5:2"], ["--b", "no window lengths"]),
        (["--b", "5:40:0"], ["--b", "not an integer"]),
        (["--b", "80"], ["at least 101 needed", "a=20, b=80"]),
    ],
)
def test_bad_options_sweep(tmp_path, capsys, extra, needles):
    status, out, err = _run(capsys, ["sweep", _good_csv(tmp_path), *extra])
    _assert_one_line_error(status, out, err, *needles)


def test_missing_file_and_file_or_example(tmp_path, capsys):
    missing = str(tmp_path / "nope.csv")
    _assert_one_line_error(*_run(capsys, ["detect", missing]), missing, "no such file")
    _assert_one_line_error(*_run(capsys, ["detect"]), "no FILE given", "--example")
    _assert_one_line_error(*_run(capsys, ["detect", _good_csv(tmp_path), "--example"]), "not both")


def test_unwritable_outputs(tmp_path, capsys):
    good = _good_csv(tmp_path)
    bad_dir = str(tmp_path / "no" / "such" / "dir")
    _assert_one_line_error(*_run(capsys, ["detect", good, "--curve", bad_dir + "/c.csv"]), "cannot write the curve")
    _assert_one_line_error(*_run(capsys, ["detect", good, "--plot", bad_dir + "/p.png"]), "cannot write the figure")


def test_bad_input_via_the_installed_command_prints_one_line(tmp_path):
    path = _csv(tmp_path, "t,force\n0,1\n0.01,oops\n")
    for argv in (["detect", path, "--json"], ["detect", path, "--a", "1"], ["sweep", path, "--b", "1,x"]):
        proc = subprocess.run(
            [sys.executable, "-m", "teleop", *argv], capture_output=True, text=True, timeout=60
        )
        assert proc.returncode == 2, proc
        assert proc.stdout == "" and len(proc.stderr.splitlines()) == 1 and "Traceback" not in proc.stderr


def test_detect_json_schema(tmp_path, capsys):
    status, out, err = _run(capsys, ["detect", _good_csv(tmp_path), "--json", "--collision-time", "0.6"])
    assert status == 0 and err == ""
    doc = json.loads(out)
    assert set(doc) >= {
        "n_samples", "sample_rate_hz", "params", "detections", "first_detection", "collision_time",
        "collision_time_source", "peaks", "di", "delay_s", "peak_delay_s",
    }
    assert doc["n_samples"] == 100 and doc["sample_rate_hz"] == pytest.approx(100.0)
    assert doc["params"] == {"a": 5, "b": 40, "min_slope_n_s": 0.1, "threshold": 10.0, "optimized": True}
    assert doc["collision_time"] == 0.6 and doc["collision_time_source"] == "given"
    assert doc["collision_fit"] is None
    assert set(doc["peaks"]) == {"optimized", "unoptimized"}
    for peaks in doc["peaks"].values():
        assert {"nip", "mip", "vtp"} <= set(peaks)
    assert doc["peaks"]["optimized"]["vtp"] == pytest.approx(41.0, rel=1e-6)
    assert doc["peaks"]["optimized"]["nip"] == 0 and doc["di"] == 1.0
    assert len(doc["detections"]) == 1 and set(doc["detections"][0]) >= {"index", "t", "kr_opt"}
    first = doc["first_detection"]
    assert first == doc["detections"][0] and first["kr_opt"] >= 10.0
    assert doc["delay_s"] == pytest.approx(first["t"] - 0.6)
    assert 0.0 < doc["delay_s"] <= doc["peak_delay_s"] <= 0.06


def test_detect_estimates_the_collision_time_and_says_so(tmp_path, capsys):
    good = _good_csv(tmp_path)
    status, out, _ = _run(capsys, ["detect", good, "--json"])
    doc = json.loads(out)
    assert doc["collision_time_source"] == "estimated"
    assert doc["collision_time"] == pytest.approx(0.6, abs=1e-3)
    fit = doc["collision_fit"]
    assert fit["slope_before_n_s"] == pytest.approx(-0.2, abs=1e-3)
    assert fit["slope_after_n_s"] == pytest.approx(-8.2, abs=1e-3)
    status, out, _ = _run(capsys, ["detect", good])
    assert status == 0 and "ESTIMATED" in out


def test_detect_no_detection_gives_nulls(tmp_path, capsys):
    t = np.arange(100) * 0.01
    path = _csv(tmp_path, "t,force\n" + "".join(f"{a!r},{-0.3 * a!r}\n" for a in t.tolist()))
    status, out, _ = _run(capsys, ["detect", path, "--json", "--collision-time", "0.5"])
    doc = json.loads(out)
    assert doc["detections"] == [] and doc["first_detection"] is None
    assert doc["delay_s"] is None and doc["di"] is None and doc["peaks"]["optimized"]["vtp"] is None


def test_detect_curve_csv_and_plot(tmp_path, capsys):
    curve_path = tmp_path / "out.csv"
    plot_path = tmp_path / "fig.png"
    status, out, err = _run(
        capsys, ["detect", "--example", "--curve", str(curve_path), "--plot", str(plot_path)]
    )
    assert status == 0 and err == ""
    assert "collision time: 4.500 s (given)" in out
    with curve_path.open() as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == ["t", "force", "k_anew", "k_ba", "kr", "kr_opt"]
    data = np.array(rows[1:], dtype=float)
    from detection import slope_ratio_curves
    from detection.io import load_force_curve

    example = load_force_curve(example_path())
    curves = slope_ratio_curves(example.t_s, example.force_n)
    np.testing.assert_array_equal(data[:, 0], example.t_s)
    np.testing.assert_array_equal(data[:, 1], example.force_n)
    np.testing.assert_array_equal(data[:, 5], curves.kr_opt)  # repr round-trips exactly
    np.testing.assert_array_equal(np.isnan(data[:, 3]), np.isnan(curves.k_ba))
    assert plot_path.stat().st_size > 10_000 and plot_path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_sweep_json_table_and_plot(tmp_path, capsys):
    plot_path = tmp_path / "sweep.png"
    status, out, err = _run(
        capsys, ["sweep", "--example", "--a", "5,10", "--b", "20:40:20", "--json", "--plot", str(plot_path)]
    )
    assert status == 0 and err == ""
    doc = json.loads(out)
    assert doc["collision_time"] == EXAMPLE_CONTACT_TIME_S and doc["collision_time_source"] == "given"
    pairs = [(r["a"], r["b"]) for r in doc["results"]]
    assert pairs == [(5, 20), (5, 40), (10, 20), (10, 40)]
    for r in doc["results"]:
        assert {"a", "b", "delay_s", "peak_delay_s", "di", "vtp", "nip", "mip"} <= set(r)
        assert r["vtp"] > 10 and r["peak_delay_s"] > 0
    # Fig. 14: the delay grows with a
    by = {(r["a"], r["b"]): r for r in doc["results"]}
    assert by[(10, 40)]["peak_delay_s"] > by[(5, 40)]["peak_delay_s"]
    assert plot_path.stat().st_size > 10_000
    status, out, _ = _run(capsys, ["sweep", "--example"])
    assert status == 0 and "peak_delay_s" in out and len(out.splitlines()) == 3 + 9


def test_help_lists_the_commands(capsys):
    status, out, _ = _run(capsys, ["--help"])
    assert status == 0 and "detect" in out and "sweep" in out
