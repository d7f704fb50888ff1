"""``detect`` on the project's recordings: MCAP input, warnings for streams that are not the sensor's, bad cells."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from detection.example import example_path
from detection.io import load_force_curve
from plant.interface import ForceSample
from teleop.cli import main
from teleop.telemetry import channels as tc
from teleop.telemetry.hub import Telemetry
from teleop.telemetry.sinks import McapFileSink


def _run(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[int, str, str]:
    try:
        status = main(argv)
    except SystemExit as exc:
        status = int(exc.code or 0)
    out, err = capsys.readouterr()
    return status, out, err


def _one_line_error(status: int, err: str, *needles: str) -> None:
    assert status == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in err, (n, err)


def _example() -> tuple[np.ndarray, np.ndarray]:
    data = np.genfromtxt(example_path(), delimiter=",", names=True)
    names = data.dtype.names
    assert names is not None
    return data[names[0]].astype(float), data[names[1]].astype(float)


def _mcap(path: Path, t: np.ndarray, f: np.ndarray, repeat_every: int = 0) -> Path:
    hub = Telemetry([McapFileSink(path)], tc.SLAVE_CHANNELS)
    for i, (ti, fi) in enumerate(zip(t, f)):
        hub.emit(tc.RIG_FORCE, ForceSample(float(ti), float(fi), i), float(ti))
        if repeat_every and i % repeat_every == 0:  # the same sample twice (a retransmission)
            hub.emit(tc.RIG_FORCE, ForceSample(float(ti), float(fi), i), float(ti))
    hub.close()
    return path


def test_detect_reads_an_mcap_like_the_csv_it_came_from(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    t, f = _example()
    path = _mcap(tmp_path / "s.mcap", t, f, repeat_every=7)
    curve = load_force_curve(path)
    assert np.array_equal(curve.t_s, t) and np.array_equal(curve.force_n, f)  # each sample once
    s_mcap, out_mcap, err = _run(capsys, ["detect", "--json", str(path)])
    s_csv, out_csv, _ = _run(capsys, ["detect", "--json", str(example_path())])
    assert s_mcap == s_csv == 0 and "warning" not in err
    a, b = json.loads(out_mcap), json.loads(out_csv)
    a.pop("file"), b.pop("file")
    assert a == b


def test_detect_on_an_mcap_without_sensor_samples_says_what_it_holds(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from teleop.protocol.messages import Feedback, SafetyState

    path = tmp_path / "observer.mcap"
    hub = Telemetry([McapFileSink(path)], tc.OBSERVER_CHANNELS)
    for i in range(100):
        hub.emit(tc.FEEDBACK, Feedback(i * 0.002, i, 1.0, 0.0, 0.0, 0.0, SafetyState.FOLLOWING))
    hub.close()
    status, _, err = _run(capsys, ["detect", str(path)])
    _one_line_error(status, err, "no force-sensor samples", "/rig/force", "feedback")
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap at all")
    status, _, err = _run(capsys, ["detect", str(tmp_path / "junk.mcap")])
    _one_line_error(status, err, "junk.mcap", "cannot read the MCAP")


def test_detect_warns_on_a_resampled_stream(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    t, f = _example()
    t5 = np.arange(t.size * 5) * (t[1] - t[0]) / 5 + t[0]
    path = tmp_path / "fast.csv"
    path.write_text("t,force\n" + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(t5, np.repeat(f, 5))))
    status, _, err = _run(capsys, ["detect", str(path)])
    assert status == 0 and "runs of 5 identical values" in err, err
    status, _, err = _run(capsys, ["detect", str(example_path())])  # the sensor's own samples: no warning
    assert status == 0 and "warning" not in err


def test_detect_warns_on_the_slaves_feedback_csv(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    t, f = _example()
    path = tmp_path / "feedback.csv"
    path.write_text("wall_s,t_s,force_n,pos_m,vel_mps,kr_opt,state\n"
                    + "".join(f"{1e9 + a!r},{float(a)!r},{float(b)!r},0,0,0,FOLLOWING\n" for a, b in zip(t, f)))
    status, _, err = _run(capsys, ["detect", str(path)])
    assert status == 0 and "feedback stream" in err and "not the force sensor's samples" in err


@pytest.mark.parametrize("cell", ["1e308", "-1e300", "2e6"])
def test_detect_refuses_forces_no_sensor_can_measure(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                     cell: str) -> None:
    t, f = _example()
    rows = [f"{float(a)!r},{float(b)!r}" for a, b in zip(t, f)]
    rows[100] = f"{float(t[100])!r},{cell}"
    path = tmp_path / "c.csv"
    path.write_text("t,force\n" + "\n".join(rows) + "\n")
    with _no_warnings():
        status, _, err = _run(capsys, ["detect", str(path)])
    _one_line_error(status, err, "line 102", "column 'force'", "N is beyond")


def test_detect_refuses_digit_grouping(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "c.csv"
    path.write_text("t,force\n0,1\n1_000,2\n")
    status, _, err = _run(capsys, ["detect", str(path)])
    _one_line_error(status, err, "line 3", "'1_000' is not a number")


def test_detect_refuses_two_force_columns(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "c.csv"
    path.write_text("t,force,Force\n0,1,2\n1,2,3\n")
    status, _, err = _run(capsys, ["detect", str(path)])
    _one_line_error(status, err, "2 columns named 'force'", "columns 2, 3")


class _no_warnings:
    """Fail on any warning (numpy overflow) while detect runs; pytest's filterwarnings=error does the same."""

    def __enter__(self) -> None:
        import warnings

        self._ctx = warnings.catch_warnings()
        self._ctx.__enter__()
        warnings.simplefilter("error")

    def __exit__(self, *exc: object) -> None:
        self._ctx.__exit__(*exc)
