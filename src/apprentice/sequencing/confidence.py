"""Confident supervision (``--approval confident``), in the manner of Confidence-Based
Autonomy (Chernova & Veloso, the paper's ref. [70]).

A supervisor switches it on and sets a threshold. Every proposal has a confidence
from its evidence (:func:`apprentice.knowledge.improved.confidence_of`: count,
failures, agreement among co-workers, exact vs generalised vs nearest, distance).
At or above the threshold the proposal *and then its motion plan* are approved by
the policy; below it a person is asked, for both. A demonstration always waits
for a person.

Evidence knows where it was earned: every decision is recorded with its cell
context (``sequencing/cell_context.py``). A proposal is auto-approved only when
its action was executed successfully under the matched SDA *in this cell
context*; knowledge from another cell (another arrangement of devices) is
proposed, but asked of a person until it has been confirmed here.

Irreversible primitives (Nail, Screw, Cut, Drill, Caulk, Paint, any primitive
registered ``irreversible``) are never executed without a person unless the
supervisor gave a *standing approval* for that primitive (``--standing Nail``);
a standing approval is withdrawn at the first failure of that primitive, and
applies only where the session found the step's preconditions held (a refused
or blocked step always goes to a person, whatever this policy says).

Safety rule (the session's): no motion primitive executes without an approval -
here a person's, or this policy's, which only approves plans of proposals it
approved itself.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from apprentice.knowledge.improved import confidence_of
from apprentice.primitives.base import Action
from apprentice.primitives.registry import Registry, default_registry
from apprentice.sequencing.cell_context import decision_context
from apprentice.sequencing.events import (
    DecisionCancelled,
    DecisionRequested,
    PlanProposed,
    StepRecorded,
)

if TYPE_CHECKING:
    from apprentice.sequencing.session import PendingDecision, Session

#: Default supervisor threshold: exact knowledge executed successfully three times
#: (0.75), or more often with some disagreement; one or two examples are not enough.
DEFAULT_THRESHOLD = 0.75

APPROVAL_MODES: tuple[str, ...] = ("ask", "confident")


@dataclass
class ConfidentApproval:
    """Auto-approve proposals (and their plans) whose confidence reaches ``threshold``."""

    supervisor: str
    threshold: float = DEFAULT_THRESHOLD
    standing: Iterable[str] = ()
    registry: Registry | None = None
    #: Standing approvals withdrawn after a failure: (primitive, step, message).
    withdrawn: list[tuple[str, int, str]] = field(default_factory=list)
    #: Audit of the policy's own approvals: (decision id, kind, primitive, confidence).
    approvals: list[tuple[int, str, str, float]] = field(default_factory=list)
    #: The cell context approvals are for (set by :meth:`attach` from the session).
    cell: str = ""
    #: Successful executions per (decision context, session, SDA key, action) in
    #: :attr:`cell` (the context adds the options the scene refused at the decision).
    confirmed: dict[tuple[str, str, str, str], int] = field(default_factory=dict)
    name: str = field(default="", init=False)
    _active: set[str] = field(default_factory=set, init=False)
    _approved: tuple[str, str, str, str, float] | None = field(default=None, init=False)
    #: The refused options of the latest decision per (session, SDA key), for its record.
    _blocked: dict[tuple[str, str], tuple[str, ...]] = field(default_factory=dict, init=False)

    def __post_init__(self) -> None:
        if not self.supervisor:
            raise ValueError("a supervisor must be named to switch confident approval on")
        if not 0.0 <= self.threshold <= 1.0:
            raise ValueError(f"threshold {self.threshold} is not in [0, 1]")
        registry = self.registry or default_registry()
        self.registry = registry
        active = set()
        for name in self.standing:
            primitive = registry.primitive(name)  # unknown names raise, listing valid ones
            if not primitive.irreversible:
                raise ValueError(
                    f"{name} is not irreversible: a standing approval is only for "
                    "irreversible primitives (the others follow the threshold)"
                )
            active.add(name)
        self._active = active
        self.standing = tuple(sorted(active))
        self.name = f"confident>={self.threshold:g} by {self.supervisor}"

    @property
    def active_standing(self) -> frozenset[str]:
        return frozenset(self._active)

    def attach(self, session: Session) -> Callable[[], None]:
        """Learn the session's cell context and what was confirmed in it (from the
        knowledge base's provenance), and watch its steps: a success confirms, a
        failure withdraws a standing approval."""
        if session.cell_context != self.cell:
            self.cell = session.cell_context
            self.confirmed = {}
            prefix = self.cell + "|"
            for line in session.kb.store.provenance():
                if line.outcome == "ok" and line.cell.startswith(prefix):
                    where = (line.cell, line.session, line.sda, line.action)
                    self.confirmed[where] = self.confirmed.get(where, 0) + 1
        self._blocked = {}
        return session.subscribe(self)

    def confirmed_here(self, context: str, session: str, key: str, action: str) -> bool:
        """Whether ``action`` succeeded under ``key`` in this decision context."""
        return self.confirmed.get((context, session, key, action), 0) > 0

    def __call__(self, event: object) -> None:
        if isinstance(event, DecisionRequested):
            decision = event.decision
            if decision.kind == "choose":
                self._blocked[(decision.session, decision.sda.key)] = tuple(decision.blocked)
            return
        if not isinstance(event, StepRecorded):
            return
        record = event.record
        if record.decided_by == "default":
            return
        if record.success:
            blocked = self._blocked.get((record.session, record.sda), ())
            context = decision_context(self.cell, blocked)
            where = (context, record.session, record.sda, record.primitive)
            self.confirmed[where] = self.confirmed.get(where, 0) + 1
            return
        try:
            primitive = Action.parse(record.primitive).primitive
        except ValueError:
            return
        if primitive in self._active:
            self._active.discard(primitive)
            why = f"{record.outcome}: {record.message}" if record.message else record.outcome
            self.withdrawn.append((primitive, record.step, why))

    def _irreversible(self, action: str) -> bool:
        assert self.registry is not None
        name = Action.parse(action).primitive
        return self.registry.has_primitive(name) and self.registry.primitive(name).irreversible

    def needs_person(self, decision: PendingDecision) -> bool:
        if decision.kind == "choose":
            self._approved = None
            proposal = decision.proposal
            if proposal is None:
                return True
            value = confidence_of(proposal.evidence, proposal.action)
            if value < self.threshold:
                return True
            # The matched key is the SDA's own for an exact match; a generalised or nearest
            # one must have been confirmed under the key it was matched on.
            evidence = proposal.evidence
            where = evidence.matched_session or decision.session
            context = decision_context(self.cell, decision.blocked)
            if not self.confirmed_here(context, where, evidence.matched, proposal.action):
                return True  # earned in another cell, or never here: a person confirms it
            self._approved = (
                decision.workpiece,
                decision.session,
                decision.sda.key,
                proposal.action,
                value,
            )
            self.approvals.append((decision.id, "choose", proposal.action, value))
            return False
        if decision.kind == "plan":
            approved, self._approved = self._approved, None
            if approved is None or decision.decided_by != "learned":
                return True
            workpiece, session, key, chosen, value = approved
            if (workpiece, session, key, chosen) != (
                decision.workpiece,
                decision.session,
                decision.sda.key,
                decision.chosen,
            ):
                return True
            irreversible = decision.irreversible or self._irreversible(chosen)
            if irreversible and Action.parse(chosen).primitive not in self._active:
                return True
            self.approvals.append((decision.id, "plan", chosen, value))
            return False
        return True


@dataclass
class SupervisionCounter:
    """Counts irreversible executions that no person approved (``auto_irreversible``)."""

    registry: Registry | None = None
    auto_irreversible: int = 0
    #: Primitives whose plans were shown since the last step: a step of one of them is
    #: an execution (a step without a plan is a planning error or a reasoning primitive).
    _planned: list[str] = field(default_factory=list, init=False)

    def __call__(self, event: object) -> None:
        if isinstance(event, PlanProposed):
            self._planned.append(event.plan.request.primitive)
            return
        if isinstance(event, DecisionCancelled):
            self._planned.clear()
            return
        if not isinstance(event, StepRecorded):
            return
        record = event.record
        planned = set(self._planned)
        self._planned.clear()
        if record.decided_by == "default":
            return
        registry = self.registry or default_registry()
        try:
            name = Action.parse(record.primitive).primitive
        except ValueError:
            return
        if name not in planned:
            return
        if not registry.has_primitive(name) or not registry.primitive(name).irreversible:
            return
        approver = str(record.parameters.get("plan_approved_by") or record.by)
        if approver.startswith("policy:"):
            self.auto_irreversible += 1
