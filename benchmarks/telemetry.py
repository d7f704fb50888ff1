"""What the live view / MCAP recording adds to the slave's 1 kHz loop (prints numbers, asserts nothing).

    python benchmarks/telemetry.py [--periods 6000] [--spin-ms 0]

The loop of benchmarks/slave_loop.py (SlaveCore.step against an in-process
kinematic axis, a 100 Hz force sample, a 1 kHz axis state, a command every
period) is run three ways, each paced by the real DeadlineLoop:

1. no telemetry;
2. with the node's telemetry calls (the same ``emit`` calls as
   ``teleop.node_slave``: force, axis, command, detector, feedback, status,
   plus two MAVLink frames per period as the rig link's tap would) into a
   hub feeding an MCAP file and a Foxglove server with a plain WebSocket
   client (another process) subscribed to every channel; the hub's drain
   thread competes with the loop for the interpreter lock;

and reports the in-loop cost of the emit calls (perf_counter around them)
and the period statistics of each run. On a host shared with other work the
absolute numbers move between runs, so a third run alternates blocks of 500
periods with and without the emits (the hub, server and client stay up):
both halves see the same load, and the difference is what telemetry costs.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from plant.interface import AxisMode, AxisState, ForceSample, Received
from teleop.protocol.messages import Heartbeat, OperatorCommand
from teleop.core.realtime import DeadlineLoop, quiet_gc
from teleop.slave import SlaveConfig, SlaveCore
from teleop.telemetry import channels as tc
from teleop.telemetry.hub import Telemetry
from teleop.telemetry.sinks import FoxgloveServerSink, McapFileSink


def _client(port: int, seconds: float) -> None:
    """A subscriber to every channel, in its own process (``--client PORT``): prints what it received."""
    import websockets

    counter = [0]

    async def run() -> None:
        end = time.monotonic() + seconds
        async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],  # type: ignore[list-item]
                                      max_size=None) as ws:
            while time.monotonic() < end:
                try:
                    m = await asyncio.wait_for(ws.recv(), 0.2)
                except asyncio.TimeoutError:
                    continue
                if isinstance(m, str):
                    d = json.loads(m)
                    if d["op"] == "advertise":
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": c["id"], "channelId": c["id"]} for c in d["channels"]]}))
                else:
                    counter[0] += 1

    try:
        asyncio.run(run())
    except Exception:  # noqa: BLE001 - the server went away at the end
        pass
    print(counter[0])


def interleaved(periods: int, spin_s: float, telemetry: Telemetry, block: int = 500) -> None:
    """Blocks of ``block`` periods with and without the emits, alternating: both see the same host load."""
    cfg = SlaveConfig()
    core = SlaveCore(cfg)
    loop = DeadlineLoop(cfg.control_period_s, spin_s=spin_s)
    no_gc = quiet_gc()
    start = loop.start()
    telemetry.start(start)
    dev: dict[bool, list[float]] = {True: [], False: []}
    prev = start
    seq = 0
    for k in range(1, periods + 1):
        now = loop.wait()
        on = (k // block) % 2 == 1
        dev[on].append(abs(now - prev - cfg.control_period_s))
        prev = now
        tel = [Received(now, AxisState(now - start, 0.0, 0.0, 0.0, AxisMode.VELOCITY))]
        if k % 10 == 0:
            seq += 1
            tel.append(Received(now, ForceSample(now - start, 4.8, seq)))
        cmd = OperatorCommand(now, k, 0.0, False)
        out = core.step(now, cmd, Heartbeat(now, k, "m"), tel)
        if on:
            for rec in tel:
                telemetry.emit(tc.RIG_FORCE if isinstance(rec.value, ForceSample) else tc.RIG_AXIS, rec.value, rec.rx_s)
            telemetry.emit(tc.OPERATOR_COMMAND, cmd, now)
            if out.feedback is not None:
                telemetry.emit(tc.FEEDBACK, out.feedback, now)
            unix = time.time()
            telemetry.emit(tc.RIG_MAVLINK, tc.MavlinkFrame(unix, bytes(40)))
            telemetry.emit(tc.RIG_MAVLINK, tc.MavlinkFrame(unix, bytes(40)))
    no_gc.close()
    for on in (False, True):
        d = sorted(dev[on])
        print(f"  interleaved, telemetry {'on ' if on else 'off'}: |period - 1 ms| p50 {d[len(d) // 2] * 1e3:.3f} ms, "
              f"p99 {d[int(len(d) * 0.99)] * 1e3:.3f} ms, max {d[-1] * 1e3:.3f} ms ({len(d)} periods)")


def run(periods: int, spin_s: float, telemetry: Telemetry | None) -> tuple[str, list[float]]:
    cfg = SlaveConfig()
    T = cfg.control_period_s
    core = SlaveCore(cfg)
    loop = DeadlineLoop(T, spin_s=spin_s)
    no_gc = quiet_gc()
    start = loop.start()
    if telemetry is not None:
        telemetry.start(start)
    pos, seq = 0.0, 0
    costs: list[float] = []
    frame = bytes(40)
    for k in range(1, periods + 1):
        now = loop.wait()
        t = now - start
        tel = [Received(now, AxisState(t, pos, 0.0, 0.0, AxisMode.VELOCITY))]
        sample = None
        if k % 10 == 0:
            seq += 1
            sample = ForceSample(t - 0.002, 4.8 - 0.1 * t, seq)
            tel.append(Received(now, sample))
        cmd = OperatorCommand(t, k, 10.0 if k > 100 else 0.0, k > 50)
        out = core.step(now, cmd, Heartbeat(t, k, "m"), tel)
        if telemetry is not None:
            c0 = time.perf_counter()
            emit = telemetry.emit
            for rec in tel:
                emit(tc.RIG_FORCE if isinstance(rec.value, ForceSample) else tc.RIG_AXIS, rec.value, rec.rx_s)
            emit(tc.OPERATOR_COMMAND, cmd, now)
            if sample is not None:
                emit(tc.DETECTOR, tc.DetectorScore(sample.t_s, core.kr_opt, 10.0, core.armed, core.clamp.engaged), now)
            if out.feedback is not None:
                emit(tc.FEEDBACK, out.feedback, now)
            if out.status is not None:
                emit(tc.SAFETY, out.status, now)
            unix = time.time()
            emit(tc.RIG_MAVLINK, tc.MavlinkFrame(unix, frame))  # the axis command, sent
            emit(tc.RIG_MAVLINK, tc.MavlinkFrame(unix, frame))  # the axis state, received
            costs.append(time.perf_counter() - c0)
        if out.command.mode == AxisMode.VELOCITY:
            pos += out.command.setpoint * T
    no_gc.close()
    s = loop.stats.summary()
    line = (f"period p50 {s.period_p50_s * 1e3:.3f} ms, p99 {s.period_p99_s * 1e3:.3f} ms, "
            f"max {s.period_max_s * 1e3:.3f} ms, |error| p99 {s.error_p99_s * 1e3:.3f} ms, overruns {s.overruns}")
    return line, costs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=6000)
    ap.add_argument("--spin-ms", type=float, default=0.0)
    ap.add_argument("--client", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.client:
        _client(args.client, args.periods * 1e-3 + 1.0)
        return
    spin = args.spin_ms * 1e-3

    base, _ = run(args.periods, spin, None)
    print(f"no telemetry:               {base}")

    with tempfile.TemporaryDirectory() as tmp:
        server = FoxgloveServerSink("127.0.0.1", 0)
        hub = Telemetry([McapFileSink(Path(tmp) / "b.mcap"), server], tc.SLAVE_CHANNELS)
        client = subprocess.Popen([sys.executable, __file__, "--client", str(server.port), "--periods",
                                   str(2 * args.periods)], stdout=subprocess.PIPE, text=True)
        time.sleep(1.5)  # connected and subscribed
        line, costs = run(args.periods, spin, hub)
        interleaved(args.periods, spin, hub)
        out, _ = client.communicate(timeout=30)
        received = [int(out.strip() or 0)]
        hub.close()
        size = (Path(tmp) / "b.mcap").stat().st_size
    costs.sort()
    print(f"MCAP + Foxglove + client:   {line}")
    print(f"  in-loop emit cost per period: mean {statistics.fmean(costs) * 1e6:.1f} µs, "
          f"p50 {costs[len(costs) // 2] * 1e6:.1f} µs, p99 {costs[int(len(costs) * 0.99)] * 1e6:.1f} µs, "
          f"max {costs[-1] * 1e6:.1f} µs")
    print(f"  hub {hub.stats.as_dict()}, client received {received[0]} messages, MCAP {size / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
