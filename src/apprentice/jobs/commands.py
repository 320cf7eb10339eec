"""What ``simulate``, ``resume`` and ``replay`` do, given their :class:`JobOptions`.

Every input is read and validated before a knowledge base is opened, so a bad file
never changes an existing KB (exit 2). ``simulate`` is journaled (every step durable,
see :mod:`apprentice.jobs.journal`) or runs as one KB transaction; ``resume`` goes on
from a journal after any stop; ``replay`` answers from an earlier run's log exactly
once (its decision ids), all or nothing, or goes on where the log ends.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import yaml

from apprentice.errors import InputError
from apprentice.errors.secrets import is_url
from apprentice.inputs.checks import (
    check_distinct,
    check_kb_path,
    check_log_path,
)
from apprentice.inputs.files import read_input_text
from apprentice.jobs.options import JobOptions
from apprentice.jobs.rollback import restore_on_refusal
from apprentice.jobs.run import JobResult
from apprentice.sequencing.log import read_log
from apprentice.sequencing.teacher import Teacher, load_teacher
from apprentice.site.file import load_site
from apprentice.site.model import Site
from apprentice.site.reach import check_sites_runnable

__all__ = ["replay", "resume", "simulate"]


def _observers(log_path: str | None, total: int) -> tuple[list[Callable[[object], None]], Any]:
    from apprentice.jobs.run import Progress
    from apprentice.sequencing.log import JsonlLog

    observers: list[Callable[[object], None]] = []
    log = None
    if log_path:
        try:
            log = JsonlLog(log_path)
        except OSError as exc:
            raise InputError(f"cannot write the log ({exc.strerror})", file=log_path) from None
        observers.append(log)
    observers.append(Progress(total))
    return observers, log


def _load_sites(paths: Sequence[str]) -> list[Site]:
    sites = [load_site(path) for path in paths]
    check_sites_runnable(sites)  # every pose within reach of the arm that goes there
    return sites


# -- simulate ---------------------------------------------------------------------------
def simulate(options: JobOptions) -> JobResult:
    """Run ``options.sites`` with the simulated co-worker of ``options.teacher``."""
    from apprentice.sequencing.teacher_check import check_teacher_covers

    if options.teacher is None:
        raise InputError("simulate needs a teacher file", field="--teacher")
    # Validate everything before the knowledge base is touched. No output is an input.
    check_distinct(
        {
            "--journal": options.journal,
            "--kb": options.kb,
            "--cache": options.cache,
            "--log": options.log,
        },
        {
            "--teacher": options.teacher,
            **{f"SITE {n}": path for n, path in enumerate(options.sites, start=1)},
        },
    )
    sites = [load_site(path) for path in options.sites]
    teacher = load_teacher(options.teacher)
    check_sites_runnable(sites)
    check_teacher_covers(teacher, sites)  # an incomplete teacher is refused up front
    check_log_path(options.log)
    if options.sensing:  # the MuJoCo twin's pose sensing (truth | markers)
        os.environ["APPRENTICE_SENSING"] = options.sensing
    check_kb_path(options.kb)
    check_kb_path(options.cache)
    check_storable(sites, options.kb)
    # Journaled (durable steps) or one KB transaction. Without a journal, a run refused
    # at run time also leaves the log as it was.
    journaled = bool(options.journal)
    with restore_on_refusal(None if journaled else options.kb, None if journaled else options.log):
        return run_simulate(options, sites, teacher)


def run_simulate(options: JobOptions, sites: Sequence[Site], teacher: Teacher) -> JobResult:
    """Run a validated ``simulate``: journaled (durable steps) or as one KB transaction."""
    from apprentice.jobs.journal import Journal
    from apprentice.jobs.run import run_site
    from apprentice.jobs.runner import DecisionIds, atomic_kb, run_journaled_job
    from apprentice.knowledge.kb import open_kb

    policy, approval = options.proposal_policy(), options.approval_policy()
    kb_path = options.kb
    created = _creates(kb_path)
    observers, log = _observers(options.log, sum(len(s.targets) for s in sites))
    try:
        kb = open_kb(kb_path, cache=options.cache)
    except BaseException:
        if log is not None:
            log.close()
        raise
    journal = None
    if options.journal:
        try:
            journal = Journal.create(
                options.journal,
                command="simulate",
                sites=list(options.sites),
                kb=kb_path,
                twin=options.twin,
                log=options.log,
                teacher=options.teacher,
                cache=options.cache,
                robot=options.robot,
            ).lock()
            journal.set_meta("policy_flags", json.dumps(options.policy_flags()))
        except BaseException:
            kb.close()
            if log is not None:
                log.close()
            if created:  # refused before any step: leave no KB behind either
                for suffix in ("", "-wal", "-shm"):
                    Path(str(kb_path) + suffix).unlink(missing_ok=True)
            raise
    result = JobResult()
    try:
        if journal is not None:
            result = run_journaled_job(
                sites,
                teacher,
                kb,
                journal,
                twin=options.twin,
                observers=observers,
                proposal_policy=policy,
                approval_policy=approval,
                robot=options.robot,
            )
        else:
            ids = DecisionIds()
            with atomic_kb(kb, created):
                for site in sites:
                    run_site(
                        site,
                        teacher,
                        kb,
                        twin=options.twin,
                        observers=observers,
                        result=result,
                        journal=ids,
                        proposal_policy=policy,
                        approval_policy=approval,
                        robot=options.robot,
                    )
    finally:
        if log is not None:
            log.close()
        kb.close()
        if journal is not None:
            journal.close()
    return result


# -- resume -----------------------------------------------------------------------------
def resume(
    journal_path: str,
    *,
    teacher: str | None = None,
    kb: str | None = None,
    robot: str | None = None,
    retry: bool = False,
) -> JobResult:
    """Go on with the job of ``journal_path`` after any stop (``teacher`` replaces the
    journaled teacher file, e.g. one that ran out of steps, corrected).

    ``kb`` names the journaled knowledge base again, e.g. with the password the journal
    never keeps (it must be the same database); ``robot`` replaces the journaled robot
    name for the steps still to come. ``retry``: the cause of a fault stop was fixed; the
    failure watch starts afresh (and a simulated cell's injected faults are repaired)
    from the last committed step."""
    from apprentice.jobs.journal import Journal
    from apprentice.jobs.runner import (
        check_resumable,
        mark_retry,
        repair_log,
        run_journaled_job,
    )
    from apprentice.knowledge.kb import open_kb
    from apprentice.sequencing.teacher import teacher_from_mapping

    journal = Journal.open(journal_path).lock()
    try:
        check_resumable(journal)
        spec = journal.spec
        sites = _load_sites(journal.check_sites())
        if teacher:
            loaded = load_teacher(teacher)
            text = read_input_text(teacher, "teacher")
        else:
            assert spec.teacher_text is not None
            try:
                data = yaml.safe_load(spec.teacher_text)
            except yaml.YAMLError as exc:
                raise InputError(f"not valid YAML ({exc})", file=spec.teacher) from None
            loaded = teacher_from_mapping(data, file=spec.teacher or "teacher")
            text = None
        kb_url = _resumed_kb(spec.kb, kb, journal_path)
        if spec.kb is not None and not is_url(spec.kb) and not Path(spec.kb).parent.exists():
            raise InputError("the job's knowledge base folder is gone", file=spec.kb)
        if spec.cache is not None and not Path(spec.cache).parent.exists():
            raise InputError("the job's knowledge base cache folder is gone", file=spec.cache)
        if spec.log is not None:
            repair_log(spec.log, journal.steps(), int(journal.meta("log_offset", 0)))
        if retry:
            mark_retry(journal)
        if text is not None:  # every input checked: now the journal may change
            assert teacher is not None
            journal.set_meta("teacher", str(Path(teacher).resolve()))
            journal.set_meta("teacher_text", text)
        if robot is not None:
            journal.set_meta("robot", robot)
        flags = json.loads(journal.meta("policy_flags", "{}") or "{}")
        options = JobOptions(twin=spec.twin, kb=spec.kb, log=spec.log).with_policy_flags(flags)
        policy, approval = options.proposal_policy(), options.approval_policy()
        knowledge = open_kb(kb_url, cache=spec.cache)
        observers, log = _observers(spec.log, sum(len(s.targets) for s in sites))
        try:
            return run_journaled_job(
                sites,
                loaded,
                knowledge,
                journal,
                twin=spec.twin,
                observers=observers,
                proposal_policy=policy,
                approval_policy=approval,
                robot=robot or spec.robot,
            )
        finally:
            if log is not None:
                log.close()
            knowledge.close()
    finally:
        journal.close()


def check_storable(sites: Sequence[Site], kb: str | None) -> None:
    """Text a fleet database cannot store is bad input before anything runs: PostgreSQL's
    text holds no NUL character, and a site's name goes into every provenance line."""
    if not is_url(kb):
        return
    for site in sites:
        if "\x00" in site.name:
            raise InputError(
                "the site name holds a NUL character, which PostgreSQL cannot store",
                file=str(site.source),
                field="name",
            )


def _creates(kb: str | None) -> bool:
    """Whether opening ``kb`` creates a SQLite file (a URL or memory creates none)."""
    return kb is not None and kb != ":memory:" and not is_url(kb) and not Path(kb).exists()


def _resumed_kb(journaled: str | None, given: str | None, journal: str) -> str | None:
    """The KB location a resumed job opens: the journaled one, or ``given`` (``resume
    --kb``), which must name the same KB; only its password may be new."""
    if given is None:
        return journaled
    from apprentice.jobs.journal import kb_location

    if journaled is None or kb_location(given) != journaled:
        raise InputError(
            f"this job's knowledge base is {journaled or 'in memory'}, not {kb_location(given)}",
            file=journal,
            field="kb",
        )
    return given


# -- replay -----------------------------------------------------------------------------
def replay(options: JobOptions, log_path: str, *, go_on: bool = False) -> JobResult:
    """Re-run ``options.sites`` from the decision log ``log_path``: exactly once (the
    log's decision ids), all or nothing; with ``go_on`` (``replay --resume``) the
    simulated co-worker of ``options.teacher`` goes on where the log ends."""
    from apprentice.jobs.runner import LogDecisionIds, atomic_kb, replay_sites
    from apprentice.knowledge.kb import open_kb

    sites = _load_sites(options.sites)
    check_kb_path(options.kb)
    check_kb_path(options.cache)
    check_storable(sites, options.kb)
    lines = read_log(log_path)
    teacher = None
    if go_on:
        if not options.teacher:
            raise InputError(
                "--resume goes on with a simulated co-worker where the log ends: give --teacher",
                field="--teacher",
            )
        teacher = load_teacher(options.teacher)
    policy = options.proposal_policy()
    created = _creates(options.kb)
    kb = open_kb(options.kb, cache=options.cache)
    result = JobResult()
    try:
        with atomic_kb(kb, created):
            replay_sites(
                sites,
                lines,
                kb,
                twin=options.twin,
                result=result,
                source=log_path,
                ids=LogDecisionIds(lines),
                teacher=teacher,
                proposal_policy=policy,
                robot=options.robot,
            )
    finally:
        kb.close()
    return result
