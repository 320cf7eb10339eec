"""fast_init builds the same frozen values as the dataclass-generated __init__."""

from __future__ import annotations

import dataclasses
from dataclasses import InitVar, dataclass, field
from types import MappingProxyType
from typing import Any

import pytest

from apprentice.knowledge.base import Provenance
from apprentice.scene.fastinit import fast_init
from apprentice.scene.pose import Pose
from apprentice.sequencing.session import PendingDecision, StepRecord
from apprentice.twin.base import MotionRequest, Outcome, Plan


@dataclass(frozen=True, slots=True)
class Plain:
    a: int
    b: str = "b"
    c: list[int] = field(default_factory=list)
    d: int = field(default=4, init=False)
    e: dict[str, int] = field(default_factory=dict, init=False)
    f: int = field(default=6, kw_only=True)
    g: int = field(kw_only=True, default=7)


def _twin() -> type[Any]:
    @fast_init
    @dataclass(frozen=True, slots=True)
    class Twin:
        a: int
        b: str = "b"
        c: list[int] = field(default_factory=list)
        d: int = field(default=4, init=False)
        e: dict[str, int] = field(default_factory=dict, init=False)
        f: int = field(default=6, kw_only=True)
        g: int = field(kw_only=True, default=7)

        def __post_init__(self) -> None:
            if self.a < 0:
                raise ValueError("a must be >= 0")

    return Twin


def test_same_values_defaults_factories_and_keywords() -> None:
    twin = _twin()
    cases: list[tuple[tuple[Any, ...], dict[str, Any]]] = [
        ((1,), {}),
        ((1, "x", [2]), {"g": 9}),
        ((3,), {"f": 0}),
    ]
    for args, kwargs in cases:
        made, want = twin(*args, **kwargs), Plain(*args, **kwargs)
        assert dataclasses.astuple(made) == dataclasses.astuple(want)
    assert twin(1).c is not twin(1).c  # a fresh default per instance, as with dataclasses
    with pytest.raises(TypeError):
        twin(1, "x", [], 5)  # f is keyword-only
    with pytest.raises(ValueError):
        twin(-1)  # __post_init__ runs


def test_still_frozen_hashable_and_equal() -> None:
    twin = _twin()
    value = twin(1)
    with pytest.raises(dataclasses.FrozenInstanceError):
        value.a = 2
    assert twin(1) == twin(1) and twin(1) != twin(2)
    pose = Pose(1.0, 2.0)
    assert hash(pose) == hash(Pose(1.0, 2.0)) and pose == Pose(1.0, 2.0, 0.0)
    with pytest.raises(TypeError):
        Pose("1")  # type: ignore[arg-type]


def test_refuses_what_it_cannot_reproduce() -> None:
    @dataclass(frozen=True, slots=True)
    class WithInitVar:
        a: int
        scale: InitVar[int] = 1

    with pytest.raises(TypeError):
        fast_init(WithInitVar)

    @dataclass(slots=True)
    class NotFrozen:
        a: int

    with pytest.raises(TypeError):
        fast_init(NotFrozen)


def test_session_values_build_as_before() -> None:
    request = MotionRequest("Reach", "arm", "wp", (Pose(),), role="target")
    assert request.component is None and request.role == "target"
    plan = Plan(request, (Pose(),))
    assert plan.data == {} and isinstance(plan.data, MappingProxyType)
    assert Outcome(True).kind == "ok" and Outcome(False, "x").message == ""
    line = Provenance("M", "k", "Grasp", "r", "c", "demonstrated", "ok", "t")
    assert line.source == "local" and line.decision_id == ""
    pending = PendingDecision(1, "choose", "s", "wp", "upper", "M", None, None, ())  # type: ignore[arg-type]
    assert pending.plan is None and pending.parameters == {}
    record = StepRecord(
        1,
        "s",
        "wp",
        "upper",
        "M",
        "k",
        {},
        "default",
        None,
        "Start",
        {},
        "ok",
        True,
        False,
        "robot",
        "t",
    )
    assert record.message == "" and record.explanation is None
