"""teleop.core.frozen.fast_init builds the same objects as the dataclass's own __init__, still frozen."""

from __future__ import annotations

import dataclasses
import pickle

import pytest

from teleop.core.frozen import fast_init


@dataclasses.dataclass(frozen=True, slots=True)
class _Plain:
    a: float
    b: int = 2
    c: str | None = dataclasses.field(default=None, compare=False)


@fast_init
@dataclasses.dataclass(frozen=True, slots=True)
class _Fast:
    a: float
    b: int = 2
    c: str | None = dataclasses.field(default=None, compare=False)


@fast_init
@dataclasses.dataclass(frozen=True, slots=True)
class _Checked:
    x: float

    def __post_init__(self) -> None:
        if self.x < 0:
            raise ValueError("x < 0")


def _as_tuple(obj: object) -> tuple[object, ...]:
    return tuple(getattr(obj, f.name) for f in dataclasses.fields(obj))  # type: ignore[arg-type]


@pytest.mark.parametrize(("args", "kwargs"), [((1.5,), {}), ((1.5, 7), {}), ((1.5, 7, "s"), {}),
                                              ((), {"a": 0.5, "c": "k"}), ((0.5,), {"b": 3})])
def test_same_values_defaults_keywords(args: tuple, kwargs: dict) -> None:
    plain, fast = _Plain(*args, **kwargs), _Fast(*args, **kwargs)
    assert _as_tuple(plain) == _as_tuple(fast)
    assert repr(plain).replace("_Plain", "_Fast") == repr(fast)
    assert fast == _Fast(*args, **kwargs) and hash(fast) == hash(_Fast(*args, **kwargs))
    assert pickle.loads(pickle.dumps(fast)) == fast
    assert dataclasses.replace(fast, b=9) == _Fast(fast.a, 9, fast.c)


def test_still_frozen_and_the_same_errors() -> None:
    fast = _Fast(1.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.a = 2.0  # type: ignore[misc]
    for call in (lambda cls: cls(), lambda cls: cls(1.0, 2, "s", 4), lambda cls: cls(1.0, d=1)):
        with pytest.raises(TypeError) as plain_err:
            call(_Plain)
        with pytest.raises(TypeError) as fast_err:
            call(_Fast)
        assert str(plain_err.value).replace("_Plain", "_Fast") == str(fast_err.value)
    assert _Checked(1.0).x == 1.0
    with pytest.raises(ValueError, match="x < 0"):
        _Checked(-1.0)


def test_refuses_what_it_does_not_reproduce() -> None:
    with pytest.raises(TypeError, match="frozen, slotted"):
        fast_init(dataclasses.dataclass(slots=True)(type("NotFrozen", (), {"__annotations__": {"a": int}})))
    with pytest.raises(TypeError, match="plain defaults"):
        @fast_init
        @dataclasses.dataclass(frozen=True, slots=True)
        class _Factory:
            a: list[int] = dataclasses.field(default_factory=list)


def test_the_per_period_messages_use_it() -> None:
    """The classes a lockstep period builds (see the module docstring) carry the fast __init__."""
    from haptics.operator_profiles import Intent, Perceived, ProfileState
    from haptics.scripted_operator import OperatorAction
    from plant.interface import AxisCommand, AxisMode, AxisState, ForceSample, Received
    from sim_plant.rig_model import RigTruth
    from teleop.protocol.messages import CollisionEvent, Feedback, Heartbeat, OperatorCommand, SafetyStatus
    from teleop.slave.core import SlaveOutput
    from teleop.slave.invariants import PeriodRecord

    for cls in (Intent, Perceived, ProfileState, OperatorAction, AxisCommand, AxisState, ForceSample, Received,
                RigTruth, CollisionEvent, Feedback, Heartbeat, OperatorCommand, SafetyStatus, SlaveOutput,
                PeriodRecord):
        assert cls.__init__.__module__ == cls.__module__ and "_s_" in cls.__init__.__code__.co_freevars[0], cls
    state = AxisState(0.1, 0.002, -0.001, 3.5, AxisMode.VELOCITY)
    assert (state.t_s, state.pos_m, state.vel_mps, state.drive_force_n, state.mode, state.command_seq) == (
        0.1, 0.002, -0.001, 3.5, AxisMode.VELOCITY, None)
