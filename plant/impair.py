"""A delaying, lossy UDP proxy on loopback: a bad network between the slave and the rig, for tests.

``tc netem`` is not available on these machines (DEPENDENCY-NOTES), so the
impairment is a userspace proxy: the slave talks to the proxy's port as if it
were the rig, the proxy forwards each datagram to the rig and the rig's
replies back to the slave, each direction with its own

- delay: ``delay_s`` ± ``jitter_s`` (uniform) per datagram;
- loss: each datagram dropped with probability ``loss``;
- order: kept by default (a datagram is never released before the one sent
  ahead of it, as on one network path); ``reorder=True`` lets the jitter
  reorder them, as netem does.

Deterministic for a seed (the random draws, not the OS's timing); loopback
only (any other address is refused); bounded in time (``max_duration_s``: a
forgotten proxy stops on its own). Use as a context manager::

    with ImpairedUdpProxy(("127.0.0.1", rig_port), delay_s=0.05, jitter_s=0.01, loss=0.2, seed=1) as proxy:
        url = f"udp:127.0.0.1:{proxy.port}"       # give this to the slave as --plant

or from a shell: ``python -m plant.impair --to 127.0.0.1:14560 --listen-port 14570 --delay-ms 50 --jitter-ms 10 --loss 0.2``.
"""

from __future__ import annotations

import argparse
import heapq
import ipaddress
import random
import selectors
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass, field

__all__ = ["DirectionStats", "ImpairedUdpProxy"]


@dataclass
class DirectionStats:
    """What one direction of the proxy did."""

    received: int = 0
    dropped: int = 0
    forwarded: int = 0
    delays_s: deque[float] = field(default_factory=lambda: deque(maxlen=100_000), repr=False)  #: achieved delays (newest)


def _loopback(host: str) -> str:
    if not ipaddress.ip_address(host).is_loopback:
        raise ValueError(f"{host}: the impairing proxy is for loopback addresses only")
    return host


class ImpairedUdpProxy:
    """Forward UDP between one client and ``target`` with delay, jitter and loss (see the module docstring)."""

    def __init__(self, target: tuple[str, int], *, delay_s: float = 0.0, jitter_s: float = 0.0, loss: float = 0.0,
                 seed: int = 0, reorder: bool = False, listen_port: int = 0, max_duration_s: float = 120.0) -> None:
        if not (0.0 <= loss < 1.0):
            raise ValueError(f"loss = {loss!r}: must be in [0, 1)")
        if not (0.0 <= jitter_s <= delay_s):
            raise ValueError(f"jitter_s = {jitter_s!r} s: must be in [0, delay_s = {delay_s}] s")
        if not (0.0 < max_duration_s <= 3600.0):
            raise ValueError(f"max_duration_s = {max_duration_s!r} s: must be in (0, 3600] s")
        self.target = (_loopback(target[0]), int(target[1]))
        self.delay_s, self.jitter_s, self.loss, self.reorder = delay_s, jitter_s, loss, reorder
        self.max_duration_s = max_duration_s
        self._rng = {"up": random.Random(f"{seed}-up"), "down": random.Random(f"{seed}-down")}
        self.up = DirectionStats()  #: client -> target (the slave's commands)
        self.down = DirectionStats()  #: target -> client (the rig's telemetry)
        self._front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the client talks to this one
        self._front.bind((self.target[0], listen_port))
        self._back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # this one talks to the target
        self._back.bind((self.target[0], 0))
        self._back.connect(self.target)
        for s in (self._front, self._back):
            s.setblocking(False)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self._client: tuple[str, int] | None = None
        self._queue: list[tuple[float, int, str, bytes]] = []
        self._last_release = {"up": 0.0, "down": 0.0}
        self._n = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="impaired-udp-proxy", daemon=True)

    def impair(self, *, delay_s: float, jitter_s: float, loss: float) -> None:
        """Change the impairment from now on (e.g. a link that goes bad in the middle of a run)."""
        if not (0.0 <= loss < 1.0 and 0.0 <= jitter_s <= delay_s):
            raise ValueError(f"loss {loss!r}, jitter {jitter_s!r} s, delay {delay_s!r} s: need 0 <= loss < 1, "
                             "0 <= jitter <= delay")
        self.delay_s, self.jitter_s, self.loss = delay_s, jitter_s, loss

    @property
    def port(self) -> int:
        """The port the client should send to (the rig's stand-in)."""
        return int(self._front.getsockname()[1])

    def start(self) -> ImpairedUdpProxy:
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._front.close()
        self._back.close()

    def __enter__(self) -> ImpairedUdpProxy:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ the loop

    def _schedule(self, direction: str, data: bytes, now: float) -> None:
        stats = self.up if direction == "up" else self.down
        rng = self._rng[direction]
        stats.received += 1
        drop = rng.random() < self.loss
        delay = self.delay_s + (rng.uniform(-self.jitter_s, self.jitter_s) if self.jitter_s else 0.0)
        if drop:
            stats.dropped += 1
            return
        release = now + delay
        if not self.reorder:
            release = max(release, self._last_release[direction])
        self._last_release[direction] = release
        self._n += 1
        heapq.heappush(self._queue, (release, self._n, direction, data))
        stats.delays_s.append(release - now)

    def _release_due(self, now: float) -> None:
        while self._queue and self._queue[0][0] <= now:
            _, _, direction, data = heapq.heappop(self._queue)
            try:
                if direction == "up":
                    self._back.send(data)
                    self.up.forwarded += 1
                elif self._client is not None:
                    self._front.sendto(data, self._client)
                    self.down.forwarded += 1
            except OSError:
                pass  # nobody listening (yet): lost, as on a wire

    def _run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self._front, selectors.EVENT_READ, "up")
        sel.register(self._back, selectors.EVENT_READ, "down")
        end = time.monotonic() + self.max_duration_s
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                if now >= end:
                    break
                timeout = 0.05 if not self._queue else max(0.0, min(0.05, self._queue[0][0] - now))
                for key, _ in sel.select(timeout):
                    sock = key.fileobj
                    assert isinstance(sock, socket.socket)
                    for _ in range(256):
                        try:
                            data, addr = sock.recvfrom(4096)
                        except (BlockingIOError, InterruptedError):
                            break
                        except OSError:  # e.g. ICMP port unreachable from an earlier send
                            continue
                        if key.data == "up":
                            self._client = (addr[0], addr[1])
                        self._schedule(str(key.data), data, time.monotonic())
                self._release_due(time.monotonic())
        finally:
            sel.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m plant.impair", description=__doc__.splitlines()[0])
    parser.add_argument("--to", required=True, metavar="HOST:PORT", help="the rig (loopback)")
    parser.add_argument("--listen-port", type=int, default=0, help="port the slave sends to (default: any free one)")
    parser.add_argument("--delay-ms", type=float, default=50.0)
    parser.add_argument("--jitter-ms", type=float, default=10.0)
    parser.add_argument("--loss", type=float, default=0.2, help="drop probability per datagram, each direction")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--reorder", action="store_true")
    parser.add_argument("--duration", type=float, default=600.0, metavar="S")
    args = parser.parse_args(argv)
    host, _, port = args.to.rpartition(":")
    try:
        proxy = ImpairedUdpProxy((host, int(port)), delay_s=args.delay_ms * 1e-3, jitter_s=args.jitter_ms * 1e-3,
                                 loss=args.loss, seed=args.seed, reorder=args.reorder, listen_port=args.listen_port,
                                 max_duration_s=args.duration)
    except (ValueError, OSError) as exc:
        parser.exit(2, f"python -m plant.impair: error: {exc}\n")
    print(f"proxy udp:127.0.0.1:{proxy.port} -> {host}:{port}", flush=True)
    with proxy:
        try:
            proxy._thread.join()
        except KeyboardInterrupt:
            pass
    print(f"up {proxy.up.received} received, {proxy.up.dropped} dropped; down {proxy.down.received} received, "
          f"{proxy.down.dropped} dropped", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
