"""A master-side loop for the passivity tests: virtual operator -> renderer -> delayed link -> toy slave.

The slave is a bare first-order admittance ``B v = F_cmd + F_env`` on a tissue
spring and a stiff bone contact (``F_env`` is the sensor's Fz: tension +, contact
-), with any admittance and delay the test asks for: the plant a delayed link
drives into a limit cycle, which the master's passivity controller must damp.
Everything else about the whole chain (the real slave core, its detector and
the simulated rig) runs in :mod:`teleop.studies.chain` (tests/teleop/test_full_chain.py).
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

import numpy as np

from haptics.output import DeviceWriter
from haptics.renderer import Renderer, RendererConfig
from haptics.virtual_operator import VirtualOperatorConfig, VirtualOperatorDevice
from teleop.protocol.messages import Feedback, SafetyState


@dataclass
class LoopResult:
    t_s: np.ndarray
    stick: np.ndarray  #: push-positive deflection (fraction)
    force_n: np.ndarray  #: displayed device force
    energy_j: np.ndarray
    force_cmd_n: np.ndarray
    slave_pos_m: np.ndarray
    cue: np.ndarray
    operator: VirtualOperatorDevice


def run_loop(
    *,
    renderer_config: RendererConfig,
    operator_config: VirtualOperatorConfig,
    duration_s: float,
    delay_s: float = 0.05,
    feedback_rate_hz: float = 1000.0,
    k_contact_n_m: float = 5000.0,
    b_admittance_n_s_m: float = 200.0,
    tension_n: float = 0.8,
    contact_at_m: float = 0.002,
    dt_s: float = 0.001,
) -> LoopResult:
    t = [0.0]
    op = VirtualOperatorDevice(operator_config, clock=lambda: t[0])
    renderer = Renderer(renderer_config)
    writer = DeviceWriter(op)
    n_delay = max(0, int(round(delay_s / dt_s)))
    to_slave: collections.deque = collections.deque([(0.0, False)] * n_delay)
    to_master: collections.deque = collections.deque([None] * n_delay)
    fb_every = max(1, int(round(1.0 / (feedback_rate_hz * dt_s))))
    x = 0.0
    state = SafetyState.FOLLOWING
    rows = []
    seq = 0
    for i in range(int(round(duration_s / dt_s))):
        t[0] = i * dt_s
        reading = op.read()
        fb = to_master.popleft()
        out = renderer.step(reading, t[0], feedback=fb)
        writer.write(out)
        to_slave.append((out.command.force_cmd_n, out.command.deadman))
        cmd, deadman = to_slave.popleft()

        def env(pos: float) -> float:
            return tension_n - (k_contact_n_m * (pos - contact_at_m) if pos > contact_at_m else 0.0)

        f_env = env(x)
        v = (cmd + f_env) / b_admittance_n_s_m if deadman else 0.0
        x += v * dt_s
        f_env = env(x)
        fb_out = Feedback(t[0], seq, f_env, x, v, 0.0, state) if i % fb_every == 0 else None
        seq += 1
        to_master.append(fb_out)
        d = reading.axes[1] * (-1.0 if operator_config.axis_invert else 1.0)
        rows.append((t[0], d, out.force_n, out.energy_j, out.command.force_cmd_n, x, int(out.cue)))
    a = np.array(rows)
    return LoopResult(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5], a[:, 6].astype(int), op)


def band_amplitude(x: np.ndarray, lo_hz: float, hi_hz: float, dt_s: float = 0.001) -> float:
    """Largest sinusoid amplitude (Hann-windowed spectrum) of ``x`` between ``lo_hz`` and ``hi_hz``."""
    x = x - x.mean()
    w = np.hanning(x.size)
    spec = np.abs(np.fft.rfft(x * w)) * 2.0 / w.sum()
    freq = np.fft.rfftfreq(x.size, dt_s)
    return float(spec[(freq >= lo_hz) & (freq <= hi_hz)].max())
