"""The `apprentice` command line.

Exit status: 0 success, 1 a run that did not reproduce / a fault it could not
recover from, 2 bad input (the message on stderr names file, component, field).
Every input is read and validated before a knowledge base is opened, so a bad
file never changes an existing KB.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from apprentice import __version__
from apprentice.errors.rendering import JsonErrorParser, run_command
from apprentice.jobs.rollback import restore_on_refusal


def _print_json(data: Any) -> None:
    sys.stdout.write(json.dumps(data, indent=None, separators=(",", ":")) + "\n")


def _table(report: dict[str, Any]) -> str:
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


# -- simulate ---------------------------------------------------------------
def cmd_simulate(args: argparse.Namespace) -> int:
    from apprentice.inputs.checks import check_output_path, check_sites_runnable
    from apprentice.jobs.jobs_cli import run_simulate
    from apprentice.sequencing.teacher import load_teacher
    from apprentice.sequencing.teacher_check import check_teacher_covers
    from apprentice.site.file import load_site

    # Validate everything before the knowledge base is touched.
    sites = [load_site(path) for path in args.sites]
    teacher = load_teacher(args.teacher)
    check_sites_runnable(sites)  # every pose within reach of the arm that goes there
    check_teacher_covers(teacher, sites)  # an incomplete teacher is refused up front
    check_output_path(args.log, "log")
    if getattr(args, "sensing", None):  # the MuJoCo twin's pose sensing (truth | markers)
        os.environ["APPRENTICE_SENSING"] = args.sensing
    _check_kb_path(args.kb)
    _check_kb_path(args.cache)
    # Journaled (durable steps) or one KB transaction: see apprentice.jobs. Without a
    # journal, a run refused at run time also leaves the log as it was.
    journaled = bool(getattr(args, "journal", None))
    with restore_on_refusal(None if journaled else args.kb, None if journaled else args.log):
        result = run_simulate(args, sites, teacher)
    report = result.report(supervision=True)
    if args.json:
        _print_json(report)
    else:
        print(_table(report))
    return 0


def _check_kb_path(path: str | None) -> None:
    if path is not None and str(path).startswith(("postgresql://", "postgres://")):
        return  # a fleet database: checked when it is opened
    from apprentice.inputs.checks import check_kb_path

    check_kb_path(path)  # a folder, a missing folder, not SQLite, not writable: exit 2


# -- replay -----------------------------------------------------------------
def cmd_replay(args: argparse.Namespace) -> int:
    from apprentice.inputs.checks import check_sites_runnable
    from apprentice.jobs.jobs_cli import run_replay
    from apprentice.site.file import load_site

    sites = [load_site(path) for path in args.sites]
    check_sites_runnable(sites)
    _check_kb_path(args.kb)
    _check_kb_path(getattr(args, "cache", None))
    # Exactly once (the log's decision ids), all or nothing, or go on with --resume.
    result = run_replay(args, sites)
    report = result.report(supervision=True)
    if args.json:
        _print_json(report)
    else:
        print(_table(report))
    return 0


# -- reproduce --------------------------------------------------------------
def cmd_reproduce(args: argparse.Namespace) -> int:
    from apprentice.learning_cli import approval_factory
    from apprentice.reproduce import format_report, reproduce

    report = reproduce(twin=args.twin, learning=args.learning, approval=approval_factory(args))
    if args.plot:
        from apprentice.reproduce.plotting import reproduce_plots

        written = reproduce_plots(report, Path(args.plot))
        if not args.json:
            for path in written:
                print(f"wrote {path}")
    if args.json:
        _print_json(report)
    else:
        print(format_report(report))
    # improved learning is meant to differ from the paper's figures
    return 0 if report["match"] or args.learning != "paper" else 1


# -- kb ---------------------------------------------------------------------
def cmd_kb_show(args: argparse.Namespace) -> int:
    from apprentice.knowledge.base import SESSIONS
    from apprentice.knowledge.kb import read_knowledge

    kb = read_knowledge(args.kb)
    data = kb.to_json()
    kb.close()
    entries = [e for e in data["entries"] if args.session in (None, e["session"])]
    if args.json:
        _print_json({"entries": entries, "provenance": data["provenance"]})
        return 0
    teachers: dict[tuple[str, str, str], set[str]] = {}
    for p in data["provenance"]:
        teachers.setdefault((p["session"], p["sda"], p["primitive"]), set()).add(
            f"{p['coworker']}@{p['robot']}"
        )
    print(
        f"{args.kb}: {len({(e['session'], e['sda']) for e in data['entries']})} SDA keys, "
        f"{len(data['entries'])} mappings, {len(data['provenance'])} recorded decisions"
    )
    for session in SESSIONS:
        rows = [e for e in entries if e["session"] == session]
        if not rows:
            continue
        print(f"\nsession {session}")
        for e in sorted(rows, key=lambda e: (e["sda"], -e["count"])):
            who = ", ".join(sorted(teachers.get((session, e["sda"], e["primitive"]), ())))
            print(f"  {e['sda']:<40} -> {e['primitive']:<22} x{e['count']:<5} {who}")
    return 0


def cmd_kb_export(args: argparse.Namespace) -> int:
    from apprentice.inputs.checks import check_output_path
    from apprentice.knowledge.kb import read_knowledge

    check_output_path(args.out, "export file")
    kb = read_knowledge(args.kb)
    text = json.dumps(kb.to_json(), indent=1)
    kb.close()
    if args.out and args.out != "-":
        Path(args.out).write_text(text + "\n", encoding="utf-8")
    else:
        sys.stdout.write(text + "\n")
    return 0


def cmd_kb_import(args: argparse.Namespace) -> int:
    from apprentice.knowledge.kb import open_kb, read_knowledge

    incoming = read_knowledge(args.file)  # validated in memory first
    _check_kb_path(args.kb)
    kb = open_kb(args.kb)
    try:
        merged = kb.merge_from(incoming, source=Path(args.file).name)
    finally:
        kb.close()
    print(f"imported {merged} mappings from {args.file} into {args.kb}")
    return 0


def cmd_kb_merge(args: argparse.Namespace) -> int:
    from apprentice.knowledge.kb import open_kb, read_knowledge

    sources = [(Path(s).name, read_knowledge(s)) for s in args.sources]
    _check_kb_path(args.kb)
    kb = open_kb(args.kb)
    try:
        merged = sum(kb.merge_from(other, source=name) for name, other in sources)
    finally:
        kb.close()
    print(f"merged {merged} mappings from {len(sources)} knowledge bases into {args.kb}")
    return 0


def cmd_primitives(args: argparse.Namespace) -> int:
    from apprentice.primitives.registry import default_registry

    registry = default_registry()
    rows: list[dict[str, Any]] = [
        {
            "name": p.name,
            "kind": p.kind,
            "roles": list(p.roles),
            "irreversible": p.irreversible,
            "description": p.description,
        }
        for p in registry.primitives()
    ]
    methods: list[dict[str, Any]] = [
        {
            "name": m.name,
            "operation": m.operation,
            "motion_id": m.motion_id,
            "cells": [c.name for c in m.cells],
            "motions": list(m.motions),
        }
        for m in registry.methods()
    ]
    if args.json:
        _print_json({"primitives": rows, "methods": methods})
        return 0
    for r in rows:
        roles = f"({'|'.join(r['roles'])})" if r["roles"] else ""
        flag = "  irreversible" if r["irreversible"] else ""
        print(f"{r['kind']:<10}{r['name'] + roles:<34}{r['description']}{flag}")
    print()
    for m in methods:
        print(
            f"method {m['name']:<10} {m['operation']:<20} id {m['motion_id']}  "
            f"bottom cells {' '.join(m['cells'])}"
        )
    return 0


# -- parser -----------------------------------------------------------------
_CACHE_HELP = "local SQLite cache and outbox for a postgresql:// KB (keeps working offline)"


def build_parser() -> argparse.ArgumentParser:
    from apprentice import explain, learning_cli

    parser = JsonErrorParser(
        prog="apprentice",
        description="Construction robots that learn motion sequences from their co-workers.",
    )
    parser.add_argument("--version", action="version", version=f"apprentice {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    twin_help = "twin backend: kinematic (default), mujoco or ros2; also $APPRENTICE_TWIN"
    p = sub.add_parser("simulate", help="run sites with the simulated co-worker")
    p.add_argument("sites", nargs="+", metavar="SITE", help="site files (.yaml, .json, .ifc)")
    p.add_argument("--teacher", required=True, help="teacher file (YAML)")
    p.add_argument(
        "--kb",
        help="knowledge base (SQLite file, created if missing; postgresql://... for a fleet; "
        "in memory if omitted)",
    )
    p.add_argument("--cache", help=_CACHE_HELP)
    p.add_argument("--twin", choices=("kinematic", "mujoco", "ros2"), help=twin_help)
    p.add_argument(
        "--sensing",
        choices=("truth", "markers"),
        help="mujoco twin: board poses from the simulation (truth) or from ArUco markers "
        "seen by a rendered camera (markers); also $APPRENTICE_SENSING",
    )
    p.add_argument("--log", help="write one JSON line per step to this file")
    p.add_argument("--journal", help="job journal (SQLite): every step durable; see `resume`")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    learning_cli.add_flags(p)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("replay", help="re-run sites from a decision log")
    p.add_argument("log", help="a --log file of an earlier run")
    p.add_argument("sites", nargs="+", metavar="SITE")
    p.add_argument("--kb")
    p.add_argument("--cache", help=_CACHE_HELP)
    p.add_argument("--twin", choices=("kinematic", "mujoco", "ros2"), help=twin_help)
    p.add_argument("--resume", action="store_true", help="where the log ends, go on with --teacher")
    p.add_argument("--teacher", help="teacher file for --resume")
    p.add_argument("--json", action="store_true")
    learning_cli.add_learning_flag(p)
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("reproduce", help="the paper's case studies and wooden frame")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="DIR", help="write Fig. 21/22 style charts as PNG")
    p.add_argument("--twin", choices=("kinematic", "mujoco", "ros2"), help=twin_help)
    learning_cli.add_flags(p)
    p.set_defaults(func=cmd_reproduce)

    kb = sub.add_parser("kb", help="inspect and share knowledge")
    kb_sub = kb.add_subparsers(dest="kb_command", required=True, metavar="ACTION")
    p = kb_sub.add_parser("show", help="list what a knowledge base holds and who taught it")
    p.add_argument("kb", help="SQLite KB or JSON export")
    p.add_argument("--session", choices=("M", "TM", "TC", "TF", "MP", "C", "F"))
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_kb_show)
    p = kb_sub.add_parser("export", help="write a knowledge base as JSON")
    p.add_argument("kb")
    p.add_argument("--out", help="file (default: stdout)")
    p.set_defaults(func=cmd_kb_export)
    p = kb_sub.add_parser("import", help="add a JSON export (or another KB) into a KB")
    p.add_argument("file")
    p.add_argument("--kb", required=True)
    p.set_defaults(func=cmd_kb_import)
    p = kb_sub.add_parser("merge", help="sum other robots' knowledge into a KB, with provenance")
    p.add_argument("kb", help="target SQLite KB (created if missing)")
    p.add_argument("sources", nargs="+", help="SQLite KBs or JSON exports")
    p.set_defaults(func=cmd_kb_merge)
    __import__("apprentice.fleet_cli").fleet_cli.add_fleet_commands(kb_sub)

    p = sub.add_parser("primitives", help="list registered primitives and methods")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_primitives)

    _optional_commands(sub)
    explain.register(sub)
    return parser


def _optional_commands(sub: Any) -> None:
    """Commands whose modules need optional dependencies register themselves lazily."""
    for module, function in (
        ("apprentice.bim.bim_cli", "add_bim_commands"),
        ("apprentice.twin.snapshot_cli", "add_snapshot_command"),
        ("apprentice.server.cli_server", "add_server_commands"),
        ("apprentice.jobs.jobs_cli", "register"),
        ("apprentice.ros2.cli", "register"),
    ):
        try:
            imported = __import__(module, fromlist=[function])
        except ImportError:
            continue
        getattr(imported, function)(sub)


def main(argv: Sequence[str] | None = None) -> int:
    # Every failure is one line (and a JSON error object with --json): see cli_errors.
    raw = list(sys.argv[1:] if argv is None else argv)
    JsonErrorParser.json_mode = "--json" in raw
    parser = build_parser()
    args = parser.parse_args(raw)
    return run_command(lambda: int(args.func(args)), json_mode=bool(getattr(args, "json", False)))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
