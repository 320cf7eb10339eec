"""``apprentice simulate | resume | replay``: run a job, go on after a stop, re-run a log.

Each command builds one :class:`~apprentice.jobs.options.JobOptions` from its flags
and calls :mod:`apprentice.jobs.commands`, which validates every input before a
knowledge base is opened.
"""

from __future__ import annotations

import argparse
from typing import Any

from apprentice.cli.common import (
    CACHE_HELP,
    TWIN_CHOICES,
    TWIN_HELP,
    add_learning_flag,
    add_policy_flags,
    add_robot_flag,
    policy_fields,
    print_report,
)
from apprentice.jobs.options import JobOptions


def register(sub: Any) -> None:
    p = sub.add_parser("simulate", help="run sites with the simulated co-worker")
    p.add_argument("sites", nargs="+", metavar="SITE", help="site files (.yaml, .json, .ifc)")
    p.add_argument("--teacher", required=True, help="teacher file (YAML)")
    p.add_argument(
        "--kb",
        help="knowledge base (SQLite file, created if missing; postgresql://... for a fleet; "
        "in memory if omitted)",
    )
    p.add_argument("--cache", help=CACHE_HELP)
    p.add_argument("--twin", choices=TWIN_CHOICES, help=TWIN_HELP)
    p.add_argument(
        "--sensing",
        choices=("truth", "markers"),
        help="mujoco twin: board poses from the simulation (truth) or from ArUco markers "
        "seen by a rendered camera (markers); also $APPRENTICE_SENSING",
    )
    p.add_argument("--log", help="write one JSON line per step to this file")
    p.add_argument("--journal", help="job journal (SQLite): every step durable; see `resume`")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_robot_flag(p)
    add_policy_flags(p)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser(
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
    p.add_argument(
        "--kb",
        help="the job's knowledge base again, e.g. a postgresql:// URL with the password the "
        "journal never keeps (or use PGPASSWORD, ~/.pgpass or a service file)",
    )
    p.add_argument(
        "--retry",
        action="store_true",
        help="the job stopped on a fault (its failure watch) and the cause is fixed: the "
        "watch starts afresh from the last committed step (a simulated cell's injected "
        "faults are repaired)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_robot_flag(p)
    p.set_defaults(func=cmd_resume)

    p = sub.add_parser("replay", help="re-run sites from a decision log")
    p.add_argument("log", help="a --log file of an earlier run")
    p.add_argument("sites", nargs="+", metavar="SITE")
    p.add_argument("--kb")
    p.add_argument("--cache", help=CACHE_HELP)
    p.add_argument("--twin", choices=TWIN_CHOICES, help=TWIN_HELP)
    p.add_argument("--resume", action="store_true", help="where the log ends, go on with --teacher")
    p.add_argument("--teacher", help="teacher file for --resume")
    p.add_argument("--json", action="store_true")
    add_robot_flag(p)
    add_learning_flag(p)
    p.set_defaults(func=cmd_replay)


def cmd_simulate(args: argparse.Namespace) -> int:
    from apprentice.jobs.commands import simulate

    options = JobOptions(
        sites=tuple(args.sites),
        teacher=args.teacher,
        twin=args.twin,
        kb=args.kb,
        cache=args.cache,
        journal=args.journal,
        log=args.log,
        sensing=args.sensing,
        robot=args.robot,
        **policy_fields(args),
    )
    result = simulate(options)
    print_report(result.report(supervision=True), as_json=args.json)
    return 0


def cmd_resume(args: argparse.Namespace) -> int:
    from apprentice.jobs.commands import resume
    from apprentice.jobs.options import check_robot_name

    if args.robot is not None:
        check_robot_name(args.robot)
    result = resume(
        args.journal, teacher=args.teacher, kb=args.kb, robot=args.robot, retry=args.retry
    )
    print_report(result.report(supervision=True), as_json=args.json)
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from apprentice.jobs.commands import replay

    options = JobOptions(
        sites=tuple(args.sites),
        teacher=args.teacher,
        twin=args.twin,
        kb=args.kb,
        cache=args.cache,
        robot=args.robot,
        **policy_fields(args),
    )
    result = replay(options, args.log, go_on=args.resume)
    print_report(result.report(supervision=True), as_json=args.json)
    return 0
