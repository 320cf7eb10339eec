"""What several commands share: output helpers, the job report table, and the flags of
the learning and supervision modes.

``--learning paper|improved`` picks the proposal policy (knowledge/improved.py);
``--approval ask|confident`` with ``--threshold``, ``--standing PRIMITIVE``
(repeatable) and ``--supervisor NAME`` picks the approval policy
(sequencing/confidence.py). Defaults are the paper's: learn as the paper does,
ask a person for everything. :func:`policy_fields` turns the parsed flags into the
fields of a :class:`~apprentice.jobs.options.JobOptions`.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from apprentice.knowledge.improved import LEARNING_MODES
from apprentice.sequencing.confidence import APPROVAL_MODES, DEFAULT_THRESHOLD

TWIN_HELP = "twin backend: kinematic (default), mujoco or ros2; also $APPRENTICE_TWIN"
TWIN_CHOICES = ("kinematic", "mujoco", "ros2")
CACHE_HELP = "local SQLite cache and outbox for a postgresql:// KB (keeps working offline)"
SESSION_CHOICES = ("M", "TM", "TC", "TF", "MP", "C", "F")


def print_json(data: Any) -> None:
    sys.stdout.write(json.dumps(data, indent=None, separators=(",", ":")) + "\n")


def report_table(report: dict[str, Any]) -> str:
    """A job report (``JobResult.report``) as the terminal table of ``simulate``."""
    from apprentice.sequencing.metrics import Counts, metrics_of

    lines = [
        f"{'workpiece':<28}{'steps':>7}{'demo':>7}{'learned':>9}{'default':>9}"
        f"{'rejected':>10}{'effort':>9}"
    ]
    for w in report["workpieces"]:
        m = metrics_of(Counts(w["steps"], w["demonstrated"], w["learned"], w["default"]))
        effort = "-" if m["teaching_effort"] is None else f"{100 * m['teaching_effort']:.1f}%"
        lines.append(
            f"{w['name']:<28}{w['steps']:>7}{w['demonstrated']:>7}{w['learned']:>9}"
            f"{w['default']:>9}{w['rejected']:>10}{effort:>9}"
        )
    t = report["total"]
    lines.append(
        f"{'total':<28}{t['steps']:>7}{t['demonstrated']:>7}{t['learned']:>9}"
        f"{t['default']:>9}{t['rejected']:>10}"
    )
    m = report["metrics"]

    def pct(v: float | None) -> str:
        return "-" if v is None else f"{100 * v:.2f} %"

    lines.append("")
    lines.append(f"teaching effort (Eq. 4)            {pct(m['teaching_effort'])}")
    lines.append(f"teaching quality (Eq. 5)           {pct(m['teaching_quality'])}")
    eff = m["teaching_efficiency"]
    lines.append(f"teaching efficiency (Eq. 6)        {'-' if eff is None else f'{eff:.2f}'}")
    lines.append(f"default transition quality (Eq. 7) {pct(m['default_transition_quality'])}")
    return "\n".join(lines)


def print_report(report: dict[str, Any], *, as_json: bool) -> None:
    if as_json:
        print_json(report)
    else:
        print(report_table(report))


# -- learning and supervision flags ---------------------------------------------------
def add_learning_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--learning",
        choices=LEARNING_MODES,
        default="paper",
        help="proposal policy: paper (the paper's rules, default) or improved "
        "(generalises what was taught; see README 'Improved learning')",
    )


def add_approval_flags(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--approval",
        choices=APPROVAL_MODES,
        default="ask",
        help="ask: a person approves every step and plan (default); confident: the "
        "supervisor's policy approves proposals and plans whose confidence reaches "
        "--threshold",
    )
    parser.add_argument(
        "--threshold",
        type=float,
        default=DEFAULT_THRESHOLD,
        help=f"confidence a proposal needs to be approved without a person "
        f"(0..1, default {DEFAULT_THRESHOLD})",
    )
    parser.add_argument(
        "--standing",
        action="append",
        default=[],
        metavar="PRIMITIVE",
        help="standing approval for an irreversible primitive (e.g. Nail; repeatable); "
        "without one, irreversible primitives always wait for a person",
    )
    parser.add_argument(
        "--supervisor",
        default=None,
        help="who switches confident approval on (default: $USER)",
    )


def add_robot_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--robot",
        metavar="NAME",
        help="this robot's name in the knowledge base's provenance "
        "(default: HOST/DEVICE, the host name and the site's handling device)",
    )


def add_policy_flags(parser: argparse.ArgumentParser) -> None:
    add_learning_flag(parser)
    add_approval_flags(parser)


def policy_fields(args: argparse.Namespace) -> dict[str, Any]:
    """The JobOptions fields of the learning and supervision flags a parser has."""
    fields: dict[str, Any] = {"learning": args.learning}
    if hasattr(args, "approval"):
        fields.update(
            approval=args.approval,
            threshold=args.threshold,
            standing=tuple(args.standing),
            supervisor=args.supervisor,
        )
    return fields
