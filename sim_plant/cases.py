"""The training case library: named reductions for ``fracture-teleop train``.

Each :class:`TrainingCase` is one simulated patient: tissue mass (6–36 g of
muscle strips), collision area and angle, how far the fragment starts from the
bone (the approach), the force sensor's noise, and optionally a surprise
(contact right after the start pause, slack tissue that gives no warning, a
stiffer fragment). The trainee sees the name, the description and the
difficulty — never the approach distance: where the bone is must be felt.
The start distance is also jittered per attempt (``gap_jitter``, drawn from
the attempt's seed) so that a case cannot be learnt by counting seconds.

The cases are registered in :mod:`sim_plant.scenarios` under their names, so
``fracture-teleop sim-plant --scenario NAME`` serves the same rig.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from sim_plant.params import RigParams
from teleop.core.errors import ConfigError, UserError
from teleop.core.validation import check_number

__all__ = ["CASES", "TrainingCase", "case_names", "get_case"]


@dataclass(frozen=True, slots=True)
class TrainingCase:
    """One training scenario (user-facing units in the names).

    Parameters
    ----------
    name, description
        What the trainee is shown (the description never gives the distance).
    difficulty
        1 (first session) … 5 (expert).
    tissue_mass_g
        Soft-tissue mass, a multiple of the 6 g strip, 6 … 36 g.
    collision_area_mm2, collision_angle_deg
        Contact geometry (90° = frontal).
    gap_mm
        Nominal approach: start this far from bone contact, mm.
    gap_jitter
        Relative spread of the start distance per attempt (uniform ±, fraction).
    duration_s
        Length of the attempt (the master's run), s.
    sensor_noise_std_n
        White noise of the force sensor, N (the Nano-17's is 0.003 N).
    sensor_drop_probability
        Fraction of force samples lost on the way.
    tension_scale
        Initial tissue tension relative to the paper's 0.8 N per strip
        (< 1: slack tissue, little force warns of the approach).
    contact_stiffness_scale
        Bone contact stiffness relative to the geometry's (> 1: a stiffer
        fragment, force rises faster after contact).
    prior_cycles
        Earlier stretch cycles of every strip (softened tissue).
    """

    name: str
    description: str
    difficulty: int
    tissue_mass_g: float = 24.0
    collision_area_mm2: float = 12.0
    collision_angle_deg: float = 90.0
    gap_mm: float = 4.0
    gap_jitter: float = 0.15
    duration_s: float = 8.0
    sensor_noise_std_n: float = 0.003
    sensor_drop_probability: float = 0.0
    tension_scale: float = 1.0
    contact_stiffness_scale: float = 1.0
    prior_cycles: int = 2

    def __post_init__(self) -> None:
        if not self.name or not all(c.isalnum() or c == "-" for c in self.name):
            raise ConfigError(f"TrainingCase.name = {self.name!r}: letters, digits and '-' only")
        check_number(self, "difficulty", "(1 … 5)", lo=1, hi=5, integer=True)
        check_number(self, "gap_mm", "mm", lo=0.5, hi=20.0)
        check_number(self, "gap_jitter", "(fraction)", lo=0.0, hi=0.5)
        check_number(self, "duration_s", "s", lo=3.0, hi=120.0)
        check_number(self, "sensor_noise_std_n", "N", lo=0.0, hi=1.0)
        check_number(self, "sensor_drop_probability", "(probability)", lo=0.0, hi=0.2)
        check_number(self, "tension_scale", "(fraction)", lo=0.0, hi=2.0)
        check_number(self, "contact_stiffness_scale", "(factor)", lo=0.1, hi=10.0)
        check_number(self, "prior_cycles", "cycles", lo=0, hi=10, integer=True)
        from sim_plant.experiments import check_factors

        check_factors(self.tissue_mass_g, self.collision_area_mm2, self.collision_angle_deg, 1.0)

    def rig_params(self) -> RigParams:
        """The simulated rig of this case (contact at x = 0)."""
        from sim_plant.experiments import ExperimentPreset, rig_params_for

        strips = int(round(self.tissue_mass_g / 6.0))
        preset = ExperimentPreset(self.name, self.tissue_mass_g, self.collision_area_mm2, self.collision_angle_deg,
                                  1.0, specimen=4, prior_cycles=(self.prior_cycles,) * strips)
        p = rig_params_for(preset)
        tissue = replace(p.tissue, initial_tension_n=p.tissue.initial_tension_n * self.tension_scale)
        k = self.contact_stiffness_scale
        contact = replace(p.contact, k_elastic_n_per_m=p.contact.k_elastic_n_per_m * k,
                          k_kelvin_n_per_m=p.contact.k_kelvin_n_per_m * k, eta_n_s_per_m=p.contact.eta_n_s_per_m * k)
        sensor = replace(p.sensor, noise_std_n=self.sensor_noise_std_n,
                         drop_probability=self.sensor_drop_probability)
        return replace(p, tissue=tissue, contact=contact, sensor=sensor)

    def gap_for(self, seed: int) -> float:
        """The start distance of the attempt with ``seed``, mm (hidden from the trainee)."""
        rng = np.random.default_rng([seed, 0x7EA1])
        return float(self.gap_mm * (1.0 + rng.uniform(-self.gap_jitter, self.gap_jitter)))

    def public(self) -> dict[str, object]:
        """What the trainee may know: name, description, difficulty."""
        return {"name": self.name, "description": self.description, "difficulty": self.difficulty}


#: the curriculum, in order (``train --next`` walks it)
CASES: tuple[TrainingCase, ...] = (
    TrainingCase("first-reduction", "medium tissue (24 g), a clean frontal contact: feel the bone and stop",
                 1, tissue_mass_g=24, collision_area_mm2=12, collision_angle_deg=90, gap_mm=4.0),
    TrainingCase("light-tissue", "a single thin muscle strip (6 g): little tension, the contact is crisp",
                 1, tissue_mass_g=6, collision_area_mm2=12, collision_angle_deg=90, gap_mm=3.0, prior_cycles=0),
    TrainingCase("broad-contact", "wide fracture faces (48 mm²), stiff frontal contact after a longer pull",
                 2, tissue_mass_g=24, collision_area_mm2=48, collision_angle_deg=90, gap_mm=5.0),
    TrainingCase("heavy-tissue", "heavy soft tissue (36 g): its tension masks the moment of contact",
                 2, tissue_mass_g=36, collision_area_mm2=12, collision_angle_deg=90, gap_mm=4.0, prior_cycles=3),
    TrainingCase("oblique-contact", "a 30° oblique fracture: the faces slide, the contact builds up softly",
                 3, tissue_mass_g=24, collision_area_mm2=12, collision_angle_deg=30, gap_mm=4.0),
    TrainingCase("noisy-sensor", "a worn force sensor: ten times the usual noise and some lost samples",
                 3, gap_mm=4.0, sensor_noise_std_n=0.03, sensor_drop_probability=0.005),
    # Measured: the tissue goes slack on the way back, and the slope-ratio
    # detector then misses the contact (docs/training.md) -- the trainee must feel it.
    TrainingCase("long-approach", "a long way back through 18 g of tissue: by the bone it has gone slack, and "
                 "the collision warning may not come", 4, tissue_mass_g=18, collision_area_mm2=24,
                 collision_angle_deg=70, gap_mm=8.0, duration_s=11.0),
    TrainingCase("pause-then-contact", "surprise: the bone is much closer than it feels, right after you start",
                 4, tissue_mass_g=18, collision_area_mm2=24, collision_angle_deg=90, gap_mm=1.0, gap_jitter=0.2,
                 duration_s=6.0),
    TrainingCase("slack-tissue", "surprise: slack tissue, no tension to warn of the approaching bone, and no "
                 "collision warning either", 4, tissue_mass_g=24, collision_area_mm2=12, collision_angle_deg=90,
                 gap_mm=4.0, tension_scale=0.1),
    TrainingCase("stiff-fragment", "surprise: a dense, stiff fragment (4x the contact stiffness) under 30 g",
                 5, tissue_mass_g=30, collision_area_mm2=24, collision_angle_deg=90, gap_mm=4.0,
                 contact_stiffness_scale=4.0),
)


def case_names() -> list[str]:
    return [c.name for c in CASES]


def get_case(name: str) -> TrainingCase:
    """The case ``name``; an unknown one raises UserError listing the cases."""
    for case in CASES:
        if case.name == name:
            return case
    raise UserError(f"unknown training scenario {name!r}: expected one of {', '.join(case_names())}")
