"""The slave core (and the invariant observer) behave bit for bit as before the issue-14 speed-up.

``tests/teleop/slave_traces.py`` drives the core through seeded, generated worlds
(every fault path of the inputs) and two lockstep sessions, hashing every
period's outputs and observable state; the digests in
``tests/teleop/data/slave_core_digests.json`` were recorded from main's core
before its per-period code was rewritten.
"""

from __future__ import annotations

import json

import pytest

from tests.teleop.slave_traces import DIGESTS, SESSIONS, WORLDS, digest_session, digest_world

_RECORDED: dict[str, str] = json.loads(DIGESTS.read_text(encoding="utf-8"))


@pytest.mark.parametrize("seed,periods,detector", WORLDS, ids=[f"{s}-{d}" for s, _, d in WORLDS])
def test_generated_world_gives_the_recorded_trace(seed: int, periods: int, detector: str) -> None:
    assert digest_world(seed, periods, detector) == _RECORDED[f"{seed}/{periods}/{detector}"]


@pytest.mark.parametrize("name,kwargs", SESSIONS, ids=[n for n, _ in SESSIONS])
def test_lockstep_session_gives_the_recorded_result(name: str, kwargs: dict) -> None:
    assert digest_session(kwargs) == _RECORDED[f"session {name}"]
