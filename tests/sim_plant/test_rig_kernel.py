"""The compiled rig kernel (sim_plant.rig_kernel) equals the reference rig_step to 1e-12, over whole traces.

Every comparison is field by field on everything the rig emits (each AxisState and ForceSample), its
ground truth each period, and its full state at points along the trace and at the end: the paper
protocol on the ideal, realistic and all-disturbances rigs for several experiments; closed-loop sessions;
and generated command sequences (hypothesis) that reach refusals, timeouts, following errors and
sub-tick calls.
"""

from __future__ import annotations

import math
import os
from dataclasses import fields, replace
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from plant.interface import AxisCommand, AxisMode, AxisState, DriveFault
from sim_plant import rig_kernel
from sim_plant.disturbances import Disturbances
from sim_plant.experiments import PAPER_EXPERIMENTS, _PaperProtocol, rig_params_for, simulate
from sim_plant.rig import SimRig

pytestmark = pytest.mark.skipif(not rig_kernel.available(), reason="numba not installed (the 'fast' extra)")

TOL = 1e-12


def _close(a: Any, b: Any, where: str) -> None:
    if isinstance(a, float) or isinstance(b, float):
        if math.isnan(a) and math.isnan(b):
            return
        assert a == b or math.isclose(a, b, rel_tol=TOL, abs_tol=TOL), f"{where}: {a!r} != {b!r}"
    elif isinstance(a, tuple) and not hasattr(a, "__dataclass_fields__"):
        assert isinstance(b, tuple) and len(a) == len(b), f"{where}: {a!r} != {b!r}"
        for i, (x, y) in enumerate(zip(a, b)):
            _close(x, y, f"{where}[{i}]")
    elif hasattr(a, "__dataclass_fields__"):
        assert type(a) is type(b), f"{where}: {type(a).__name__} != {type(b).__name__}"
        for f in fields(a):
            _close(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def _outputs_close(ref: list, fast: list, where: str) -> None:
    assert len(ref) == len(fast), f"{where}: {len(ref)} != {len(fast)} telemetry values"
    for i, (a, b) in enumerate(zip(ref, fast)):
        _close(a, b, f"{where}: item {i}")


def _rig(kind: str, experiment: str) -> Any:
    preset = PAPER_EXPERIMENTS[experiment]
    if kind == "all_on":  # stick-slip too (off in the realistic rig)
        return replace(rig_params_for(preset), disturbances=Disturbances.all_on())
    return rig_params_for(preset, rig=kind)


@pytest.mark.parametrize(("kind", "experiment"), [("ideal", "1.1"), ("realistic", "2.3"), ("all_on", "3.2"),
                                                  ("all_on", "4.5")])
def test_paper_protocol_trace_equal(kind: str, experiment: str) -> None:
    """The whole protocol, at no less than 4 mm/s (the tissue and contact of the experiment; 1 mm/s: below)."""
    params = _rig(kind, experiment)
    speed = max(PAPER_EXPERIMENTS[experiment].speed_mps, 0.004)
    ref_rig = SimRig(params, seed=5, fast=False)
    fast_rig = SimRig(params, seed=5, fast=True)
    assert fast_rig.compiled and not ref_rig.compiled
    proto = _PaperProtocol(speed, start_m=params.contact.contact_pos_m)
    period = 0.01
    k = 0
    while not proto.done(k * period, ref_rig.state) and k < 5000:
        t = k * period
        cmd = proto(t, ref_rig.state)
        where = f"{kind} {experiment} t={t:.2f}"
        _outputs_close(ref_rig.advance(t + period, cmd), fast_rig.advance(t + period, cmd), where)
        _close(ref_rig.truth, fast_rig.truth, where + " truth")
        if k % 97 == 0:
            _close(ref_rig.state, fast_rig.state, where + " state")
        k += 1
    assert proto.phase == 4  # the whole protocol ran: pull, dwell, push through contact, hold
    assert math.isfinite(ref_rig.state.contact_time_s)
    _close(ref_rig.state, fast_rig.state, f"{kind} {experiment} final state")


def test_simulate_records_equal() -> None:
    """experiments.simulate (what run_protocol uses) gives the same samples either way (1.1 at its 1 mm/s)."""
    params = _rig("realistic", "1.1")
    out = []
    for fast in (False, True):
        proto = _PaperProtocol(PAPER_EXPERIMENTS["1.1"].speed_mps, start_m=params.contact.contact_pos_m)
        out.append(simulate(params, proto, 20.0, seed=2, stop=proto.done, fast=fast))
    (s_ref, f_ref, p_ref, o_ref), (s_fast, f_fast, p_fast, o_fast) = out
    _outputs_close(f_ref, f_fast, "samples")
    _close(tuple(p_ref), tuple(p_fast), "positions")
    _close(tuple(o_ref), tuple(o_fast), "onsets")
    _close(s_ref, s_fast, "final state")


def test_closed_loop_session_equal(monkeypatch: pytest.MonkeyPatch) -> None:
    """A lockstep session (operator, slave, rig) on the realistic rig: its result and whole trace."""
    from teleop.studies.lockstep import SessionSpec, run_session

    spec = SessionSpec(experiment="4.5", rig="realistic", seed=1, record=True)
    monkeypatch.setattr(rig_kernel, "auto_compiled", lambda: True)
    fast = run_session(spec)
    monkeypatch.setattr(rig_kernel, "auto_compiled", lambda: False)
    ref = run_session(spec)
    assert ref.to_json_dict() == fast.to_json_dict() or _json_close(ref.to_json_dict(), fast.to_json_dict())
    assert ref.trace is not None and fast.trace is not None
    for name, values in ref.trace.items():
        _close(tuple(values), tuple(fast.trace[name]), f"trace {name}")


def _json_close(a: Any, b: Any) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_json_close(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(_json_close(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=TOL, abs_tol=TOL)
    return bool(a == b)


_STEP = st.tuples(
    st.sampled_from(["none", "vel", "pos", "disable", "bad", "weak", "weak"]),
    st.floats(-0.02, 0.02),
    st.sampled_from([0.0, 0.0002, 0.0005, 0.001, 0.0013, 0.01, 0.05, 0.2]),
)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(["ideal", "realistic", "all_on"]), seed=st.integers(0, 2**40),
       steps=st.lists(_STEP, min_size=1, max_size=60))
def test_generated_command_sequences_equal(kind: str, seed: int, steps: list[tuple[str, float, float]]) -> None:
    params = _rig(kind, "2.1")
    ref_rig = SimRig(params, seed=seed, fast=False)
    fast_rig = SimRig(params, seed=seed, fast=True)
    t = 0.0
    for i, (what, value, dt) in enumerate(steps):
        cmd: AxisCommand | None
        if what == "none":
            cmd = None
        elif what == "vel":
            cmd = AxisCommand(t, AxisMode.VELOCITY, value, 0.02, 40.0, i)
        elif what == "pos":
            cmd = AxisCommand(t, AxisMode.POSITION, value * 0.5, 0.01, 40.0, i)
        elif what == "disable":
            cmd = AxisCommand(t, AxisMode.DISABLED, 0.0, 0.0, 0.0, i)
        elif what == "bad":  # refused: a limit outside the drive's
            cmd = AxisCommand(t, AxisMode.VELOCITY, value, -1.0, 40.0, i)
        else:  # a fast move with too little force: saturation, then a following error (latched)
            cmd = AxisCommand(t, AxisMode.POSITION, 0.004 if value > 0 else -0.004, 0.05, 0.5, i)
        t += dt
        where = f"step {i} ({what}) to t={t:.4f}"
        _outputs_close(ref_rig.advance(t, cmd), fast_rig.advance(t, cmd), where)
        _close(ref_rig.truth, fast_rig.truth, where + " truth")
    _close(ref_rig.state, fast_rig.state, "final state")


@pytest.mark.parametrize(("rate_hz", "period"), [(1000.0, 0.01), (100.0, 0.0013)])
def test_advance_samples_is_advance_filtered(rate_hz: float, period: float) -> None:
    """advance_samples (the evaluation's case generation) = advance's samples, each with the report before it."""
    params = _rig("realistic", "2.3")
    params = replace(params, sensor=replace(params.sensor, rate_hz=rate_hz))
    full = SimRig(params, seed=4, fast=True)
    ref_rig, fast_rig = SimRig(params, seed=4, fast=False), SimRig(params, seed=4, fast=True)
    assert math.isnan(fast_rig.drive_report[0]) and math.isnan(ref_rig.drive_report[0])
    pos = vel = math.nan
    n = 60 if period >= 0.01 else 150
    for k in range(n):
        t = k * period
        cmd = AxisCommand(t, AxisMode.VELOCITY, 0.003 if k < 0.6 * n else -0.002, 0.02, 40.0, k) if k % 3 else None
        expected = []
        for o in full.advance(t + period, cmd):
            if isinstance(o, AxisState):
                pos, vel = o.pos_m, o.vel_mps
            else:
                expected.append((o, pos, vel))
        got_ref, got_fast = ref_rig.advance_samples(t + period, cmd), fast_rig.advance_samples(t + period, cmd)
        _close(tuple(expected), tuple(got_fast), f"t={t:.4f} fast")
        _close(tuple(expected), tuple(got_ref), f"t={t:.4f} reference")
        _close(full.drive_report, fast_rig.drive_report, f"t={t:.4f} drive report")
        _close(full.drive_report, ref_rig.drive_report, f"t={t:.4f} reference drive report")
    _close(ref_rig.state, fast_rig.state, "final state")


def test_readout_is_the_state_while_current() -> None:
    """SimRig.readout (experiments.simulate's per-period view): the state's fields, never a stale one."""
    rig = SimRig(_rig("realistic", "1.1"), seed=3, fast=True)
    rig.advance(0.25, AxisCommand(0.0, AxisMode.VELOCITY, 0.004, 0.02, 40.0, 1))
    view, state = rig.readout(), rig.state
    for name in ("t_s", "x_meas", "x_ref", "v_ref", "contact_onset_s", "faults", "pending"):
        _close(getattr(state, name), getattr(view, name), name)
    rig.advance(0.26)
    assert view.t_s == state.t_s  # the readout's own fields stay as read
    with pytest.raises(RuntimeError, match="moved on"):
        _ = view.integ


def test_a_following_error_is_latched_alike() -> None:
    """The generated sequences reach it too; here it is certain (then a disable clears it)."""
    params = _rig("realistic", "2.1")
    ref_rig, fast_rig = SimRig(params, seed=1, fast=False), SimRig(params, seed=1, fast=True)
    for k in range(14):
        mode = AxisMode.DISABLED if k == 12 else AxisMode.POSITION
        cmd = AxisCommand(0.01 * k, mode, -0.004, 0.05, 0.5, k)
        _outputs_close(ref_rig.advance(0.01 * (k + 1), cmd), fast_rig.advance(0.01 * (k + 1), cmd), f"period {k}")
        if k == 10:
            assert ref_rig.state.faults & DriveFault.FOLLOWING_ERROR
    assert not ref_rig.state.faults & DriveFault.FOLLOWING_ERROR
    _close(ref_rig.state, fast_rig.state, "final state")


def test_state_set_from_outside_is_taken_over() -> None:
    """Assigning SimRig.state (as a test or a restart does) re-seeds the engine from that state."""
    params = _rig("realistic", "1.1")
    a = SimRig(params, seed=3, fast=True)
    b = SimRig(params, seed=3, fast=False)
    cmd = AxisCommand(0.0, AxisMode.VELOCITY, -0.002, 0.02, 40.0, 1)
    a.advance(0.3, cmd)
    b.advance(0.3, cmd)
    snapshot = b.state
    a.state = snapshot
    _close(a.state, snapshot, "after assignment")
    _outputs_close(b.advance(0.6), a.advance(0.6), "after assignment")
    _close(a.state, b.state, "state")


def test_no_numba_falls_back_to_the_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(rig_kernel, "available", lambda: False)
    assert not SimRig(_rig("ideal", "1.1"), seed=0).compiled
    assert not SimRig(_rig("ideal", "1.1"), seed=0, fast=True).compiled


def test_auto_mode_switches_to_the_kernel_mid_run_exactly(monkeypatch: pytest.MonkeyPatch) -> None:
    """fast=None starts on the reference and switches once the process has stepped enough ticks."""
    monkeypatch.setattr(rig_kernel, "_reference_ticks", 0)
    monkeypatch.setattr(rig_kernel, "auto_compiled", lambda: rig_kernel._reference_ticks >= 500)
    params = _rig("realistic", "4.5")
    auto, ref = SimRig(params, seed=2), SimRig(params, seed=2, fast=False)
    assert not auto.compiled
    switched_at = None
    for k in range(1, 600):
        cmd = AxisCommand((k - 1) * 1e-3, AxisMode.VELOCITY, 0.004, 0.02, 40.0, k)
        _outputs_close(ref.advance(k * 1e-3, cmd), auto.advance(k * 1e-3, cmd), f"period {k}")
        if auto.compiled and switched_at is None:
            switched_at = k
    assert switched_at == 250  # 2 ticks per period: 500 ticks
    _close(ref.state, auto.state, "final state")


def test_mode_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    for value, expected in (("0", "off"), ("off", "off"), ("1", "on"), ("auto", "auto"), ("", "auto")):
        monkeypatch.setenv("FRACTURE_TELEOP_JIT", value)
        assert rig_kernel.mode() == expected
    monkeypatch.delenv("FRACTURE_TELEOP_JIT")
    with rig_kernel.prefer_compiled():
        assert rig_kernel.mode() == "on"
    assert "FRACTURE_TELEOP_JIT" not in os.environ  # restored: a command run in-process leaves no trace
    monkeypatch.setenv("FRACTURE_TELEOP_JIT", "0")
    with rig_kernel.prefer_compiled():  # the user's choice stands
        assert rig_kernel.mode() == "off"
    assert os.environ["FRACTURE_TELEOP_JIT"] == "0"
