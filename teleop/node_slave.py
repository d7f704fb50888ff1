"""The slave node: :class:`teleop.slave.SlaveCore` between zenoh and the rig's MAVLink link.

One loop at the control rate (1 kHz), paced by :class:`~teleop.realtime.DeadlineLoop`:

1. ``SlaveLink.inputs(now)``: the claim holder's newest command and heartbeat
   (commands from any other master are dropped by the link);
2. ``SlaveCore.step(now, new_command, new_heartbeat, plant.poll())``: admittance,
   estimator, detector, clamp, supervisor — the heartbeat watchdog (50 ms)
   and every other fault reaction live in the core;
3. the axis command to the rig; feedback, collision events and status to zenoh;
   the slave heartbeat at 100 Hz.

The core and the rig link share the slave's monotonic clock. If this process
dies, the rig's drive holds on its own command timeout; if the master dies or
freezes, the core holds within the heartbeat timeout.

Run directly (the demo does)::

    python -m teleop.node_slave --plant udp:127.0.0.1:14560 --listen tcp/127.0.0.1:7447 [--json]
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import logging
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from plant.interface import AxisMode, AxisState, ForceSample, Plant, Received
from teleop.errors import ConfigError, UserError
from teleop.link import HEARTBEAT_PERIOD_S, LinkError, SlaveLink, wire_clock
from teleop.messages import Heartbeat, OperatorCommand, SafetyState
from teleop.realtime import DeadlineLoop
from teleop.slave import SlaveConfig, SlaveCore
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

    def __post_init__(self) -> None:
        for name in ("duration_s", "telemetry_wait_s"):
            if not getattr(self, name) > 0.0:
                raise ConfigError(f"{name} must be > 0 s, got {getattr(self, name)}")


@dataclass(slots=True)
class SlaveReport:
    """What happened at the slave; times on the wall clock (seconds since the epoch)."""

    node_id: str = ""
    start_wall_s: float = math.nan
    stop_wall_s: float = math.nan
    #: the control period in which the detector first fired (its start, on the loop's clock)
    detection_wall_s: float = math.nan
    #: the first control period whose setpoint obeyed the clamp (same clock: never before detection)
    clamp_wall_s: float = math.nan
    #: when that first collision event was published to zenoh (its wire stamp; after detection)
    event_sent_wall_s: float = math.nan
    detections: int = 0
    states: list[tuple[float, str]] = field(default_factory=list)
    faults: list[tuple[float, str]] = field(default_factory=list)  #: (wall time, fault) each time it is raised
    final_state: str = ""
    peak_force_n: float = math.nan  #: largest |Fz| the slave measured
    loop: dict[str, Any] = field(default_factory=dict)
    streams: dict[str, Any] = field(default_factory=dict)
    plant: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in self.__slots__}


class SlaveNode:
    """Runs the slave loop until stopped.

    Parameters
    ----------
    options
        Shared transport options.
    plant
        An open :class:`plant.interface.Plant` (owned: closed when the node stops).
    config
        The slave core's configuration.
    node
        I/O settings.
    detector
        ``"paper"`` or None (no detection: contrast runs only).
    """

    def __init__(
        self,
        options: TransportOptions,
        plant: Plant,
        config: SlaveConfig | None = None,
        node: SlaveNodeConfig | None = None,
        detector: str | None = "paper",
    ) -> None:
        self.options = options
        self.plant = plant
        self.config = config or SlaveConfig()
        self.node = node or SlaveNodeConfig()
        self.core = SlaveCore(self.config, detector=detector)
        self.stop_event = threading.Event()
        self.report = SlaveReport()

    def stop(self) -> None:
        self.stop_event.set()

    def run(self) -> SlaveReport:
        """Join the network, run the loop; always leave the drive holding and close everything."""
        rep = self.report
        try:
            link = SlaveLink(self.options, self.node.node_id)
        except BaseException:
            self.plant.close()
            raise
        rep.node_id = link.node_id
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
            self._loop(link, rows)
        finally:
            rep.stop_wall_s = wire_clock()
            self._hold()
            rep.streams = {k: v.as_dict() for k, v in link.stats().items()}
            try:
                h = self.plant.health()
                rep.plant = dataclasses.asdict(h)
            except Exception:  # health is a report, never a reason to fail the shutdown
                rep.plant = {}
            link.close()
            self.plant.close()
            if csv_file is not None:
                csv_file.close()
        return rep

    def _hold(self) -> None:
        """Leave the drive at standstill (it would also hold on its command timeout)."""
        last = getattr(self, "_last_command", None)
        if last is None:
            return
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
        raise LinkError(
            f"no telemetry from the rig within {timeout_s:g} s "
            f"({'no force samples' if ForceSample not in kinds else 'no axis state'}): is the rig (or sim-plant) running?"
        )

    def _loop(self, link: SlaveLink, rows: Any) -> None:
        rep, core = self.report, self.core
        pending = self._await_telemetry(self.node.telemetry_wait_s)
        ticker = DeadlineLoop(self.config.control_period_s, spin_s=0.0)
        hb_every = max(1, round(HEARTBEAT_PERIOD_S / self.config.control_period_s))
        start = ticker.start()
        offset = wire_clock() - start  # monotonic -> wall, for the report
        rep.start_wall_s = start + offset
        seen_faults: set[str] = set()
        state: SafetyState | None = None
        peak = -math.inf
        last_command: OperatorCommand | None = None
        last_beat: Heartbeat | None = None
        holder = ""
        i = 0
        while not self.stop_event.is_set():
            now = ticker.wait()
            if now - start >= self.node.duration_s:
                break
            inputs = link.inputs(now)
            telemetry = self.plant.poll()
            if pending:
                telemetry, pending = [*pending, *telemetry], []
            # The core takes what arrived *since the last period* (None if
            # nothing): it re-accepts a repeated message once its watchdog has
            # expired (a restarted master's sequence starts again), so handing
            # it the same stale heartbeat every period would keep it alive.
            command = inputs.command if inputs.command is not last_command else None
            beat = inputs.last_heartbeat if inputs.last_heartbeat is not last_beat else None
            if holder and not inputs.master_id and last_command is not None:
                # The holder's session is gone (killed: its TCP connection
                # closed). Nobody holds the deadman any more: say so now
                # rather than wait out the heartbeat watchdog.
                command = dataclasses.replace(last_command, seq=last_command.seq + 1, deadman=False,
                                              acknowledge=False, force_cmd_n=0.0)
                log.warning("%s: master %s gone: deadman released", link.node_id, holder)
            holder = inputs.master_id
            last_command, last_beat = inputs.command, inputs.last_heartbeat
            out = core.step(now, command, beat, telemetry)
            self.plant.send(out.command)
            self._last_command = out.command
            if out.feedback is not None:
                fb = link.publish(out.feedback)
                if math.isfinite(out.feedback.force_n):
                    peak = max(peak, abs(out.feedback.force_n))
                if rows is not None:
                    f = out.feedback
                    rows.writerow((f"{fb.t_s:.6f}", f"{f.t_s:.6f}", f.force_n, f.pos_m, f.vel_mps, f.kr_opt, f.state.name))
            for ev in out.events:
                sent = link.publish(ev)
                rep.detections += 1
                if math.isnan(rep.detection_wall_s):
                    # ev.t_s is the core's period time: the clamp of the same
                    # period carries the same stamp, so the report can never show
                    # a clamp before the detection that caused it. The wire stamp
                    # (later in the period) is kept apart for the link latency.
                    rep.detection_wall_s = ev.t_s + offset
                    rep.event_sent_wall_s = sent.t_s
                log.info("%s: collision detected, KR_opt %.2f, force %.3f N", link.node_id, ev.kr_opt, ev.force_n)
            if out.status is not None:
                link.publish(out.status)
                active = set(out.status.faults)
                for name in sorted(active - seen_faults):  # rising edges only
                    rep.faults.append((now + offset, name))
                seen_faults = active
            if core.state != state:
                state = core.state
                rep.states.append((now + offset, state.name))
                log.info("%s: state %s %s", link.node_id, state.name, core.detail)
            if math.isnan(rep.clamp_wall_s) and math.isfinite(core.clamp_applied_t_s):
                rep.clamp_wall_s = core.clamp_applied_t_s + offset
            if i % hb_every == 0:
                link.send_heartbeat()
            i += 1
        rep.final_state = core.state.name
        rep.peak_force_n = peak if math.isfinite(peak) else math.nan
        rep.loop = ticker.stats.summary().to_json_dict()


def main(argv: list[str] | None = None) -> int:
    """Process entry point (the demo's slave process)."""
    import json
    import signal
    import sys

    from plant.link import PlantLink
    from teleop.cli_master import json_safe
    from teleop.errors import UserError
    from teleop.slave import load_config
    from teleop.transport_options import add_transport_arguments

    parser = argparse.ArgumentParser(prog="python -m teleop.node_slave", description=__doc__.split("\n\n")[0])
    parser.add_argument("--plant", default="udp:127.0.0.1:14560", metavar="URL", help="the rig's MAVLink endpoint")
    parser.add_argument("--slave-config", metavar="FILE", help="slave configuration (TOML/JSON)")
    parser.add_argument("--signing-key", metavar="FILE", help="MAVLink signing key")
    parser.add_argument("--tlog", metavar="FILE", help="record the rig traffic to a .tlog")
    parser.add_argument("--record-csv", metavar="FILE", help="record feedback (force, KR_opt, state) as CSV")
    parser.add_argument("--detector", choices=("paper", "none"), default="paper")
    parser.add_argument("--duration", type=float, default=math.inf, metavar="S")
    parser.add_argument("--node-id", default=None)
    parser.add_argument("--json", action="store_true", help="print the session report as one JSON object")
    parser.add_argument("-v", "--verbose", action="store_true")
    add_transport_arguments(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(asctime)s slave %(levelname)s %(message)s", stream=sys.stderr,
    )
    try:
        options = TransportOptions.from_args(args)
        config = load_config(args.slave_config) if args.slave_config else SlaveConfig()
        node_cfg = SlaveNodeConfig(
            duration_s=args.duration, node_id=args.node_id,
            record_csv=Path(args.record_csv) if args.record_csv else None,
        )
        plant = PlantLink.open(args.plant, key_file=args.signing_key, tlog=args.tlog)
        node = SlaveNode(options, plant, config, node_cfg, detector=None if args.detector == "none" else "paper")
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: node.stop())
        report = node.run()
    except UserError as exc:
        print(f"slave: error: {exc}", file=sys.stderr)
        return exc.exit_status
    if args.json:
        print(json.dumps(json_safe(report.as_dict())), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
