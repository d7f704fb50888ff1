"""The slave process: :class:`teleop.slave.SlaveCore` between the operator and the rig's MAVLink link.

``fracture-teleop slave`` (:mod:`teleop.cli_slave`) runs :class:`SlaveNode`:
one loop at the control rate (1 kHz), paced by
:class:`~teleop.core.realtime.DeadlineLoop`, with the cyclic garbage collector
frozen while it runs:

1. ``source.inputs(now)``: the operator's newest command and heartbeat from an
   :class:`~teleop.operator_source.OperatorSource` — the claim holder over zenoh
   (:class:`~teleop.operator_source.ZenohMaster`; commands from any other
   master are dropped by the link) or a scripted operator in this process
   (:class:`~teleop.operator_source.LocalOperator`);
2. ``SlaveCore.step(now, new_command, new_heartbeat, plant.poll())``: admittance,
   estimator, detector, clamp, supervisor — the heartbeat watchdog (50 ms)
   and every other fault reaction live in the core;
3. the axis command to the rig; feedback, collision events and status to the
   source; the slave heartbeat at 100 Hz.

The core and the rig link share the slave's monotonic clock. If this process
dies, the rig's drive holds on its own command timeout; if the master dies or
freezes, the core holds within the heartbeat timeout.
"""

from __future__ import annotations

import csv
import dataclasses
import logging
import math
import sys
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from plant.description import REFERENCE_RIG, RigDescription
from plant.interface import AxisMode, AxisState, ForceSample, Plant, Received
from teleop.core.errors import UserError
from teleop.link.base import LinkError, wire_clock
from teleop.protocol.heartbeat import HEARTBEAT_PERIOD_S
from teleop.protocol.messages import SafetyState
from teleop.operator_source import OperatorSource, ZenohMaster
from teleop.core.realtime import DeadlineLoop, quiet_gc
from teleop.slave import SlaveConfig, SlaveCore
from teleop.slave.invariants import SlaveObserver
from teleop.telemetry import channels as tc
from teleop.telemetry.channels import ChannelSpec
from teleop.telemetry.hub import Telemetry
from teleop.core.validation import check_number

if TYPE_CHECKING:
    from teleop.slave.control_law import LinearLaw
    from teleop.transport_options import TransportOptions

log = logging.getLogger("teleop.slave.node")

CSV_COLUMNS = ("wall_s", "t_s", "force_n", "pos_m", "vel_mps", "kr_opt", "state")


@dataclass(frozen=True, slots=True)
class SlaveNodeConfig:
    """I/O settings of the slave node (the control settings are :class:`SlaveConfig`)."""

    duration_s: float = math.inf
    node_id: str | None = None
    record_csv: Path | None = None  #: every feedback sample: force, position, KR_opt, state
    telemetry_wait_s: float = 5.0  #: how long to wait for the rig's first telemetry
    #: busy-wait before each deadline (0: sleep only, the right choice when
    #: master, slave and rig share a small host; 0.2 ms on a dedicated one)
    spin_s: float = 0.0
    status_period_s: float = math.inf  #: a status line (state, faults, loop timing) this often
    #: judge every period with the independent invariant monitor (teleop.slave.invariants); report counts
    check_invariants: bool = False

    def __post_init__(self) -> None:
        for name in ("duration_s", "telemetry_wait_s", "status_period_s"):
            check_number(self, name, "s", lo=0.0, lo_open=True, allow_inf=True)
        check_number(self, "spin_s", "s", lo=0.0, hi=0.001)


@dataclass(slots=True)
class SlaveReport:
    """What happened at the slave; times on the wall clock (seconds since the epoch)."""

    node_id: str = ""
    operator: str = ""  #: the operator source: "zenoh" or "local:<profile>"
    scheduling: str = "normal priority"
    start_wall_s: float = math.nan
    stop_wall_s: float = math.nan
    #: the control period in which the detector first fired (its start, on the loop's clock)
    detection_wall_s: float = math.nan
    #: the first control period whose setpoint obeyed the clamp (same clock: never before detection)
    clamp_wall_s: float = math.nan
    #: when that first collision event was published to zenoh (its wire stamp; after detection)
    event_sent_wall_s: float = math.nan
    detections: int = 0
    #: every collision event: wall time, KR_opt, force (N), position (m)
    events: list[dict[str, float]] = field(default_factory=list)
    states: list[tuple[float, str]] = field(default_factory=list)
    faults: list[tuple[float, str]] = field(default_factory=list)  #: (wall time, fault) each time it is raised
    final_state: str = ""
    final_cause: str = ""  #: why the slave ended in final_state, and what clears it ("" in FOLLOWING)
    peak_force_n: float = math.nan  #: largest |Fz| the slave measured
    #: the control loop's timing (teleop.core.realtime.LoopSummary.to_json_dict: period p50/p99/max, overruns, …)
    loop: dict[str, Any] = field(default_factory=dict)
    streams: dict[str, Any] = field(default_factory=dict)
    #: what the claim binding refused (teleop.link.SlaveLink.security_counters; empty without zenoh)
    security: dict[str, int] = field(default_factory=dict)
    plant: dict[str, Any] = field(default_factory=dict)
    #: the live view / recording: messages emitted, written, dropped (empty without one)
    telemetry: dict[str, int] = field(default_factory=dict)
    #: with ``check_invariants``: {"periods", "violations", "counts", "first"} of the invariant monitor
    invariants: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in self.__slots__}


class SlaveNode:
    """Runs the slave loop until stopped.

    Parameters
    ----------
    source
        The operator's side: :class:`~teleop.operator_source.ZenohMaster`
        (a :class:`~teleop.transport_options.TransportOptions` is taken as
        one) or :class:`~teleop.operator_source.LocalOperator`.
    plant
        An open :class:`plant.interface.Plant` (owned: closed when the node stops).
    config
        The slave core's configuration.
    node
        I/O settings.
    detector
        ``"config"`` (default: ``config.detector``), a registry key
        (``detection.keys.KEYS``; ``"none"``: no detection, contrast runs
        only), or None (no detection).
    status_out
        Where the status lines go (every ``node.status_period_s``).
    telemetry
        The live view / MCAP recording (:class:`teleop.telemetry.Telemetry`
        over :data:`teleop.telemetry.channels.SLAVE_CHANNELS`), or None. The
        loop only queues values on it; the node starts it and closes it.
    law
        A user's control law (:class:`teleop.slave.control_law.LinearLaw`,
        ``--controller``) in place of the built-in admittance; proven by the
        caller before the node runs.
    """

    def __init__(
        self,
        source: OperatorSource | TransportOptions,
        plant: Plant,
        config: SlaveConfig | None = None,
        node: SlaveNodeConfig | None = None,
        detector: str | None = "config",
        status_out: TextIO | None = None,
        telemetry: Telemetry | None = None,
        law: LinearLaw | None = None,
        rig: RigDescription = REFERENCE_RIG,
    ) -> None:
        from teleop.transport_options import TransportOptions

        self.rig = rig
        self.node = node or SlaveNodeConfig()
        self.source: OperatorSource = (
            ZenohMaster(source, self.node.node_id) if isinstance(source, TransportOptions) else source
        )
        self.status_out = status_out if status_out is not None else sys.stderr
        self.plant = plant
        self.config = config or SlaveConfig()
        self.core = SlaveCore(self.config, detector=detector, law=law)
        self.stop_event = threading.Event()
        self.report = SlaveReport()
        self.telemetry = telemetry
        if telemetry is not None:
            telemetry.every(1.0, self._link_latency)
        self._seen_status: object = None  # the newest RIG_STATUS already looked at
        self._was_commander = False  # the rig has named this slave its commander
        self.lease_waited_s = 0.0  # how long the start waited for a stalled commander's lease (0: not at all)

    def stop(self) -> None:
        self.stop_event.set()

    def run(self) -> SlaveReport:
        """Join the network, run the loop; always leave the drive holding and close everything."""
        rep = self.report
        source = self.source
        rep.operator = source.name
        try:
            rep.node_id = source.open()
        except BaseException:
            self.plant.close()
            if self.telemetry is not None:
                from teleop.telemetry import close_telemetry

                close_telemetry(self.telemetry)
            raise
        csv_file: TextIO | None = None
        try:
            if self.node.record_csv is not None:
                try:  # never over an earlier recording
                    csv_file = open(self.node.record_csv, "x", newline="", encoding="utf-8")  # noqa: SIM115
                except OSError as exc:
                    raise UserError(f"cannot record to {self.node.record_csv}: {exc.strerror or exc}") from None
            rows = None
            if csv_file is not None:
                rows = csv.writer(csv_file)
                rows.writerow(CSV_COLUMNS)
            self._loop(source, rows)
        finally:
            rep.stop_wall_s = wire_clock()
            self._hold()
            rep.streams = source.stats()
            counters = getattr(source, "security_counters", None)
            rep.security = counters() if counters is not None else {}
            try:
                h = self.plant.health()
                rep.plant = dataclasses.asdict(h)
                watch = self.core.drive_watch
                if watch.acks_seen:  # the rig acknowledges commands: how late, at worst (RIG_LINK_DELAYED)
                    rep.plant["ack_age_max_ms"] = round(watch.max_age_seen_s * 1e3, 3)
                commander = getattr(self.plant, "commander", None)
                if callable(commander):
                    rep.plant["commander"] = commander()  # "self", "other", "free" (one commander per rig)
                if self.lease_waited_s:
                    rep.plant["lease_waited_s"] = round(self.lease_waited_s, 3)
            except Exception:  # health is a report, never a reason to fail the shutdown
                rep.plant = {}
            source.close()
            self.plant.close()
            if csv_file is not None:
                csv_file.close()
            if self.telemetry is not None:
                from teleop.telemetry import close_telemetry

                close_telemetry(self.telemetry)
                rep.telemetry = self.telemetry.stats.as_dict()
        return rep

    def _link_latency(self) -> list[tuple[ChannelSpec, Any]]:
        """Per-stream latency statistics (called by the telemetry thread, once a second)."""
        link = getattr(self.source, "link", None)
        if link is None:
            return []
        now = time.monotonic()
        return [(tc.LINK_LATENCY, tc.LinkLatency(now, name, summary)) for name, summary in link.stats().items()]

    def _hold(self) -> None:
        """Leave the drive at standstill (it would also hold on its command timeout)."""
        last = getattr(self, "_last_command", None)
        if last is None or last.mode == AxisMode.DISABLED:
            return  # never enable a disabled drive on the way out
        try:
            self.plant.send(
                dataclasses.replace(last, t_s=time.monotonic(), mode=AxisMode.VELOCITY, setpoint=0.0, seq=last.seq + 1)
            )
        except Exception as exc:
            log.warning("could not send the final hold command: %s", exc)

    def _await_telemetry(self, timeout_s: float) -> list[Received]:
        """Collect telemetry until the rig has sent a force sample and an axis state.

        The core treats a rig that never answered as a lost plant link (FAULT,
        which only a reset leaves), so the loop starts only once it is heard.
        """
        got: list[Received] = []
        kinds: set[type] = set()
        deadline = time.monotonic() + timeout_s
        while not self.stop_event.is_set() and time.monotonic() < deadline:
            for rec in self.plant.poll():
                got.append(rec)
                kinds.add(type(rec.value))
            if {ForceSample, AxisState} <= kinds:
                return got
            time.sleep(0.002)
        if self.stop_event.is_set():
            return got
        stats = getattr(self.plant, "stats", None)
        counters = stats() if callable(stats) else None
        signing = getattr(getattr(self.plant, "endpoint", None), "signing", None)
        if counters is not None and getattr(counters, "rx_signed", 0) > 0 and signing is False:
            raise LinkError(
                f"no telemetry from the rig within {timeout_s:g} s, but it answers with signed frames "
                f"({counters.rx_signed}): the rig uses MAVLink signing and refuses this slave's unsigned commands; "
                "start the slave with the rig's --signing-key FILE"
            )
        if counters is not None and getattr(counters, "rx_frames", 1) == 0 and signing is False:
            raise LinkError(
                f"no telemetry from the rig within {timeout_s:g} s (no frame at all): is it running at that address? A rig "
                "started with --signing-key (MAVLink signing) also stays silent to a slave without the key: "
                "then start the slave with the same --signing-key FILE"
            )
        raise LinkError(
            f"no telemetry from the rig within {timeout_s:g} s "
            f"({'no force samples' if ForceSample not in kinds else 'no axis state'}): is the rig (or sim-plant) running?"
        )

    def _start_checks(self, timeout_s: float, got: list[Received]) -> list[Received]:
        """Before the first period: the rig is free (or ours) and can carry out this configuration.

        Waits (collecting telemetry for the first period after ``got``) until
        the rig's RIG_STATUS and RIG_AXIS_CONFIG are in — the rig sends both
        at once when a peer appears — then refuses in one line (UserError,
        exit 2) a rig that another live source commands (docs/protocol.md,
        "One commander"), waits out the lease of a stalled one
        (:meth:`_wait_for_lease`), and refuses a configuration outside the
        drive's limits. A plant that is not a MAVLink rig (an in-process one)
        has nothing to check. Returns the telemetry for the first period.
        """
        from plant.link import PlantLink
        from teleop.slave.rig_check import check_config_against_rig

        link = self.plant
        if not isinstance(link, PlantLink):
            return got
        deadline = time.monotonic() + timeout_s
        while not self.stop_event.is_set() and (link.rig_status is None or link.axis_config is None):
            if time.monotonic() >= deadline:
                missing = " and ".join(n for n, v in (("RIG_STATUS", link.rig_status), ("RIG_AXIS_CONFIG",
                                                                                         link.axis_config)) if v is None)
                raise UserError(f"the rig ({link.endpoint.transport.description}) sent no {missing} within "
                                f"{timeout_s:g} s: cannot check that it is free and that this configuration fits its "
                                "drive")
            got.extend(link.poll())
            time.sleep(0.002)
        if self.stop_event.is_set():
            return got
        if self._wait_for_lease(link):
            if self.stop_event.is_set():
                return []
            # what arrived while waiting is up to a lease old: the first period starts on fresh telemetry
            got = self._await_telemetry(timeout_s)
        self._refuse_if_busy(link)
        assert link.axis_config is not None
        check_config_against_rig(self.config, link.axis_config, link.sensor_config, rig=self.rig)
        return got

    def _wait_for_lease(self, link: Any) -> bool:
        """A stalled commander holds the rig: wait (one status line) until its lease runs out or it is back.

        The rig keeps the drive for a commander whose commands stopped until
        its lease runs out (``RIG_AXIS_CONFIG.commander_lease_ms``; docs/safety.md,
        "Commander lease"); meanwhile ``RIG_STATUS.commander_idle_ms`` says how
        long it has been silent. A live commander is not waited for (the
        caller refuses the busy rig at once). Returns True if it waited; the
        rig is then free or still busy (the commander came back, or the lease
        did not run out as reported), which the caller refuses.
        """
        from plant.commander import lease_wait_s
        from plant.dialect import STATUS_PERIOD_S

        status, cfg = link.rig_status, link.axis_config
        if link.commander() != "other" or status is None or cfg is None:
            return False
        left = lease_wait_s(status.commander_idle_s, cfg.command_timeout_s, cfg.commander_lease_s)
        if left is None:
            return False
        t0 = time.monotonic()
        self._say(f"slave: the rig's drive is held by a stalled commander (system {status.commander_system}/"
                  f"{status.commander_component}, session {status.commander_session:08x}), silent for "
                  f"{status.commander_idle_s:.2f} s: waiting up to {left:.2f} s for its lease ({cfg.lease_s:g} s) "
                  "to run out; this slave then starts DISABLED and needs a fresh deadman press")
        # the rig reports the lease's end at once (RIG_STATUS on every commander change) and a commander
        # that came back at its next periodic RIG_STATUS; two status periods cover a report's age
        deadline = t0 + left + 2.0 * STATUS_PERIOD_S + 0.1
        seen = status
        while not self.stop_event.is_set() and time.monotonic() < deadline:
            list(link.poll())  # stale by the time the loop starts: dropped
            status = link.rig_status
            if status is not seen:
                seen = status
                if link.commander() != "other":
                    break
                if lease_wait_s(status.commander_idle_s, cfg.command_timeout_s, cfg.commander_lease_s) is None:
                    break  # the stalled commander is back: it keeps the drive
            time.sleep(0.002)
        waited = time.monotonic() - t0
        self.lease_waited_s = waited
        if link.commander() != "other" and not self.stop_event.is_set():
            self._say(f"slave: the rig's drive is free after {waited:.2f} s (the stalled commander's lease ran out): "
                      "starting DISABLED; release and press the deadman to enable")
        return True

    def _say(self, line: str) -> None:
        """One line for the operator on the status stream (stderr), and the log."""
        log.info("%s", line)
        try:
            print(line, file=self.status_out, flush=True)
        except (OSError, ValueError):
            pass

    def _refuse_if_busy(self, link: Any) -> None:
        status = link.rig_status
        if link.commander() != "other" or status is None:
            return
        waited = (f" (it came back within its lease while this slave waited {self.lease_waited_s:.2f} s)"
                  if self.lease_waited_s else "")
        raise UserError(
            f"the rig ({link.endpoint.transport.description}) is busy: another source commands its drive (system "
            f"{status.commander_system}/{status.commander_component}, session {status.commander_session:08x}){waited}; "
            "stop that slave first (the rig frees the drive when it disables or its commands stop for the rig's "
            "commander lease)")

    def _watch_commander(self, link: Any) -> None:
        """Each new RIG_STATUS: are we still the rig's commander? (one commander per rig)"""
        status = link.rig_status
        if status is self._seen_status:
            return
        self._seen_status = status
        who = link.commander()
        if who == "self":
            self._was_commander = True
        elif who == "other":
            if not self._was_commander:
                self._refuse_if_busy(link)  # never ours: a second slave on a busy rig
            from teleop.slave.faults import Fault

            self.core.latch_fault(Fault.COMMANDER_LOST, f"the rig reports another commander (system "
                                  f"{status.commander_system}/{status.commander_component}, session "
                                  f"{status.commander_session:08x}): its drive no longer follows this slave")

    def _loop(self, source: OperatorSource, rows: Any) -> None:
        rep, core = self.report, self.core
        loop = DeadlineLoop(self.config.control_period_s, spin_s=self.node.spin_s)
        hb_every = max(1, round(HEARTBEAT_PERIOD_S / self.config.control_period_s))
        seen_faults: set[str] = set()
        state: SafetyState | None = None
        peak = -math.inf
        i = 0
        # No cyclic-GC pause inside a period (nothing in the loop forms cycles);
        # the collection it starts with runs before the rig's first telemetry
        # is awaited, so it never ages the telemetry the first period consumes.
        tm = self.telemetry
        threshold = core.detector.threshold if core.detector is not None else math.inf
        last_command: Any = None
        observer = SlaveObserver(self.config) if self.node.check_invariants else None
        gc_guard = quiet_gc()
        try:
            if tm is not None:
                tm.start()
            pending = self._start_checks(self.node.telemetry_wait_s,
                                         self._await_telemetry(self.node.telemetry_wait_s))
            if self.stop_event.is_set():
                return
            from plant.link import PlantLink

            link = self.plant if isinstance(self.plant, PlantLink) else None
            self._seen_status = link.rig_status if link is not None else None
            self._was_commander = link is not None and link.commander() == "self"
            start = loop.start()
            rep.start_wall_s = start + _wall_offset()
            if tm is not None:
                tm.start(start)  # session_t_s = 0 at the loop's first period
            source.start(start)
            next_status = start + self.node.status_period_s
            while not self.stop_event.is_set():
                now = loop.wait()
                if now - start >= self.node.duration_s:
                    break
                off: float | None = None  # this period's wall-clock offset, read once when first needed
                command, beat = source.inputs(now)
                telemetry: Iterable[Received] = self.plant.poll()
                if pending:
                    telemetry, pending = [*pending, *telemetry], []
                sample: ForceSample | None = None
                if tm is not None:
                    telemetry = list(telemetry)
                    for rec in telemetry:  # every sample once, stamped with its arrival
                        v = rec.value
                        if isinstance(v, ForceSample):
                            sample = v
                            tm.emit(tc.RIG_FORCE, v, rec.rx_s)
                        else:
                            tm.emit(tc.RIG_AXIS, v, rec.rx_s)
                if observer is not None and not isinstance(telemetry, list):
                    telemetry = list(telemetry)
                out = core.step(now, command, beat, telemetry)
                self.plant.send(out.command)
                if observer is not None:
                    observer.observe(now, command, beat, telemetry, core.state, core.cause, out.command,
                                     commander_other=link.commander() == "other" if link is not None else None)
                if link is not None:
                    self._watch_commander(link)
                self._last_command = out.command
                if tm is not None:
                    if command is not None and command is not last_command:
                        last_command = command
                        tm.emit(tc.OPERATOR_COMMAND, command, now)
                    if sample is not None and core.detector is not None:
                        tm.emit(tc.DETECTOR, tc.DetectorScore(sample.t_s, core.score, threshold, core.armed,
                                                              core.clamp.engaged), now)
                    if out.feedback is not None:
                        tm.emit(tc.FEEDBACK, out.feedback, now)
                    for ev in out.events:
                        tm.emit(tc.COLLISION, ev, now)
                    if out.status is not None:
                        tm.emit(tc.SAFETY, out.status, now)
                if out.feedback is not None:
                    f = out.feedback
                    sent = source.publish(f)
                    if math.isfinite(f.force_n):
                        peak = max(peak, abs(f.force_n))
                    if rows is not None:
                        rows.writerow((f"{sent:.6f}", f"{f.t_s:.6f}", f.force_n, f.pos_m, f.vel_mps, f.kr_opt, f.state.name))
                for ev in out.events:
                    sent = source.publish(ev)
                    rep.detections += 1
                    off = _wall_offset() if off is None else off
                    rep.events.append({"wall_s": ev.t_s + off, "kr_opt": ev.kr_opt, "force_n": ev.force_n,
                                       "pos_m": ev.pos_m})
                    if math.isnan(rep.detection_wall_s):
                        # ev.t_s is the core's period time: the clamp of the same
                        # period carries the same stamp, so the report can never show
                        # a clamp before the detection that caused it. The send stamp
                        # (later in the period) is kept apart for the link latency.
                        rep.detection_wall_s = ev.t_s + off
                        rep.event_sent_wall_s = sent
                    log.info("%s: collision detected, KR_opt %.2f, force %.3f N", rep.node_id, ev.kr_opt, ev.force_n)
                if out.status is not None:
                    source.publish(out.status)
                    active = set(out.status.faults)
                    for name in sorted(active - seen_faults):  # rising edges only
                        off = _wall_offset() if off is None else off
                        rep.faults.append((now + off, name))
                        if tm is not None:
                            tm.emit(tc.FAULTS, tc.FaultChange(now, name, True), now)
                    if tm is not None:
                        for name in sorted(seen_faults - active):
                            tm.emit(tc.FAULTS, tc.FaultChange(now, name, False), now)
                    seen_faults = active
                if core.state != state:
                    state = core.state
                    off = _wall_offset() if off is None else off
                    rep.states.append((now + off, state.name))
                    log.info("%s: state %s%s %s", rep.node_id, state.name, _cause_text(core), core.detail)
                if math.isnan(rep.clamp_wall_s) and math.isfinite(core.clamp_applied_t_s):
                    off = _wall_offset() if off is None else off  # the detection's, in the same period
                    rep.clamp_wall_s = core.clamp_applied_t_s + off
                if i % hb_every == 0:
                    source.send_heartbeat()
                i += 1
                if now >= next_status:
                    next_status += self.node.status_period_s
                    self._status_line(now - start, loop)
        finally:
            gc_guard.close()
            rep.final_state = core.state.name
            rep.final_cause = f"{core.cause}: {core.clears}" if core.cause else ""
            if observer is not None:
                mon = observer.monitor
                rep.invariants = {"periods": mon.periods, "violations": len(mon.violations),
                                  "counts": dict(mon.counts), "first": [str(v) for v in mon.violations[:5]]}
            rep.peak_force_n = peak if math.isfinite(peak) else math.nan
            rep.loop = loop.stats.summary().to_json_dict()

    def _status_line(self, t_s: float, loop: DeadlineLoop) -> None:
        # the recent periods only: a summary of the whole ring would itself stall the loop
        recent = max(1, round(min(self.node.status_period_s, 10.0) / self.config.control_period_s))
        try:
            # state and faults first (parsers key on "STATE faults=[…]"), then the cause and what clears it
            print(f"slave t={t_s:7.2f}s {self.core.state.name} faults=[{', '.join(self.core.active_faults)}]"
                  f"{_cause_text(self.core)} "
                  f"| last {recent} periods: {loop.stats.summary(last=recent).line()}", file=self.status_out,
                  flush=True)
        except (OSError, ValueError):  # a closed or broken stderr never stops the control loop
            pass


def _cause_text(core: SlaveCore) -> str:
    """`` cause=X (what clears it)`` for a status line; empty in FOLLOWING."""
    cause = core.cause
    return f" cause={cause} ({core.clears})" if cause else ""


def _wall_offset() -> float:
    """Wall clock minus the loop's monotonic clock, read now (for the report's wall times).

    Read when needed rather than once at start: the wall clock may be slewed
    (NTP, PTP) against the monotonic one during a session, and a stamp must
    never come out later than a wall-clock stamp taken after it (the event's
    send stamp). The tightest of three bracketed readings: a preemption
    between the two clock reads would otherwise shift the offset.
    """
    best, width = 0.0, math.inf
    for _ in range(3):
        m0 = time.monotonic()
        w = wire_clock()
        m1 = time.monotonic()
        if m1 - m0 < width:
            best, width = w - 0.5 * (m0 + m1), m1 - m0
    return best
