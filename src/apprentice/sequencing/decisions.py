"""The values a session shows and records: the pending decision, the step record, the journal.

:class:`PendingDecision` is what the session waits for, :class:`StepRecord` one
step it took (one log line), :class:`StepJournal` where it makes its steps durable.
The approval policies and the events speak of these values; the session builds them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Literal, Protocol

from apprentice.knowledge.policy import Proposal
from apprentice.scene.fastinit import fast_init
from apprentice.scene.sda import SDA
from apprentice.twin.base import Plan

DecisionKind = Literal["target", "choose", "plan"]
DecidedBy = Literal["default", "learned", "demonstrated"]


def _frozen(data: Mapping[str, Any] | None = None) -> Mapping[str, Any]:
    return MappingProxyType(dict(data or {}))


#: The empty parameters / data of most values: immutable, so one serves them all.
_EMPTY: Mapping[str, Any] = MappingProxyType({})


def _empty() -> Mapping[str, Any]:
    return _EMPTY


@fast_init
@dataclass(frozen=True, slots=True)
class PendingDecision:
    """What the session waits for. ``id`` identifies it for conflict detection.

    ``blocked`` maps each option whose preconditions fail in the sensed scene to the
    failed condition in plain words (choosing it is refused). ``refusal``, when set, is
    why this decision waits for a person whatever the approval policy: the proposal or
    a default transition was refused by a precondition, an execution was refused just
    before it ran, or the job's failure budget is spent. A front end shows it as is.
    """

    id: int
    kind: DecisionKind
    site: str
    workpiece: str
    layer: str
    session: str
    sda: SDA
    proposal: Proposal | None
    options: tuple[str, ...]
    plan: Plan | None = None
    chosen: str | None = None
    decided_by: DecidedBy | None = None
    irreversible: bool = False
    instance: str | None = None
    method: str | None = None
    parameters: Mapping[str, Any] = field(default_factory=_empty)
    blocked: Mapping[str, str] = field(default_factory=_empty)
    refusal: str | None = None

    def to_json(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "kind": self.kind,
            "site": self.site,
            "workpiece": self.workpiece,
            "layer": self.layer,
            "session": self.session,
            "sda": self.sda.to_json(),
            "sda_key": self.sda.key,
            "proposal": None
            if self.proposal is None
            else {
                "primitive": self.proposal.action,
                "evidence": self.proposal.evidence.to_json(),
            },
            "options": list(self.options),
            "chosen": self.chosen,
            "decided_by": self.decided_by,
            "irreversible": self.irreversible,
            "instance": self.instance,
            "method": self.method,
            "parameters": dict(self.parameters),
            "blocked": dict(self.blocked),
            "refusal": self.refusal,
            "plan": None
            if self.plan is None
            else {
                **self.plan.summary(),
                "tool_path": [p.as_list() for p in self.plan.tool_path],
                "times": list(self.plan.times),
                "joint_names": list(self.plan.joint_names),
                "joint_trajectory": [list(q) for q in self.plan.joint_trajectory],
            },
        }


@fast_init
@dataclass(frozen=True, slots=True)
class StepRecord:
    """One step: a default transition or an executed decision (one log line)."""

    step: int
    site: str
    workpiece: str
    layer: str
    session: str
    sda: str
    sda_cells: Any
    decided_by: DecidedBy
    proposal: str | None
    primitive: str
    parameters: Mapping[str, Any]
    outcome: str
    success: bool
    rejected: bool
    by: str
    time: str
    message: str = ""
    #: The decision id the KB counts this step under ("" for default transitions or
    #: when the session was given no journal): recording it again counts nothing.
    decision_id: str = ""
    #: The proposal's evidence (why the robot proposed it), None without a proposal.
    explanation: Mapping[str, Any] | None = None

    def to_log(self) -> dict[str, Any]:
        line: dict[str, Any] = {
            "step": self.step,
            "site": self.site,
            "workpiece": self.workpiece,
            "layer": self.layer,
            "session": self.session,
            "sda": self.sda,
            "sda_cells": self.sda_cells,
            "decided_by": self.decided_by,
            "proposal": self.proposal,
            "primitive": self.primitive,
            "parameters": dict(self.parameters),
            "outcome": self.outcome,
            "success": self.success,
            "rejected": self.rejected,
            "by": self.by,
            "time": self.time,
            "message": self.message,
        }
        if self.decision_id:
            line["decision_id"] = self.decision_id
        if self.explanation is not None:
            line["explanation"] = dict(self.explanation)
        return line


class StepJournal(Protocol):
    """Where a session makes its steps durable before anyone sees them (apprentice.jobs).

    ``decision_id(step)`` names the decision a step number is counted under;
    ``commit(record)`` stores the step and returns the record to acknowledge: the same
    one, or, while a job is being restored, the record the journal already holds.
    """

    def decision_id(self, step: int) -> str: ...

    def commit(self, record: StepRecord) -> StepRecord: ...
