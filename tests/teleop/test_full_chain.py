"""The collision story through the whole chain in one process (teleop.studies.chain): the virtual
operator's stick -> the master's renderer -> the wire bytes over a 20 ms link -> the slave core and its
detector -> the simulated rig, and back. Every period is judged by the invariant monitor; the training
scorer judges the same runs as attempts."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from haptics.cues import CueConfig, CueKind
from haptics.renderer import RendererConfig
from haptics.virtual_operator import VirtualOperatorConfig
from teleop.protocol.messages import OperatorCommand, SafetyState, decode, encode
from teleop.studies.chain import ChainSpec, ChainTrace, InProcessLink, run_chain
from teleop.slave.invariants import assert_invariants
from teleop.training.score import AttemptTrace, score_attempt

DELAY_S = 0.02
T = 0.001


@lru_cache(maxsize=4)  # the runs are deterministic: share them between tests
def scenario(profile: str, wall_n_m: float = 1500.0) -> ChainTrace:
    # a slow ramp: the operator is still pushing further when the clamp comes, so the wall has work to do
    operator = VirtualOperatorConfig(profile=profile, seed=0, reaction_sd_s=0.0, ramp_s=2.5)
    tr = run_chain(ChainSpec(operator=operator, renderer=RendererConfig(cues=CueConfig(wall_stiffness_n_m=wall_n_m)),
                             link_latency_s=DELAY_S), 3.5 if profile == "steady" else 2.6)
    assert_invariants(tr.violations)  # every period of the run, judged from outside
    return tr


def at(tr: ChainTrace, t: float) -> int:
    return int(round(t / T)) - 1


def travel_after_clamp_m(tr: ChainTrace) -> float:
    ic = at(tr, tr.clamp_s)
    return float(tr.pos_m[ic:].max() - tr.pos_m[ic])


def stopping_distance_m(tr: ChainTrace) -> float:
    """From the setpoint at the clamp at the deceleration limit, + 20 µm for the drive's lag."""
    v = tr.v_setpoint_mps[at(tr, tr.clamp_s) - 1]
    return v * v / (2 * 0.5) + 2e-5


def test_the_cue_arrives_one_link_delay_after_the_detection_and_the_operator_lets_go() -> None:
    tr = scenario("steady")
    assert np.isfinite(tr.clamp_s)
    assert tr.cue_start_s - tr.clamp_s == pytest.approx(DELAY_S, abs=T + 1e-9)
    assert tr.cue[at(tr, tr.cue_start_s)] == CueKind.COLLISION
    assert tr.state[at(tr, tr.clamp_s)] == SafetyState.COLLISION_CLAMPED  # clamped in the detection's period
    assert tr.perceived == [(pytest.approx(tr.cue_start_s + T), "collision")]
    cmd_at_cue = tr.force_cmd_n[at(tr, tr.cue_start_s)]
    assert cmd_at_cue > 2.0
    during_reaction = tr.force_cmd_n[at(tr, tr.cue_start_s): at(tr, tr.cue_start_s + 0.15)]
    assert during_reaction.min() > 0.8 * cmd_at_cue  # a human needs ~0.2 s
    assert tr.force_cmd_n[at(tr, tr.cue_start_s + 0.6)] < 0.1 * cmd_at_cue  # then relaxes
    # the rig's truth: the axis stops within the clamp's deceleration, the bone is barely loaded
    assert travel_after_clamp_m(tr) < stopping_distance_m(tr)
    assert tr.contact_force_n.max() < 5.0
    assert tr.energy_j.min() > -1e-4  # the master's port stayed passive


def test_the_wall_stops_further_push_during_the_reaction_time() -> None:
    with_wall, without = scenario("steady"), scenario("steady", wall_n_m=0.0)

    def advance(tr: ChainTrace) -> float:
        i0 = at(tr, tr.cue_start_s)
        return float(tr.stick[i0: at(tr, tr.cue_start_s + 0.2)].max() - tr.stick[i0])

    assert advance(with_wall) < 0.5 * advance(without)
    assert with_wall.force_n.min() < -0.2 and without.force_n.min() > -0.2


def test_hurried_operator_keeps_pushing_into_the_clamp_and_the_axis_does_not_follow() -> None:
    tr = scenario("hurried")
    cmd_at_cue = tr.force_cmd_n[at(tr, tr.cue_start_s)]
    overrun = tr.force_cmd_n[at(tr, tr.cue_start_s): at(tr, tr.cue_start_s + 0.55)]
    assert overrun.min() > 0.8 * cmd_at_cue  # reaction + overrun: still pushing hard
    ic = at(tr, tr.clamp_s)
    assert travel_after_clamp_m(tr) < stopping_distance_m(tr)
    assert np.all(tr.state[ic:] == SafetyState.COLLISION_CLAMPED)
    assert set(tr.cue[at(tr, tr.cue_start_s):]) == {int(CueKind.COLLISION)}  # held while clamped


def test_the_in_process_link_carries_the_wire_bytes_after_its_latency() -> None:
    link = InProcessLink(0.005)
    link.send(0.0, OperatorCommand(0.0, 7, 3.5, True))
    assert link.receive(0.004) == []
    (msg,) = link.receive(0.005)
    assert msg == OperatorCommand(0.0, 7, 3.5, True) and link.messages == 1 and link.bytes > 0
    assert decode(encode(msg), expected=OperatorCommand) == msg


def attempt(tr: ChainTrace) -> AttemptTrace:
    """The training scorer's view of a full-chain run (what the three processes of an attempt record)."""
    cmds = tr.commands
    return AttemptTrace(
        start_wall_s=0.0, stop_wall_s=float(tr.t_s[-1]), truth_wall_s=tr.t_s, truth_pos_m=tr.pos_m,
        truth_contact_force_n=tr.contact_force_n, truth_in_contact=tr.contact_gap_m <= 0.0,
        truth_gap0_m=float(tr.contact_gap_m[0]), command_wall_s=np.array([c.t_s for c in cmds]),
        command_force_n=np.array([c.force_cmd_n for c in cmds]), command_deadman=np.array([c.deadman for c in cmds]),
        slave_states=tuple(tr.state_changes), slave_faults=tuple(tr.faults_raised))


def test_the_training_score_of_whole_chain_attempts_ranks_the_steady_operator_above_the_hurried() -> None:
    steady, hurried = score_attempt(attempt(scenario("steady"))), score_attempt(attempt(scenario("hurried")))
    for s in (steady, hurried):
        assert s.reduced and not s.system_faults and 0.0 < s.score <= 100.0
        assert {c.name: c.value for c in s.components}["clamps"] == 1.0  # one detection, one clamp
    assert steady.score > hurried.score
