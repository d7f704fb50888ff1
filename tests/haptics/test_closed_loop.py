"""Virtual operator + renderer + delayed link + a toy clamping slave: the collision story."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from haptics.cues import CueConfig, CueKind
from haptics.renderer import RendererConfig
from haptics.virtual_operator import VirtualOperatorConfig
from tests.haptics.loop import LoopResult, run_loop

DELAY_S = 0.02


@lru_cache(maxsize=4)  # the runs are deterministic: share them between tests
def scenario(profile: str, wall_n_m: float = 1500.0) -> LoopResult:
    return run_loop(
        renderer_config=RendererConfig(cues=CueConfig(wall_stiffness_n_m=wall_n_m)),
        operator_config=VirtualOperatorConfig(profile=profile, seed=0, reaction_sd_s=0.0),
        duration_s=2.1,
        delay_s=DELAY_S,
        feedback_rate_hz=100.0,
        contact_at_m=0.01,
        clamp_at_force_n=2.0,
    )


def at(res: LoopResult, t: float) -> int:
    return int(round(t / 0.001))


def test_cue_arrives_one_link_delay_after_the_clamp_and_the_operator_lets_go() -> None:
    res = scenario("steady")
    assert np.isfinite(res.clamp_s)
    assert res.cue_start_s - res.clamp_s == pytest.approx(DELAY_S, abs=0.0011)
    assert res.cue[at(res, res.cue_start_s)] == CueKind.COLLISION
    assert res.operator.perceived == [(pytest.approx(res.cue_start_s + 0.001), "collision")]
    cmd_at_cue = res.force_cmd_n[at(res, res.cue_start_s)]
    assert cmd_at_cue > 2.0
    during_reaction = res.force_cmd_n[at(res, res.cue_start_s): at(res, res.cue_start_s + 0.15)]
    assert during_reaction.min() > 0.8 * cmd_at_cue  # a human needs ~0.2 s
    assert res.force_cmd_n[at(res, res.cue_start_s + 0.6)] < 0.1 * cmd_at_cue  # then relaxes
    # the slave never advanced after the clamp
    assert res.slave_pos_m[at(res, res.clamp_s):].max() <= res.slave_pos_m[at(res, res.clamp_s)] + 1e-12
    assert res.energy_j.min() > -1e-4


def test_the_wall_stops_further_push_during_the_reaction_time() -> None:
    with_wall, without = scenario("steady"), scenario("steady", wall_n_m=0.0)

    def advance(res: LoopResult) -> float:
        i0 = at(res, res.cue_start_s)
        return float(res.stick[i0: at(res, res.cue_start_s + 0.2)].max() - res.stick[i0])

    assert advance(with_wall) < 0.4 * advance(without)
    assert with_wall.force_n.min() < -0.5 and without.force_n.min() > -0.5


def test_hurried_operator_keeps_pushing_into_the_clamp() -> None:
    res = scenario("hurried")
    cmd_at_cue = res.force_cmd_n[at(res, res.cue_start_s)]
    overrun = res.force_cmd_n[at(res, res.cue_start_s): at(res, res.cue_start_s + 0.55)]
    assert overrun.min() > 0.8 * cmd_at_cue  # reaction + overrun: still pushing hard
    assert res.slave_pos_m[at(res, res.clamp_s):].max() <= res.slave_pos_m[at(res, res.clamp_s)] + 1e-12
    assert set(res.cue[at(res, res.cue_start_s):]) == {int(CueKind.COLLISION)}  # held while clamped
