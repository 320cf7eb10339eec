"""`simulate --journal`, `apprentice resume` and exactly-once `replay` (CLI edge).

``register(subparsers)`` adds ``resume``; ``run_simulate`` and ``run_replay`` are
the bodies of ``simulate`` and ``replay`` once their inputs are validated.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import yaml

from apprentice.errors import InputError
from apprentice.jobs.run import JobResult


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "resume",
        help="continue a journaled job after any stop",
        description="Restore the twin's world from a job journal (re-executing committed "
        "steps without recording them again) and go on; the report is the whole job's.",
    )
    p.add_argument("journal", metavar="JOURNAL", help="a --journal file of `simulate`")
    p.add_argument(
        "--teacher",
        help="go on with this teacher file instead of the journaled one (e.g. one that "
        "ran out of steps, corrected); kept in the journal",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_resume)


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


#: The learning and supervision flags a journal keeps, so `resume` goes on in the same mode.
_POLICY_FLAGS = ("learning", "approval", "threshold", "standing", "supervisor")


def _policies(args: argparse.Namespace) -> tuple[Any, Any]:
    from apprentice.learning_cli import approval_factory, proposal_policy_of

    return proposal_policy_of(args), approval_factory(args)()


def run_simulate(args: argparse.Namespace, sites: Sequence[Any], teacher: Any) -> JobResult:
    """Run a validated `simulate`: journaled (durable steps) or as one KB transaction."""
    from apprentice.jobs.journal import Journal
    from apprentice.jobs.run import run_site
    from apprentice.jobs.runner import DecisionIds, atomic_kb, run_journaled_job
    from apprentice.knowledge.kb import open_kb

    journal_path = getattr(args, "journal", None)
    policy, approval = _policies(args)  # flags checked before anything is opened
    created = args.kb is not None and not Path(args.kb).exists()
    observers, log = _observers(args.log, sum(len(s.targets) for s in sites))
    try:
        kb = open_kb(args.kb, cache=getattr(args, "cache", None))
    except BaseException:
        if log is not None:
            log.close()
        raise
    journal = None
    if journal_path:
        try:
            journal = Journal.create(
                journal_path,
                command="simulate",
                sites=args.sites,
                kb=args.kb,
                twin=args.twin,
                log=args.log,
                teacher=args.teacher,
            ).lock()
            flags = {flag: getattr(args, flag, None) for flag in _POLICY_FLAGS}
            journal.set_meta("policy_flags", json.dumps(flags))
        except BaseException:
            kb.close()
            if log is not None:
                log.close()
            if created:  # refused before any step: leave no KB behind either
                for suffix in ("", "-wal", "-shm"):
                    Path(str(args.kb) + suffix).unlink(missing_ok=True)
            raise
    result = JobResult()
    try:
        if journal is not None:
            result = run_journaled_job(
                sites,
                teacher,
                kb,
                journal,
                twin=args.twin,
                observers=observers,
                proposal_policy=policy,
                approval_policy=approval,
            )
        else:
            ids = DecisionIds()
            with atomic_kb(kb, created):
                for site in sites:
                    run_site(
                        site,
                        teacher,
                        kb,
                        twin=args.twin,
                        observers=observers,
                        result=result,
                        journal=ids,
                        proposal_policy=policy,
                        approval_policy=approval,
                    )
    finally:
        if log is not None:
            log.close()
        kb.close()
        if journal is not None:
            journal.close()
    return result


def cmd_resume(args: argparse.Namespace) -> int:
    from apprentice.cli import _print_json, _table
    from apprentice.jobs.journal import Journal
    from apprentice.jobs.runner import check_resumable, repair_log, run_journaled_job
    from apprentice.knowledge.kb import open_kb
    from apprentice.sequencing.teacher import load_teacher, teacher_from_mapping
    from apprentice.site.file import load_site

    journal = Journal.open(args.journal).lock()
    try:
        check_resumable(journal)
        spec = journal.spec
        paths = journal.check_sites()
        sites = [load_site(path) for path in paths]
        from apprentice.inputs.checks import check_sites_runnable

        check_sites_runnable(sites)
        if args.teacher:
            teacher = load_teacher(args.teacher)
            text = Path(args.teacher).read_text(encoding="utf-8")
        else:
            assert spec.teacher_text is not None
            try:
                data = yaml.safe_load(spec.teacher_text)
            except yaml.YAMLError as exc:
                raise InputError(f"not valid YAML ({exc})", file=spec.teacher) from None
            teacher = teacher_from_mapping(data, file=spec.teacher or "teacher")
            text = None
        if spec.kb is not None and not Path(spec.kb).parent.exists():
            raise InputError("the job's knowledge base folder is gone", file=spec.kb)
        if spec.log is not None:
            repair_log(spec.log, journal.steps(), int(journal.meta("log_offset", 0)))
        if text is not None:  # every input checked: now the journal may change
            journal.set_meta("teacher", str(Path(args.teacher).resolve()))
            journal.set_meta("teacher_text", text)
        flags = json.loads(journal.meta("policy_flags", "{}") or "{}")
        policy, approval = _policies(argparse.Namespace(**flags))
        kb = open_kb(spec.kb)
        observers, log = _observers(spec.log, sum(len(s.targets) for s in sites))
        try:
            result = run_journaled_job(
                sites,
                teacher,
                kb,
                journal,
                twin=spec.twin,
                observers=observers,
                proposal_policy=policy,
                approval_policy=approval,
            )
        finally:
            if log is not None:
                log.close()
            kb.close()
    finally:
        journal.close()
    report = result.report(supervision=True)
    if args.json:
        _print_json(report)
    else:
        print(_table(report))
    return 0


def read_log_lines(path: str) -> list[dict[str, Any]]:
    """A log's lines; a torn last line (a stop while writing it) is left out."""
    lines: list[dict[str, Any]] = []
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read log ({exc})", file=path) from None
    rows = text.split("\n")
    for number, row in enumerate(rows, start=1):
        if not row.strip():
            continue
        try:
            line = json.loads(row)
        except json.JSONDecodeError as exc:
            if number == len(rows):  # no newline after it: torn while written
                break
            raise InputError(f"not JSON ({exc.msg})", file=path, field=f"line {number}") from None
        if not isinstance(line, dict):
            raise InputError("expected a JSON object", file=path, field=f"line {number}")
        lines.append(line)
    return lines


def run_replay(args: argparse.Namespace, sites: Sequence[Any]) -> JobResult:
    """`replay`: exactly once (the log's decision ids), all or nothing, or `--resume`."""
    from apprentice.jobs.runner import LogDecisionIds, atomic_kb, replay_sites
    from apprentice.knowledge.kb import open_kb
    from apprentice.sequencing.teacher import load_teacher

    lines = read_log_lines(args.log)
    teacher = None
    if getattr(args, "resume", False):
        if not args.teacher:
            raise InputError(
                "--resume goes on with a simulated co-worker where the log ends: give --teacher",
                field="--teacher",
            )
        teacher = load_teacher(args.teacher)
    from apprentice.learning_cli import proposal_policy_of

    policy = proposal_policy_of(args)
    created = args.kb is not None and not Path(args.kb).exists()
    kb = open_kb(args.kb, cache=getattr(args, "cache", None))
    result = JobResult()
    try:
        with atomic_kb(kb, created):
            replay_sites(
                sites,
                lines,
                kb,
                twin=args.twin,
                result=result,
                source=args.log,
                ids=LogDecisionIds(lines),
                teacher=teacher,
                proposal_policy=policy,
            )
    finally:
        kb.close()
    return result
