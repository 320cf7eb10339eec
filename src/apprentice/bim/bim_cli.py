"""``apprentice bim ...``: IFC import, export, framing and validation.

Registered by :func:`add_bim_commands` on the top-level subparsers::

    apprentice bim import FILE.ifc --out site.yaml
    apprentice bim export site.yaml --out FILE.ifc [--schema IFC4|IFC4X3]
    apprentice bim frame FILE.ifc [--rules RULES] --out site.yaml|site.json|FILE.ifc
    apprentice bim validate FILE [--json]

Every handler returns an exit status: 0 success, 2 bad input (the message on
stderr names the file, the entity as ``#id (GlobalId)`` and the field).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from apprentice.errors import InputError

__all__ = ["add_bim_commands", "main"]

Handler = Callable[[argparse.Namespace], int]


def _guarded(handler: Handler) -> Handler:
    # apprentice.cli.main reports every error (one line, exit 2, a JSON object with --json).
    return handler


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


def _schema_errors(path: Path) -> list[dict[str, Any]]:
    import ifcopenshell.validate

    validate: Any = ifcopenshell.validate
    logger = validate.json_logger()
    validate.validate(str(path), logger, express_rules=True)
    return [dict(s) for s in logger.statements if s.get("level", "error") == "error"]


def _describe_statement(statement: dict[str, Any]) -> str:
    from apprentice.bim.ifc_import import entity_label

    instance = statement.get("instance")
    where = ""
    if instance is not None and hasattr(instance, "id"):
        where = f"component {entity_label(instance)}: "
    attribute = statement.get("attribute")
    if attribute:
        where += f"{attribute}: "
    message = str(statement.get("message", ""))
    message = message.split("Violated by")[0]  # express rules: keep the rule, drop the trace
    return where + " ".join(message.split())


def cmd_validate(args: argparse.Namespace) -> int:
    """Check an IFC against its schema and the robot attributes (or check a site file)."""
    from apprentice.errors.rendering import shorten
    from apprentice.inputs.checks import check_sites_runnable

    path = Path(args.file)
    report: dict[str, Any] = {"file": str(path), "valid": False}
    site: Any = None
    problems: list[str] = []
    if path.suffix.lower() == ".ifc":
        from apprentice.bim.ifc_import import load_ifc_site, open_ifc
        from apprentice.bim.ifc_integrity import check_ifc_file

        try:
            check_ifc_file(path)  # truncated or damaged STEP text, reported like the rest
        except InputError as error:
            report["integrity_error"] = str(error)
            if args.json:
                sys.stdout.write(json.dumps(report) + "\n")
            print(f"apprentice: error: {shorten(str(error))}", file=sys.stderr)
            return 2
        model = open_ifc(path)  # schema check (IFC4 / IFC4X3) and parse
        report["schema"] = str(model.schema_identifier)
        errors = _schema_errors(path)
        report["schema_errors"] = [_describe_statement(s) for s in errors]
        problems += [f"{path}: {text}" for text in report["schema_errors"]]
        try:
            site = load_ifc_site(path)
            check_sites_runnable([site])  # every pose within reach of its device
        except InputError as error:
            report["robot_error"] = str(error)
            problems.append(str(error))
    else:
        from apprentice.site.file import load_site

        site = load_site(path)
        check_sites_runnable([site])
    if problems:
        if args.json:
            sys.stdout.write(json.dumps(report) + "\n")
        for text in problems:
            print(f"apprentice: error: {shorten(text)}", file=sys.stderr)
        return 2
    report.update(
        valid=True,
        targets=len(site.targets),
        materials=len(site.materials),
        instances=sum(1 for c in site.components if c.family != "workpiece"),
    )
    if args.json:
        sys.stdout.write(json.dumps(report) + "\n")
    else:
        what = f"valid {report['schema']}, " if "schema" in report else "valid site, "
        print(f"{path}: {what}robot-ready: {_summary(site)}")
    return 0


def add_bim_commands(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``bim import|export|frame|validate`` under a ``bim`` subparser."""
    bim: argparse.ArgumentParser = subparsers.add_parser(
        "bim", help="read and write IFC, derive robot jobs from framing"
    )
    sub = bim.add_subparsers(dest="bim_command", required=True, metavar="ACTION")

    p = sub.add_parser("import", help="robot-ready IFC -> site file (.yaml, .json)")
    p.add_argument("file", help="IFC2X3 / IFC4 / IFC4X3 file with RBT_Table9 property sets")
    p.add_argument("--out", required=True, help="site file to write (.yaml, .yml, .json)")
    p.add_argument("--all-warnings", action="store_true", help=_ALL_WARNINGS)
    p.set_defaults(func=_guarded(cmd_import))

    p = sub.add_parser("export", help="site file -> IFC")
    p.add_argument("site", help="site file (.yaml, .yml, .json, .ifc)")
    p.add_argument("--out", required=True, help="IFC file to write")
    p.add_argument("--schema", choices=("IFC4", "IFC4X3"), default="IFC4")
    p.set_defaults(func=_guarded(cmd_export))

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
    p.set_defaults(func=_guarded(cmd_frame))

    p = sub.add_parser("validate", help="check an IFC (schema + robot attributes) or a site file")
    p.add_argument("file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_guarded(cmd_validate))
    return bim


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m apprentice.bim.bim_cli ...`` (the same as ``apprentice bim ...``)."""
    parser = argparse.ArgumentParser(prog="apprentice")
    add_bim_commands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["bim", *(argv if argv is not None else sys.argv[1:])])
    code: int = args.func(args)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
