"""Force samples from an ATI Net F/T box (via ``pynetft``), for rigs whose drive has no force input.

Install with ``pip install 'fracture-teleop[netft]'``. Pass an instance as
``PlantLink.open(..., force_source=NetFTForceSource("192.168.1.1"))``; the
link then takes force samples from here and ignores the rig's own.

The RDT protocol carries no sensor timestamp, so ``t_s`` is pynetft's receive
time (``CLOCK_MONOTONIC``, the same clock as the link's ``rx_s``); ``seq`` is
the RDT sequence number, so lost UDP records show up as gaps.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

from plant.interface import ForceSample, SensorFlag
from teleop.core.errors import UserError

#: newtons per unit of each pynetft ForceUnit value
_N_PER_UNIT = {"N": 1.0, "kN": 1e3, "lbf": 4.4482216152605, "klbf": 4448.2216152605, "kgf": 9.80665}
_CHANNELS = {"fx": 0, "fy": 1, "fz": 2}


class NetFTForceSource:
    """Stream one force channel of a Net F/T as :class:`plant.interface.ForceSample`.

    Parameters
    ----------
    host
        The Net F/T box's address.
    rdt_port
        Its RDT UDP port (49152 on real boxes).
    channel
        Which force axis is the reduction axis: ``"fx"``, ``"fy"`` or ``"fz"``.
    sign
        +1 or -1: maps the sensor's axis onto the rig's +x (plant.interface).
    saturation_n
        |force| at or beyond this is flagged SATURATED (the sensor's range).
    calibration
        A ``pynetft.Calibration`` to use instead of reading it from the box's
        web server (needed when only RDT is reachable, e.g. in tests).
    queue_size
        Samples buffered between polls; older ones are dropped (counted).
    receive_timeout_s
        Silence after which pynetft reconnects (counted in :attr:`errors`).
    """

    def __init__(
        self,
        host: str,
        *,
        rdt_port: int = 49152,
        channel: str = "fz",
        sign: float = 1.0,
        saturation_n: float = math.inf,
        calibration: Any = None,
        queue_size: int = 4096,
        receive_timeout_s: float = 0.1,
    ) -> None:
        try:
            import pynetft
        except ImportError:
            raise UserError("the Net F/T force source needs pynetft: pip install 'fracture-teleop[netft]'") from None
        if channel not in _CHANNELS:
            raise UserError(f"netft channel {channel!r}: expected fx, fy or fz")
        if sign not in (1.0, -1.0):
            raise UserError(f"netft sign {sign!r}: expected +1 or -1")
        self._index = _CHANNELS[channel]
        self._sign = float(sign)
        self._saturation_n = float(saturation_n)
        self._queue: deque[Any] = deque(maxlen=queue_size)
        self.dropped = 0  #: samples lost because nobody polled for ``queue_size`` samples
        # error-status samples are delivered and flagged INVALID: a visible fault, not a silent gap
        config = pynetft.Config(
            sensor_host=host,
            rdt_port=rdt_port,
            calibration_override=calibration,
            deliver_samples_with_error_status=True,
            receive_timeout=receive_timeout_s,
        )
        try:
            # pynetft's own queue feeds its callback thread; a short one drops samples whenever
            # that thread is not scheduled in time (seen under load with queue_size=1)
            self._client = pynetft.Client(config, queue_size=queue_size, callback=self._on_sample)
            self._client.start()
        except (pynetft.NetFTError, OSError, ValueError) as exc:
            raise UserError(f"Net F/T at {host}:{rdt_port}: {exc}") from None

    def _on_sample(self, sample: Any) -> None:
        # runs on pynetft's dispatcher thread; deque.append is atomic
        if len(self._queue) == self._queue.maxlen:
            self.dropped += 1
        self._queue.append(sample)

    def to_force_sample(self, sample: Any) -> ForceSample:
        """One pynetft Sample -> ForceSample (N, reduction-axis sign, flags)."""
        unit = getattr(sample.force_unit, "value", sample.force_unit)
        scale = _N_PER_UNIT.get(str(unit), math.nan)
        force_n = self._sign * scale * float(sample.force[self._index])
        flags = SensorFlag.NONE
        if sample.status != 0 or not math.isfinite(force_n):
            flags |= SensorFlag.INVALID
        if abs(force_n) >= self._saturation_n:
            flags |= SensorFlag.SATURATED
        return ForceSample(t_s=sample.received_at_ns * 1e-9, force_n=force_n, seq=int(sample.rdt_sequence), flags=flags)

    def poll(self) -> list[tuple[float, ForceSample]]:
        out = []
        while self._queue:
            s = self.to_force_sample(self._queue.popleft())
            out.append((s.t_s, s))
        return out

    @property
    def errors(self) -> int:
        """Malformed records, device errors and timeouts seen by pynetft."""
        h = self._client.health()
        return int(h.malformed_count + h.device_error_count + h.timeout_count + h.python_queue_dropped_count) + self.dropped

    def health(self) -> Any:
        """pynetft's full health record (rates, lost, reconnects ...)."""
        return self._client.health()

    def close(self) -> None:
        self._client.stop()
