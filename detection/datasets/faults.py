"""Sensor faults injected at the sensor's output: spikes, dropouts, a bias step.

The simulated rig models a healthy Nano-17 (noise, quantisation, drift,
occasional lost samples); these are the faults a detector must survive on a
real bench: electrical spikes (single-sample outliers), bursts of lost
samples, and a sudden offset (a cable knock, a re-zeroing glitch).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from teleop.core.validation import check_number


@dataclass(frozen=True)
class SensorFaults:
    """What goes wrong with the sensor in one recording.

    Attributes
    ----------
    spike_rate_hz : float
        Mean rate of single-sample spikes (1/s, >= 0).
    spike_amplitude_n : float
        Spike magnitude (N, >= 0); the sign is random.
    dropout_rate_hz : float
        Mean rate of dropout bursts (1/s, >= 0).
    dropout_max_samples : int
        Each burst loses 1 … this many consecutive samples.
    bias_step_n : float
        Offset added from ``bias_step_at`` on (N); 0 for none.
    bias_step_at : float
        Where the step happens, as a fraction of the recording's
        non-collision time (0 … 1).
    """

    spike_rate_hz: float = 0.0
    spike_amplitude_n: float = 0.0
    dropout_rate_hz: float = 0.0
    dropout_max_samples: int = 1
    bias_step_n: float = 0.0
    bias_step_at: float = 0.5

    def __post_init__(self) -> None:
        for name, unit in (
            ("spike_rate_hz", "1/s"),
            ("spike_amplitude_n", "N"),
            ("dropout_rate_hz", "1/s"),
        ):
            check_number(self, name, unit, lo=0.0)
        check_number(self, "dropout_max_samples", "samples", lo=1, integer=True)
        check_number(self, "bias_step_n", "N")
        check_number(self, "bias_step_at", "(fraction of the record)", lo=0.0, hi=1.0)

    @property
    def any(self) -> bool:
        return bool(self.spike_rate_hz or self.dropout_rate_hz or self.bias_step_n)


def apply_faults(
    t_s: NDArray[np.float64],
    force_n: NDArray[np.float64],
    faults: SensorFaults,
    rng: np.random.Generator,
    clean_until_s: float | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return the recording with ``faults`` injected (inputs are not modified).

    Parameters
    ----------
    t_s, force_n : ndarray
        The healthy recording.
    faults : SensorFaults
        What to inject.
    rng : numpy.random.Generator
        Source of the fault times (deterministic for a seed).
    clean_until_s : float, optional
        Faults are placed only before this time (the contact), so that they
        test false alarms and a fault never masks the contact itself.
    """
    t = np.array(t_s, dtype=float)
    f = np.array(force_n, dtype=float)
    if not faults.any or t.size == 0:
        return t, f
    end = t[-1] if clean_until_s is None else min(t[-1], clean_until_s)
    span = max(end - t[0], 0.0)
    eligible = np.flatnonzero(t < end)
    if faults.bias_step_n and eligible.size:
        i = int(np.searchsorted(t, t[0] + faults.bias_step_at * span))
        f[i:] += faults.bias_step_n
    if faults.spike_rate_hz and eligible.size:
        k = rng.poisson(faults.spike_rate_hz * span)
        idx = rng.choice(eligible, size=min(k, eligible.size), replace=False)
        f[idx] += faults.spike_amplitude_n * rng.choice([-1.0, 1.0], size=idx.size)
    keep = np.ones(t.size, dtype=bool)
    if faults.dropout_rate_hz and eligible.size:
        k = rng.poisson(faults.dropout_rate_hz * span)
        starts = rng.choice(eligible, size=min(k, eligible.size), replace=False)
        lengths = rng.integers(1, faults.dropout_max_samples + 1, size=starts.size)
        for s, n in zip(starts.tolist(), lengths.tolist()):
            keep[s : s + n] = False
        keep[0] = True
    return t[keep], f[keep]
