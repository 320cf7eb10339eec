"""``apprentice bim ...``: IFC import, export, framing and validation.

Registered by :func:`register` on the top-level subparsers::

    apprentice bim import FILE.ifc --out site.yaml
    apprentice bim export site.yaml --out FILE.ifc [--schema IFC4|IFC4X3]
    apprentice bim frame FILE.ifc [--rules RULES] --out site.yaml|site.json|FILE.ifc
    apprentice bim validate FILE [--json] [--ids [SPEC.ids]] [--bcf OUT.bcf]

Every handler returns an exit status: 0 success, 2 bad input (the message on
stderr names the file, the entity as ``#id (GlobalId)`` and the field).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from apprentice.errors import InputError

__all__ = ["register", "warning_lines"]


def _write_site_any(site: Any, out: str, schema: str, openings: Sequence[Any] = ()) -> None:
    path = Path(out)
    if path.suffix.lower() == ".ifc":
        from apprentice.bim.ifc_export import write_ifc_site

        write_ifc_site(site, path, schema=schema, openings=openings)
        return
    from apprentice.site.file import write_site

    write_site(site, path)


def _summary(site: Any) -> str:
    instances = sum(1 for c in site.components if c.family != "workpiece")
    return (
        f"{len(site.targets)} targets, {len(site.materials)} materials, "
        f"{instances} operation instances, {len(site.cell)} devices"
    )


def _check_out(out: str, allowed: Sequence[str]) -> None:
    suffix = Path(out).suffix.lower()
    if suffix not in allowed:
        raise InputError(
            f"cannot write {suffix or 'a file without suffix'!r}", file=out, valid=allowed
        )
    if not Path(out).resolve().parent.exists():
        raise InputError("directory does not exist", file=out)


#: What differs between two warnings of one kind: numbers and GlobalIds.
_WARNING_DETAIL = re.compile(r"\([0-9A-Za-z_$]{22}\)|[0-9]+")


def warning_lines(warnings: Sequence[str], *, every: bool = False) -> list[str]:
    """The warnings to print: each kind (the text with its numbers and GlobalIds taken
    out) once, with how many more of that kind there are, unless ``every``. A house
    repeats one warning per wall: 146 identical header lines say less than one."""
    if every:
        return list(warnings)
    kinds: dict[str, list[str]] = {}
    for warning in warnings:
        kinds.setdefault(_WARNING_DETAIL.sub("#", warning), []).append(warning)
    lines = []
    for same in kinds.values():
        more = len(same) - 1
        lines.append(
            same[0] + (f" (and {more} more like it; --all-warnings lists them)" if more else "")
        )
    return lines


_ALL_WARNINGS = "print every warning (default: each kind once, with how many more)"


def cmd_import(args: argparse.Namespace) -> int:
    """Read a robot-ready IFC and write it as a site file."""
    from apprentice.bim.ifc_import import load_ifc_site

    _check_out(args.out, (".yaml", ".yml", ".json"))
    notes: list[str] = []
    site = load_ifc_site(args.file, notes=notes)
    for note in warning_lines(notes, every=args.all_warnings):
        print(f"apprentice: warning: {note}", file=sys.stderr)
    _write_site_any(site, args.out, "IFC4")
    print(f"wrote {args.out}: {_summary(site)}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """Write a site (YAML, JSON or IFC) as IFC."""
    from apprentice.bim.ifc_export import write_ifc_site
    from apprentice.site.file import load_site

    _check_out(args.out, (".ifc",))
    site = load_site(args.site)
    write_ifc_site(site, args.out, schema=args.schema)
    print(f"wrote {args.out} ({args.schema}): {_summary(site)}")
    return 0


def cmd_frame(args: argparse.Namespace) -> int:
    """Derive a robot job from plain framing."""
    from apprentice.bim.framing import frame_ifc

    _check_out(args.out, (".yaml", ".yml", ".json", ".ifc"))
    result = frame_ifc(args.file, args.rules, wall=args.wall)
    _write_site_any(result.site, args.out, args.schema, result.wall_openings)
    for warning in warning_lines(result.warnings, every=args.all_warnings):
        print(f"apprentice: warning: {warning}", file=sys.stderr)
    if args.json:
        sys.stdout.write(json.dumps({"out": args.out, "counts": dict(result.counts)}) + "\n")
    else:
        print(f"wrote {args.out}: {_summary(result.site)}")
        for key, value in result.counts.items():
            print(f"  {key:<40}{value:>6}")
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    """Check an IFC against its schema and the robot attributes (or check a site file)."""
    from apprentice.bim.validate import validate_file
    from apprentice.errors.rendering import shorten

    if args.bcf is not None:
        _check_out(args.bcf, (".bcf", ".bcfzip"))
    ids: Path | None = None
    if args.ids is not None or args.bcf is not None:
        ids = Path(args.ids) if args.ids else _default_ids()
    found = validate_file(args.file, ids=ids, bcf=args.bcf)
    if found.problems:
        if args.json:
            sys.stdout.write(json.dumps(found.report) + "\n")
        for text in found.problems:
            print(f"apprentice: error: {shorten(text)}", file=sys.stderr)
        return 2
    report = found.report
    if args.json:
        sys.stdout.write(json.dumps(report) + "\n")
    else:
        what = f"valid {report['schema']}, " if "schema" in report else "valid site, "
        print(f"{args.file}: {what}robot-ready: {_summary(found.site)}")
    return 0


def _default_ids() -> Path:
    from apprentice.bim.ids_check import default_ids_path

    return default_ids_path()


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``bim import|export|frame|validate`` under a ``bim`` subparser."""
    bim: argparse.ArgumentParser = subparsers.add_parser(
        "bim", help="read and write IFC, derive robot jobs from framing"
    )
    sub = bim.add_subparsers(dest="bim_command", required=True, metavar="ACTION")

    p = sub.add_parser("import", help="robot-ready IFC -> site file (.yaml, .json)")
    p.add_argument("file", help="IFC2X3 / IFC4 / IFC4X3 file with RBT_Table9 property sets")
    p.add_argument("--out", required=True, help="site file to write (.yaml, .yml, .json)")
    p.add_argument("--all-warnings", action="store_true", help=_ALL_WARNINGS)
    p.set_defaults(func=cmd_import)

    p = sub.add_parser("export", help="site file -> IFC")
    p.add_argument("site", help="site file (.yaml, .yml, .json, .ifc)")
    p.add_argument("--out", required=True, help="IFC file to write")
    p.add_argument("--schema", choices=("IFC4", "IFC4X3"), default="IFC4")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("frame", help="plain framing IFC -> robot job (fasteners from rules)")
    p.add_argument(
        "file", help="IFC2X3 / IFC4 / IFC4X3 framing (IfcMember, IfcColumn, IfcBeam, IfcPlate)"
    )
    p.add_argument("--rules", help="rules file (YAML; default: the shipped wood-framing.yaml)")
    p.add_argument("--out", required=True, help="site file or IFC to write")
    p.add_argument(
        "--schema", choices=("IFC4", "IFC4X3"), default="IFC4", help="schema when --out is .ifc"
    )
    p.add_argument("--json", action="store_true", help="print the counts as one JSON object")
    p.add_argument("--wall", help="frame one wall: its GlobalId or Name, or wN (the N-th wall)")
    p.add_argument("--all-warnings", action="store_true", help=_ALL_WARNINGS)
    p.set_defaults(func=cmd_frame)

    p = sub.add_parser("validate", help="check an IFC (schema + robot attributes) or a site file")
    p.add_argument("file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--ids",
        nargs="?",
        const="",
        help="also check against an IDS 1.0 file (default: the shipped robot-ready.ids)",
    )
    p.add_argument("--bcf", help="write the IDS failures as BCF, one topic per element")
    p.set_defaults(func=cmd_validate)
    return bim
