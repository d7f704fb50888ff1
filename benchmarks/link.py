"""Link latency across processes on loopback, and the master's 1 kHz loop timing.

    python benchmarks/link.py [--events 2000] [--rate-hz 500] [--keys DIR | --secure]

``--keys DIR`` (or ``--secure``: fresh credentials in a temporary folder) runs
every link over zenoh mutual TLS with access control, as ``--keys`` on the
nodes does; the connect line then includes the TLS handshakes.

Prints:

1. event-to-callback: a slave process publishes CollisionEvents; the master
   process's zenoh callback stamps their arrival (one host, one wall clock:
   one-way latency). Target p99 <= 2 ms.
2. event-to-cue: the same events through the master's real render loop
   (``haptics.MasterHaptics`` on the virtual operator at 1 kHz): from the
   slave's send stamp to the device's ``play_effect`` call.
3. the master loop period at 1 kHz (p50/p99/max, p99 error, overruns) while
   it runs under (2).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys
import threading
import time

import numpy as np

# `python benchmarks/link.py` puts benchmarks/ first on sys.path, where other
# benchmark scripts (haptics.py, ...) would shadow the packages of the same name.
_HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _HERE]


KEYS: str | None = None  #: credentials folder for every link (None: plain TCP)


def _options(rig: str, keys: str | None, **endpoints: tuple[str, ...]):  # noqa: ANN202
    from pathlib import Path

    from teleop.transport_options import TransportOptions

    return TransportOptions(rig_id=rig, keys_dir=Path(keys) if keys else None, **endpoints)


def _endpoint() -> str:
    from teleop.link import free_tcp_endpoint

    return free_tcp_endpoint(protocol="tls" if KEYS else "tcp")


def _slave(endpoint: str, rig: str, n: int, rate_hz: float, start: mp.Event, keys: str | None = None) -> None:
    from teleop.link import SlaveLink
    from teleop.protocol.messages import CollisionEvent, Feedback, SafetyState

    link = SlaveLink(_options(rig, keys, listen=(endpoint,)), "bench-slave")
    try:
        start.wait(30.0)
        period = 1.0 / rate_hz
        nxt = time.monotonic()
        for i in range(n):
            link.publish(CollisionEvent(0.0, 0, 12.0, -2.0, 0.001 * i))
            link.publish(Feedback(0.0, 0, -2.0, 0.0, 0.0, 12.0, SafetyState.COLLISION_CLAMPED))
            if i % 2 == 0:
                link.send_heartbeat()
            nxt += period
            time.sleep(max(0.0, nxt - time.monotonic()))
        time.sleep(0.2)
    finally:
        link.close()


def _pct(samples_s: np.ndarray) -> str:
    ms = np.asarray(samples_s) * 1e3
    p50, p99 = np.percentile(ms, [50, 99])
    return f"n={ms.size}  p50={p50:.3f} ms  p99={p99:.3f} ms  max={ms.max():.3f} ms"


def _event_to_callback(n: int, rate_hz: float) -> None:
    from teleop.link import MasterLink, wire_clock

    ctx = mp.get_context("spawn")
    endpoint, rig = _endpoint(), "bench1"
    lat: list[float] = []
    done = threading.Event()

    def on_event(ev, _rx):  # noqa: ANN001
        lat.append(wire_clock() - ev.t_s)
        if len(lat) >= n:
            done.set()

    start = ctx.Event()
    proc = ctx.Process(target=_slave, args=(endpoint, rig, n, rate_hz, start, KEYS), daemon=True)
    proc.start()
    time.sleep(1.5)  # the slave process is up and listening: time the connection alone
    t0 = time.monotonic()
    link = MasterLink(_options(rig, KEYS, connect=(endpoint,)), "bench-master", on_event=on_event)
    try:
        link.wait_for_slave(10.0)
        t_seen = time.monotonic() - t0
        link.claim()
        t_claimed = time.monotonic() - t0
        print(f"connect ({'mutual TLS' if KEYS else 'plain TCP'}): session open -> slave seen {t_seen * 1e3:.1f} ms, "
              f"-> claim granted {t_claimed * 1e3:.1f} ms")
        time.sleep(0.2)
        start.set()
        done.wait(n / rate_hz + 10.0)
        ev = link.stats()["events"]
    finally:
        link.close()
        proc.join(5.0)
    print(f"event -> master callback (across processes): {_pct(np.array(lat))}  (lost {ev.lost} of {n})")


def _event_to_cue(n: int, rate_hz: float) -> None:
    from haptics.master import MasterHaptics
    from haptics.open import open_device
    from teleop.link import MasterLink, wire_clock
    from teleop.core.realtime import DeadlineLoop

    ctx = mp.get_context("spawn")
    endpoint, rig = _endpoint(), "bench2"
    device = open_device("virtual")
    played: list[float] = []
    pending: list = []
    lock = threading.Lock()
    haptics = MasterHaptics(device)

    def on_event(ev, _rx):  # noqa: ANN001
        with lock:
            pending.append(ev)

    start = ctx.Event()
    proc = ctx.Process(target=_slave, args=(endpoint, rig, n, rate_hz, start, KEYS), daemon=True)
    proc.start()
    link = MasterLink(_options(rig, KEYS, connect=(endpoint,)), "bench-master2", on_event=on_event)
    ticker = DeadlineLoop(0.001, spin_s=0.0)  # as the master node: sleep only
    try:
        link.wait_for_slave(10.0)
        time.sleep(0.2)
        start.set()
        ticker.start()
        deadline = time.monotonic() + n / rate_hz + 3.0
        while time.monotonic() < deadline and len(played) < n:
            now = ticker.wait()
            with lock:
                events, pending[:] = list(pending), []
            fb = link.latest_feedback()
            out = haptics.step(now, feedback=fb[0] if fb else None, collision=events[-1] if events else None)
            if events:
                # step() has commanded this event's cue to the device
                played.append(wire_clock() - events[-1].t_s)
            link.send(out.command)
    finally:
        link.close()
        haptics.close()
        proc.join(5.0)
    print(f"event -> cue commanded to the device (1 kHz render loop): {_pct(np.array(played))}")
    print(f"master render loop at 1 kHz: {ticker.stats.summary().line()}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--events", type=int, default=2000)
    parser.add_argument("--rate-hz", type=float, default=500.0, help="events per second")
    secure = parser.add_mutually_exclusive_group()
    secure.add_argument("--keys", metavar="DIR", help="credentials of 'fracture-teleop keys init': mutual TLS")
    secure.add_argument("--secure", action="store_true", help="mutual TLS with fresh credentials in a temp folder")
    args = parser.parse_args(argv)
    global KEYS
    if args.secure:
        import tempfile

        from teleop.credentials import init_keys

        KEYS = str(init_keys(tempfile.mkdtemp(prefix="bench-keys-") + "/keys").root)
    elif args.keys:
        KEYS = args.keys
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())} ({os.cpu_count()} CPUs)")
    if args.events < 1000:
        print("note: fewer than 1000 events make p99 a rough estimate", file=sys.stderr)
    _event_to_callback(args.events, args.rate_hz)
    try:
        import haptics.master  # noqa: F401
    except ImportError as exc:
        print(f"event -> cue: skipped ({exc})")
        return 0
    _event_to_cue(args.events, args.rate_hz)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
