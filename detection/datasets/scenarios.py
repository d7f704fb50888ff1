"""The scenario suite: named, seeded recordings with known contact or none.

A :class:`Scenario` is pure data: which of the paper's experiments sets the
tissue and bone, which motion the operator scripts, the sensor (rate, noise)
and the faults. :func:`suite` lists the scenarios of the ``quick`` and
``full`` suites; :mod:`detection.datasets.generate` turns a scenario and a
seed into a :class:`~detection.datasets.case.Case` with the simulated rig.

Geometry of every motion: the rig starts with the fragments just touching
(zero contact force, paper Sec. 3.3), the operator first pulls the distal
fragment ``GAP_M`` = 4 mm away, then does what the scenario says. Contact
happens when the commanded travel back reaches the 4 mm; tissue-only
sessions stay at least ``TISSUE_ONLY_MARGIN_M`` short of it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from detection.datasets.case import CALIBRATION, TEST
from detection.datasets.faults import SensorFaults
from detection.datasets.motion import MM, MotionProfile
from teleop.core.errors import UserError

#: distance pulled away from contact before every scenario's own motion (paper Sec. 3.3)
GAP_M = 4.0 * MM
#: closest approach to contact in tissue-only sessions
TISSUE_ONLY_MARGIN_M = 0.5 * MM
#: recorded time after the true contact
POST_CONTACT_S = 1.0
#: hold before the first pull (drive enabled, at rest) and dwell after it (paper protocol)
START_HOLD_S = 0.2
DWELL_S = 1.0

#: the paper's 19 experiments (Tables 1-4), preset ids of sim_plant.experiments
PAPER_IDS = tuple(
    [f"1.{i}" for i in range(1, 7)]
    + [f"2.{i}" for i in range(1, 5)]
    + [f"3.{i}" for i in range(1, 5)]
    + [f"4.{i}" for i in range(1, 6)]
)
#: the hardest experiment of each factor (smallest slope ratio, paper Fig. 11)
HARDEST_IDS = ("1.6", "2.4", "3.1", "4.5")
#: noise levels of the noise group, from the Nano-17 to a coarse industrial sensor
NOISE_LEVELS_N = (0.005, 0.01, 0.02, 0.05, 0.1)

MotionFn = Callable[[float, np.random.Generator], MotionProfile]


def _pull(v: float) -> list[tuple[float, float]]:
    """Hold, pull the fragment 4 mm away from contact, dwell (paper Sec. 3.3)."""
    return [(START_HOLD_S, 0.0), (GAP_M / v, -v), (DWELL_S, 0.0)]


def _protocol(v: float, rng: np.random.Generator) -> MotionProfile:
    """Paper protocol: pull 4 mm, push back and keep pushing through contact."""
    return MotionProfile.of([*_pull(v), (GAP_M / v, v)])


def _after_pause(gap_mm: float, pause_s: float) -> MotionFn:
    def make(v: float, rng: np.random.Generator) -> MotionProfile:
        approach = GAP_M - gap_mm * MM
        return MotionProfile.of([*_pull(v), (approach / v, v), (pause_s, 0.0), (gap_mm * MM / v, v)])

    return make


def _approach(gap_m: float) -> MotionFn:
    """From rest ``gap_m`` away from contact (tissue at its pretension there): push through contact."""

    def make(v: float, rng: np.random.Generator) -> MotionProfile:
        return MotionProfile.of([(START_HOLD_S, 0.0), (gap_m / v, v)])

    return make


def _irregular(v: float, rng: np.random.Generator) -> MotionProfile:
    """Fig. 12: irregular pushing with pauses and speed changes before contact."""
    pairs: list[tuple[float, float]] = _pull(v)
    left = GAP_M
    while left > 0.6 * MM:
        step = min(float(rng.uniform(0.3, 0.9)) * MM, left - 0.3 * MM)
        speed = v * float(rng.uniform(0.4, 1.6))
        pairs.append((step / speed, speed))
        pairs.append((float(rng.uniform(0.2, 1.5)), 0.0))
        left -= step
    pairs.append((left / v, v))
    return MotionProfile.of(pairs)


def _speed_change(v: float, rng: np.random.Generator) -> MotionProfile:
    """Push slowly, speed up threefold, slow down again, reach contact."""
    return MotionProfile.of(
        [*_pull(v), (1.5 * MM / v, v), (1.5 * MM / (3 * v), 3 * v), (1.0 * MM / v, v)]
    )


def _reversal(v: float, rng: np.random.Generator) -> MotionProfile:
    """Push, back off, push again, back off a little, then reach contact."""
    return MotionProfile.of(
        [
            *_pull(v),
            (2.0 * MM / v, v),
            (1.0 * MM / v, -v),
            (2.0 * MM / v, v),
            (0.5 * MM / v, -v),
            (1.5 * MM / v, v),
        ]
    )


def _tremor(amplitude_mm: float, freq_hz: float) -> MotionFn:
    def make(v: float, rng: np.random.Generator) -> MotionProfile:
        pull = _pull(v)
        return MotionProfile.of(
            [*pull, (GAP_M / v, v)],
            tremor_amplitude_m=amplitude_mm * MM,
            tremor_freq_hz=freq_hz,
            tremor_from_s=sum(d for d, _ in pull),
        )

    return make


def _tissue_session(duration_s: float, creep: bool = False) -> MotionFn:
    """Random moves inside the gap: stops, restarts, retractions (or slow creep)."""

    def make(v: float, rng: np.random.Generator) -> MotionProfile:
        pairs: list[tuple[float, float]] = _pull(v)
        pos, t = -GAP_M, sum(d for d, _ in pairs)
        lo, hi = -GAP_M + 0.2 * MM, -TISSUE_ONLY_MARGIN_M
        while t < duration_s:
            if creep:
                # hold (tissue relaxes and creeps), then inch forward slowly
                hold = float(rng.uniform(3.0, 8.0))
                speed = float(rng.uniform(0.05, 0.2)) * MM
                target = min(pos + float(rng.uniform(0.1, 0.4)) * MM, hi)
                if target <= pos + 1e-6 * MM:
                    target = lo
                    speed = v
            else:
                hold = float(rng.uniform(0.0, 2.0))
                speed = v * float(rng.choice([0.3, 0.5, 1.0, 1.0, 2.0, 3.0]))
                target = float(rng.uniform(lo, hi))
            if hold > 0:
                pairs.append((hold, 0.0))
            dist = target - pos
            if abs(dist) > 1e-3 * MM:
                pairs.append((abs(dist) / speed, math.copysign(speed, dist)))
            pos = target
            t = sum(d for d, _ in pairs)
        return MotionProfile.of(pairs)

    return make


@dataclass(frozen=True)
class Scenario:
    """One kind of recording; a seed makes it a case.

    Attributes
    ----------
    name : str
        Unique, e.g. ``"after-pause/1.4/gap-0.2mm"``.
    group : str
        Condition group for the table.
    experiment : str
        Paper experiment preset that sets tissue, bone and speed.
    motion : callable
        ``motion(speed_mps, rng) -> MotionProfile``.
    contact : bool
        The motion reaches the bone.
    rate_hz : float
        Sensor rate (Hz).
    noise_sigma_n : float or None
        Sensor white-noise sigma (N); None keeps the rig's Nano-17 default.
    faults : SensorFaults
        Injected sensor faults.
    duration_s : float or None
        Length of a tissue-only session (s).
    speed_mm_s : float or None
        The operator's nominal speed (mm/s); None: the experiment's own.
    start_gap_m : float
        The rig starts at rest this far from contact, the tissue at its
        pretension there (0: the paper's start, fragments touching).
    extra_calibration_seeds : tuple of int
        More seeds of this scenario in the calibration split only (beyond the
        suite's): non-collision minutes for a sensor configuration whose
        threshold would otherwise rest on a few minutes. The test split is
        unchanged.
    """

    name: str
    group: str
    experiment: str
    motion: MotionFn = field(repr=False, compare=False)
    contact: bool = True
    rate_hz: float = 100.0
    noise_sigma_n: float | None = None
    faults: SensorFaults = SensorFaults()
    duration_s: float | None = None
    speed_mm_s: float | None = None
    start_gap_m: float = 0.0
    extra_calibration_seeds: tuple[int, ...] = ()


@dataclass(frozen=True)
class SuiteSpec:
    """Scenarios and the seeds of each split."""

    name: str
    scenarios: tuple[Scenario, ...]
    calibration_seeds: tuple[int, ...]
    test_seeds: tuple[int, ...]

    def items(self) -> list[tuple[Scenario, str, int]]:
        """Every (scenario, split, seed) of the suite, in a stable order."""
        out = []
        for sc in self.scenarios:
            out += [(sc, CALIBRATION, s) for s in self.calibration_seeds]
            out += [(sc, CALIBRATION, s) for s in sc.extra_calibration_seeds if s not in self.calibration_seeds]
            out += [(sc, TEST, s) for s in self.test_seeds]
        return out


#: calibration-only seeds of the tissue-only sessions at sigma >= 0.05 N
NOISY_EXTRA_CALIBRATION_SEEDS: tuple[int, ...] = (3, 4, 5, 6, 7, 8, 9, 10)

SPIKES = SensorFaults(spike_rate_hz=0.5, spike_amplitude_n=0.5)
DROPOUTS = SensorFaults(dropout_rate_hz=1.0, dropout_max_samples=5)
BIAS_STEP = SensorFaults(bias_step_n=-0.3, bias_step_at=0.6)
FAULT_KINDS = {"spikes": SPIKES, "dropouts": DROPOUTS, "bias-step": BIAS_STEP}


def _full() -> list[Scenario]:
    out = [Scenario(f"paper/{e}", "paper 100 Hz", e, _protocol) for e in PAPER_IDS]
    for sigma in NOISE_LEVELS_N:
        out += [
            Scenario(f"noise/{e}/sigma-{sigma:g}N", f"noise {sigma:g} N", e, _protocol, noise_sigma_n=sigma,
                     extra_calibration_seeds=NOISY_EXTRA_CALIBRATION_SEEDS if sigma >= 0.05 else ())
            for e in HARDEST_IDS
        ]
    out += [Scenario(f"rate-1kHz/{e}", "1 kHz", e, _protocol, rate_hz=1000.0) for e in ("1.1", "1.6", "2.4", "3.1", "4.1", "4.5")]
    out += [Scenario(f"irregular/{e}", "irregular motion", e, _irregular) for e in ("1.1", "1.4", "3.1", "4.2")]
    for gap in (0.05, 0.2, 0.5):
        out += [
            Scenario(f"after-pause/{e}/gap-{gap:g}mm", "contact after pause", e, _after_pause(gap, 1.0))
            for e in ("1.4", "1.6", "3.1", "4.3")
        ]
    out += [Scenario(f"speed-change/{e}", "speed change", e, _speed_change) for e in ("1.1", "1.4", "3.1")]
    out += [Scenario(f"reversal/{e}", "reversal", e, _reversal) for e in ("1.1", "1.4", "3.1")]
    for amp in (0.02, 0.1):
        out += [
            Scenario(f"tremor/{e}/amp-{amp:g}mm", "tremor", e, _tremor(amp, 9.0)) for e in ("1.1", "1.6", "4.3")
        ]
    for e in ("1.1", "1.4", "1.6", "3.1", "4.2", "4.3"):
        out.append(Scenario(f"tissue-only/{e}", "tissue only", e, _tissue_session(120.0), contact=False, duration_s=120.0))
    for e in ("1.4", "1.6"):
        out.append(Scenario(f"creep/{e}", "tissue only", e, _tissue_session(60.0, creep=True), contact=False, duration_s=60.0))
    # long approaches from rest 10-40 mm away: the strips go slack ~5 mm into the push (paper Sec. 3.3
    # pretension, 0.15 N/mm static stiffness per strip), so the contact comes from a slack, flat force
    for e in ("1.4", "4.3"):
        for gap, speed in ((10, 1), (10, 9), (20, 3), (20, 7), (30, 5), (40, 1), (40, 9)):
            out.append(Scenario(f"long/{e}/gap-{gap}mm/{speed}mm_s", "long approach", e, _approach(gap * MM),
                                speed_mm_s=float(speed), start_gap_m=gap * MM))
    # slack tissue right at contact after a short approach (light tissue, 8 mm), incl. the softest face
    for e in ("1.1", "1.6", "3.1"):
        out.append(Scenario(f"slack/{e}/gap-8mm", "slack tissue", e, _approach(8 * MM), start_gap_m=8 * MM))
    # the softest contact (30°, experiment 3.1) at every speed of Table 4
    for speed in (1, 3, 5, 7, 9):
        out.append(Scenario(f"soft-30deg/{speed}mm_s", "softest contact 30°", "3.1", _protocol, speed_mm_s=float(speed)))
        out.append(Scenario(f"soft-30deg/after-pause/{speed}mm_s", "softest contact 30°", "3.1",
                            _after_pause(0.2, 0.5), speed_mm_s=float(speed)))
    # non-collision operation for every sensor configuration, so that its threshold is calibrated on
    # minutes of tissue-only motion and not only on the seconds before a few contacts
    # (the noisiest sensors' thresholds sit on the tail of their noise: 8 more calibration minutes each)
    for sigma in NOISE_LEVELS_N:
        out.append(Scenario(f"tissue-only/1.4/sigma-{sigma:g}N", "tissue only", "1.4", _tissue_session(60.0),
                            contact=False, duration_s=60.0, noise_sigma_n=sigma,
                            extra_calibration_seeds=NOISY_EXTRA_CALIBRATION_SEEDS if sigma >= 0.05 else ()))
    out.append(Scenario("tissue-only/1.4/1kHz", "tissue only", "1.4", _tissue_session(60.0), contact=False,
                        duration_s=60.0, rate_hz=1000.0))
    for kind, faults in FAULT_KINDS.items():
        out += [Scenario(f"fault-{kind}/{e}", f"fault: {kind}", e, _protocol, faults=faults) for e in ("1.1", "1.6", "4.5")]
        out.append(
            Scenario(f"fault-{kind}/tissue-only/1.4", f"fault: {kind}", "1.4", _tissue_session(60.0), contact=False, faults=faults, duration_s=60.0)
        )
    return out


def _quick() -> list[Scenario]:
    return [
        Scenario("paper/1.6", "paper 100 Hz", "1.6", _protocol),
        Scenario("paper/4.5", "paper 100 Hz", "4.5", _protocol),
        Scenario("noise/1.4/sigma-0.05N", "noise 0.05 N", "1.4", _protocol, noise_sigma_n=0.05),
        Scenario("rate-1kHz/1.4", "1 kHz", "1.4", _protocol, rate_hz=1000.0),
        Scenario("after-pause/1.4/gap-0.2mm", "contact after pause", "1.4", _after_pause(0.2, 1.0)),
        Scenario("long/4.5/gap-20mm/9mm_s", "long approach", "4.5", _approach(20 * MM), start_gap_m=20 * MM),
        Scenario("tissue-only/1.4", "tissue only", "1.4", _tissue_session(15.0), contact=False, duration_s=15.0),
        Scenario("fault-spikes/tissue-only/1.4", "fault: spikes", "1.4", _tissue_session(10.0), contact=False, faults=SPIKES, duration_s=10.0),
    ]


SUITES: dict[str, Callable[[], SuiteSpec]] = {
    "quick": lambda: SuiteSpec("quick", tuple(_quick()), (1,), (101,)),
    "full": lambda: SuiteSpec("full", tuple(_full()), (1, 2), (101, 102)),
}


def suite(name: str) -> SuiteSpec:
    """The named suite (``quick`` or ``full``)."""
    try:
        return SUITES[name]()
    except KeyError:
        raise UserError(f"unknown suite {name!r}; choose one of: {', '.join(SUITES)}") from None
