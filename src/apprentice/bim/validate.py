"""``bim validate``: is an IFC (or a site file) valid and robot-ready?

:func:`validate_file` checks an IFC's STEP text (:mod:`apprentice.bim.ifc_integrity`),
its schema with express rules (IfcOpenShell's validator), and the robot attributes by
reading it as a site (every pose within reach of its device); a site file is read and
checked for reach. It returns what was found; the command prints it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from apprentice.errors import InputError

__all__ = ["Validation", "validate_file"]


@dataclass
class Validation:
    """What ``bim validate`` found: the ``--json`` report, the problems (one line each),
    the site when it could be read, and whether the file itself is damaged."""

    report: dict[str, Any]
    problems: list[str] = field(default_factory=list)
    site: Any = None
    damaged: bool = False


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


def validate_file(path: str | Path) -> Validation:
    """Check an IFC against its schema and the robot attributes (or check a site file).

    A site file that cannot be read, or whose poses are out of reach, raises
    InputError as any bad input does."""
    from apprentice.site.reach import check_sites_runnable

    path = Path(path)
    found = Validation({"file": str(path), "valid": False})
    report = found.report
    if path.suffix.lower() == ".ifc":
        from apprentice.bim.ifc_import import load_ifc_site, open_ifc
        from apprentice.bim.ifc_integrity import check_ifc_file

        try:
            check_ifc_file(path)  # truncated or damaged STEP text, reported like the rest
        except InputError as error:
            report["integrity_error"] = str(error)
            found.problems.append(str(error))
            found.damaged = True
            return found
        model = open_ifc(path)  # schema check (IFC4 / IFC4X3) and parse
        report["schema"] = str(model.schema_identifier)
        errors = _schema_errors(path)
        report["schema_errors"] = [_describe_statement(s) for s in errors]
        found.problems += [f"{path}: {text}" for text in report["schema_errors"]]
        try:
            found.site = load_ifc_site(path)
            check_sites_runnable([found.site])  # every pose within reach of its device
        except InputError as error:
            report["robot_error"] = str(error)
            found.problems.append(str(error))
    else:
        from apprentice.site.file import load_site

        found.site = load_site(path)
        check_sites_runnable([found.site])
    if not found.problems:
        site = found.site
        report.update(
            valid=True,
            targets=len(site.targets),
            materials=len(site.materials),
            instances=sum(1 for c in site.components if c.family != "workpiece"),
        )
    return found
