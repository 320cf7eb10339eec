"""Running whole jobs with the simulated co-worker (what `simulate` and `reproduce` do).

This is an edge module: it picks a twin backend and wires observers; the
session itself stays unaware of both.
"""

from __future__ import annotations

import random
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, TextIO

from apprentice.errors import ExecutionFault, InputError
from apprentice.jobs.options import default_robot
from apprentice.knowledge.kb import KnowledgeBase
from apprentice.knowledge.policy import ProposalPolicy
from apprentice.primitives.registry import Registry
from apprentice.sequencing.approval import ApprovalPolicy
from apprentice.sequencing.confidence import SupervisionCounter
from apprentice.sequencing.events import Handler, StepRecorded, WorkpieceFinished
from apprentice.sequencing.metrics import MetricsCollector
from apprentice.sequencing.session import Session, StepJournal
from apprentice.sequencing.teacher import SimulatedCoworker, Teacher
from apprentice.site.model import Site
from apprentice.twin import make_twin
from apprentice.twin.base import Twin


def check_budget(session: Session, site: Site) -> None:
    """End the job in one line (exit 1) once the session's failure watch is spent.

    The watch (``sequencing/watch.py``) sees every step, asked or not; a spent budget
    makes the session hand every decision to a person, and here, where the person is
    simulated, the job stops instead. With a journal the steps so far are committed
    and ``apprentice resume`` goes on from them.
    """
    spent = session.budget.spent
    if spent is None:
        return
    kind, sentence = spent
    raise ExecutionFault(kind, f"{site.source}: {sentence}", {"site": site.name})


@dataclass
class JobResult:
    metrics: MetricsCollector = field(default_factory=MetricsCollector)
    steps: int = 0
    #: Decisions that waited for a person (choose, plan, target), over all sites.
    asked: int = 0
    supervision: SupervisionCounter = field(default_factory=SupervisionCounter)

    def report(self, *, supervision: bool = False) -> dict[str, Any]:
        """The ``--json`` shape; with ``supervision`` the total gains ``asked`` and
        ``auto_irreversible`` (what simulate, replay and reproduce print)."""
        report = self.metrics.report()
        if not supervision:
            return report
        report["total"] = {
            **report["total"],
            "asked": self.asked,
            "auto_irreversible": self.supervision.auto_irreversible,
        }
        return report


class Progress:
    """A one-line progress display on a terminal (stderr) for long runs."""

    def __init__(self, total: int, stream: TextIO | None = None, every: int = 25) -> None:
        self.total = total
        self.stream = stream or sys.stderr
        self.every = every
        self.done = 0
        self.steps = 0
        self.enabled = self.stream.isatty() and total >= every

    def __call__(self, event: object) -> None:
        if isinstance(event, StepRecorded):
            self.steps += 1
        elif isinstance(event, WorkpieceFinished):
            self.done += 1
            if self.enabled and (self.done % self.every == 0 or self.done == self.total):
                percent = 100.0 * self.done / max(self.total, 1)
                self.stream.write(
                    f"\r  {self.done}/{self.total} workpieces ({percent:5.1f} %), "
                    f"{self.steps} steps"
                )
                if self.done == self.total:
                    self.stream.write("\n")
                self.stream.flush()


def run_site(
    site: Site,
    teacher: Teacher,
    kb: KnowledgeBase,
    *,
    twin: Twin | str | None = None,
    registry: Registry | None = None,
    observers: Sequence[Handler] = (),
    approval_policy: ApprovalPolicy | None = None,
    result: JobResult | None = None,
    robot: str | None = None,
    journal: StepJournal | None = None,
    proposal_policy: ProposalPolicy | None = None,
) -> JobResult:
    """Run every target workpiece of ``site`` with the simulated co-worker."""
    result = result or JobResult()
    backend = twin if isinstance(twin, Twin) else make_twin(twin)
    session = Session(
        site,
        kb,
        backend,
        registry=registry,
        proposal_policy=proposal_policy,
        approval_policy=approval_policy,
        rng=random.Random(site.simulation.seed),
        robot=default_robot(site, robot),
        step_offset=result.steps,
        journal=journal,
    )
    session.subscribe(result.metrics)
    session.subscribe(result.supervision)
    for policy in (proposal_policy, approval_policy):
        attach = getattr(policy, "attach", None)
        if callable(attach):
            attach(session)  # improved learning follows the steps; confident approval too
    for observer in observers:
        session.subscribe(observer)
    twin_observer = getattr(backend, "session_observer", None)  # the ROS 2 decision topic
    if twin_observer is not None:
        session.subscribe(twin_observer)
    coworker = SimulatedCoworker(teacher, registry).attach(session)
    try:
        session.setup()  # inside: a cell that never answers still gets its node closed
        while (decision := session.pending) is not None:
            check_budget(session, site)
            result.asked += 1  # the approval policy left this decision to a person
            coworker.respond(decision)
    finally:
        result.steps = session.steps
        backend.close()
    return result


def run_job(
    sites: Sequence[Site],
    teacher: Teacher,
    kb: KnowledgeBase,
    *,
    twin: str | None = None,
    observers: Sequence[Handler] = (),
    registry: Registry | None = None,
    twin_factory: Callable[[], Twin] | None = None,
    proposal_policy: ProposalPolicy | None = None,
    approval_policy: ApprovalPolicy | None = None,
) -> JobResult:
    """Run the sites one after another on one shared knowledge base."""
    result = JobResult()
    for site in sites:
        backend: Twin | str | None = twin_factory() if twin_factory else twin
        run_site(
            site,
            teacher,
            kb,
            twin=backend,
            observers=observers,
            registry=registry,
            result=result,
            proposal_policy=proposal_policy,
            approval_policy=approval_policy,
        )
    return result


class ReplayCoworker:
    """Answers a session's decisions from an earlier run's log, line by line.

    Default transitions are skipped (the session makes them itself); each other
    line says who decided, what was proposed and what was chosen. A session
    that reaches a different SDA than the log says is reported, not guessed.
    """

    def __init__(self, lines: Sequence[dict[str, Any]], source: str) -> None:
        self._lines = [line for line in lines if line.get("decided_by") != "default"]
        self._position = 0
        self.source = source

    @property
    def remaining(self) -> list[dict[str, Any]]:
        return self._lines[self._position :]

    def respond(self, session: Session) -> None:

        decision = session.pending
        assert decision is not None
        if decision.kind in ("plan", "target"):
            session.approve(by="replay", decision=decision.id)
            return
        if self._position >= len(self._lines):
            raise InputError(f"the log ends before {decision.workpiece} is done", file=self.source)
        line = self._lines[self._position]
        self._position += 1
        if line.get("sda") != decision.sda.key or line.get("workpiece") != decision.workpiece:
            raise InputError(
                f"the run diverged from the log at line {self._position}: log has "
                f"{line.get('workpiece')} {line.get('sda')}, the session is at "
                f"{decision.workpiece} {decision.sda.key}",
                file=self.source,
                component=str(line.get("workpiece")),
                field="sda",
            )
        by = str(line.get("by") or "replay")
        primitive = str(line["primitive"])
        parameters = line.get("parameters") or {}
        chosen = (
            {"component": parameters["component"]}
            if (
                isinstance(parameters, dict)
                and parameters.get("role") == "material"
                and "component" in parameters
            )
            else None
        )
        if (
            line.get("decided_by") == "learned"
            and decision.proposal is not None
            and decision.proposal.action == primitive
        ):
            session.approve(by=by, decision=decision.id)
        else:
            session.demonstrate(primitive, by=by, decision=decision.id, parameters=chosen)
