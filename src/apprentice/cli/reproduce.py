"""``apprentice reproduce``: the paper's case studies and wooden frame, ours beside theirs."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from apprentice.cli.common import (
    TWIN_CHOICES,
    TWIN_HELP,
    add_policy_flags,
    policy_fields,
    print_json,
)
from apprentice.jobs.options import JobOptions


def register(sub: Any) -> None:
    p = sub.add_parser("reproduce", help="the paper's case studies and wooden frame")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="DIR", help="write Fig. 21/22 style charts as PNG")
    p.add_argument("--twin", choices=TWIN_CHOICES, help=TWIN_HELP)
    add_policy_flags(p)
    p.set_defaults(func=cmd_reproduce)


def cmd_reproduce(args: argparse.Namespace) -> int:
    from apprentice.reproduce import format_report, reproduce

    options = JobOptions(twin=args.twin, **policy_fields(args))
    report = reproduce(
        twin=options.twin, learning=options.learning, approval=options.approval_policy
    )
    if args.plot:
        from apprentice.reproduce.plotting import reproduce_plots

        written = reproduce_plots(report, Path(args.plot))
        if not args.json:
            for path in written:
                print(f"wrote {path}")
    if args.json:
        print_json(report)
    else:
        print(format_report(report))
    # improved learning is meant to differ from the paper's figures
    return 0 if report["match"] or options.learning != "paper" else 1
