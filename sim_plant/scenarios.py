"""Named rigs for ``fracture-teleop sim-plant --scenario NAME`` and for tests.

``paper-<id>`` is the rig of one of the paper's experiments (``paper-1.1`` …
``paper-4.5``); the others are paper rigs with one aspect changed, for
robustness work, and the training cases of :mod:`sim_plant.cases`
(``fracture-teleop train --list-scenarios``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

from sim_plant.params import RigParams
from teleop.core.errors import UserError


def _paper(pid: str) -> Callable[[], RigParams]:
    def make() -> RigParams:
        from sim_plant.experiments import rig_params_for

        return rig_params_for(pid)

    return make


def _irregular() -> RigParams:
    # Fig. 12 was built on the force curve of experiment 1.4; the irregular
    # motion itself is the operator's (or irregular_motion_record's).
    return _paper("1.4")()


def _lossy_sensor() -> RigParams:
    p = _paper("4.5")()
    return replace(p, sensor=replace(p.sensor, drop_probability=0.01, latency_s=0.005))


def _fast_sensor() -> RigParams:
    p = _paper("4.5")()
    return replace(p, sensor=replace(p.sensor, rate_hz=1000.0))


def _weak_tissue() -> RigParams:
    return _paper("1.1")()


def _oblique() -> RigParams:
    return _paper("3.1")()


_DESCRIPTIONS: dict[str, tuple[str, Callable[[], RigParams]]] = {
    "irregular": ("rig of experiment 1.4, used for the irregular approach of Fig. 12", _irregular),
    "lossy-sensor": ("experiment 4.5 with 1 % dropped force samples and 5 ms latency", _lossy_sensor),
    "fast-sensor": ("experiment 4.5 with the sensor at 1 kHz", _fast_sensor),
    "weak-tissue": ("experiment 1.1: one 6 g strip, the stiffest contact ratio (KR ≈ 220)", _weak_tissue),
    "oblique": ("experiment 3.1: 30° collision, the softest contact", _oblique),
}


def _all() -> dict[str, tuple[str, Callable[[], RigParams]]]:
    from sim_plant.experiments import PAPER_EXPERIMENTS

    out: dict[str, tuple[str, Callable[[], RigParams]]] = {}
    for pid, p in PAPER_EXPERIMENTS.items():
        out[f"paper-{pid}"] = (
            f"experiment {pid}: {p.tissue_mass_g:g} g tissue, {p.collision_area_mm2:g} mm², "
            f"{p.collision_angle_deg:g}°, {p.speed_mm_s:g} mm/s", _paper(pid))
    out.update(_DESCRIPTIONS)
    from sim_plant.cases import CASES

    for case in CASES:
        out[case.name] = (f"training: {case.description}", case.rig_params)
    return out


def scenario_names() -> list[str]:
    return list(_all())


def rig_params(name: str) -> RigParams:
    """The rig of scenario ``name``; an unknown name raises UserError listing the valid ones."""
    return _lookup(name)[1]()


def _lookup(name: str) -> tuple[str, Callable[[], RigParams]]:
    table = _all()
    try:
        return table[name]
    except KeyError:
        others = ", ".join(n for n in table if not n.startswith("paper-"))
        raise UserError(f"unknown scenario {name!r}: expected paper-1.1 … paper-4.5 or one of {others}") from None
