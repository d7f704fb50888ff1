"""Every fault of docs/safety.md injected in the lockstep simulation (rig, slave core, scripted operator).

The injections come from the registry (:mod:`teleop.studies.injections`): every ``Fault`` member must
have one and a row in docs/safety.md's fault table naming it. Each run: experiment 4.5 at 9 mm/s, the fault injected 0.3 s into the approach
(while moving toward the proximal fragment), run until 0.9 s after it.
Checked: the state and fault name, the reaction's time bound, that every
setpoint change respects the deceleration limit, that the axis comes to a
standstill and holds its position (never continued motion), and no contact.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from teleop.core.errors import ConfigError
from teleop.protocol.messages import SafetyState
from teleop.studies import Injection, SessionSpec
from teleop.studies.injections import INJECTIONS, RIG_LINK_DELAY_S, injections_for
from teleop.slave.faults import FAULTS, Fault, Reaction
from tests.teleop.monitor import run_checked
from teleop.slave.config import LimitParams, SlaveConfig
from teleop.slave.invariants import MonitorLimits

INJECT_AT = 0.3  # s after the push began
CFG = SlaveConfig()
T = CFG.control_period_s
SENSOR = CFG.sensor_period_s
LINK = 0.001  # session default master<->slave latency

ROOT = Path(__file__).resolve().parents[2]


def _fault_table_rows() -> dict[str, str]:
    """docs/safety.md's fault table: fault name -> its row."""
    text = (ROOT / "docs" / "safety.md").read_text(encoding="utf-8")
    table = text[text.index("## Fault table"):]
    rows = {}
    for line in table.splitlines():
        m = re.match(r"\| `([A-Z_]+)` \|", line)
        if m:
            rows[m.group(1)] = line
    return rows


def test_every_fault_has_an_injection_and_a_row_in_the_docs_naming_it() -> None:
    rows = _fault_table_rows()
    for fault in Fault:
        kinds = injections_for(fault)
        assert kinds, f"{fault.value}: no injection in teleop.studies.injections"
        assert fault.value in rows, f"{fault.value}: no row in docs/safety.md's fault table"
        for kind in kinds:
            assert f"`[{kind.name}]`" in rows[fault.value], f"{fault.value}: its row does not name [{kind.name}]"
    assert set(rows) == {f.value for f in Fault}, "a row for a fault that does not exist"
    assert set(FAULTS) == set(Fault)
    # the tests with real processes the registry names exist
    for kind in INJECTIONS.values():
        for node in kind.across_processes:
            path, name = node.split("::")
            assert f"def {name}(" in (ROOT / path).read_text(encoding="utf-8"), node


@pytest.fixture(scope="module")
def push_start() -> float:
    r = run_checked(SessionSpec(experiment="4.5", speed_mm_s=9.0, record=False, max_duration_s=1.5))
    assert math.isfinite(r.push_start_s)
    return r.push_start_s


@pytest.mark.parametrize("kind", list(INJECTIONS))
def test_injected_fault_is_detected_and_the_axis_stops_within_limits(kind: str, push_start: float) -> None:
    """Each injection of the registry, 0.3 s into the approach: the fault table's reaction, in bound, and
    every period of the run judged by the invariant monitor (``run_checked``)."""
    inj = INJECTIONS[kind]
    state = SafetyState.HOLD if FAULTS[inj.fault].reaction == Reaction.HOLD else SafetyState.FAULT
    name, bound = inj.fault.value, inj.bound_s(CFG, LINK)
    t_inj = push_start + INJECT_AT
    monitor = None
    if kind == "plant_link_loss":
        # the slave's stop never reaches the drive: the drive's own command timeout (100 ms on the
        # simulated rig) decelerates it, so the axis may stop that much later (docs/safety.md)
        from sim_plant.params import AxisParams

        monitor = MonitorLimits.from_config(CFG, ramp_delay_s=AxisParams().command_timeout_s + 2 * T)
    if kind == "rig_link_delay":
        # the slave's stop reaches the drive one rig-link delay late
        monitor = MonitorLimits.from_config(CFG, ramp_delay_s=RIG_LINK_DELAY_S + 2 * T)
    r = run_checked(SessionSpec(experiment="4.5", speed_mm_s=9.0, record=True, max_duration_s=t_inj + 0.9,
                                injections=(Injection(kind, INJECT_AT, inj.duration_s),), monitor=monitor))
    assert r.push_start_s == pytest.approx(push_start)
    assert name in r.faults, r.faults
    assert r.final_state == state.name
    tr = {k: np.asarray(v) for k, v in r.trace.items()}
    t = tr["t_s"]
    st = tr["state"]
    before = (t < t_inj - T)
    assert np.all(st[before & (t > push_start)] == SafetyState.FOLLOWING)
    reacted = np.nonzero((t >= t_inj) & (st != SafetyState.FOLLOWING))[0]
    assert reacted.size, "no reaction"
    t_react = t[reacted[0]]
    assert t_react - t_inj <= bound + 1e-9, f"{kind}: reacted after {t_react - t_inj:.4f} s > {bound:.4f} s"
    # never an abrupt stop: every setpoint step within the deceleration (and acceleration) limit
    v = tr["v_setpoint_mps"]
    dv = np.abs(np.diff(v))
    assert np.all(dv <= CFG.limits.max_decel_mps2 * T + 1e-12)
    # ... and never continued motion: standstill within the stop time (+ the drive's own reaction;
    # another commander moves the drive until it lets go)
    stop_by = max(t_react, t_inj + (inj.duration_s if math.isfinite(inj.duration_s) else 0.0)) \
        + CFG.limits.stop_time_s + 0.15
    late = t > stop_by
    after_stop = v[t > t_react + CFG.limits.stop_time_s + 2 * T]
    pos = tr["pos_m"]
    if FAULTS[inj.fault].relief == "none":
        assert np.all(after_stop == 0.0) or kind == "plant_link_loss"
        assert np.ptp(pos[late]) < 2e-5, f"{kind}: moved {np.ptp(pos[late]) * 1e3:.3f} mm while holding"
    else:
        # only the relief direction may move: here away from the bone (compression; beyond pos_max)
        assert np.all(after_stop <= 0.0)
        assert pos[late].max() - pos[late][0] < 2e-5, f"{kind}: advanced toward the bone while holding"
    assert np.max(tr["contact_force_n"]) < 1.0  # the fault came before the bone: no collision


def test_fault_state_disables_the_drive_after_holding() -> None:
    r = run_checked(SessionSpec(experiment="4.5", speed_mm_s=9.0, record=True, max_duration_s=2.4,
                                injections=(Injection("drive_fault", INJECT_AT, 0.05),)))
    assert r.final_state == "FAULT"  # stays, although the drive fault bit went away: needs reset()


def _trace(r) -> dict[str, np.ndarray]:
    return {k: np.asarray(v) for k, v in r.trace.items()}


def _assert_held_from_first_hold(tr: dict[str, np.ndarray], label: str) -> None:
    """From the first HOLD period on: HOLD in every period, no velocity toward the bone after the
    stop ramp, and the axis does not advance (the whole trace, not the final state)."""
    t, st, v, pos = tr["t_s"], tr["state"], tr["v_setpoint_mps"], tr["pos_m"]
    first = int(np.argmax(st == SafetyState.HOLD))
    assert st[first] == SafetyState.HOLD, f"{label}: never in HOLD"
    assert np.all(st[first:] == SafetyState.HOLD), f"{label}: left HOLD without a fresh deadman press"
    after_ramp = t > t[first] + CFG.limits.stop_time_s + T
    moving = np.count_nonzero(v[after_ramp] > 0.0)
    assert moving == 0, f"{label}: {moving} periods in HOLD with a setpoint toward the bone"
    stopped = np.nonzero(after_ramp)[0][0]
    travel = pos[stopped:].max() - pos[stopped]
    assert travel < 2e-5, f"{label}: {travel * 1e3:.3f} mm of travel toward the bone in HOLD"


def test_hold_recovers_only_after_a_fresh_deadman_press() -> None:
    # issue 10 item 1: the heartbeat comes back after 0.2 s; the hurried operator keeps the deadman held.
    # HOLD must hold in every period (before the fix it followed the operator: 841 periods, 1.6 mm).
    r = run_checked(SessionSpec(experiment="4.5", speed_mm_s=9.0, record=True, max_duration_s=2.6,
                                injections=(Injection("heartbeat_loss", INJECT_AT, 0.2),)))
    assert r.final_state == "HOLD"
    _assert_held_from_first_hold(_trace(r), "heartbeat loss")
    # a deadman release-and-press recovers, and only after the press does the axis move toward the bone
    r = run_checked(SessionSpec(experiment="4.5", speed_mm_s=9.0, max_duration_s=3.0, record=True,
                                injections=(Injection("deadman_release", INJECT_AT, 0.2),)))
    assert r.final_state in ("FOLLOWING", "COLLISION_CLAMPED")
    tr = _trace(r)
    t, st, v = tr["t_s"], tr["state"], tr["v_setpoint_mps"]
    t_press = r.push_start_s + INJECT_AT + 0.2 + LINK
    first = int(np.argmax(st == SafetyState.HOLD))
    resumed = first + int(np.argmax(st[first:] != SafetyState.HOLD))
    assert t[resumed] >= t_press - 1e-9
    assert np.all(v[(t > t[first] + CFG.limits.stop_time_s + T) & (t < t_press)] <= 0.0)


def test_a_frozen_master_that_comes_back_with_the_deadman_held_stays_stopped() -> None:
    # issue 10 item 2: the master stalls (no commands, no heartbeats) for 0.2 s; its operator never
    # lets go of the deadman. Commands going stale must not forget that it is held: no new press.
    # (Its commands come back 20 ms after its heartbeat, as after a SIGCONT when the heartbeat is
    # sent first: the first fresh command with the deadman held arrives with no cause left.)
    freeze = (Injection("heartbeat_loss", INJECT_AT, 0.2), Injection("command_loss", INJECT_AT, 0.22))
    r = run_checked(SessionSpec(experiment="4.5", speed_mm_s=9.0, record=True, max_duration_s=2.6,
                                injections=freeze))
    assert r.final_state == "HOLD"
    _assert_held_from_first_hold(_trace(r), "frozen master")


def test_force_limit_without_detector_holds_below_sensor_saturation() -> None:
    cfg = SlaveConfig(limits=LimitParams(force_limit_n=15.0, force_limit_hysteresis_n=2.0))
    r = run_checked(SessionSpec(experiment="4.5", speed_mm_s=9.0, detector="none", config=cfg))
    assert "FORCE_LIMIT" in r.faults and r.final_state == "HOLD"
    assert r.peak_abs_sensor_force_n < 15.0 + 5.0  # overshoot of the stop at the deceleration limit
    assert r.peak_abs_sensor_force_n < 35.0


def test_soft_position_limit_is_never_crossed() -> None:
    cfg = SlaveConfig(limits=LimitParams(pos_min_m=-0.0025))  # the protocol pulls 4 mm
    r = run_checked(SessionSpec(experiment="4.5", speed_mm_s=9.0, config=cfg, record=True, max_duration_s=2.0))
    pos = np.asarray(r.trace["pos_m"])
    assert pos.min() >= cfg.limits.pos_min_m - cfg.limits.pos_limit_tolerance_m
    assert "POSITION_LIMIT" not in r.faults  # the braking curve stops it before the fault


def test_bad_configuration_is_refused_before_anything_moves() -> None:
    with pytest.raises(ConfigError, match="max_decel_mps2"):
        run_checked(SessionSpec(config=SlaveConfig(limits=LimitParams(max_decel_mps2=2.0))))
    with pytest.raises(ConfigError, match="sensor_rate_hz"):
        run_checked(SessionSpec(config=SlaveConfig(sensor_rate_hz=200.0)))
