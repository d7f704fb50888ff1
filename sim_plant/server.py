"""The simulated rig as a MAVLink 2 protocol server (the rig's SITL).

:class:`SimPlantServer` runs a :class:`sim_plant.rig.SimRig` against the wall
clock (``speedup`` x faster if asked) behind a :class:`plant.endpoint.MavEndpoint`,
speaking exactly the dialect of the real rig (docs/protocol.md):

- RIG_FORCE_SAMPLE at the sensor rate and RIG_AXIS_STATE at the drive's state
  rate, both on the rig's clock (with ``speedup`` X, X times as many per wall
  second);
- HEARTBEAT at 1 Hz, RIG_STATUS at 2 Hz (and at once after a refused
  command, a change of commander and when a commander's stall begins or
  ends), RIG_SENSOR_CONFIG and RIG_AXIS_CONFIG at 1 Hz, on the wall clock;
- RIG_AXIS_COMMAND passes the single-commander gate (:mod:`plant.commander`:
  the first source that enables the drive commands it until it disables or
  falls silent for its lease, ``ServerConfig.commander_lease_s``, reported in
  RIG_AXIS_CONFIG.commander_lease_ms; any other source's commands are refused,
  counted in RIG_STATUS.commands_refused_busy and named by STATUSTEXT at most
  once a second per source), then goes to the SimRig, which decides: commands
  outside the drive's limits are refused (reported in RIG_STATUS and by
  STATUSTEXT), and without a valid command for the drive's command timeout
  (100 ms) it decelerates within its limit and holds.

The loop is I/O at the edge: all physics is the SimRig's; :meth:`SimPlantServer.step`
takes the wall time as an argument and is what tests drive.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from plant.commander import DEFAULT_LEASE_S, CommanderGate, Source
from plant.dialect import CONFIG_PERIOD_S, HEARTBEAT_PERIOD_S, STATUS_PERIOD_S, load
from plant.dialect.convert import (
    AxisConfig,
    ConversionError,
    RigStatus,
    SensorConfig,
    axis_config_msg,
    axis_state_msg,
    force_sample_msg,
    rig_status_msg,
    sensor_config_msg,
    to_axis_command,
)
from plant.endpoint import MavEndpoint
from plant.interface import AxisCommand, AxisMode, AxisState, DriveFault, ForceSample
from sim_plant.axis import check_command
from sim_plant.rig import SimRig
from teleop.core.errors import ConfigError
from teleop.core.validation import check_number

_STATUSTEXT_LEN = 50
_U32 = 0xFFFFFFFF


@dataclass(frozen=True, slots=True)
class ServerConfig:
    """Timing of the server loop (the rig's own rates live in its RigParams)."""

    speedup: float = 1.0  #: rig seconds per wall second
    loop_period_s: float = 0.001  #: wall period of receive -> advance -> send
    max_lag_s: float = 0.25  #: wall lag after which the rig clock skips ahead (counted as an overrun)
    heartbeat_period_s: float = HEARTBEAT_PERIOD_S
    status_period_s: float = STATUS_PERIOD_S
    config_period_s: float = CONFIG_PERIOD_S
    sensor_model: str = "sim ATI Nano17"
    #: a silent commander keeps the drive this long (plant.commander; at least the drive's command timeout)
    commander_lease_s: float = DEFAULT_LEASE_S

    def __post_init__(self) -> None:
        for name, lo, hi, unit in (
            ("speedup", 0.01, 1000.0, "x real time"),
            ("loop_period_s", 1e-4, 0.1, "s"),
            ("max_lag_s", 0.01, 60.0, "s"),
            ("heartbeat_period_s", 0.01, 60.0, "s"),
            ("status_period_s", 0.01, 60.0, "s"),
            ("config_period_s", 0.01, 600.0, "s"),
            ("commander_lease_s", 0.001, 60.0, "s"),
        ):
            check_number(self, name, unit, lo=lo, hi=hi)


class SimPlantServer:
    """Serve one SimRig on one endpoint.

    Parameters
    ----------
    rig
        The simulated rig (owned: advanced only by this server).
    endpoint
        Listener endpoint with the rig's address (``RIG_SYSTEM_ID``/``RIG_COMPONENT_ID``).
    config
        Loop timing.
    log
        Called with one line per notable event (refusals, timeouts, overruns).
    """

    def __init__(
        self,
        rig: SimRig,
        endpoint: MavEndpoint,
        config: ServerConfig | None = None,
        *,
        log: Callable[[str], None] | None = None,
    ) -> None:
        self.rig = rig
        self.endpoint = endpoint
        self.config = config or ServerConfig()
        self._log = log or (lambda line: None)
        self._mav = load()
        self._wall0: float | None = None
        self._rig0 = rig.t_s
        self._next_heartbeat = self._next_status = self._next_config = -math.inf
        self.commands_accepted = 0
        self.commands_refused = 0
        self.command_timeouts = 0
        self.last_refused_seq = 0
        self.overruns = 0
        self.max_loop_gap_s = 0.0  #: longest wall time between two loop iterations (a starved host shows here)
        self.not_for_us = 0  #: commands addressed to another system (ignored)
        #: commands missing by sequence number (RIG_STATUS.commands_lost): a flood or a full
        #: socket buffer drops datagrams silently, this makes the loss visible
        self.commands_lost = 0
        self._last_seq: dict[tuple[int, int], int] = {}
        self._timed_out = bool(rig.state.faults & DriveFault.COMMAND_TIMEOUT)
        self._statustext_id = 0
        self._joined = 0
        #: one commander at a time (plant.commander): a stalled commander keeps the drive for its lease
        timeout_s = rig.params.axis.command_timeout_s
        if self.config.commander_lease_s < timeout_s:
            raise ConfigError(f"ServerConfig.commander_lease_s = {self.config.commander_lease_s:g} s: must be >= the "
                              f"drive's command timeout ({timeout_s:g} s, AxisParams.command_timeout_s)")
        self.commander = CommanderGate(timeout_s, self.config.commander_lease_s)
        self._stalled = False  #: the commander was silent beyond the command timeout (logged once per stall)
        self._busy_notice_s: dict[Source, float] = {}  #: wall time of the last busy STATUSTEXT per source
        self._commander_changes = 0
        self._wall_now = 0.0

    # --- messages ---------------------------------------------------------------

    def rig_status(self) -> RigStatus:
        c = self.endpoint.counters
        owner = self.commander.commander
        return RigStatus(
            t_s=self.rig.t_s,
            faults=DriveFault(self.rig.state.faults),
            commands_accepted=self.commands_accepted,
            commands_refused=self.commands_refused,
            command_timeouts=self.command_timeouts,
            last_refused_seq=self.last_refused_seq,
            sig_unsigned_dropped=c.unsigned_dropped,
            sig_bad_dropped=c.bad_signature,
            sig_replay_dropped=c.replayed,
            rx_errors=c.junk + c.malformed + c.truncated + c.foreign + c.invalid_values + c.io_errors,
            signing=self.endpoint.signing,
            commands_refused_busy=self.commander.refused_busy,
            commander_session=owner.session if owner is not None else 0,
            commander_system=owner.system if owner is not None else 0,
            commander_component=owner.component if owner is not None else 0,
            commands_lost=self.commands_lost,
            commander_idle_s=self.commander.idle_s(self.rig.t_s),
        )

    def sensor_config(self) -> SensorConfig:
        sp = self.rig.params.sensor
        return SensorConfig(
            sample_rate_hz=sp.rate_hz,
            fz_range_n=sp.range_n,
            fz_resolution_n=sp.resolution_n,
            model=self.config.sensor_model,
        )

    def axis_config(self) -> AxisConfig:
        ap = self.rig.params.axis
        return AxisConfig(
            pos_min_m=ap.travel_min_m,
            pos_max_m=ap.travel_max_m,
            vel_max_mps=ap.max_vel_mps,
            accel_max_mps2=ap.decel_limit_mps2,
            force_max_n=ap.motor_force_limit_n,
            command_timeout_s=ap.command_timeout_s,
            state_rate_hz=ap.state_rate_hz,
            vel_ramp_mps2=ap.accel_limit_mps2,
            commander_lease_s=self.commander.lease_s,
        )

    def _heartbeat(self) -> Any:
        mav = self._mav
        state = self.rig.state
        if state.faults & (DriveFault.ESTOP | DriveFault.INTERNAL | DriveFault.FOLLOWING_ERROR):
            status = mav.MAV_STATE_CRITICAL
        elif state.mode == AxisMode.DISABLED:
            status = mav.MAV_STATE_STANDBY
        else:
            status = mav.MAV_STATE_ACTIVE
        return mav.MAVLink_heartbeat_message(
            type=mav.MAV_TYPE_GENERIC,
            autopilot=mav.MAV_AUTOPILOT_GENERIC,
            base_mode=0,
            custom_mode=int(state.mode),
            system_status=status,
            mavlink_version=3,
        )

    def status_text(self, text: str, severity: int) -> None:
        """Send ``text`` as STATUSTEXT, in 50-byte chunks sharing an id if longer."""
        # ASCII only: pymavlink decodes each 50-byte chunk on its own, so a
        # multi-byte character split across two chunks would be mangled
        ascii_text = text.replace("±", "+/-").replace("…", "...").replace("²", "^2")
        raw = ascii_text.encode("ascii", "replace")[: _STATUSTEXT_LEN * 8]
        chunks = [raw[i : i + _STATUSTEXT_LEN] for i in range(0, len(raw), _STATUSTEXT_LEN)] or [b""]
        msg_id = 0
        if len(chunks) > 1:
            self._statustext_id = self._statustext_id % 0xFFFF + 1
            msg_id = self._statustext_id
        for seq, chunk in enumerate(chunks):
            self.endpoint.send(self._mav.MAVLink_statustext_message(severity, chunk, msg_id, seq))
        self._log(text)

    # --- the loop -------------------------------------------------------------

    def _handle_command(self, msg: Any, address: object = None) -> None:
        if msg.target_system not in (0, self.endpoint.source_system) or msg.target_component not in (
            0,
            self.endpoint.source_component,
        ):
            self.not_for_us += 1
            return
        self._count_gap(msg.get_srcSystem(), msg.get_srcComponent(), int(msg.seq))
        source = Source(address, msg.get_srcSystem(), msg.get_srcComponent(), int(getattr(msg, "session_id", 0)))
        t_rig = self.rig.t_s
        if not self.commander.admits(source, t_rig):
            self._refused_busy(source, int(msg.seq))
            return
        try:
            cmd: AxisCommand = to_axis_command(msg)
        except ConversionError as exc:
            self.endpoint.counters.invalid_values += 1
            self.commander.heard(source, t_rig)
            self._refused(int(msg.seq), str(exc))
            return
        # applied at the current tick; the SimRig decides (and may deliver pending samples)
        self._send_telemetry(self.rig.advance(self.rig.t_s, cmd))
        if self.rig.state.faults & DriveFault.COMMAND_REFUSED:
            self.commander.heard(source, t_rig)
            reason = check_command(cmd, self.rig.params.axis) or "drive fault latched: send DISABLED to reset"
            self._refused(cmd.seq, reason)
        else:
            self.commands_accepted += 1
            self.commander.executed(source, cmd.mode != AxisMode.DISABLED, t_rig)
        self._commander_changed()
        self._watch_stall()

    def _refused_busy(self, source: Source, seq: int) -> None:
        """A command of a source other than the commander: refused, counted, named at most once a second."""
        last = self._busy_notice_s.get(source)
        if last is not None and self._wall_now - last < 1.0:
            return
        if len(self._busy_notice_s) > 64:  # sources that came and went
            self._busy_notice_s.clear()
        self._busy_notice_s[source] = self._wall_now
        owner = self.commander.commander
        held = f"{owner.describe()} since rig t={self.commander.since_s:.3f} s" if owner is not None else "another source"
        self.status_text(f"refused command {seq} from {source.describe()}: rig busy, commanded by {held}",
                         self._mav.MAV_SEVERITY_WARNING)
        self.endpoint.send(rig_status_msg(self.rig_status()))

    def _commander_changed(self) -> None:
        """Tell every peer at once when the drive's commander changes (taken, released, timed out)."""
        if self.commander.changes == self._commander_changes:
            return
        self._commander_changes = self.commander.changes
        owner = self.commander.commander
        self._log(f"commander: {owner.describe()}" if owner is not None else "commander: none (drive free)")
        self.endpoint.send(rig_status_msg(self.rig_status()))

    def _watch_stall(self) -> None:
        """A commander's stall begins or ends (back, or the lease ran out): a log line and RIG_STATUS at once.

        The RIG_STATUS tells a peer waiting for the lease at once that the
        stalled commander is back (``commander_idle_ms`` small again).
        """
        gate, t = self.commander, self.rig.t_s
        stalled = gate.stalled(t)
        if stalled == self._stalled:
            return
        self._stalled = stalled
        owner = gate.commander
        if owner is None:
            return  # the lease ran out: _commander_changed said so
        if stalled:
            self._log(f"commander {owner.describe()} silent for {gate.idle_s(t) * 1e3:.0f} ms: the drive holds on "
                      f"its command timeout and stays this commander's until its lease ({gate.lease_s:g} s) runs out")
        else:
            self._log(f"commander {owner.describe()} back within its lease: it keeps the drive")
        self.endpoint.send(rig_status_msg(self.rig_status()))

    def _count_gap(self, system: int, component: int, seq: int) -> None:
        sender = (system, component)
        last = self._last_seq.get(sender)
        if last is not None and seq > last + 1:
            self.commands_lost += seq - last - 1
        # seq <= last: a restarted sender (or a reordered datagram): a new base, nothing counted
        self._last_seq[sender] = seq

    def _refused(self, seq: int, reason: str) -> None:
        self.commands_refused += 1
        self.last_refused_seq = seq & _U32
        self.status_text(f"refused command {seq}: {reason}", self._mav.MAV_SEVERITY_WARNING)
        self.endpoint.send(rig_status_msg(self.rig_status()))

    def _send_telemetry(self, out: list[ForceSample | AxisState]) -> None:
        seq = self.rig.state.last_command_seq
        for value in out:
            if isinstance(value, ForceSample):
                self.endpoint.send(force_sample_msg(value))
            else:
                self.endpoint.send(axis_state_msg(value, command_seq=seq & _U32))
                timed_out = bool(value.faults & DriveFault.COMMAND_TIMEOUT)
                if timed_out and not self._timed_out:
                    self.command_timeouts += 1
                    self.status_text(
                        f"command timeout ({self.rig.params.axis.command_timeout_s * 1e3:.0f} ms): decelerating, holding",
                        self._mav.MAV_SEVERITY_WARNING,
                    )
                self._timed_out = timed_out

    def step(self, wall_s: float) -> None:
        """One loop iteration at wall time ``wall_s``: commands in, rig advanced, telemetry out."""
        cfg = self.config
        if self._wall0 is None:
            self._wall0 = wall_s
        self._wall_now = wall_s
        for _, msg, address in self.endpoint.receive_from():
            if msg.get_type() == "RIG_AXIS_COMMAND":
                self._handle_command(msg, address)
        joined = getattr(self.endpoint.transport, "joined", 0)
        if joined != self._joined:
            # a new peer: announce heartbeat, status and configuration at once
            self._joined = joined
            self._next_heartbeat = self._next_status = self._next_config = -math.inf
        target = self._rig0 + (wall_s - self._wall0) * cfg.speedup
        lag_s = (target - self.rig.t_s) / cfg.speedup
        if lag_s > cfg.max_lag_s:
            # starved of CPU: skip the rig clock ahead instead of a burst of catch-up
            self.overruns += 1
            self._log(f"overrun: rig {lag_s * 1e3:.0f} ms behind the wall clock; skipping ahead")
            self._rig0 = self.rig.t_s + cfg.loop_period_s * cfg.speedup
            self._wall0 = wall_s
            target = self._rig0
        self._send_telemetry(self.rig.advance(target))
        self.commander.expire(self.rig.t_s)  # a silent commander loses the drive when its lease runs out
        self._commander_changed()
        self._watch_stall()
        if wall_s >= self._next_heartbeat:
            self._next_heartbeat = wall_s + cfg.heartbeat_period_s
            self.endpoint.send(self._heartbeat())
        if wall_s >= self._next_status:
            self._next_status = wall_s + cfg.status_period_s
            self.endpoint.send(rig_status_msg(self.rig_status()))
        if wall_s >= self._next_config:
            self._next_config = wall_s + cfg.config_period_s
            self.endpoint.send(sensor_config_msg(self.sensor_config()))
            self.endpoint.send(axis_config_msg(self.axis_config()))

    def run(
        self,
        stop: threading.Event,
        *,
        duration_s: float | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        """Serve until ``stop`` is set (or ``duration_s`` of wall time has passed).

        Sleeps to absolute deadlines (no drift), see DEPENDENCY-NOTES.
        """
        period = self.config.loop_period_s
        start = clock()
        deadline = start
        last = start
        while not stop.is_set():
            now = clock()
            if duration_s is not None and now - start >= duration_s:
                break
            self.max_loop_gap_s = max(self.max_loop_gap_s, now - last)
            last = now
            self.step(now)
            deadline += period
            delay = deadline - clock()
            if delay > 0:
                sleep(delay)
            elif delay < -period:
                deadline = clock()  # do not try to catch up missed loop periods

    def close(self) -> None:
        self.endpoint.close()
