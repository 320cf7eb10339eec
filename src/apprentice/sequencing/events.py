"""Events a session emits; the log, metrics and front ends subscribe to them."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from apprentice.sequencing.decisions import PendingDecision, StepRecord
    from apprentice.twin.base import Plan


@dataclass(frozen=True, slots=True)
class WorkpieceStarted:
    workpiece: str
    index: int
    site: str


@dataclass(frozen=True, slots=True)
class DecisionRequested:
    decision: PendingDecision


@dataclass(frozen=True, slots=True)
class PlanProposed:
    decision: PendingDecision
    plan: Plan


@dataclass(frozen=True, slots=True)
class DecisionCancelled:
    workpiece: str
    primitive: str
    by: str


@dataclass(frozen=True, slots=True)
class StepRefused:
    """A step that did not execute because a precondition failed in the sensed scene.

    ``reason`` names the condition in plain words; ``decided_by`` is who chose the step
    (``default`` for a default transition, else the choice's kind); nothing was
    executed or counted, and the decision went to a person.
    """

    workpiece: str
    layer: str
    primitive: str
    reason: str
    decided_by: str
    by: str


@dataclass(frozen=True, slots=True)
class StepRecorded:
    record: StepRecord


@dataclass(frozen=True, slots=True)
class WorkpieceFinished:
    workpiece: str
    site: str


@dataclass(frozen=True, slots=True)
class SessionFinished:
    site: str


Event = (
    WorkpieceStarted
    | DecisionRequested
    | PlanProposed
    | DecisionCancelled
    | StepRefused
    | StepRecorded
    | WorkpieceFinished
    | SessionFinished
)
Handler = Callable[[Any], None]


class EventBus:
    """Synchronous fan-out; a handler's exception propagates (observers must not fail)."""

    def __init__(self) -> None:
        # A tuple replaced on every (un)subscribe: emit, which runs several times a
        # step, walks it as it is, and a handler that unsubscribes during an emit does
        # not disturb that walk.
        self._handlers: tuple[Handler, ...] = ()

    def subscribe(self, handler: Handler) -> Callable[[], None]:
        self._handlers = (*self._handlers, handler)

        def unsubscribe() -> None:
            handlers = list(self._handlers)
            if handler in handlers:
                handlers.remove(handler)
                self._handlers = tuple(handlers)

        return unsubscribe

    def emit(self, event: Event) -> None:
        for handler in self._handlers:
            handler(event)
