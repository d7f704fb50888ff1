"""SimRig.run_periods (many command periods in one call) equals the loop of advance_samples it replaces.

Equal means bit for bit on the same path: the compiled batch against the compiled per-period loop, the
reference batch against the reference loop (the two paths agree to 1e-12: test_rig_kernel.py). Checked
on every delivered sample (time, value, seq, flags, the drive's report attached), every period's readout,
the rig's state afterwards (so a later call continues alike), with generated command sequences that
include refused commands, no command, zero-length and uneven periods, and every stop rule; then the two
users: the evaluation's case generation and the paper protocol of ``experiments``.
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from plant.interface import AxisCommand, AxisMode
from sim_plant import rig_kernel
from sim_plant.experiments import (
    COMMAND_PERIOD_S,
    DWELL_S,
    END_HOLD_S,
    PAPER_EXPERIMENTS,
    PULL_M,
    PUSH_M,
    START_HOLD_S,
    _PaperProtocol,
    rig_params_for,
    run_protocol,
    simulate,
)
from sim_plant.rig import SimRig

PATHS = [pytest.param(True, id="compiled",
                      marks=pytest.mark.skipif(not rig_kernel.available(), reason="numba not installed")),
         pytest.param(False, id="reference")]


def _same(a: Any, b: Any, where: str) -> None:
    if isinstance(a, float) and isinstance(b, float) and a != a and b != b:
        return
    if isinstance(a, tuple) and isinstance(b, tuple) and not hasattr(a, "__dataclass_fields__"):
        assert len(a) == len(b), f"{where}: {a!r} != {b!r}"
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{where}[{i}]")
    elif hasattr(a, "__dataclass_fields__"):
        for f in fields(a):
            _same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def _loop(rig: SimRig, t_end: list[float], cmds: list[AxisCommand | None], reach: float = math.nan,
          stop_at: float = math.inf, armed: float = -math.inf, post: float = math.inf,
          contact: float = math.nan) -> tuple[np.ndarray, np.ndarray, float]:
    """What run_periods replaces: a commander's loop over advance_samples, with the same stop rules."""
    samples, periods = [], []
    for t, cmd in zip(t_end, cmds):
        for s, pos, vel in rig.advance_samples(t, cmd):
            samples.append((s.t_s, s.force_n, s.seq, int(s.flags), pos, vel))
        r = rig.readout()
        periods.append((r.t_s, r.x_meas, r.x_ref, r.v_ref, r.contact_onset_s))
        onset = r.contact_onset_s
        if contact != contact and onset == onset and onset >= armed:
            contact = onset
        if (r.x_ref == reach and r.v_ref == 0.0) or r.t_s >= stop_at or (
                contact == contact and rig.t_s >= contact + post):
            break
    return np.array(samples, dtype=float).reshape(-1, 6), np.array(periods, dtype=float).reshape(-1, 5), contact


def _batch(rig: SimRig, t_end: list[float], cmds: list[AxisCommand | None], **rules: float
           ) -> tuple[np.ndarray, np.ndarray, float]:
    run = rig.run_periods(t_end, cmds, **rules)
    s = np.column_stack((run.sample_t_s, run.sample_force_n, run.sample_seq, run.sample_flags, run.sample_pos_m,
                         run.sample_vel_mps))
    p = np.column_stack((run.t_s, run.x_meas_m, run.x_ref_m, run.v_ref_mps, run.contact_onset_s))
    assert run.periods == len(p)
    return s, p, run.contact_s


def _assert_runs_equal(a: tuple[np.ndarray, np.ndarray, float], b: tuple[np.ndarray, np.ndarray, float],
                       where: str) -> None:
    assert a[0].shape == b[0].shape, f"{where}: samples {a[0].shape} != {b[0].shape}"
    assert np.array_equal(a[0], b[0], equal_nan=True), f"{where}: samples differ"
    assert a[1].shape == b[1].shape, f"{where}: periods {a[1].shape} != {b[1].shape}"
    assert np.array_equal(a[1], b[1], equal_nan=True), f"{where}: period readouts differ"
    _same(a[2], b[2], f"{where}: contact")


def _rigs(fast: bool, experiment: str = "4.5", seed: int = 3, start_pos_m: float | None = None
          ) -> tuple[SimRig, SimRig]:
    params = rig_params_for(PAPER_EXPERIMENTS[experiment])
    a, b = (SimRig(params, seed=seed, start_pos_m=start_pos_m, fast=fast) for _ in range(2))
    assert a.compiled == b.compiled == fast
    return a, b


def _after(a: SimRig, b: SimRig, where: str) -> None:
    """Both rigs continue alike: the same state, drive report, pending samples and next call."""
    _same(a.state, b.state, where + " state")
    assert a.drive_report == b.drive_report or (math.isnan(a.drive_report[0]) and math.isnan(b.drive_report[0]))
    t = a.t_s + 0.05
    cmd = AxisCommand(t, AxisMode.VELOCITY, -0.001, 0.01, 40.0, 99)
    _same(a.advance(t, cmd), b.advance(t, cmd), where + " next call")


@pytest.mark.parametrize("fast", PATHS)
@pytest.mark.parametrize("experiment", ["1.1", "2.3", "4.5"])
def test_a_push_and_return_equals_the_loop(fast: bool, experiment: str) -> None:
    a, b = _rigs(fast, experiment)
    x0 = a.state.pos_m
    there = AxisCommand(0.0, AxisMode.POSITION, x0 + 0.004, 0.004, 120.0, 1)
    back = AxisCommand(0.0, AxisMode.POSITION, x0 - 0.002, 0.002, 120.0, 2)
    t_end = [k * 0.01 + 0.01 for k in range(300)]
    cmds: list[AxisCommand | None] = [there] * 150 + [back] * 150
    _assert_runs_equal(_loop(a, t_end, cmds), _batch(b, t_end, cmds), experiment)
    _after(a, b, experiment)


_COMMANDS = st.one_of(
    st.none(),
    st.tuples(st.sampled_from([AxisMode.POSITION, AxisMode.VELOCITY, AxisMode.DISABLED]),
              st.floats(-0.01, 0.01), st.sampled_from([0.002, 0.01, 0.0, 5.0]), st.sampled_from([40.0, 120.0, -1.0])),
)


@pytest.mark.parametrize("fast", PATHS)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(steps=st.lists(st.tuples(_COMMANDS, st.sampled_from([0.0, 0.0003, 0.001, 0.0025, 0.01, 0.037]),
                                st.integers(1, 6)), min_size=1, max_size=12),
       split=st.integers(0, 40), seed=st.integers(0, 50))
def test_generated_sequences_equal_the_loop(fast: bool, steps: list[Any], split: int, seed: int) -> None:
    """Refused commands (zero or too high a velocity limit, a negative force limit), no command,
    zero-length and sub-tick periods, and a batch split into two calls at any period."""
    a, b = _rigs(fast, seed=seed)
    x0 = a.state.pos_m
    t, t_end, cmds = 0.0, [], []
    for spec, dt, repeat in steps:
        cmd = None if spec is None else AxisCommand(
            t, spec[0], x0 + spec[1] if spec[0] == AxisMode.POSITION else spec[1], spec[2], spec[3], len(cmds))
        for _ in range(repeat):
            t += dt
            t_end.append(t)
            cmds.append(cmd)
    loop = _loop(a, t_end, cmds)
    split = min(split, len(cmds))
    first = _batch(b, t_end[:split], cmds[:split])
    rest = _batch(b, t_end[split:], cmds[split:], contact_s=first[2])
    _assert_runs_equal(loop, (np.concatenate((first[0], rest[0])), np.concatenate((first[1], rest[1])), rest[2]),
                       "generated")
    _after(a, b, "generated")


@pytest.mark.parametrize("fast", PATHS)
def test_stop_rules_end_the_run_where_the_loop_breaks(fast: bool) -> None:
    for rule in ("reach", "time", "contact"):
        a, b = _rigs(fast, start_pos_m=rig_params_for(PAPER_EXPERIMENTS["4.5"]).contact.contact_pos_m - 0.002)
        x0 = a.state.pos_m
        target = x0 + 0.004 if rule != "reach" else x0 + 0.001  # reach: arrives before the bone
        cmd = AxisCommand(0.0, AxisMode.POSITION, target, 0.004, 120.0, 1)
        t_end = [k * 0.01 + 0.01 for k in range(400)]
        rules: dict[str, float] = {"reach": {"reach_setpoint_m": target}, "time": {"stop_at_s": 0.7333},
                                   "contact": {"contact_after_s": 0.0, "post_contact_s": 0.25}}[rule]
        loop = _loop(a, t_end, [cmd] * 400, reach=rules.get("reach_setpoint_m", math.nan),
                     stop_at=rules.get("stop_at_s", math.inf), armed=rules.get("contact_after_s", -math.inf),
                     post=rules.get("post_contact_s", math.inf))
        batch = _batch(b, t_end, [cmd] * 400, **rules)
        assert 10 < len(loop[1]) < 400, f"{rule}: the rule never fired ({len(loop[1])} periods)"
        _assert_runs_equal(loop, batch, rule)
        _after(a, b, rule)


@pytest.mark.skipif(not rig_kernel.available(), reason="numba not installed")
def test_auto_mode_switching_inside_a_run_equals_the_loop(monkeypatch: pytest.MonkeyPatch) -> None:
    """fast=None: the reference steps the first periods, the kernel the rest of the same call."""
    monkeypatch.setattr(rig_kernel, "_reference_ticks", 0)
    monkeypatch.setattr(rig_kernel, "auto_compiled", lambda: rig_kernel._reference_ticks >= 1000)
    params = rig_params_for(PAPER_EXPERIMENTS["4.5"])
    auto = SimRig(params, seed=2)
    x0 = auto.state.pos_m
    cmd = AxisCommand(0.0, AxisMode.POSITION, x0 + 0.003, 0.004, 120.0, 1)
    t_end = [k * 0.01 + 0.01 for k in range(200)]
    batch = _batch(auto, t_end, [cmd] * 200)
    assert auto.compiled
    monkeypatch.setattr(rig_kernel, "_reference_ticks", 0)
    loop = _loop(SimRig(params, seed=2), t_end, [cmd] * 200)
    _assert_runs_equal(loop, batch, "auto")


@pytest.mark.skipif(not rig_kernel.available(), reason="numba not installed")
def test_a_period_longer_than_the_output_arrays_is_refused() -> None:
    rig = SimRig(rig_params_for(PAPER_EXPERIMENTS["4.5"]), seed=1, fast=True)
    with pytest.raises(ValueError, match="longer than"):
        rig.run_periods([0.01, 10.0], [None, None])
    assert rig.t_s == pytest.approx(0.01)  # the first period ran; the rig is consistent for the next call


def test_mismatched_lengths_are_refused() -> None:
    rig = SimRig(rig_params_for(PAPER_EXPERIMENTS["4.5"]), seed=1, fast=False)
    with pytest.raises(ValueError, match="2 commands for 1 periods"):
        rig.run_periods([0.01], [None, None])


# -- the users --------------------------------------------------------------------------------------------


def _protocol_by_loop(experiment: str, seed: int, fast: bool) -> tuple[Any, ...]:
    """run_protocol's simulation as it was written: the commander called every period (simulate)."""
    preset = PAPER_EXPERIMENTS[experiment]
    params = rig_params_for(preset)
    proto = _PaperProtocol(preset.speed_mps, start_m=params.contact.contact_pos_m)
    duration = START_HOLD_S + (PULL_M + PUSH_M) / preset.speed_mps + DWELL_S + END_HOLD_S + 2.0
    state, samples, positions, onsets = simulate(params, proto, duration, seed, stop=proto.done, fast=fast)
    return state.t_s, samples, positions, onsets, proto.pull_end, proto.push_start, proto.push_end


@pytest.mark.parametrize("fast", PATHS)
@pytest.mark.parametrize("experiment", ["1.1", "3.3", "4.5"])
def test_the_paper_protocol_by_phases_equals_the_loop(fast: bool, experiment: str) -> None:
    t_end, samples, positions, onsets, pull_end, push_start, push_end = _protocol_by_loop(experiment, 4, fast)
    preset = PAPER_EXPERIMENTS[experiment]
    params = rig_params_for(preset)
    proto = _PaperProtocol(preset.speed_mps, start_m=params.contact.contact_pos_m)
    rig = SimRig(params, 4, fast=fast)
    duration = START_HOLD_S + (PULL_M + PUSH_M) / preset.speed_mps + DWELL_S + END_HOLD_S + 2.0
    runs = proto.run(rig, int(math.ceil(duration / COMMAND_PERIOD_S)))
    assert (proto.pull_end, proto.push_start, proto.push_end) == (pull_end, push_start, push_end)
    assert rig.state.t_s == t_end
    got = [(t, f, q, fl) for r in runs for t, f, q, fl in zip(r.sample_t_s.tolist(), r.sample_force_n.tolist(),
                                                              r.sample_seq.tolist(), r.sample_flags.tolist())]
    assert got == [(s.t_s, s.force_n, s.seq, int(s.flags)) for s in samples]
    assert [(t, x) for r in runs for t, x in zip(r.t_s.tolist(), r.x_meas_m.tolist())] == positions
    onset_rows = [o for r in runs for o in r.contact_onset_s.tolist()]
    assert [o for i, o in enumerate(onset_rows) if o == o and (i == 0 or o != onset_rows[i - 1])] == onsets


def test_run_protocol_records_the_loops_samples() -> None:
    """The record run_protocol builds from the phases is the one built from the loop's samples."""
    t_end, samples, positions, onsets, pull_end, push_start, _ = _protocol_by_loop("2.1", 0, rig_kernel.available())
    rec = run_protocol("2.1", seed=0)
    record_from = max(pull_end, push_start - 0.5)
    kept = [s for s in samples if s.t_s >= record_from - 1e-9]
    assert rec.t_s.tolist() == [s.t_s for s in kept]
    assert rec.force_n.tolist() == [s.force_n for s in kept]
    assert rec.saturated.tolist() == [s.saturated for s in kept]
    assert rec.duration_s == t_end
    pt, px = np.array([p[0] for p in positions]), np.array([p[1] for p in positions])
    assert np.array_equal(rec.pos_m, np.interp(rec.t_s, pt, px))
