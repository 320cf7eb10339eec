"""A session's state, and what every layer does with it: record a step, ask for a decision.

:class:`SessionState` holds what a :class:`~apprentice.sequencing.session.Session` is
built with and where it stands: the state of its upper, transit and bottom layers,
the chosen motion waiting for its plan, the pending decision. Every layer records
its steps through ``_record`` (journal, knowledge base, then events) and asks for a
decision through ``_ask``. The layers and the public calls build on it.
"""

from __future__ import annotations

import datetime as _dt
import random
import time as _time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from apprentice.errors import InvalidChoiceError
from apprentice.knowledge.kb import KnowledgeBase
from apprentice.knowledge.policy import PaperProposalPolicy, ProposalPolicy
from apprentice.primitives.base import Action, Method
from apprentice.primitives.registry import Registry, default_registry
from apprentice.scene.sda import SDA
from apprentice.sequencing.approval import ApprovalPolicy, AskEveryStep
from apprentice.sequencing.cell_context import cell_context, decision_context
from apprentice.sequencing.decisions import (
    DecidedBy,
    PendingDecision,
    StepJournal,
    StepRecord,
    _frozen,
)
from apprentice.sequencing.events import EventBus, StepRecorded
from apprentice.sequencing.watch import StepBudget
from apprentice.site.model import Component, Site
from apprentice.twin.base import MotionRequest, Outcome, Plan, SceneView, Twin

#: (UTC second, its ISO 8601 text): _utc_now formats the date and time once a second.
_second_text: tuple[int, str] = (-1, "")


def _utc_now() -> str:
    """Now as ``datetime.now(UTC).isoformat(timespec="milliseconds")`` writes it.

    Every step is stamped; building and formatting a datetime each time was a few
    per cent of a simulated job, so only the milliseconds are formatted per call.
    """
    global _second_text
    second, nanoseconds = divmod(_time.time_ns(), 1_000_000_000)
    if second != _second_text[0]:
        moment = _dt.datetime.fromtimestamp(second, _dt.UTC)
        _second_text = (second, moment.isoformat(timespec="seconds").removesuffix("+00:00"))
    return f"{_second_text[1]}.{nanoseconds // 1_000_000:03d}+00:00"


@dataclass
class _Upper:
    workpiece: Component
    material: str | None = None


@dataclass
class _Transit:
    operation: str
    last_method: Method | None = None


@dataclass
class _Bottom:
    method: Method
    instance: Component
    device: str
    reached: bool = False


@dataclass
class _Choice:
    """A chosen motion primitive waiting for its plan to be approved."""

    action: Action
    decided_by: DecidedBy
    by: str
    rejected: bool
    proposal: str | None
    sda: SDA
    session: str
    layer: str
    request: MotionRequest
    plans: list[Plan] = field(default_factory=list)
    explanation: Mapping[str, Any] | None = None
    #: The options the scene refused at the decision (its context in the KB).
    blocked: tuple[str, ...] = ()


class SessionState:
    """The state of a :class:`~apprentice.sequencing.session.Session` and its constructor."""

    def __init__(
        self,
        site: Site,
        kb: KnowledgeBase,
        twin: Twin,
        *,
        registry: Registry | None = None,
        proposal_policy: ProposalPolicy | None = None,
        approval_policy: ApprovalPolicy | None = None,
        robot: str | None = None,
        clock: Callable[[], str] | None = None,
        rng: random.Random | None = None,
        confirm_targets: bool = False,
        step_offset: int = 0,
        journal: StepJournal | None = None,
        budget: StepBudget | None = None,
    ) -> None:
        self.site = site
        self.kb = kb
        self.twin = twin
        self.registry = registry or default_registry()
        self.proposal_policy: ProposalPolicy = proposal_policy or PaperProposalPolicy()
        self.approval_policy: ApprovalPolicy = approval_policy or AskEveryStep()
        self.clock = clock or _utc_now
        self.rng = rng if rng is not None else random.Random(site.simulation.seed)
        self.confirm_targets = confirm_targets
        self.journal = journal
        #: The failure watch of every step, asked or not (sequencing/watch.py).
        self.budget = budget if budget is not None else StepBudget()
        self.bus = EventBus()
        handlers = site.devices_with("Grasp")
        if not handlers:
            raise InvalidChoiceError(f"{site.source}: no device of the cell owns Grasp")
        self.handler = handlers[0].name
        self.robot = robot or self.handler
        #: What the handling robot and the other devices do (recorded with every decision).
        self.cell_context = cell_context(site, self.registry, self.handler)
        self._targets: list[Component] = list(site.targets)
        self._index = 0
        self._upper: _Upper | None = None
        self._transit: _Transit | None = None
        self._bottom: _Bottom | None = None
        self._choice: _Choice | None = None
        self._pending: PendingDecision | None = None
        self._decision_ids = 0
        self._steps = step_offset
        self._done = False
        self._started = False
        # Materials not yet built in, by type, in file order (a dict: O(1) removal).
        self._available: dict[str, dict[str, None]] = {}
        for material in site.materials:
            self._available.setdefault(material.type or "", {})[material.name] = None
        self._scene: SceneView | None = None
        self._tool_cache: dict[str, str] = {}
        # Per-step caches: fractions are asked twice per upper step for the same scene.
        self._fractions_cache: tuple[SceneView, Component, dict[str, float]] | None = None
        self._handler_options: tuple[str, ...] | None = None
        # The plan planned for a proposal before it was approved (see preview_proposal).
        self._preview: tuple[int, MotionRequest, Plan] | None = None
        # The plans previewed before it for the same proposal ("another plan").
        self._preview_rejected: list[Plan] = []
        # Why the last chosen step was refused just before it ran (shown on the next ask).
        self._refused: str | None = None
        # (scene, layer, option -> failed precondition or None): checked once per scene.
        self._blocked_memo: tuple[SceneView, str, dict[str, str | None]] | None = None

    def _next_id(self) -> int:
        self._decision_ids += 1
        return self._decision_ids

    def _record(
        self,
        *,
        layer: str,
        session: str,
        sda: SDA,
        decided_by: DecidedBy,
        proposal: str | None,
        primitive: str,
        parameters: Mapping[str, Any] | None = None,
        outcome: Outcome | None = None,
        rejected: bool = False,
        by: str = "robot",
        explanation: Mapping[str, Any] | None = None,
        blocked: tuple[str, ...] = (),
    ) -> StepRecord:
        assert self._upper is not None
        self._steps += 1
        time = self.clock()
        success = outcome.success if outcome is not None else True
        outcome_kind = outcome.kind if outcome is not None else "ok"
        journal = self.journal
        decision_id = ""
        if journal is not None and decided_by != "default":
            decision_id = journal.decision_id(self._steps)
        record = StepRecord(
            step=self._steps,
            site=self.site.name,
            workpiece=self._upper.workpiece.name,
            layer=layer,
            session=session,
            sda=sda.key,
            sda_cells=sda.to_json(),
            decided_by=decided_by,
            proposal=proposal,
            primitive=primitive,
            parameters=_frozen(parameters),
            outcome=outcome_kind,
            success=success,
            rejected=rejected,
            by=by,
            time=time,
            message=outcome.message if outcome is not None else "",
            decision_id=decision_id,
            explanation=explanation,
        )
        # Journal first, then the KB, then the acknowledgement (events, log, screens): a
        # stop in between is repaired from the journal, and the decision id keeps the KB
        # from counting a re-recorded step twice.
        if journal is not None:
            record = journal.commit(record)
        if record.decided_by != "default":
            self.kb.record(
                record.session,
                record.sda,
                record.primitive,
                methods=sda.methods_key,
                robot=self.robot,
                coworker=record.by,
                decided_by=record.decided_by,
                outcome=record.outcome,
                time=record.time,
                decision_id=record.decision_id,
                site=self.site.name,
                cell=decision_context(self.cell_context, blocked),
            )
        self.budget.record(record)
        self.bus.emit(StepRecorded(record))
        return record
