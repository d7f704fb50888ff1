"""Runner: thresholds come from the calibration split only, per sensor; reports are written."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from detection.datasets.case import CALIBRATION, TEST, Case
from detection.evaluation import EvalConfig, evaluate
from detection.evaluation.calibration import choose_threshold
from detection.evaluation.report import text_table, to_json, write_markdown
from detection.metrics import AlarmPolicy
from teleop.core.errors import ConfigError


def synth(name: str, split: str, seed: int, contact: bool = True, sigma: float = 0.005, sensor: str = "s1",
          group: str = "ramp", disturb: float = 0.0) -> Case:
    """Tissue ramp, optional steep contact ramp; ``disturb`` adds a force dip at 3 s."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 10.0, 0.01)
    tc = 6.0 + 0.5 * rng.uniform() if contact else None
    f = 3.0 - 0.3 * t + rng.normal(0.0, sigma, t.size)
    if contact:
        f -= 20.0 * np.clip(t - tc, 0.0, None)
    f[(t > 3.0) & (t < 3.1)] -= disturb
    return Case(name, group, split, seed, t, f, tc, 100.0, sigma, sensor=sensor)


def cases(disturb_test: float = 0.0) -> list[Case]:
    out = []
    for s in range(4):
        out += [synth(f"c{s}", CALIBRATION, s), synth(f"q{s}", CALIBRATION, 50 + s, contact=False, group="quiet")]
    for s in range(4):
        out += [
            synth(f"t{s}", TEST, 100 + s, disturb=disturb_test),
            synth(f"u{s}", TEST, 150 + s, contact=False, group="quiet", disturb=disturb_test),
        ]
    return out


def test_test_split_never_moves_the_threshold():
    keys = ["window-slope", "force-level"]
    clean = evaluate(cases(), keys, hindsight=False)
    # a disturbance present only in the test split: more false alarms, same thresholds
    dirty = evaluate(cases(disturb_test=2.0), keys, hindsight=False)
    for a, b in zip(clean.detectors, dirty.detectors):
        assert a.choices["s1"].threshold == b.choices["s1"].threshold
    slope = {d.key: d for d in dirty.detectors}["window-slope"]
    assert slope.test.false_alarms > 0
    assert {d.key: d for d in clean.detectors}["window-slope"].test.detection_rate == 1.0


def test_thresholds_are_per_sensor_configuration():
    cs = [synth(f"a{s}", CALIBRATION, s, sensor="quiet sensor") for s in range(3)]
    cs += [synth(f"b{s}", CALIBRATION, 10 + s, sigma=0.1, sensor="noisy sensor") for s in range(3)]
    cs += [synth(f"c{s}", TEST, 20 + s, sensor="quiet sensor") for s in range(2)]
    cs += [synth(f"d{s}", TEST, 30 + s, sigma=0.1, sensor="noisy sensor") for s in range(2)]
    r = evaluate(cs, ["window-slope"], hindsight=False)
    ch = r.detectors[0].choices
    assert set(ch) == {"quiet sensor", "noisy sensor"}
    assert ch["noisy sensor"].threshold > ch["quiet sensor"].threshold


def test_calibration_rule_prefers_detection_within_the_false_alarm_target():
    t = np.arange(0.0, 3600.0, 0.5)  # one hour, no contact
    quiet = np.zeros(t.size)
    quiet[100] = 5.0  # one disturbance at score 5
    hit_t = np.arange(0.0, 10.0, 0.01)
    hit = np.clip((hit_t - 5.0) * 100.0, 0.0, None)  # crosses 8 at 5.08 s
    recs = [(t, quiet, None), (hit_t, hit, 5.0)]
    strict = choose_threshold(recs, AlarmPolicy(), fa_target_per_h=0.0)
    assert strict.threshold > 5.0 and strict.calibration.false_alarms == 0
    lenient = choose_threshold(recs, AlarmPolicy(), fa_target_per_h=1.0)
    assert lenient.threshold <= 5.0 and lenient.calibration.false_alarms == 1
    assert lenient.calibration.delay.median_ms < strict.calibration.delay.median_ms


def test_report_files_and_json(tmp_path):
    r = evaluate(cases(), ["paper", "glr"], EvalConfig(fa_target_per_h=2.0))
    table = text_table(r)
    assert "paper" in table and "hindsight" in table and "quiet" in table
    data = json.loads(json.dumps(to_json(r)))
    assert data["n_calibration"] == 8 and data["n_test"] == 8
    assert {row["group"] for row in data["rows"]} == {"ramp", "quiet", "all"}
    path = write_markdown(r, tmp_path)
    text = path.read_text()
    assert "Not yet available" in text and "delay_vs_false_alarms.png" in text
    for name in ("delay_vs_false_alarms.png", "per_scenario.png", "results.json"):
        assert (tmp_path / name).stat().st_size > 0


def test_needs_both_splits_and_known_detectors():
    with pytest.raises(ConfigError, match="both splits"):
        evaluate([c for c in cases() if c.split == TEST], ["glr"])
    with pytest.raises(ConfigError, match="unknown detector"):
        evaluate(cases(), ["nope"])


def test_scoring_in_two_processes_equals_one():
    """Detectors scored in a pool (issue 14): the same results as in this process, in the same order."""
    from dataclasses import replace

    keys = ["window-slope", "force-level", "cusum"]
    one = evaluate(cases(), keys, hindsight=False, jobs=1)
    two = evaluate(cases(), keys, hindsight=False, jobs=2)
    assert [d.key for d in two.detectors] == keys
    # compute_s is the measured time of each detector's scoring: the one field that may differ;
    # repr compares every float exactly, NaN included (NaN != NaN would fail ==)
    assert [repr(replace(d, compute_s=0.0)) for d in one.detectors] == \
        [repr(replace(d, compute_s=0.0)) for d in two.detectors]


def test_calibration_keeps_a_margin_within_equally_good_thresholds():
    # non-contact scores reach 5 at most; every contact jumps to 20 in its first sample, so every threshold
    # in (5, 20] detects all at the same delay: the rule takes the middle of that range, not the edge at 5
    t = np.arange(0.0, 3600.0, 0.5)
    quiet = np.zeros(t.size)
    quiet[100] = 5.0
    hit_t = np.arange(0.0, 10.0, 0.01)
    hit = np.where(hit_t >= 5.0, 20.0 + (hit_t - 5.0) * 10.0, 0.0)
    recs = [(t, quiet, None), (hit_t, hit, 5.0), (hit_t, hit * 1.5, 5.0)]
    ch = choose_threshold(recs, AlarmPolicy(), fa_target_per_h=0.0)
    assert ch.threshold == pytest.approx(math.sqrt(5.0 * 20.0), rel=1e-6)
    assert ch.calibration.false_alarms == 0 and ch.calibration.n_detected == 2
    assert ch.calibration.delay.median_samples == 0
