"""``fracture-teleop stability`` and ``--controller`` on simulate/slave (issue 16), through the real CLI."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from teleop.cli import main
from tests.support import rt_argv

CONTROLLERS = Path(__file__).resolve().parents[2] / "examples" / "controllers.py"


def _run(capsys, argv: list[str]) -> tuple[int, str, str]:
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def test_stability_json_proves_the_default_configuration(capsys) -> None:
    rc, out, err = _run(capsys, ["stability", "--json"])
    assert rc == 0, err
    d = json.loads(out)
    assert d["ok"] and d["passive"] and d["reason"] == ""
    assert d["worst_case"]["environment"] == "contact 126300 N/m"
    assert d["worst_gain_margin_db"] >= 6.0 and d["worst_phase_margin_deg"] >= 45.0
    assert len(d["cases"]) == 45 and d["latencies_s"] == [0.0, 0.002, 0.005]
    assert d["law"]["name"] == "built-in admittance" and d["k_max_n_per_m"] == pytest.approx(63150.2, abs=1.0)


def test_stability_refuses_far_too_little_damping_with_exit_3_and_one_line(capsys, tmp_path) -> None:
    rc, out, err = _run(capsys, ["stability", "--controller", f"{CONTROLLERS}:underdamped"])
    assert rc == 3
    assert err.count("\n") == 1 and "NOT PROVEN" in err and "contact 126300 N/m at latency" in err
    assert "controllers.py:underdamped" in out  # the table is still printed
    cfg = tmp_path / "weak.toml"
    cfg.write_text("[admittance]\ndamping_n_s_per_m = 200\n")
    rc, out, err = _run(capsys, ["stability", "--config", str(cfg), "--json"])
    assert rc == 3 and not json.loads(out)["ok"] and err.count("\n") == 1


def test_stability_text_names_the_worst_case_and_latency_option(capsys) -> None:
    rc, out, _ = _run(capsys, ["stability", "--latency-ms", "1,4", "--controller", f"{CONTROLLERS}:dual_damping"])
    assert rc == 0
    assert "proven stable; worst case" in out and "sensor latencies 1, 4 ms" in out and "passive" in out
    rc, _, err = _run(capsys, ["stability", "--latency-ms", "12"])
    assert rc == 2 and "below one sensor period" in err


def test_stability_plot_writes_bode_nyquist_and_design_chart(capsys, tmp_path) -> None:
    out_png = tmp_path / "stab.png"
    rc, _, err = _run(capsys, ["stability", "--plot", str(out_png), "--chart-grid", "3"])
    assert rc == 0, err
    assert out_png.stat().st_size > 20_000


def test_simulate_refuses_an_unproven_law_before_anything_runs(capsys) -> None:
    rc, out, err = _run(capsys, ["simulate", "--experiment", "4.5", "--controller", f"{CONTROLLERS}:underdamped"])
    assert rc == 3 and out == ""
    assert err.count("\n") == 1 and "control law controllers.py:underdamped outside the proven stable region" in err


def test_simulate_with_the_built_in_equivalent_law_prints_the_built_in_results(capsys) -> None:
    rc, out_builtin, _ = _run(capsys, ["simulate", "--experiment", "4.5", "--json"])
    assert rc == 0
    rc, out_user, err = _run(capsys, ["simulate", "--experiment", "4.5", "--json", "--controller",
                                      f"{CONTROLLERS}:builtin_equivalent"])
    assert rc == 0, err
    a, b = json.loads(out_builtin), json.loads(out_user)
    assert a["runs"] == b["runs"] and a["summary"] == b["summary"]
    assert b["controller"]["conditioning"] == "hanus"


@pytest.mark.slow
def test_built_in_equivalent_law_gives_the_built_in_results_on_all_19_experiments() -> None:
    """Issue 16's acceptance: peak contact force and travel equal to 1e-6 (they are bit-identical)."""
    from sim_plant.experiments import PAPER_EXPERIMENTS

    from sim_plant.rig_kernel import prefer_compiled
    from teleop.core.parallel import map_cases

    assert len(PAPER_EXPERIMENTS) == 19
    # 38 lockstep sessions: on both cores, with the compiled rig (each pair is independent; results in order)
    with prefer_compiled():
        pairs = map_cases(_built_in_and_equivalent, list(PAPER_EXPERIMENTS), jobs=2)
    for exp, (a, b) in zip(PAPER_EXPERIMENTS, pairs):
        assert abs(a[0] - b[0]) <= 1e-6, exp  # peak contact force (N)
        assert abs(a[1] - b[1]) <= 1e-6, exp  # travel after contact (mm)
        assert a[2:] == b[2:], exp  # detections, clamp time, final state


def _built_in_and_equivalent(exp: str) -> tuple[tuple[object, ...], tuple[object, ...]]:
    """One experiment with the built-in admittance and with the equivalent user law (run in a worker)."""
    from teleop.studies.lockstep import SessionSpec, run_session
    from teleop.slave.control_law import load_controller

    law = load_controller(f"{CONTROLLERS}:builtin_equivalent", 0.001)
    out = []
    for spec in (SessionSpec(experiment=exp), SessionSpec(experiment=exp, controller=law)):
        r = run_session(spec)
        out.append((r.peak_contact_force_n, r.travel_after_contact_mm, tuple(r.detections_s), r.clamp_time_s,
                    r.final_state))
    return out[0], out[1]


def test_slave_refuses_an_unproven_law_before_opening_the_rig(capsys) -> None:
    rc, _, err = _run(capsys, ["slave", "--plant", "udp:127.0.0.1:9", "--operator", "steady", "--controller",
                               f"{CONTROLLERS}:underdamped"])
    assert rc == 3 and err.count("\n") == 1 and "outside the proven stable region" in err


@pytest.mark.multiprocess
def test_slave_process_runs_a_user_law_against_the_simulated_rig(tmp_path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(os.environ)  # the session's shared cache (tests/conftest.py)
    rig = subprocess.Popen(
        [sys.executable, "-m", "teleop", "sim-plant", "--listen", f"udp:127.0.0.1:{port}", "--experiment", "4.5",
         "--duration", "40", *rt_argv()],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env,
    )
    try:
        assert rig.stderr is not None  # its first lines: the scheduling it got, then where it listens
        line = next((ln for ln in iter(rig.stderr.readline, "") if "listening" in ln), "")
        assert "listening" in line, line
        slave = subprocess.run(
            [sys.executable, "-m", "teleop", "slave", "--plant", f"udp:127.0.0.1:{port}", "--operator", "hurried",
             "--speed-mm-s", "9", "--duration", "3.5", "--json", "--controller", f"{CONTROLLERS}:dual_damping",
             "--spin-ms", "0", *rt_argv()],  # as deployed: at normal priority a loaded host held it on FORCE_STALE
            capture_output=True, text=True, timeout=60, env=env,
        )
        assert slave.returncode == 0, slave.stderr
        report = json.loads(slave.stdout)
        # the user's law moved the axis and every safety stage after it still acted: detected and clamped
        states = [s for _, s in report["states"]]
        assert report["detections"] >= 1 and "COLLISION_CLAMPED" in states, (report["faults"], states)
        assert "FAULT" not in states, (report["faults"], states)
    finally:
        rig.terminate()
        rig.wait(timeout=10)
        if rig.stderr is not None:
            rig.stderr.close()
