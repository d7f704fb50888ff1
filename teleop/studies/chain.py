"""The whole chain in one process, in lockstep: virtual device → renderer → link → slave core → simulated rig.

Every part is the one the real-time nodes run — the virtual operator's
:class:`~haptics.virtual_operator.VirtualOperatorDevice`, the master's
:class:`~haptics.master.MasterHaptics` (renderer, cues, passivity controller,
device writer), the wire encoding of :mod:`teleop.protocol.messages`,
:class:`~teleop.slave.core.SlaveCore` with its detector, and
:class:`~sim_plant.rig.SimRig` — joined without sockets, threads or clocks:
:meth:`FullChain.step` advances all of them by one period at a time passed in.
The master↔slave link (:class:`InProcessLink`) carries the encoded bytes and
decodes them on arrival, after a latency; the master sends its command at
``command_rate_hz`` (and at once when a button changes) and its heartbeat at
``heartbeat_rate_hz``, as :class:`teleop.node_master.MasterNode` does.

Per period ``T`` at time ``t``:

1. the rig runs ``(t−T, t]`` under the slave's previous axis command;
2. the master reads the device, renders what has arrived from the slave by
   ``t`` and sends its command and heartbeat;
3. the slave steps with what has arrived; its feedback, status and collision
   events go to the master.

Every period is judged from outside by the invariant monitor
(:class:`~teleop.slave.invariants.SlaveObserver`, with the rig's true force
and position): :attr:`FullChain.violations`.

This is a studies-layer harness (tests, benchmarks, studies): the real-time
nodes never import it.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from haptics.master import MasterHaptics
from haptics.renderer import RendererConfig, RenderOutput
from haptics.virtual_operator import VirtualOperatorConfig, VirtualOperatorDevice
from plant.interface import AxisCommand, Received
from sim_plant.params import RigParams
from sim_plant.rig import SimRig
from teleop.core.errors import ConfigError
from teleop.core.validation import check_number
from teleop.protocol.messages import (
    CollisionEvent,
    Feedback,
    Heartbeat,
    Message,
    OperatorCommand,
    SafetyState,
    SafetyStatus,
    decode,
    encode,
)
from teleop.slave.config import SlaveConfig
from teleop.slave.core import SlaveCore, detector_for
from teleop.slave.invariants import MonitorLimits, SlaveObserver, Violation

__all__ = ["ChainSpec", "ChainTrace", "FullChain", "InProcessLink", "run_chain"]


class InProcessLink:
    """One direction of the master↔slave link: real wire bytes, a fixed latency, no sockets.

    :meth:`send` encodes the message (:func:`teleop.protocol.messages.encode`);
    :meth:`receive` decodes (:func:`teleop.protocol.messages.decode`) every one whose
    arrival time has come, in the order sent.
    """

    def __init__(self, latency_s: float) -> None:
        self.latency_s = latency_s
        self._queue: deque[tuple[float, bytes]] = deque()
        self.messages = 0
        self.bytes = 0

    def send(self, t_s: float, message: Message) -> None:
        data = encode(message)
        self.messages += 1
        self.bytes += len(data)
        self._queue.append((t_s + self.latency_s, data))

    def receive(self, t_s: float) -> list[Message]:
        out: list[Message] = []
        while self._queue and self._queue[0][0] <= t_s + 1e-12:
            out.append(decode(self._queue.popleft()[1]))
        return out


@dataclass(frozen=True, slots=True)
class ChainSpec:
    """One full-chain run.

    Parameters
    ----------
    rig
        The simulated rig (default: experiment 4.5's, realistic).
    gap_m
        The start: this far before bone contact, m.
    operator
        The virtual operator and stick.
    renderer
        The master's renderer; None: its defaults for the device (as ``master --device virtual``).
    slave
        The slave's configuration.
    detector
        A detector registry key (:data:`detection.keys.KEYS`; ``"default"``: the
        production detector, as the slave runs it) or ``"none"``.
    link_latency_s
        Master ↔ slave latency each way, s.
    command_rate_hz, heartbeat_rate_hz
        The master's command and heartbeat rates (the master node's defaults).
    seed
        The rig's seed (the operator has its own, in ``operator``).
    monitor
        The invariant monitor's limits; None: from ``slave``.
    """

    rig: RigParams | None = None
    gap_m: float = 0.002
    operator: VirtualOperatorConfig = field(default_factory=VirtualOperatorConfig)
    renderer: RendererConfig | None = None
    slave: SlaveConfig = field(default_factory=SlaveConfig)
    detector: str = "default"
    link_latency_s: float = 0.001
    command_rate_hz: float = 500.0
    heartbeat_rate_hz: float = 100.0
    seed: int = 0
    monitor: MonitorLimits | None = None

    def __post_init__(self) -> None:
        from detection.keys import KEYS

        if self.detector not in KEYS:
            raise ConfigError(f"detector {self.detector!r}: expected a registry key, one of {', '.join(KEYS)}")
        check_number(self, "gap_m", "m", lo=0.0, hi=0.05)
        check_number(self, "link_latency_s", "s", lo=0.0, hi=0.5)
        check_number(self, "command_rate_hz", "Hz", lo=1.0, hi=1000.0)
        check_number(self, "heartbeat_rate_hz", "Hz", lo=20.0, hi=1000.0)


@dataclass(frozen=True, slots=True)
class ChainPeriod:
    """What one period of the chain did (the master's and the rig's side)."""

    t_s: float
    render: RenderOutput  #: the master's output: command, displayed force, cue, energy
    state: SafetyState  #: the slave's state after its step
    v_setpoint_mps: float  #: the slave's velocity setpoint
    pos_m: float  #: the rig's true position
    contact_force_n: float  #: the rig's true bone-on-bone force
    contact_gap_m: float  #: the rig's true gap to bone contact (<= 0: in contact)
    collision: bool  #: the slave detected a collision in this period


class FullChain:
    """The chain of :mod:`this module <teleop.studies.chain>`, one :meth:`step` per control period."""

    def __init__(self, spec: ChainSpec) -> None:
        from sim_plant.experiments import rig_params_for

        self.spec = spec
        cfg = spec.slave
        self.period_s = cfg.control_period_s
        params = spec.rig if spec.rig is not None else rig_params_for("4.5")
        self.rig = SimRig(params, seed=spec.seed, start_pos_m=params.contact.contact_pos_m - spec.gap_m)
        self.t_s = 0.0
        self.device = VirtualOperatorDevice(spec.operator, clock=lambda: self.t_s)
        self.master = MasterHaptics(self.device, spec.renderer)
        self.core = SlaveCore(cfg, detector=detector_for(cfg, spec.detector))
        self.observer = SlaveObserver(cfg, spec.monitor)
        self.to_slave = InProcessLink(spec.link_latency_s)
        self.to_master = InProcessLink(spec.link_latency_s)
        self._axis_cmd: AxisCommand | None = None
        self._k = 0
        self._cmd_every = max(1, round(1.0 / (spec.command_rate_hz * self.period_s)))
        self._hb_every = max(1, round(1.0 / (spec.heartbeat_rate_hz * self.period_s)))
        self._last_buttons: tuple[bool, bool, bool] | None = None
        self._hb_seq = 0
        self._cmd_seq = 0
        self.commands: list[OperatorCommand] = []  #: every command the master sent
        self.state_changes: list[tuple[float, str]] = []  #: (t, state) at each change of the slave's state
        self.faults_raised: list[tuple[float, str]] = []  #: (t, fault) each time a fault appears in the status
        self._faults_now: frozenset[str] = frozenset()

    @property
    def violations(self) -> list[Violation]:
        """Every invariant violation so far (empty: every period held)."""
        return self.observer.violations

    def step(self, t_s: float) -> ChainPeriod:
        """Advance every part to ``t_s`` (one control period after the previous call)."""
        self.t_s = t_s
        self._k += 1
        telemetry = [Received(t_s, v) for v in self.rig.advance(t_s, self._axis_cmd)]

        # master: what has arrived from the slave, the render step, command and heartbeat
        feedback: Feedback | None = None
        status: SafetyStatus | None = None
        event: CollisionEvent | None = None
        for msg in self.to_master.receive(t_s):
            if isinstance(msg, Feedback):
                feedback = msg
            elif isinstance(msg, SafetyStatus):
                status = msg
            elif isinstance(msg, CollisionEvent):
                event = msg
        out = self.master.step(t_s, feedback=feedback, collision=event, status=status)
        c = out.command
        buttons = (c.deadman, c.acknowledge, c.reset)
        if buttons != self._last_buttons or self._k % self._cmd_every == 0:
            self._cmd_seq += 1
            sent = OperatorCommand(t_s, self._cmd_seq, c.force_cmd_n, c.deadman, c.acknowledge, reset=c.reset)
            self.to_slave.send(t_s, sent)
            self.commands.append(sent)
            self._last_buttons = buttons
        if self._k % self._hb_every == 0:
            self._hb_seq += 1
            self.to_slave.send(t_s, Heartbeat(t_s, self._hb_seq, "chain-master"))

        # slave: the newest command and heartbeat that have arrived
        command: OperatorCommand | None = None
        beat: Heartbeat | None = None
        for msg in self.to_slave.receive(t_s):
            if isinstance(msg, OperatorCommand):
                command = msg
            elif isinstance(msg, Heartbeat):
                beat = msg
        slave = self.core.step(t_s, command, beat, telemetry)
        self._axis_cmd = slave.command
        truth = self.rig.truth
        self.observer.observe(t_s, command, beat, telemetry, self.core.state, self.core.cause, slave.command,
                              force_n=truth.sensor_force_n, pos_m=truth.pos_m)
        for reply in (slave.feedback, slave.status, *slave.events):
            if reply is not None:
                self.to_master.send(t_s, reply)
        if not self.state_changes or self.state_changes[-1][1] != self.core.state.name:
            self.state_changes.append((t_s, self.core.state.name))
        if slave.status is not None:
            now = frozenset(slave.status.faults)
            self.faults_raised += [(t_s, f) for f in sorted(now - self._faults_now)]
            self._faults_now = now
        return ChainPeriod(t_s, out, self.core.state, self.core.v_setpoint, truth.pos_m, truth.contact_force_n,
                           truth.contact_gap_m, bool(slave.events))

    def close(self) -> None:
        self.master.close()


@dataclass
class ChainTrace:
    """A whole run of :func:`run_chain`, one row per period (SI units)."""

    t_s: NDArray[np.float64]
    stick: NDArray[np.float64]  #: the operator's push deflection, fraction (+ = push)
    force_n: NDArray[np.float64]  #: the force displayed on the stick
    energy_j: NDArray[np.float64]  #: the passivity observer's energy
    force_cmd_n: NDArray[np.float64]  #: the master's commanded force
    cue: NDArray[np.int64]  #: the master's cue (haptics.cues.CueKind)
    state: NDArray[np.int64]  #: the slave's state (SafetyState)
    v_setpoint_mps: NDArray[np.float64]
    pos_m: NDArray[np.float64]  #: the rig's true position
    contact_force_n: NDArray[np.float64]
    contact_gap_m: NDArray[np.float64]  #: the true gap to bone contact (<= 0: in contact)
    contact_pos_m: float  #: where the bone is
    clamp_s: float  #: the slave's first collision detection (NaN: none)
    cue_start_s: float  #: the first period the master played a cue (NaN: none)
    perceived: list[tuple[float, str]]  #: the virtual operator's perceived cues (time, kind)
    violations: list[Violation]
    commands: list[OperatorCommand]  #: every command the master sent
    state_changes: list[tuple[float, str]]  #: (t, state) at each change of the slave's state
    faults_raised: list[tuple[float, str]]  #: (t, fault) each time a fault appeared in the slave's status


def run_chain(spec: ChainSpec, duration_s: float) -> ChainTrace:
    """Run the chain for ``duration_s`` from t = 0 and return its trace."""
    chain = FullChain(spec)
    T = chain.period_s
    sign = -1.0 if spec.operator.axis_invert else 1.0
    rows: list[tuple[float, ...]] = []
    clamp_s = cue_s = math.nan
    try:
        for k in range(1, round(duration_s / T) + 1):
            p = chain.step(k * T)
            reading = chain.master.last_input
            stick = sign * reading.axes[spec.operator.axis_index] if reading is not None else math.nan
            if p.collision and math.isnan(clamp_s):
                clamp_s = p.t_s
            if p.render.effect is not None and math.isnan(cue_s):
                cue_s = p.t_s
            r = p.render
            rows.append((p.t_s, stick, r.force_n, r.energy_j, r.command.force_cmd_n, float(r.cue), float(p.state),
                         p.v_setpoint_mps, p.pos_m, p.contact_force_n, p.contact_gap_m))
    finally:
        chain.close()
    a = np.asarray(rows)
    return ChainTrace(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5].astype(np.int64), a[:, 6].astype(np.int64),
                      a[:, 7], a[:, 8], a[:, 9], a[:, 10], chain.rig.params.contact.contact_pos_m, clamp_s, cue_s,
                      list(chain.device.perceived), chain.violations, chain.commands, chain.state_changes,
                      chain.faults_raised)
