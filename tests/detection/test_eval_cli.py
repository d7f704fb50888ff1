"""``fracture-teleop evaluate``: the quick suite end to end, and bad input."""

from __future__ import annotations

import json

import pytest

from detection import cli_evaluate
from detection.keys import COMPARED, KEYS
from detection.registry import DETECTORS
from teleop.cli import main


def test_detector_keys_of_the_cli_match_the_registry():
    assert tuple(DETECTORS) == KEYS


def test_quick_suite_runs_end_to_end(tmp_path, capsys):
    out = tmp_path / "report"
    assert main(["evaluate", "--suite", "quick", "--json", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    data = json.loads(captured.out)
    assert data["suite"] == "quick"
    assert [d["key"] for d in data["detectors"]] == list(COMPARED)
    groups = set(data["groups"])
    assert {"paper 100 Hz", "1 kHz", "contact after pause", "tissue only"} <= groups
    for d in data["detectors"]:
        assert d["test"]["n_contacts"] > 0 and d["test"]["non_collision_h"] > 0
        assert all(v["threshold"] is not None for v in d["calibration"].values())
    assert data["closed_loop"]["available"] in (True, False)
    assert "simulat" in captured.err and "scoring" in captured.err  # progress on stderr (simulating, or simulated when parallel)
    assert (out / "report.md").is_file() and (out / "delay_vs_false_alarms.png").is_file()


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["--detectors", "paper,bogus"], "unknown bogus"),
        (["--max-delay-s", "0"], "--max-delay-s"),
        (["--fa-target-per-h", "-1"], "--fa-target-per-h"),
        (["--suite", "huge"], "invalid choice"),
        (["--detectors", ","], "no detector named"),
    ],
)
def test_bad_options_are_one_line_exit_2(argv, needle, capsys):
    with pytest.raises(SystemExit) if argv[0] == "--suite" else _no_raise():
        status = main(["evaluate", *argv])
        assert status == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1


class _no_raise:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> bool:
        return False


def test_unwritable_out_fails_before_the_suite_runs(tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    assert main(["evaluate", "--out", str(blocker / "report")]) == 2
    captured = capsys.readouterr()
    assert captured.err.strip().splitlines() == [
        f"fracture-teleop evaluate: error: --out {blocker / 'report'}: cannot write there: Not a directory"
    ]  # one line, and no "simulating" progress: nothing was computed and thrown away


def test_closed_loop_only_runs_the_lockstep_sessions_and_the_lifted_envelope_keeps_the_approach_time(capsys):
    """``--closed-loop only``: no offline suite; the production detector's steady 9 mm/s approach from
    20 mm takes at most 1.15× the time it takes with no detector (the envelope's evidence, docs/safety.md)."""
    assert main(["evaluate", "--closed-loop", "only", "--detectors", "default", "--jobs", "1", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    closed = data["closed_loop"]
    assert closed["available"] and "detectors" not in data  # the offline comparison did not run
    assert set(closed["summary"]) == {"default", "none"}
    s = closed["summary"]["default"]["all"]
    assert s["missed"] == 0 and s["false_detections"] == 0 and s["invariant_violations"] == 0
    ratio = closed["approach_ratio"]["default"]
    assert ratio["meets_target"] and ratio["max_ratio"] <= 1.15


def test_closed_loop_skip_leaves_it_out(monkeypatch, capsys):
    import detection.evaluation.closed_loop as cl

    def _must_not_run(*a, **k):
        raise AssertionError("closed loop ran")

    monkeypatch.setattr(cl, "closed_loop_results", _must_not_run)
    assert main(["evaluate", "--closed-loop", "skip", "--detectors", "force-level", "--no-hindsight", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["closed_loop"] is None


def test_the_detection_command_alone_has_no_closed_loop_runner():
    """Layering (issue 11): detection.cli_evaluate never imports the session; the studies layer injects it."""
    import argparse

    from teleop.core.errors import UserError

    parser = argparse.ArgumentParser()
    cli_evaluate.add_arguments(parser)
    with pytest.raises(UserError, match="no closed-loop runner"):
        cli_evaluate.run(parser.parse_args(["--closed-loop", "only"]))
