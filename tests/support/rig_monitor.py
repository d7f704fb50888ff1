"""An independent observer of the rig: its own UDP socket and pymavlink's parser on ``sim-plant --out``.

The rig's telemetry is the ground truth of what the axis did. This monitor
uses none of the project's link code (no PlantLink, no MavEndpoint, no
``plant.dialect.convert``): only pymavlink's ``MAVLink`` parser over the
module pymavlink's mavgen generated from the XML, reading the raw fields.
"""

from __future__ import annotations

import socket
import threading
import time
from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class AxisSample:
    rx_s: float  #: time.monotonic() at arrival
    wall_s: float  #: time.time() at arrival (to line up with the slave's --record-csv wall_s)
    t_s: float  #: the rig's clock
    pos_m: float
    vel_mps: float
    mode: int
    command_seq: int


@dataclass(frozen=True, slots=True)
class ForceSample:
    rx_s: float
    t_s: float  #: the sensor's clock
    fz_n: float  #: tissue tension +, bone contact -
    flags: int


@dataclass(frozen=True, slots=True)
class StatusSample:
    rx_s: float
    commands_accepted: int
    commands_refused_busy: int
    commander_system: int
    commander_session: int
    commander_idle_ms: int = 0  #: dialect version 2: silence of the commander (0 from an older rig)


@dataclass
class RigMonitor:
    """Collect RIG_AXIS_STATE, RIG_FORCE_SAMPLE and RIG_STATUS from a ``sim-plant --out udp:127.0.0.1:<port>``."""

    axis: list[AxisSample] = field(default_factory=list)
    forces: list[ForceSample] = field(default_factory=list)
    status: list[StatusSample] = field(default_factory=list)
    texts: list[tuple[float, str]] = field(default_factory=list)

    def __post_init__(self) -> None:
        import os

        os.environ.setdefault("MAVLINK20", "1")
        from plant.dialect import load  # the module pymavlink's mavgen generated; no project decoding

        self._mav = load().MAVLink(None)
        self._mav.robust_parsing = True
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self._sock.bind(("127.0.0.1", 0))
        self._sock.settimeout(0.05)
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"udp:127.0.0.1:{self._sock.getsockname()[1]}"

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self._sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            now, wall = time.monotonic(), time.time()
            for msg in self._mav.parse_buffer(data) or []:
                kind = msg.get_type()
                with self._lock:
                    if kind == "RIG_AXIS_STATE":
                        self.axis.append(AxisSample(now, wall, msg.time_usec * 1e-6, msg.pos_m, msg.vel_mps, msg.mode,
                                                    msg.command_seq))
                    elif kind == "RIG_FORCE_SAMPLE":
                        self.forces.append(ForceSample(now, msg.time_usec * 1e-6, msg.fz_n, msg.flags))
                    elif kind == "RIG_STATUS":
                        # the commander fields are MAVLink 2 extensions: a rig without them reads as 0
                        self.status.append(StatusSample(now, msg.commands_accepted,
                                                        getattr(msg, "commands_refused_busy", 0),
                                                        getattr(msg, "commander_system", 0),
                                                        getattr(msg, "commander_session", 0),
                                                        getattr(msg, "commander_idle_ms", 0)))
                    elif kind == "STATUSTEXT":
                        text = msg.text if isinstance(msg.text, str) else msg.text.decode("ascii", "replace")
                        self.texts.append((now, text))

    def axis_between(self, t0: float, t1: float) -> list[AxisSample]:
        """Axis states that arrived in [t0, t1] (monotonic clock of this process)."""
        with self._lock:
            return [a for a in self.axis if t0 <= a.rx_s <= t1]

    def rig_clock_offset(self, t0: float, t1: float) -> float:
        """``rx_s - t_s`` of the least delayed axis state that arrived in [t0, t1]: the rig clock's offset.

        Arrival times carry this process's own scheduling delay: on a loaded host its receiving thread can
        fall hundreds of ms behind the rig (the datagrams wait in the socket buffer), and every state then
        "arrives" late. The rig stamps each state with its own clock when it is produced; the smallest
        ``rx_s - t_s`` in a window is the offset between the two clocks plus the least delay seen in it,
        so ``t_s + offset`` says when the rig produced a state on this process's clock.
        """
        with self._lock:
            lags = [a.rx_s - a.t_s for a in self.axis if t0 <= a.rx_s <= t1]
        if not lags:
            raise ValueError(f"no axis state arrived in [{t0:.3f}, {t1:.3f}] s")
        return min(lags)

    def axis_produced_between(self, t0: float, t1: float, offset_s: float) -> list[AxisSample]:
        """Axis states the rig produced in [t0, t1] (this process's clock, via ``offset_s`` from
        :meth:`rig_clock_offset`), whenever they arrived."""
        with self._lock:
            return [a for a in self.axis if t0 <= a.t_s + offset_s <= t1]

    def status_between(self, t0: float, t1: float) -> list[StatusSample]:
        with self._lock:
            return [s for s in self.status if t0 <= s.rx_s <= t1]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self._sock.close()


def usurp(port: int, *, vel_mps: float, duration_s: float, session_id: int = 0x5EC0_17D5) -> int:
    """Another commander from outside the project's code: raw RIG_AXIS_COMMAND frames at ~1 kHz.

    VELOCITY commands at ``vel_mps`` (positive: toward the bone) from a socket of its own, packed by
    pymavlink's generated codec with system 255/190 (the slave's own ids) and its own ``session_id``.
    Returns the number of commands sent.
    """
    from plant.dialect import load

    mav = load()
    packer = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    sent = 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            sent += 1
            msg = mav.MAVLink_rig_axis_command_message(
                time_usec=int(time.monotonic() * 1e6), seq=sent, setpoint=vel_mps, vel_limit_mps=0.01,
                force_limit_n=100.0, target_system=1, target_component=1, axis=0, mode=1, session_id=session_id)
            sock.sendto(msg.pack(packer), ("127.0.0.1", port))
            time.sleep(0.001)
    return sent
