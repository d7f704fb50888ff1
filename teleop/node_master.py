"""The master node: operator device + renderer at 1 kHz, joined to the slave over zenoh.

One loop, paced by :class:`~teleop.core.realtime.DeadlineLoop` (sleep only, no spin):

1. take what the link's callbacks stored since the last period (newest
   feedback, newest status, the latest collision event);
2. :meth:`haptics.master.MasterHaptics.step`: read the device, render the
   reduction force and the cues, command them to the device;
3. publish the operator's command (every period in which deadman or
   acknowledge changed, else at ``command_rate_hz``) and the heartbeat at
   ``heartbeat_rate_hz``.

The zenoh callbacks only store values: the renderer stays single-threaded and
a collision cue reaches the device within one render period of the event's
arrival. Lost link (no slave feedback, slave heartbeat or liveliness) shows
as the renderer's LINK_LOST cue; the slave holds on its own watchdog.
"""

from __future__ import annotations

import csv
import logging
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from haptics.cues import CueKind
from haptics.device import HapticDevice
from haptics.master import MasterHaptics, reset_available
from haptics.renderer import RendererConfig
from teleop.core.errors import ConfigError, UserError
from teleop.link import LinkError, MasterLink, wire_clock
from teleop.protocol.messages import CollisionEvent, Feedback, SafetyState, SafetyStatus
from teleop.core.realtime import DeadlineLoop
from teleop.transport_options import TransportOptions
from teleop.observer import RigStatus
from teleop.telemetry import channels as tc
from teleop.core.validation import check_number

if TYPE_CHECKING:
    from teleop.telemetry.hub import Telemetry

log = logging.getLogger("teleop.master")

#: columns of ``MasterNodeConfig.record_csv``
COMMAND_CSV_COLUMNS = ("wall_s", "t_s", "seq", "force_cmd_n", "deadman", "acknowledge")


@dataclass(frozen=True, slots=True)
class MasterNodeConfig:
    """Rates and time-outs of the master node (Hz, s)."""

    render_rate_hz: float = 1000.0
    command_rate_hz: float = 500.0
    heartbeat_rate_hz: float = 100.0
    slave_wait_s: float = 10.0  #: how long to wait for a slave at start-up
    claim_timeout_s: float = 3.0
    duration_s: float = math.inf  #: stop after this long (inf: until stopped)
    node_id: str | None = None
    #: every operator command sent to the slave (wall time, force, buttons): the trainee's own input, for scoring
    record_csv: Path | None = None

    def __post_init__(self) -> None:
        check_number(self, "render_rate_hz", "Hz", lo=50.0, hi=5000.0)
        if not 10.0 <= self.command_rate_hz <= self.render_rate_hz:
            raise ConfigError(
                f"command_rate_hz {self.command_rate_hz} Hz: expected 10 Hz..render_rate_hz ({self.render_rate_hz} Hz)"
            )
        if not 20.0 <= self.heartbeat_rate_hz <= self.render_rate_hz:
            # 20 Hz is the floor: the slave's 50 ms watchdog needs > 1 beat per window.
            raise ConfigError(f"heartbeat_rate_hz {self.heartbeat_rate_hz} Hz: expected 20 Hz..render_rate_hz")
        for name in ("slave_wait_s", "claim_timeout_s", "duration_s"):
            check_number(self, name, "s", lo=0.0, lo_open=True, allow_inf=True)


@dataclass(slots=True)
class MasterReport:
    """What happened at the master (wall-clock times, seconds since the epoch)."""

    node_id: str = ""
    start_wall_s: float = math.nan
    stop_wall_s: float = math.nan
    first_event_wall_s: float = math.nan  #: the first collision event's send stamp (slave)
    cue_wall_s: float = math.nan  #: the collision cue first commanded to the device
    event_to_cue_ms: list[float] = field(default_factory=list)
    cues: list[tuple[float, str]] = field(default_factory=list)  #: (wall time, cue) at each change
    slave_states: list[tuple[float, str]] = field(default_factory=list)
    faults: list[str] = field(default_factory=list)  #: every fault the slave reported
    link_lost: int = 0  #: times the LINK_LOST cue started
    #: (wall time, line) each time the slave's state, cause or "what clears it" changed
    slave_messages: list[tuple[float, str]] = field(default_factory=list)
    peak_feedback_force_n: float = math.nan
    loop: dict[str, Any] = field(default_factory=dict)
    streams: dict[str, Any] = field(default_factory=dict)
    telemetry: dict[str, int] = field(default_factory=dict)  #: live view / recording counts (empty without)

    def as_dict(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in self.__slots__}


class MasterNode:
    """Runs the master loop until stopped.

    Parameters
    ----------
    options
        Shared transport options.
    device
        The operator's device (owned: closed when the node stops).
    config
        Rates and time-outs.
    renderer
        Renderer configuration (None: defaults for the device).
    telemetry
        The live view / MCAP recording over
        :data:`teleop.telemetry.channels.MASTER_CHANNELS` (None: none); the
        loop only queues values on it; the node closes it.
    status_out, status_period_s
        A status line (slave state, force, distance travelled, cause of
        HOLD/FAULT) this often to ``status_out`` (inf or None: none).
    """

    def __init__(
        self,
        options: TransportOptions,
        device: HapticDevice,
        config: MasterNodeConfig | None = None,
        renderer: RendererConfig | None = None,
        telemetry: Telemetry | None = None,
        status_out: TextIO | None = None,
        status_period_s: float = math.inf,
    ) -> None:
        self.telemetry = telemetry
        self.status_out = status_out
        self.status_period_s = status_period_s
        self.rig_status = RigStatus()
        self.options = options
        self.config = config or MasterNodeConfig()
        self.haptics = MasterHaptics(device, renderer)
        self.stop_event = threading.Event()
        self.report = MasterReport()
        self._lock = threading.Lock()
        self._event: CollisionEvent | None = None
        self._status: SafetyStatus | None = None
        self._feedback: Feedback | None = None
        self.link: MasterLink | None = None
        self._rows: Any = None  # csv writer of record_csv while running

    # zenoh threads: store only
    def _on_event(self, ev: CollisionEvent, _rx: float) -> None:
        with self._lock:
            self._event = ev

    def _on_status(self, st: SafetyStatus, _rx: float) -> None:
        with self._lock:
            self._status = st

    def _on_feedback(self, fb: Feedback, _rx: float) -> None:
        with self._lock:
            self._feedback = fb

    def _take(self) -> tuple[Feedback | None, CollisionEvent | None, SafetyStatus | None]:
        with self._lock:
            out = (self._feedback, self._event, self._status)
            self._feedback = self._event = self._status = None
        return out

    def stop(self) -> None:
        """Ask the loop to finish (thread- and signal-safe)."""
        self.stop_event.set()

    def run(self) -> MasterReport:
        """Connect, claim the rig, run the loop; always zero the device and release the rig.

        Raises
        ------
        LinkError
            No slave within ``slave_wait_s``; ClaimRefused if another master holds the rig.
        """
        cfg = self.config
        rep = self.report
        try:
            link = self.link = MasterLink(
                self.options, cfg.node_id,
                on_feedback=self._on_feedback, on_event=self._on_event, on_status=self._on_status,
            )
        except BaseException:
            self.haptics.close()
            self._close_telemetry()
            raise
        rep.node_id = link.node_id
        if self.telemetry is not None:
            self.telemetry.every(1.0, lambda: [(tc.LINK_LATENCY, tc.LinkLatency(time.monotonic(), name, summary))
                                               for name, summary in link.stats().items()])
            self.telemetry.start()
        record: TextIO | None = None
        try:
            if cfg.record_csv is not None:
                try:  # never over an earlier recording
                    record = open(cfg.record_csv, "x", newline="", encoding="utf-8")  # noqa: SIM115
                except OSError as exc:
                    raise UserError(f"cannot record to {cfg.record_csv}: {exc.strerror or exc}") from None
                self._rows = csv.writer(record)
                self._rows.writerow(COMMAND_CSV_COLUMNS)
            if not link.wait_for_slave(cfg.slave_wait_s, stop=self.stop_event):
                if self.stop_event.is_set():  # Ctrl-C while waiting: stop now, not after slave_wait_s
                    return rep
                raise LinkError(
                    f"no slave on rig {self.options.rig_id} within {cfg.slave_wait_s:g} s "
                    f"(connect {', '.join(self.options.connect) or '-'}, listen {', '.join(self.options.listen) or '-'})"
                )
            link.claim(cfg.claim_timeout_s)
            log.info("%s: claimed rig %s", link.node_id, self.options.rig_id)
            self._loop(link)
        finally:
            rep.stop_wall_s = wire_clock()
            rep.streams = {k: v.as_dict() for k, v in link.stats().items()}
            self.haptics.close()
            link.close()
            self._close_telemetry()
            if record is not None:
                record.close()
        return rep

    def _close_telemetry(self) -> None:
        if self.telemetry is not None:
            from teleop.telemetry import close_telemetry

            close_telemetry(self.telemetry)
            self.report.telemetry = self.telemetry.stats.as_dict()

    def _status_line(self, elapsed_s: float) -> None:
        if self.status_out is None:
            return
        try:
            print(self.rig_status.line(elapsed_s, "master"), file=self.status_out, flush=True)
        except (OSError, ValueError):  # a closed terminal never stops the render loop
            pass

    def _loop(self, link: MasterLink) -> None:
        cfg, rep = self.config, self.report
        # sleep only: spinning would cost a fifth of a core, which the slave and rig on the same host need
        ticker = DeadlineLoop(1.0 / cfg.render_rate_hz, spin_s=0.0)
        cmd_every = max(1, round(cfg.render_rate_hz / cfg.command_rate_hz))
        hb_every = max(1, round(cfg.render_rate_hz / cfg.heartbeat_rate_hz))
        start = ticker.start()
        rep.start_wall_s = wire_clock()
        last_sent: tuple[bool, bool] | None = None
        cue = CueKind.NONE
        slave_state: SafetyState | None = None
        seen_faults: set[str] = set()
        shown: tuple[SafetyState, str, str] | None = None
        if not reset_available(self.haptics.capabilities, self.haptics.renderer.config):
            log.warning("%s: device '%s' has no reset button (mapping.reset_button=%s): a slave FAULT will need "
                        "a restart of the slave", link.node_id, self.haptics.capabilities.name,
                        self.haptics.renderer.config.mapping.reset_button)
        peak = -math.inf
        rows = self._rows
        i = 0
        tm = self.telemetry
        rs = self.rig_status
        if tm is not None:
            tm.start(start)
        next_status = start + self.status_period_s
        while not self.stop_event.is_set():
            now = ticker.wait()
            if now - start >= cfg.duration_s:
                break
            feedback, event, status = self._take()
            out = self.haptics.step(now, feedback=feedback, collision=event, status=status)
            wall = wire_clock()
            if feedback is not None:
                rs.on_feedback(feedback)
            if event is not None:
                rs.on_event(event)
            if status is not None:
                if tm is not None:
                    for f in sorted(set(status.faults) - set(rs.faults)):
                        tm.emit(tc.FAULTS, tc.FaultChange(now, f, True), now)
                    for f in sorted(set(rs.faults) - set(status.faults)):
                        tm.emit(tc.FAULTS, tc.FaultChange(now, f, False), now)
                rs.on_status(status)
            if tm is not None:
                if feedback is not None:
                    tm.emit(tc.FEEDBACK, feedback, now)
                if event is not None:
                    tm.emit(tc.COLLISION, event, now)
                if status is not None:
                    tm.emit(tc.SAFETY, status, now)
                if out.cue != cue:
                    tm.emit(tc.CUE, tc.CueChange(now, out.cue.name), now)
            if now >= next_status:
                next_status += self.status_period_s
                self._status_line(now - start)
            if event is not None:
                rep.event_to_cue_ms.append((wall - event.t_s) * 1e3)
                if math.isnan(rep.first_event_wall_s):
                    rep.first_event_wall_s = event.t_s
            if out.cue != cue:
                cue = out.cue
                rep.cues.append((wall, cue.name))
                log.info("%s: cue %s", link.node_id, cue.name)
                if cue == CueKind.COLLISION and math.isnan(rep.cue_wall_s):
                    rep.cue_wall_s = wall
                if cue == CueKind.LINK_LOST:
                    rep.link_lost += 1
            if out.slave_state is not None and out.slave_state != slave_state:
                slave_state = out.slave_state
                rep.slave_states.append((wall, slave_state.name))
            if status is not None and (status.state, status.cause, status.clears) != shown:
                # the operator's display: the slave's state, its cause and what clears it
                shown = (status.state, status.cause, status.clears)
                line = f"slave {status.state.name}" + (f" ({status.cause})" if status.cause else "") + (
                    f": {status.clears}" if status.clears else "")
                rep.slave_messages.append((wall, line))
                if status.state == SafetyState.FOLLOWING:
                    log.info("%s: %s", link.node_id, line)
                else:
                    log.warning("%s: %s", link.node_id, line)
            if status is not None:
                for f in status.faults:
                    if f not in seen_faults:
                        seen_faults.add(f)
                        rep.faults.append(f)
            if feedback is not None and math.isfinite(feedback.force_n):
                peak = max(peak, abs(feedback.force_n))
            buttons = (out.command.deadman, out.command.acknowledge)
            if buttons != last_sent or i % cmd_every == 0:
                sent = link.send(out.command)
                last_sent = buttons
                if tm is not None:
                    tm.emit(tc.OPERATOR_COMMAND, sent, now)
                if rows is not None:
                    c = out.command
                    rows.writerow((f"{wall:.6f}", f"{c.t_s:.6f}", c.seq, c.force_cmd_n, int(c.deadman),
                                   int(c.acknowledge)))
            if i % hb_every == 0:
                link.send_heartbeat()
            i += 1
        rep.peak_feedback_force_n = peak if math.isfinite(peak) else math.nan
        rep.loop = ticker.stats.summary().to_json_dict()
