"""The one detector contract: every registry key, stepped like the slave steps it, on a real dataset curve."""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest

from detection import keys
from detection.contract import CollisionDetector, SensorContext
from detection.registry import DETECTORS, get, make
from plant.interface import AxisMode, AxisState, ForceSample


@pytest.fixture(scope="module")
def dataset_case():
    """One recording of the evaluation suite (simulated rig, paper protocol, 4.5 at 9 mm/s), with motion."""
    from detection.datasets.generate import generate
    from detection.datasets.scenarios import suite

    sc = next(s for s in suite("quick").scenarios if s.name == "paper/4.5")
    return generate(sc, "test", 101)


def _step_all(det: CollisionDetector, case, with_motion: bool = True):
    out = []
    for i, (t, f, p, v) in enumerate(zip(case.t_s.tolist(), case.force_n.tolist(), case.pos_m.tolist(),
                                         case.vel_mps.tolist())):
        axis = AxisState(t, p, v, 0.0, AxisMode.VELOCITY) if with_motion else None
        out.append(det.step(ForceSample(t, f, i + 1), axis))
    return out


def test_registry_keys_are_the_light_key_list_and_default_is_production():
    assert tuple(DETECTORS) == keys.KEYS
    assert get("default") is get(keys.PRODUCTION)
    assert "paper" in keys.KEYS and "none" in keys.KEYS
    assert set(keys.COMPARED) == set(keys.KEYS) - {"default", "none"}


@pytest.mark.parametrize("key", keys.KEYS)
def test_every_key_runs_through_the_contract(key, dataset_case):
    case = dataset_case
    ctx = SensorContext(case.sample_rate_hz, case.noise_sigma_n)
    det = make(key, ctx)
    assert isinstance(det, CollisionDetector)
    outs = _step_all(det, case)
    scores = np.array([o.score for o in outs])
    # the contract's rule, in every sample: collision == ready and score >= threshold
    for o in outs:
        assert o.collision == (o.ready and o.score >= det.threshold)
    # offline equals streaming, sample by sample, from a reset state (and leaves the state alone)
    offline = det.score_curve(case.t_s, case.force_n, case.pos_m, case.vel_mps)
    assert np.array_equal(np.isnan(offline), np.isnan(scores))
    ok = np.isfinite(offline)
    np.testing.assert_allclose(scores[ok], offline[ok], rtol=1e-7, atol=1e-7)
    assert np.array_equal(np.isinf(offline), np.isinf(scores))
    det.reset()
    again = _step_all(det, case)
    assert [o.collision for o in again] == [o.collision for o in outs]
    if key != "none":
        assert any(o.ready for o in outs)
    else:
        assert not any(o.collision for o in outs)


@pytest.mark.parametrize("key", [k for k in keys.KEYS if get(k).needs_motion])
def test_motion_detectors_are_not_ready_without_the_drive_state(key, dataset_case):
    ctx = SensorContext(dataset_case.sample_rate_hz, dataset_case.noise_sigma_n)
    outs = _step_all(make(key, ctx), dataset_case, with_motion=False)
    assert not any(o.ready or o.collision for o in outs)


@pytest.mark.parametrize("key", [k for k in keys.KEYS if k != "none"])
def test_bad_samples_raise_value_error(key):
    det = make(key, SensorContext(100.0, 0.005))
    axis = AxisState(0.0, 0.0, 0.001, 0.0, AxisMode.VELOCITY)
    det.step(ForceSample(1.0, 2.0, 1), axis)
    with pytest.raises(ValueError):
        det.step(ForceSample(1.0, 2.0, 2), axis)
    with pytest.raises(ValueError):
        det.step(ForceSample(2.0, math.nan, 3), axis)


def _choices(module, option: str) -> tuple[str, ...]:
    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    action = next(a for a in parser._actions if option in a.option_strings)
    return tuple(action.choices)


def test_cli_detector_choices_are_the_registry_keys():
    from detection import cli_detect
    from teleop import cli_campaign, cli_simulate, cli_slave

    for module in (cli_slave, cli_simulate, cli_campaign, cli_detect):
        assert _choices(module, "--detector") == keys.KEYS, module.__name__


def test_slave_config_takes_a_registry_key():
    from teleop.core.errors import ConfigError
    from teleop.slave import SlaveConfig, SlaveCore

    for key in keys.KEYS:
        core = SlaveCore(SlaveConfig(detector=key))
        assert (core.detector is None) == (key == "none")
    assert SlaveCore(SlaveConfig(detector="paper", detector_threshold=12.0)).detector.threshold == 12.0
    with pytest.raises(ConfigError, match="detector"):
        SlaveConfig(detector="bogus")
