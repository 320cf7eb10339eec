"""Running, resuming and replaying jobs durably (what `simulate --journal`, `resume`
and `replay` do).

Semantics (README, "Durable jobs"):

* with a journal every committed step is durable: a stop of any kind (Ctrl-C,
  ``kill -9``, a power cut, a teacher that runs out of steps) leaves the journal
  and the KB agreeing on the steps so far, and ``apprentice resume`` goes on;
* without a journal a run on a SQLite KB is one transaction: it commits at the
  end, and any failure rolls it back (the KB file is byte-identical to before,
  and a KB the run created is removed again).
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import sqlite3
import uuid
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from apprentice.errors import ApprenticeError, ExecutionFault
from apprentice.jobs.journal import (
    Journal,
    JournalError,
    record_from_line,
    restore,
)
from apprentice.jobs.options import default_robot
from apprentice.jobs.run import JobResult, check_budget
from apprentice.knowledge.kb import KnowledgeBase
from apprentice.knowledge.policy import ProposalPolicy
from apprentice.knowledge.sqlite import SQLiteStore
from apprentice.sequencing.approval import ApprovalPolicy
from apprentice.sequencing.events import Handler, StepRecorded
from apprentice.sequencing.session import Session, StepRecord
from apprentice.sequencing.teacher import SimulatedCoworker, Teacher
from apprentice.site.model import Site
from apprentice.twin import make_twin
from apprentice.twin.base import Twin
from apprentice.twin.world import FaultBudget, WorldState


class DecisionIds:
    """Decision ids without a journal: ``<job>:<step>``, acknowledged as made."""

    def __init__(self, job_id: str | None = None) -> None:
        self.job_id = job_id or uuid.uuid4().hex[:16]

    def decision_id(self, step: int) -> str:
        return f"{self.job_id}:{step}"

    def commit(self, record: StepRecord) -> StepRecord:
        return record


class LogDecisionIds:
    """A replay's decision ids: the ones its log lines carry, by step number; steps
    past the log (``replay --resume``) go on with the log's job id."""

    def __init__(self, lines: Sequence[dict[str, Any]]) -> None:
        self._ids = {
            int(line["step"]): str(line["decision_id"])
            for line in lines
            if line.get("decision_id") and isinstance(line.get("step"), int)
        }
        last = self._ids[max(self._ids)] if self._ids else ""
        self._job = last.rpartition(":")[0]

    def decision_id(self, step: int) -> str:
        known = self._ids.get(step)
        if known is not None:
            return known
        return f"{self._job}:{step}" if self._job else ""

    def commit(self, record: StepRecord) -> StepRecord:
        return record


# -- the KB as one transaction -----------------------------------------------------
@contextlib.contextmanager
def atomic_kb(kb: KnowledgeBase, created: bool) -> Iterator[None]:
    """Everything recorded inside is committed at the end or not at all.

    ``created``: the KB file did not exist before this run; on failure it is removed.
    """
    store = kb.store
    if not isinstance(store, SQLiteStore):
        yield  # a memory KB: nothing outlives the process anyway
        return
    try:
        store.begin()
    except sqlite3.OperationalError as exc:
        raise ApprenticeError(
            f"{kb.location}: the knowledge base is busy ({exc}): another process writes it"
        ) from None
    try:
        yield
    except BaseException:
        store.rollback()
        if created:
            path = Path(kb.location)
            kb.close()
            for suffix in ("", "-wal", "-shm"):
                with contextlib.suppress(FileNotFoundError):
                    Path(str(path) + suffix).unlink()
        raise
    store.commit()


# -- the log ------------------------------------------------------------------------
def repair_log(path: str | Path, lines: Sequence[dict[str, Any]], offset: int = 0) -> None:
    """Make the JSON Lines log hold exactly the journaled steps (in order) after the
    ``offset`` bytes it held before the job began.

    A ``kill -9`` can leave the log one acknowledged step short (the line was not
    written yet) or end in a torn line; both are put right from the journal.
    """
    p = Path(path)
    head = b""
    if offset and p.is_file():
        with p.open("rb") as handle:
            head = handle.read(offset)
    text = "".join(json.dumps(_log_line(line), separators=(",", ":")) + "\n" for line in lines)
    tmp = p.with_name(p.name + ".repair")
    with tmp.open("wb") as handle:
        handle.write(head + text.encode("utf-8"))
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, p)


def _log_line(line: dict[str, Any]) -> dict[str, Any]:
    return record_from_line(line).to_log()


class Acknowledge:
    """Forwards events to the acknowledging observers (log, progress) for new steps only:
    the steps a restore re-executes were acknowledged before the stop."""

    def __init__(self, observers: Sequence[Handler], restored_upto: int, *, open_: bool) -> None:
        self.observers = list(observers)
        self.restored_upto = restored_upto
        self.open = open_

    def __call__(self, event: object) -> None:
        if isinstance(event, StepRecorded):
            if event.record.step <= self.restored_upto:
                return
        elif not self.open:
            return
        for observer in self.observers:
            observer(event)


# -- retrying after a stop -------------------------------------------------------------
def retry_here(session: Session, twin: Twin) -> None:
    """The cause of a stop was fixed: the failure watch starts afresh and the simulated
    cell's remaining injected faults (``simulation.faults``) no longer fire."""
    session.budget.reset()
    try:
        world = getattr(twin, "world", None)
    except Exception:  # a backend without a world of its own (a ROS 2 cell)
        world = None
    if isinstance(world, WorldState):
        world.faults = FaultBudget()


class RetryPoints:
    """Applies :func:`retry_here` right after the journaled step a retry went on from."""

    def __init__(self, session: Session, twin: Twin, steps: Sequence[int], own: set[int]) -> None:
        self.session, self.twin = session, twin
        self.steps = {step for step in steps if step in own}

    def __call__(self, event: object) -> None:
        if isinstance(event, StepRecorded) and event.record.step in self.steps:
            retry_here(self.session, self.twin)


def mark_retry(journal: Journal) -> None:
    """``resume --retry``: record where the job goes on after its cause was fixed."""
    stopped = journal.meta("stopped")
    if not stopped:
        raise JournalError(
            f"{journal.path}: the job was not stopped by a fault (its failure watch); "
            "`apprentice resume` without --retry goes on"
        )
    retries = list(journal.meta("retries", []) or [])
    point = {"site": int(stopped["site"]), "step": journal.last_step()}
    if point not in retries:
        retries.append(point)
    journal.set_meta("retries", retries)
    journal.set_meta("stopped", None)


# -- running sites --------------------------------------------------------------------
def attach_policies(session: Session, *policies: object) -> None:
    """Improved learning and confident approval follow the session's steps."""
    for policy in policies:
        attach = getattr(policy, "attach", None)
        if callable(attach):
            attach(session)


def run_journaled_site(
    site: Site,
    index: int,
    teacher: Teacher,
    kb: KnowledgeBase,
    journal: Journal,
    result: JobResult,
    *,
    twin: Twin | str | None = None,
    observers: Sequence[Handler] = (),
    proposal_policy: ProposalPolicy | None = None,
    approval_policy: ApprovalPolicy | None = None,
    robot: str | None = None,
) -> None:
    """Run (or restore and go on with) one site of a journaled job."""
    finished = journal.finished_steps(index)
    if finished is not None:
        lines = journal.steps(index)
        ids = [str(line["decision_id"]) for line in lines if line.get("decision_id")]
        if all(kb.has_decision(decision) for decision in ids):
            # Done before the stop and all in the KB: its steps count in the report, its
            # twin is not rebuilt. (A KB that lost them, e.g. a memory KB, is restored below.)
            for line in lines:
                result.metrics(StepRecorded(record_from_line(line)))
            result.steps = finished
            result.asked += int(journal.meta(f"asked_{index}", 0) or 0)
            return
    sink = journal.site_journal(index)
    asked_before = result.asked
    backend = twin if isinstance(twin, Twin) else make_twin(twin)
    session = Session(
        site,
        kb,
        backend,
        rng=random.Random(site.simulation.seed),
        step_offset=result.steps,
        journal=sink,
        proposal_policy=proposal_policy,
        approval_policy=approval_policy,
        robot=default_robot(site, robot),
    )
    session.subscribe(sink.observe)
    session.subscribe(result.metrics)
    session.subscribe(result.supervision)
    attach_policies(session, proposal_policy, approval_policy)
    coworker = SimulatedCoworker(teacher).attach(session)
    gate = Acknowledge(observers, journal.last_step(), open_=not sink.restoring)
    session.subscribe(gate)
    # Where a `resume --retry` went on after the cause of a stop was fixed: there the
    # failure watch starts afresh and the simulated cell's injected faults are repaired,
    # at the same step on every later restore (so a kill -9 after a retry resumes to
    # the same job). Without a retry the watch counts on: a resumed job is the same job.
    retries = [int(r["step"]) for r in journal.meta("retries", []) or [] if r["site"] == index]
    own_steps = {int(line["step"]) for line in sink.pending_lines()}
    session.subscribe(RetryPoints(session, backend, retries, own_steps))
    try:
        session.setup()
        for step in retries:
            if step not in own_steps:  # retried before this site made a step
                retry_here(session, backend)
        result.asked += restore(session, sink)
        gate.open = True
        while (decision := session.pending) is not None:
            try:
                check_budget(session, site)
            except ExecutionFault as fault:
                journal.set_meta("stopped", {"site": index, "step": journal.last_step()})
                raise ExecutionFault(
                    fault.kind,
                    f"{fault.args[0].partition(': ')[2]}; once the cause is fixed, "
                    f"`apprentice resume {journal.path} --retry` goes on",
                    fault.data,
                ) from None
            result.asked += 1  # the approval policy left this decision to a person
            coworker.respond(decision)
        journal.set_meta(f"asked_{index}", result.asked - asked_before)
        journal.finish_site(index, session.steps)
    finally:
        result.steps = session.steps
        backend.close()


def run_journaled_job(
    sites: Sequence[Site],
    teacher: Teacher,
    kb: KnowledgeBase,
    journal: Journal,
    *,
    twin: str | None = None,
    observers: Sequence[Handler] = (),
    twin_factory: Callable[[], Twin] | None = None,
    proposal_policy: ProposalPolicy | None = None,
    approval_policy: ApprovalPolicy | None = None,
    robot: str | None = None,
) -> JobResult:
    result = JobResult()
    for index, site in enumerate(sites):
        backend: Twin | str | None = twin_factory() if twin_factory else twin
        run_journaled_site(
            site,
            index,
            teacher,
            kb,
            journal,
            result,
            twin=backend,
            observers=observers,
            proposal_policy=proposal_policy,
            approval_policy=approval_policy,
            robot=robot,
        )
    journal.set_meta("status", "finished")
    return result


def check_resumable(journal: Journal) -> None:
    spec = journal.spec
    if spec.command != "simulate":
        raise JournalError(
            f"{journal.path} is the journal of a served job: start "
            f"`apprentice serve {' '.join(spec.sites)} --kb {spec.kb} --journal {journal.path}` "
            "again to resume it"
        )
    if spec.teacher_text is None:
        raise JournalError(f"{journal.path}: the journal holds no teacher")


def replay_sites(
    sites: Sequence[Site],
    lines: Sequence[dict[str, Any]],
    kb: KnowledgeBase,
    *,
    twin: str | None,
    result: JobResult,
    source: str,
    ids: LogDecisionIds,
    teacher: Teacher | None = None,
    proposal_policy: ProposalPolicy | None = None,
    robot: str | None = None,
) -> None:
    """Re-run ``sites`` answering as the log says; with ``teacher``, go on where it ends."""
    from apprentice.jobs.run import ReplayCoworker

    remaining = list(lines)
    for site in sites:
        own = [line for line in remaining if line.get("site") in (None, site.name)]
        remaining = [line for line in remaining if line.get("site") not in (None, site.name)]
        backend = make_twin(twin)
        session = Session(
            site,
            kb,
            backend,
            rng=random.Random(site.simulation.seed),
            step_offset=result.steps,
            journal=ids,
            proposal_policy=proposal_policy,
            robot=default_robot(site, robot),
        )
        session.subscribe(result.metrics)
        attach_policies(session, proposal_policy, None)
        player = ReplayCoworker(own, source)
        coworker = SimulatedCoworker(teacher).attach(session) if teacher is not None else None
        live = False
        try:
            session.setup()
            while (decision := session.pending) is not None:
                result.asked += 1  # answered from the log or the teacher, as a person did
                if coworker is not None and not live:
                    live = decision.kind == "choose" and not player.remaining
                if live and coworker is not None:
                    check_budget(session, site)
                    coworker.respond(decision)
                else:
                    player.respond(session)
        finally:
            result.steps = session.steps
            backend.close()
