"""``apprentice explain LOG STEP``: why the robot did what it did at one step of a log."""

from __future__ import annotations

import argparse
from typing import Any

from apprentice.cli.common import print_json
from apprentice.errors import InputError


def register(sub: Any) -> None:
    p = sub.add_parser("explain", help="why the robot proposed what it did at one step")
    p.add_argument("log", help="a --log file (JSON Lines)")
    p.add_argument(
        "step",
        type=int,
        help="the step number (the log's 'step'; in a log appended by several runs, the last)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_explain)


def cmd_explain(args: argparse.Namespace) -> int:
    from apprentice.sequencing.explain import explain_line, format_explanation
    from apprentice.sequencing.log import read_log

    lines = read_log(args.log)
    matches = [line for line in lines if line.get("step") == args.step]
    if not matches:
        steps = [int(line["step"]) for line in lines if isinstance(line.get("step"), int)]
        span = f"steps {min(steps)}..{max(steps)}" if steps else "no steps"
        raise InputError(f"no step {args.step} in the log ({span})", file=args.log, field="step")
    data = explain_line(matches[-1])
    if args.json:
        print_json(data)
    else:
        print(format_explanation(data))
    return 0
