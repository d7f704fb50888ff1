"""The fault injections of the lockstep session, registered once: every fault of the table has one.

Each :class:`InjectionKind` names the :class:`~teleop.slave.faults.Fault` it causes,
where between the parts of the closed loop it is injected, and the detection bound the
fault table promises (docs/safety.md, "Fault table"). The defined reaction is the
table's own (:data:`teleop.slave.faults.FAULTS`: HOLD or FAULT). The session
(:func:`teleop.studies.lockstep.run_session`) carries them out;
``tests/teleop/test_session_faults.py`` asserts that every ``Fault`` member has an
injection here and a row in docs/safety.md naming it, and runs each one, judging the
reaction and every period with the invariant monitor.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from teleop.slave.config import SlaveConfig
from teleop.slave.faults import Fault

__all__ = ["INJECTIONS", "InjectionKind", "injections_for"]

#: the acknowledgement delay each way of the ``rig_link_delay`` injection (docs/safety.md: 50 ms), s
RIG_LINK_DELAY_S = 0.05
#: what another commander does with the drive: ``drive_hijack`` retracts (−x, faster than any
#: setpoint of the slave's, so the drive's velocity disagrees); ``commander_taken`` holds position
HIJACK_VEL_MPS = -0.005


@dataclass(frozen=True, slots=True)
class InjectionKind:
    """One way to cause a fault in the lockstep session.

    Attributes
    ----------
    name
        The ``Injection.kind``.
    fault
        The fault it causes.
    where
        What it changes, in one line (which message, between which parts).
    bound_s
        The latest detection after the injection starts, s, from the slave's
        configuration and the master↔slave latency (the fault table's time bound
        plus the periods it takes to be seen).
    duration_s
        How long a registry run injects it (``math.inf``: until the end; a clock
        glitch is one period, another commander lets go after a while).
    across_processes
        Tests (``path::name``) that cause the same fault with real processes and
        sockets, where there are any (the registry test checks that they exist).
    """

    name: str
    fault: Fault
    where: str
    bound_s: Callable[[SlaveConfig, float], float]
    duration_s: float = math.inf
    across_processes: tuple[str, ...] = ()


def _sensor(c: SlaveConfig, _lat: float) -> float:
    return c.sensor_period_s + c.sensor_latency_s + 2 * c.control_period_s


def _axis(c: SlaveConfig, _lat: float) -> float:
    return 2 * c.control_period_s


def _command(c: SlaveConfig, lat: float) -> float:
    return lat + 2 * c.control_period_s


_KINDS = (
    InjectionKind("heartbeat_loss", Fault.HEARTBEAT_LOST, "the link drops the master's heartbeats",
                  # + one heartbeat period (10 ms): the loss may start just after one was sent
                  lambda c, lat: c.watchdog.heartbeat_timeout_s + 0.01 + lat + 2 * c.control_period_s,
                  across_processes=("tests/teleop/test_nodes_faults.py::"
                                    "test_master_killed_or_frozen_makes_the_slave_hold_within_the_watchdog",
                                    "tests/teleop/test_master_stall_cross_process.py::"
                                    "test_a_frozen_master_stops_the_axis_within_150ms_and_it_stays_stopped")),
    InjectionKind("command_loss", Fault.COMMAND_LOST, "the link drops the master's commands",
                  lambda c, lat: c.watchdog.command_timeout_s + lat + 2 * c.control_period_s),
    InjectionKind("command_invalid", Fault.COMMAND_INVALID, "the master's commands carry a NaN force", _command),
    InjectionKind("deadman_release", Fault.DEADMAN_RELEASED, "the master's commands carry deadman false", _command),
    InjectionKind("force_stale", Fault.FORCE_STALE, "the sensor's samples stop arriving",
                  lambda c, lat: c.force_stale_s + _sensor(c, lat)),
    InjectionKind("force_nan", Fault.FORCE_INVALID, "the sensor's samples read NaN", _sensor),
    InjectionKind("force_invalid", Fault.FORCE_INVALID, "the sensor flags its samples INVALID", _sensor),
    InjectionKind("force_out_of_order", Fault.FORCE_OUT_OF_ORDER, "the sensor repeats its previous sample", _sensor),
    InjectionKind("force_saturate", Fault.FORCE_SATURATED, "the sensor reads −35 N flagged SATURATED", _sensor),
    InjectionKind("force_limit", Fault.FORCE_LIMIT,
                  "the sensor reads 2 N of compression beyond force_limit_n (not flagged)", _sensor),
    InjectionKind("position_limit", Fault.POSITION_LIMIT,
                  "the encoder's zero shifts: it reads 1 mm beyond pos_max_m + pos_limit_tolerance_m (the drive's "
                  "position loop in the same frame)", _axis),
    InjectionKind("drive_limit", Fault.DRIVE_LIMIT, "the drive's states flag FORCE_LIMIT", _axis),
    InjectionKind("axis_invalid", Fault.AXIS_STATE_INVALID, "the drive's states read position NaN", _axis),
    InjectionKind("plant_link_loss", Fault.PLANT_LINK_LOST, "the rig link carries nothing either way",
                  lambda c, lat: c.watchdog.axis_state_timeout_s + 2 * c.control_period_s),
    InjectionKind("drive_fault", Fault.PLANT_FAULT, "the drive's states flag INTERNAL", _axis),
    InjectionKind("detector_error", Fault.DETECTOR_ERROR, "the collision detector raises InvalidSampleError",
                  _sensor),
    InjectionKind("clock_error", Fault.CLOCK_ERROR, "the slave's step time repeats the previous period's, once",
                  lambda c, lat: 2 * c.control_period_s, duration_s=0.0015),
    InjectionKind("rig_link_delay", Fault.RIG_LINK_DELAYED,
                  f"the rig link's delay grows to {RIG_LINK_DELAY_S * 1e3:.0f} ms each way at half the rate of time "
                  "(the rig acknowledges commands by RIG_AXIS_STATE.command_seq)",
                  # the acknowledgement age passes the limit one delay after the switch, is sustained,
                  # and is seen one more delay later
                  lambda c, lat: (c.watchdog.rig_ack_timeout_s + c.watchdog.rig_ack_sustain_s
                                  + 2 * RIG_LINK_DELAY_S + 2 * c.control_period_s),
                  across_processes=("tests/teleop/test_rig_link_impaired.py::"
                                    "test_a_link_that_goes_bad_mid_approach_stops_the_axis_and_names_the_cause",
                                    "tests/teleop/test_rig_link_impaired.py::"
                                    "test_a_bad_link_from_the_start_holds_the_axis_and_names_the_cause")),
    InjectionKind("drive_hijack", Fault.DRIVE_MISMATCH,
                  f"the drive follows another commander (VELOCITY {HIJACK_VEL_MPS * 1e3:g} mm/s), the rig says nothing",
                  lambda c, lat: c.watchdog.drive_mismatch_s + 2 * c.control_period_s + 0.005, duration_s=0.15),
    InjectionKind("commander_taken", Fault.COMMANDER_LOST,
                  "the rig's RIG_STATUS names another commander, which holds the drive in POSITION", _axis,
                  duration_s=0.15,
                  across_processes=("tests/teleop/test_commander_lost.py::"
                                    "test_the_rig_naming_another_commander_is_a_fault_of_the_slave",)),
)

#: every injection, by name
INJECTIONS: dict[str, InjectionKind] = {k.name: k for k in _KINDS}


def injections_for(fault: Fault) -> tuple[InjectionKind, ...]:
    """The injections that cause ``fault`` (empty: the fault has none; the registry test fails)."""
    return tuple(k for k in _KINDS if k.fault == fault)
