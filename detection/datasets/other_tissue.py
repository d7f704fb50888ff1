"""Recordings from a tissue model that is *not* the project's: for testing detectors out of model.

The suite's recordings come from :mod:`sim_plant` (three-element strips,
paper Eq. 1; a three-element bone chain, Eq. 4). A detector tuned on them
could lean on that model. This module makes curves with different physics,
a pure-numpy simulation with known contact times:

- **Exponentially stiffening strips that go slack** (Fung's law,
  ``F = A (exp(B e) - 1)`` for elongation ``e > 0``, nothing when slack), with
  quasi-linear viscoelastic relaxation (one Prony term: a fraction ``g`` of
  every elastic force change relaxes with time constant ``tau``);
- **viscous drag of the surrounding tissue**, ``-c v`` (a speed-up makes the
  force fall at once, as contact does);
- **Hertzian contact**, ``F = K p^(3/2)`` for penetration ``p > 0``: zero
  stiffness at first touch, growing as ``1.5 K sqrt(p)`` (no step in
  stiffness at all, unlike the project's linear chain);
- a drive that follows its velocity command through a first-order lag
  (5 ms), an encoder with 1 µm noise-free resolution, and white sensor noise
  with 1/160 N quantisation.

Signs follow ``plant.interface``: ``pos_m`` positive toward the bone,
tissue tension +, contact pushes ``force_n`` down.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from detection.datasets.case import TEST, Case
from detection.datasets.motion import MM, MotionProfile

__all__ = ["OtherTissue", "cases", "simulate"]

#: internal integration rate (Hz)
_SIM_RATE_HZ = 10_000.0


@dataclass(frozen=True)
class OtherTissue:
    """Parameters of the out-of-model bench (SI units)."""

    n_strips: int = 4
    fung_a_n: float = 0.05  #: A of Fung's law per strip (N)
    fung_b_per_m: float = 400.0  #: B of Fung's law (1/m): the force e-folds every 2.5 mm
    pretension_m: float = 6.0e-3  #: strip elongation at the start position (m)
    relax_fraction: float = 0.3  #: g: fraction of an elastic force change that relaxes
    relax_tau_s: float = 1.0  #: relaxation time constant (s)
    drag_n_s_per_m: float = 5.0  #: viscous drag of the surrounding tissue (N·s/m)
    hertz_n_per_m15: float = 2.0e6  #: K of Hertz's law (N/m^1.5): 2 N at 0.1 mm penetration
    drive_lag_s: float = 0.005  #: the drive follows its velocity command through this lag (s)
    noise_sigma_n: float = 0.004  #: white sensor noise (N)
    resolution_n: float = 1.0 / 160.0  #: sensor quantisation (N)
    encoder_m: float = 1.0e-6  #: encoder resolution (m)


def simulate(motion: MotionProfile, tissue: OtherTissue, gap_m: float, rate_hz: float, seed: int,
             duration_s: float | None = None, post_contact_s: float = 0.5
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float | None]:
    """Run ``motion`` from rest ``gap_m`` before contact; ``(t, force, pos, vel, contact_time or None)``.

    Position 0 is the start; contact is at ``gap_m``. The recording stops
    ``post_contact_s`` after the contact (the drive keeps pushing), or at
    ``duration_s`` / the end of the motion. Vectorised: the drive's motion does
    not depend on the force (a stiff position servo), so the motion is
    integrated first and the forces follow as filters of it.
    """
    from scipy.signal import lfilter

    rng = np.random.default_rng(seed)
    h = 1.0 / _SIM_RATE_HZ
    end = float(duration_s if duration_s is not None else motion.duration_s + 2.0)
    t = np.arange(1, int(math.ceil(end / h)) + 1) * h
    cmd = np.where(t < motion.duration_s, np.asarray(motion.velocity(np.minimum(t, motion.duration_s - 1e-9))),
                   motion.segments[-1].vel_mps)
    lag = h / tissue.drive_lag_s
    v = lfilter([lag], [1.0, lag - 1.0], cmd)
    x = np.cumsum(v) * h
    # strips: Fung's law on the elongation, one Prony term of relaxation, slack carries nothing
    scale = np.exp(rng.normal(0.0, 0.1, tissue.n_strips))
    e = tissue.pretension_m - x
    force = np.zeros_like(t)
    decay = math.exp(-h / tissue.relax_tau_s)
    for a in tissue.fung_a_n * scale:
        f_el = np.where(e > 0.0, a * np.expm1(tissue.fung_b_per_m * np.maximum(e, 0.0)), 0.0)
        step = np.diff(f_el, prepend=a * math.expm1(tissue.fung_b_per_m * tissue.pretension_m))
        relax = lfilter([tissue.relax_fraction], [1.0, -decay], step)
        force += np.maximum(f_el - relax, 0.0)
    p = x - gap_m
    force -= np.where(p > 0.0, tissue.hertz_n_per_m15 * np.maximum(p, 0.0) ** 1.5, 0.0)
    force -= tissue.drag_n_s_per_m * v
    contact: float | None = None
    touched = np.flatnonzero(p > 0.0)
    if touched.size:
        k = int(touched[0])
        # the crossing between the two servo ticks, linearly
        contact = float(t[k] - p[k] / v[k] * 1.0) if v[k] > 0 else float(t[k])
        keep = t <= contact + post_contact_s
        t, force, x, v = t[keep], force[keep], x[keep], v[keep]
    every = int(round(_SIM_RATE_HZ / rate_hz))
    idx = np.arange(every - 1, t.size, every)
    noisy = force[idx] + rng.normal(0.0, tissue.noise_sigma_n, idx.size)
    quantised = np.round(noisy / tissue.resolution_n) * tissue.resolution_n
    pos = np.round(x[idx] / tissue.encoder_m) * tissue.encoder_m
    return t[idx], quantised, pos, v[idx].copy(), contact


def _segments(v: float, kind: str, rng: np.random.Generator) -> tuple[MotionProfile, float, bool]:
    """(motion, gap to contact, reaches contact) of a named scenario at speed ``v``."""
    hold = 0.3
    if kind == "protocol":  # pull 4 mm, dwell, push back through contact (paper Sec. 3.3)
        return MotionProfile.of([(hold, 0.0), (4 * MM / v, -v), (1.0, 0.0), (8 * MM / v, v)]), 0.0, True
    if kind == "long":  # 20 mm from rest: the strips go slack on the way
        return MotionProfile.of([(hold, 0.0), (25 * MM / v, v)]), 20 * MM, True
    if kind == "speed-change":
        return MotionProfile.of([(hold, 0.0), (2 * MM / v, v), (2 * MM / (3 * v), 3 * v), (6 * MM / v, v)]), 5 * MM, True
    if kind == "after-pause":
        return MotionProfile.of([(hold, 0.0), (4.8 * MM / v, v), (1.0, 0.0), (4 * MM / v, v)]), 5 * MM, True
    if kind == "tissue-only":  # stops, restarts, speed-ups and retractions that never reach the bone
        pairs: list[tuple[float, float]] = [(hold, 0.0)]
        pos = 0.0
        while sum(d for d, _ in pairs) < 40.0:
            pairs.append((float(rng.uniform(0.0, 1.5)) or 0.01, 0.0))
            target = float(rng.uniform(-3 * MM, 4 * MM))
            speed = v * float(rng.choice([0.3, 1.0, 2.0, 3.0]))
            if abs(target - pos) > 1e-5:
                pairs.append((abs(target - pos) / speed, math.copysign(speed, target - pos)))
            pos = target
        return MotionProfile.of(pairs), 6 * MM, False
    raise ValueError(f"unknown scenario kind {kind!r}")


#: (kind, speed mm/s) of the out-of-model set
SCENARIOS: tuple[tuple[str, float], ...] = (
    ("protocol", 1.0), ("protocol", 5.0), ("protocol", 9.0),
    ("long", 3.0), ("long", 9.0),
    ("speed-change", 1.0), ("speed-change", 3.0),
    ("after-pause", 1.0), ("after-pause", 5.0),
    ("tissue-only", 1.0), ("tissue-only", 3.0),
)


def cases(rate_hz: float = 100.0, seed: int = 7, tissue: OtherTissue = OtherTissue(),
          scenarios: Sequence[tuple[str, float]] = SCENARIOS) -> list[Case]:
    """The out-of-model recordings (test split), each with the drive's motion and its contact time."""
    out = []
    for k, (kind, speed) in enumerate(scenarios):
        rng = np.random.default_rng([seed, k])
        motion, gap, touches = _segments(speed * MM, kind, rng)
        t, f, x, v, contact = simulate(motion, tissue, gap if touches else 1.0, rate_hz, seed * 1000 + k,
                                       duration_s=None if touches else motion.duration_s)
        sigma = math.sqrt(tissue.noise_sigma_n ** 2 + tissue.resolution_n ** 2 / 12.0)
        out.append(Case(name=f"other-tissue/{kind}/{speed:g}mm_s", group="other tissue model", split=TEST,
                        seed=seed, t_s=t, force_n=f, contact_time_s=contact, sample_rate_hz=rate_hz,
                        noise_sigma_n=sigma, sensor=f"{rate_hz:g} Hz, other tissue model",
                        tags={"kind": kind, "speed_mm_s": speed}, pos_m=x, vel_mps=v))
    return out
