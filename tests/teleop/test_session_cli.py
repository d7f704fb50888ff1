"""``fracture-teleop simulate``: the JSON contract, plot/out files, one-line errors."""

from __future__ import annotations

import json

import pytest

from teleop.cli import main


# the stability proof is cached in the session's shared cache (tests/conftest.py)


def test_json_contract_plot_and_out(tmp_path, capsys) -> None:
    png = tmp_path / "run.png"
    out = tmp_path / "runs"
    assert main(["simulate", "--experiment", "4.5", "--json", "--plot", str(png), "--out", str(out)]) == 0
    doc = json.loads(capsys.readouterr().out)
    (run,) = doc["runs"]
    for key in ("experiment", "speed_mm_s", "contact_time_s", "detection_time_s", "clamp_time_s",
                "standstill_time_s", "travel_after_contact_mm", "peak_contact_force_n", "final_state", "faults"):
        assert key in run
    assert run["experiment"] == "4.5" and run["speed_mm_s"] == 9
    assert run["final_state"] == "COLLISION_CLAMPED" and run["faults"] == []
    assert doc["summary"]["detected"] == 1 and doc["stability"]["worst_gain_margin_db"] >= 6.0
    assert png.stat().st_size > 10_000
    assert (out / "run_4.5_9mm_s_default.json").is_file()
    header = (out / "run_4.5_9mm_s_default.csv").read_text().splitlines()[0]
    assert header.startswith("t_s,pos_m,fz_true_n")


def test_human_summary_and_contrast(capsys) -> None:
    assert main(["simulate", "--experiment", "4.5", "--detector", "none"]) == 0
    text = capsys.readouterr().out
    assert "4.5" in text and "0 detected" in text


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--experiment", "9.9"], "unknown experiment"),
        (["--speed-mm-s", "fast"], "--speed-mm-s"),
        (["--speed-mm-s", "50"], "0.1 … 20 mm/s"),
        (["--operator", "sleepy"], "--operator"),
        (["--gap-mm", "60"], "--gap-mm"),
        # behind the slave's soft limit (30 mm from the contact): it would never enable, and the run
        # would only look like an approach that never reached the bone
        (["--gap-mm", "40"], "soft limits"),
        (["--config", "/nonexistent/slave.toml"], "cannot read"),
    ],
)
def test_bad_input_is_one_line_exit_2(argv, words, capsys) -> None:
    try:
        rc = main(["simulate", *argv])
    except SystemExit as exc:  # argparse's own check (choices): the same one line, exit 2
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err
