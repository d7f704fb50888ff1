"""Test template for your own control law: copy it next to your law and run ``python -m pytest test_my_controller.py``.

What it checks, for the law ``CONTROLLER`` (``FILE.py:NAME``, where
``NAME(period_s)`` returns a discrete SISO ``control.StateSpace`` from the
force error F_cmd − F_load in N to the velocity setpoint in m/s):

1. **Proven margins** in every environment of the stability proof (free
   motion, tissue, bone contact up to twice the rig's stiffest, sensor
   latency 0 / nominal / maximum): gain margin ≥ 6 dB, phase margin ≥ 45°,
   closed-loop spectral radius < 1 — what ``fracture-teleop stability``
   prints and what the slave requires before it enables.
2. **Passivity** of the law: Re Y(e^{jωT}) ≥ 0 up to the Nyquist frequency.
3. **Closed loop on the paper's 19 experiments** (the lockstep simulator, the
   hurried operator who keeps pushing after contact, the slope-ratio
   detector and clamp): detected, no false detection, peak bone-on-bone
   force ≤ ``PEAK_CONTACT_FORCE_MAX_N`` and travel past contact ≤
   ``TRAVEL_AFTER_CONTACT_MAX_MM``.

Environment variables override the constants (the project's own suite runs
this file on the built-in-equivalent law and two experiments):
``FRACTURE_TELEOP_CONTROLLER``, ``FRACTURE_TELEOP_EXPERIMENTS`` ("all" or a
comma-separated list such as "1.1,4.5"), ``FRACTURE_TELEOP_CONFIG`` (a slave
configuration file).
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import pytest

#: your law: "path/to/file.py:NAME" (relative paths are relative to this file)
CONTROLLER = os.environ.get("FRACTURE_TELEOP_CONTROLLER", "controllers.py:builtin_equivalent")
EXPERIMENTS = os.environ.get("FRACTURE_TELEOP_EXPERIMENTS", "all")
CONFIG = os.environ.get("FRACTURE_TELEOP_CONFIG", "")

#: the project's targets (docs/safety.md; the bars of `fracture-teleop simulate --plot`)
PEAK_CONTACT_FORCE_MAX_N = 10.0
TRAVEL_AFTER_CONTACT_MAX_MM = 0.5


def _spec() -> str:
    path, _, name = CONTROLLER.rpartition(":")
    p = Path(path)
    if not p.is_absolute():
        p = Path(__file__).resolve().parent / p
    return f"{p}:{name}"


def _experiments() -> list[str]:
    from sim_plant.experiments import PAPER_EXPERIMENTS

    if EXPERIMENTS.strip() == "all":
        return list(PAPER_EXPERIMENTS)
    return [e.strip() for e in EXPERIMENTS.split(",") if e.strip()]


@pytest.fixture(scope="module")
def config():  # type: ignore[no-untyped-def]
    from teleop.slave.config import SlaveConfig, load_config

    return load_config(CONFIG) if CONFIG else SlaveConfig()


@pytest.fixture(scope="module")
def law(config):  # type: ignore[no-untyped-def]
    from teleop.slave.control_law import load_controller

    return load_controller(_spec(), config.control_period_s)


@pytest.fixture(scope="module")
def proof(config, law):  # type: ignore[no-untyped-def]
    from teleop.slave.stability import check_stability

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # python-control notes about loops without a crossover
        return check_stability(config, law=law)


def test_law_can_be_conditioned_and_decays(law) -> None:  # type: ignore[no-untyped-def]
    from teleop.slave.stability import law_problems

    assert not law_problems(law), law_problems(law)


def test_margins_are_proven_in_every_environment(proof) -> None:  # type: ignore[no-untyped-def]
    from teleop.slave.stability import MIN_GAIN_MARGIN_DB, MIN_PHASE_MARGIN_DEG, describe_case

    failing = [describe_case(c) for c in proof.cases if not c.ok]
    assert not failing, failing
    for c in proof.cases:
        assert c.spectral_radius < 1.0
        assert c.gain_margin_db >= MIN_GAIN_MARGIN_DB and c.phase_margin_deg >= MIN_PHASE_MARGIN_DEG
    print(f"worst case: {describe_case(proof.worst_case)}")


def test_law_is_passive(proof) -> None:  # type: ignore[no-untyped-def]
    assert proof.passivity_min_re >= 0.0, f"min Re Y(e^jωT) = {proof.passivity_min_re:.3g} m/(N·s)"


@pytest.mark.parametrize("experiment", _experiments())
def test_closed_loop_on_the_paper_experiment(config, law, experiment) -> None:  # type: ignore[no-untyped-def]
    from teleop.studies.lockstep import SessionSpec, run_session

    r = run_session(SessionSpec(experiment=experiment, config=config, controller=law))
    assert r.detected and r.false_detections == 0, (r.detections_s, r.contact_time_s)
    assert r.peak_contact_force_n <= PEAK_CONTACT_FORCE_MAX_N, r.peak_contact_force_n
    assert r.travel_after_contact_mm <= TRAVEL_AFTER_CONTACT_MAX_MM, r.travel_after_contact_mm
    assert r.final_state == "COLLISION_CLAMPED", (r.final_state, r.faults)
