"""The rig's own description (plant/description.py): the reference rig, rig files, the check against the rig."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from plant.description import REFERENCE_RIG, AxisLimits, RigDescription, axis_mismatch, load_rig_file
from plant.dialect.convert import AxisConfig
from teleop.core.errors import ConfigError, UserError
from teleop.slave.config import SlaveConfig
from teleop.slave.rig_check import check_config_against_rig


def test_the_simulated_rig_is_built_to_the_reference_description() -> None:
    """The slave proves against REFERENCE_RIG; the simulator must still be that rig (or the proof is of another)."""
    from sim_plant.lti import axis_servo_model, max_contact_stiffness_n_per_m
    from sim_plant.params import AxisParams, TissueParams

    ap, tp = AxisParams(), TissueParams()
    assert ap.drive_model() == REFERENCE_RIG.drive
    assert REFERENCE_RIG.environment.contact_stiffness_max_n_per_m == pytest.approx(max_contact_stiffness_n_per_m(),
                                                                                     rel=1e-6)
    env = REFERENCE_RIG.environment
    assert (env.tissue_k_series_n_per_m, env.tissue_k_kelvin_n_per_m, env.tissue_eta_n_s_per_m) == (
        tp.k_series_n_per_m, tp.k_kelvin_n_per_m, tp.eta_n_s_per_m)
    axis = REFERENCE_RIG.axis
    assert (axis.pos_min_m, axis.pos_max_m, axis.vel_max_mps, axis.force_max_n) == (
        ap.travel_min_m, ap.travel_max_m, ap.max_vel_mps, ap.motor_force_limit_n)
    # one servo model: the simulator's python-control model is the description's matrices
    a, b, c, d = REFERENCE_RIG.drive.velocity_servo()
    m = axis_servo_model(ap, "velocity")
    for x, y in ((a, m.A), (b, m.B), (c, m.C), (d, m.D)):
        np.testing.assert_array_equal(x, np.asarray(y))


def test_a_rig_file_overrides_what_it_names_and_keeps_the_rest(tmp_path: Path) -> None:
    f = tmp_path / "rig.toml"
    f.write_text('name = "bench-2"\n[drive]\nmass_kg = 2.5\n[environment]\ncontact_stiffness_max_n_per_m = 9e4\n')
    rig = load_rig_file(f)
    assert rig.name == "bench-2" and rig.drive.mass_kg == 2.5
    assert rig.environment.contact_stiffness_max_n_per_m == 9e4
    assert rig.axis == REFERENCE_RIG.axis and rig.drive.bandwidth_hz == REFERENCE_RIG.drive.bandwidth_hz


@pytest.mark.parametrize("text, needle", [
    ("[drive]\nmass_kg = -1\n", "mass_kg"),
    ("[drive]\nmass = 1\n", "unknown key(s) mass"),
    ("[axle]\n", "unknown key(s) axle"),
    ("[environment]\ncontact_stiffness_max_n_per_m = nan\n", "contact_stiffness_max_n_per_m"),
    ("[axis]\npos_min_m = 0.1\npos_max_m = 0.0\n", "pos_min_m"),
    ("not toml = = 1\n", "not TOML"),
])
def test_a_bad_rig_file_is_one_line_naming_the_field(tmp_path: Path, text: str, needle: str) -> None:
    f = tmp_path / "rig.toml"
    f.write_text(text)
    with pytest.raises(UserError) as exc:
        load_rig_file(f)
    assert needle in str(exc.value) and "\n" not in str(exc.value) and str(f) in str(exc.value)


def test_a_missing_rig_file_is_a_user_error(tmp_path: Path) -> None:
    with pytest.raises(UserError, match="rig-file"):
        load_rig_file(tmp_path / "absent.toml")


def _axis_config(**kw: float) -> AxisConfig:
    base = dict(pos_min_m=-0.05, pos_max_m=0.05, vel_max_mps=0.05, accel_max_mps2=1.0, force_max_n=150.0,
                command_timeout_s=0.1, state_rate_hz=1000.0)
    base.update(kw)
    return AxisConfig(**base)  # type: ignore[arg-type]


def test_the_description_must_be_of_the_rig_that_answers() -> None:
    """RIG_AXIS_CONFIG of the reference rig agrees; a description of a longer axis is refused, naming both."""
    assert axis_mismatch(REFERENCE_RIG, -0.05, 0.05, 0.05, 150.0) == []
    check_config_against_rig(SlaveConfig(), _axis_config(), rig=REFERENCE_RIG)
    other = RigDescription(name="long", axis=AxisLimits(pos_min_m=-0.1, pos_max_m=0.1))
    with pytest.raises(ConfigError) as exc:
        check_config_against_rig(SlaveConfig(), _axis_config(), rig=other)
    msg = str(exc.value)
    assert "rig description 'long'" in msg and "pos_max_m = 0.1" in msg and "RIG_AXIS_CONFIG.pos_max_m" in msg


def test_the_proof_is_of_the_described_rig() -> None:
    """A softer drive or a stiffer bound changes the proof; the report names the rig it proved."""
    import warnings

    from teleop.slave import stability as st

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = st.check_stability(SlaveConfig())
        stiff = RigDescription(name="stiff", environment=REFERENCE_RIG.environment.__class__(
            contact_stiffness_max_n_per_m=4 * REFERENCE_RIG.environment.contact_stiffness_max_n_per_m))
        other = st.check_stability(SlaveConfig(), stiff)
    assert ref.meta["rig"]["name"] == "reference" and other.meta["rig"]["name"] == "stiff"
    assert other.k_max_n_per_m == 4 * ref.k_max_n_per_m
    assert max(c.stiffness_n_per_m for c in other.cases) > max(c.stiffness_n_per_m for c in ref.cases)
