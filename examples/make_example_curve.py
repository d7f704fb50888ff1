#!/usr/bin/env python3
"""Generate the bundled example force curve ``detection/data/example_force_curve.csv``.

A simulated reduction push of the paper's experiment 1.4 (four tissue strips,
24 g, initial tension 0.8 N each; 1 mm/s), sampled like the paper's rig
(ATI Nano-17: resolution 1/160 N; 100 Hz), with a deliberate pause in the
motion (the "irregular motion" of the paper's Fig. 12) so the curve shows why
Eq. 11 is needed.

Model (paper Sec. 2.1), x toward the proximal fragment, force = Fz:

- soft tissue: the three-element model, Eq. 1, solved exactly for
  piecewise-constant velocity (with constant velocity from rest it is Eq. 2);
- bone contact from ``CONTACT_TIME_S`` on: Eq. 5 (stiffness K_m, viscosity
  eta_m), *added* to the tissue force (the paper neglects the tissue force
  after contact; here it keeps acting);
- sensor: Gaussian noise, then quantised to 1/160 N; timestamps with a
  small jitter (software time-stamping).

Deterministic (fixed seed): running it again reproduces the file byte for
byte (a test checks this). Usage::

    python examples/make_example_curve.py [OUT.csv]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

F0_N = 3.2  #: initial tension, 4 strips x 0.8 N
K_T_N_M = 300.0  #: tissue stiffness K_t
ETA_T_NS_M = 1200.0  #: tissue viscosity eta_t (time constant eta_t / 2K_t = 2 s)
K_M_N_M = 8000.0  #: contact stiffness K_m (bone + clamps)
ETA_M_NS_M = 1600.0  #: contact viscosity eta_m (time constant 0.1 s)
SPEED_M_S = 1e-3  #: reduction speed, 1 mm/s
PAUSE_S = (1.5, 2.0)  #: the axis stops in between (irregular motion)
GAP_M = 4e-3  #: the fragments start 4 mm apart (pulled away 4 mm)
RATE_HZ = 100.0
END_S = 5.5
NOISE_N = 0.004  #: sensor noise (standard deviation)
RESOLUTION_N = 1.0 / 160.0
JITTER_S = 3e-4  #: timestamp jitter (uniform, +-)
SEED = 20240207

#: the axis moves at SPEED_M_S except during the pause, so the gap closes at:
CONTACT_TIME_S = GAP_M / SPEED_M_S + (PAUSE_S[1] - PAUSE_S[0])


def velocity_segments() -> list[tuple[float, float, float]]:
    """``(start_s, end_s, v_m_s)`` pieces of the axis motion."""
    return [(0.0, PAUSE_S[0], SPEED_M_S), (PAUSE_S[0], PAUSE_S[1], 0.0), (PAUSE_S[1], np.inf, SPEED_M_S)]


def tissue_force(t_s: np.ndarray) -> np.ndarray:
    """Eq. 1 solved exactly, segment by segment (force continuous, F(0) = F0)."""
    lam = 2.0 * K_T_N_M / ETA_T_NS_M
    out = np.empty_like(t_s)
    force, travel = F0_N, 0.0
    for start, end, v in velocity_segments():
        c = F0_N - 0.5 * K_T_N_M * travel - 0.5 * ETA_T_NS_M * v
        alpha = c + 0.5 * K_T_N_M * v / lam
        beta = -0.5 * K_T_N_M * v

        def solution(tau: np.ndarray | float) -> np.ndarray | float:
            return alpha + beta * tau + (force - alpha) * np.exp(-lam * tau)

        inside = (t_s >= start) & (t_s < end)
        out[inside] = solution(t_s[inside] - start)
        if np.isfinite(end):
            force = float(solution(end - start))
            travel += v * (end - start)
    return out


def contact_force(t_s: np.ndarray) -> np.ndarray:
    """Eq. 5 after the contact, 0 before."""
    tau = np.maximum(t_s - CONTACT_TIME_S, 0.0)
    return -0.5 * K_M_N_M * SPEED_M_S * tau - 0.25 * ETA_M_NS_M * SPEED_M_S * (
        1.0 - np.exp(-2.0 * K_M_N_M / ETA_M_NS_M * tau)
    )


def generate() -> tuple[np.ndarray, np.ndarray]:
    """The sampled curve ``(t_s, force_n)``: times rounded to µs, force to 1/160 N."""
    rng = np.random.default_rng(SEED)
    n = int(round(END_S * RATE_HZ)) + 1
    t = np.arange(n) / RATE_HZ + rng.uniform(-JITTER_S, JITTER_S, n)
    t[0] = 0.0
    t = np.round(t, 6)
    exact = tissue_force(t) + contact_force(t)
    measured = exact + rng.normal(0.0, NOISE_N, n)
    force = np.round(measured / RESOLUTION_N) * RESOLUTION_N
    return t, force


def to_csv(t_s: np.ndarray, force_n: np.ndarray) -> str:
    lines = ["t,force"]
    lines += [f"{t:.6f},{f:.5f}" for t, f in zip(t_s.tolist(), force_n.tolist())]
    return "\n".join(lines) + "\n"


def default_path() -> Path:
    return Path(__file__).resolve().parent.parent / "detection" / "data" / "example_force_curve.csv"


def main(argv: list[str]) -> int:
    path = Path(argv[1]) if len(argv) > 1 else default_path()
    path.write_text(to_csv(*generate()), encoding="utf-8")
    print(f"wrote {path} (contact at {CONTACT_TIME_S} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
