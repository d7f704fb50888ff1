"""MAVLink cost of the rig dialect: encode/decode per message and sustained rate over loopback UDP.

Run: ``python benchmarks/mavlink.py [--seconds 3]``. Prints numbers, asserts nothing.

- encode: interface value -> dialect message -> packed frame (plant.dialect.convert + pymavlink pack),
  unsigned and signed;
- decode: frame -> pymavlink message -> interface value through the same
  MavEndpoint receive path the links use (framing, CRC, signature check);
- pymavlink's own pack / parse_buffer for comparison;
- sustained: a MavEndpoint sending RIG_FORCE_SAMPLE as fast as it can to a
  PlantLink over 127.0.0.1, counting what the link delivers.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from plant.dialect import convert, load
from plant.endpoint import MavEndpoint
from plant.interface import AxisCommand, AxisMode, AxisState, ForceSample
from plant.link import PlantLink
from plant.transport import UdpListener


class _Loop:
    """In-memory transport: what is sent is received."""

    datagrams = True

    def __init__(self) -> None:
        self.q: list[bytes] = []

    def send(self, data: bytes) -> int:
        self.q.append(data)
        return 0

    def recv(self) -> list[bytes]:
        out, self.q = self.q, []
        return out

    def close(self) -> None:
        pass


def _per_call_us(fn, n: int, repeats: int = 5) -> float:
    best = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(best)


def codec(n: int) -> None:
    load()
    values = {
        "RIG_FORCE_SAMPLE": ForceSample(12.34, -1.5, 1234),
        "RIG_AXIS_STATE": AxisState(12.34, 0.0012, 0.004, 3.2, AxisMode.VELOCITY),
        "RIG_AXIS_COMMAND": AxisCommand(12.34, AxisMode.VELOCITY, 0.004, 0.01, 50.0, 77),
    }
    key = os.urandom(32)
    print(f"{'message':18s} {'signed':>6s} {'encode us':>10s} {'decode us':>10s} {'bytes':>6s}")
    for name, value in values.items():
        for signed in (False, True):
            loop = _Loop()
            tx = MavEndpoint(loop, source_system=1, source_component=1, key=key if signed else None)
            rx = MavEndpoint(loop, source_system=2, source_component=1, key=key if signed else None)
            enc = _per_call_us(lambda: tx.pack(convert.encode(value)), n)
            frames = [tx.pack(convert.encode(value)) for _ in range(n)]  # fresh signatures: no replays
            it = iter(frames * 5)

            def one() -> None:
                loop.q.append(next(it))
                for _, m in rx.receive():
                    convert.decode(m)

            if signed:
                # each signed frame decodes once; replays would be rejected early
                rx_fresh = [MavEndpoint(loop, source_system=2, source_component=1, key=key) for _ in range(5)]
                times = []
                for ep in rx_fresh:
                    t0 = time.perf_counter()
                    for f in frames:
                        loop.q.append(f)
                        for _, m in ep.receive():
                            convert.decode(m)
                    times.append((time.perf_counter() - t0) / n * 1e6)
                dec = statistics.median(times)
            else:
                dec = _per_call_us(one, n)
            print(f"{name:18s} {str(signed):>6s} {enc:10.2f} {dec:10.2f} {len(frames[0]):6d}")
    # the share of pymavlink alone (no conversion, no endpoint bookkeeping)
    mav = load()
    packer, parser = mav.MAVLink(None, 1, 1), mav.MAVLink(None)
    msg = convert.encode(values["RIG_FORCE_SAMPLE"])
    frame = msg.pack(packer)
    pack_us = _per_call_us(lambda: msg.pack(packer), n)
    parse_us = _per_call_us(lambda: parser.parse_buffer(frame), n)
    print(f"pymavlink alone, RIG_FORCE_SAMPLE unsigned: pack {pack_us:.2f} us, parse_buffer {parse_us:.2f} us")


def sustained(seconds: float) -> None:
    listener = UdpListener("127.0.0.1", 0)
    rig = MavEndpoint(listener, source_system=1, source_component=1)
    host, port = listener.local_address
    with PlantLink.open(f"udp:{host}:{port}") as link:
        list(link.poll())  # heartbeat: the listener learns the link's address
        deadline = time.monotonic() + 2.0
        while not rig.receive() and time.monotonic() < deadline:
            time.sleep(0.001)
        sent = received = 0
        t0 = time.perf_counter()
        end = t0 + seconds
        seq = 0
        while time.perf_counter() < end:
            for _ in range(50):
                rig.send(convert.encode(ForceSample(seq * 1e-3, 0.5, seq)))
                seq += 1
            sent += 50
            received += sum(1 for _ in link.poll())
        time.sleep(0.05)
        received += sum(1 for _ in link.poll())
        elapsed = time.perf_counter() - t0
        h = link.health()
    rig.close()
    print(
        f"sustained RIG_FORCE_SAMPLE over loopback UDP (one thread sends and receives): "
        f"{sent / elapsed:,.0f} msg/s sent, {received / elapsed:,.0f} msg/s delivered, "
        f"{received / sent:.1%} delivered, {h.force_gaps} lost by seq, {h.errors} errors"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=20000, help="messages per codec measurement")
    parser.add_argument("--seconds", type=float, default=3.0, help="duration of the sustained test")
    args = parser.parse_args()
    codec(args.n)
    sustained(args.seconds)


if __name__ == "__main__":
    main()
