"""Approval policies: which decisions need a person.

Safety rule: no motion primitive executes without an approval, a person's or
that of a policy a supervisor switched on. The default asks for everything.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from apprentice.sequencing.decisions import PendingDecision


class ApprovalPolicy(Protocol):
    name: str

    def needs_person(self, decision: PendingDecision) -> bool:
        """True when a person must approve this proposal or plan."""
        ...


class AskEveryStep:
    """The paper's setting and the default: a person approves every step and every plan."""

    name = "ask-every-step"

    def needs_person(self, decision: PendingDecision) -> bool:
        return True


class SupervisorAutoApproval:
    """Auto-approve learned proposals and their plans, switched on by a named supervisor.

    Irreversible primitives (Nail, Cut, ...) still need a person unless
    ``include_irreversible`` is set; fuzzy matches always need a person.
    """

    def __init__(
        self, supervisor: str, *, include_irreversible: bool = False, min_count: int = 1
    ) -> None:
        if not supervisor:
            raise ValueError("a supervisor must be named to switch auto-approval on")
        self.supervisor = supervisor
        self.include_irreversible = include_irreversible
        self.min_count = min_count
        self.name = f"auto-approval by {supervisor}"

    def needs_person(self, decision: PendingDecision) -> bool:
        if decision.irreversible and not self.include_irreversible:
            return True
        if decision.kind == "plan":
            return decision.decided_by != "learned"
        proposal = decision.proposal
        if proposal is None or proposal.evidence.match != "exact":
            return True
        return proposal.evidence.counts.get(proposal.action, 0) < self.min_count
