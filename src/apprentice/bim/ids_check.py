"""Robot-ready as a specification: an IDS file checked with ifctester, failures as BCF.

:data:`DEFAULT_IDS` (``data/rules/robot-ready.ids``, buildingSMART IDS 1.0) says what a
robot-ready export must have: fasteners sized and typed, each in the assembly it joins,
and every piece and fastener with its RBT_Table9 attributes. :func:`check_ids` runs an IDS
over an opened model and groups the outcome by rule (one line per requirement that
fails, with how many elements fail it out of how many it applies to);
:func:`write_bcf` writes one BCF topic per failing element (bcf-client), listing every
rule that element fails, for the designer's tool to open.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from apprentice.bim.ifc_file import entity_label
from apprentice.errors import InputError

__all__ = ["DEFAULT_IDS", "IdsReport", "check_ids", "default_ids_path", "write_bcf"]

DEFAULT_IDS = "robot-ready.ids"


def default_ids_path() -> Path:
    return Path(str(resources.files("apprentice") / "data" / "rules" / DEFAULT_IDS))


@dataclass
class IdsReport:
    """The outcome by rule, and the failing elements with the rules each one fails."""

    ids: str
    title: str
    rules: list[dict[str, Any]] = field(default_factory=list)
    failing: dict[int, tuple[Any, list[str]]] = field(default_factory=dict)

    @property
    def failed(self) -> bool:
        return any(not r["passed"] for r in self.rules)

    def lines(self) -> list[str]:
        """One line per failing rule: ``spec: requirement: N of M fail (e.g. ...)``."""
        out = []
        for r in self.rules:
            if r["passed"]:
                continue
            example = f" (e.g. {r['example']})" if r.get("example") else ""
            out.append(
                f"IDS {self.ids}: {r['specification']}: {r['requirement']}: {r['failed']} of "
                f"{r['applicable']} elements fail{example}"
            )
        return out

    def to_json(self) -> dict[str, Any]:
        return {
            "ids": self.ids,
            "title": self.title,
            "rules": self.rules,
            "failing_elements": len(self.failing),
        }


def check_ids(model: Any, ids_path: str | Path | None = None) -> IdsReport:
    """Check ``model`` against an IDS file (default: the shipped robot-ready one)."""
    from ifctester import ids as ifctester_ids

    path = Path(ids_path) if ids_path is not None else default_ids_path()
    try:
        spec = ifctester_ids.open(str(path), validate=True)
    except FileNotFoundError:
        raise InputError("no such IDS file", file=str(path), field="--ids") from None
    except Exception as exc:  # xmlschema / ElementTree errors: not an IDS 1.0 file
        first = " ".join(str(exc).split())[:200]
        raise InputError(f"not a valid IDS 1.0 file: {first}", file=str(path)) from None
    spec.validate(model)
    report = IdsReport(path.name, str(spec.info.get("title") or path.name))
    for specification in spec.specifications:
        applicable = len(specification.applicable_entities)
        if not specification.requirements:
            continue
        for requirement in specification.requirements:
            text = requirement.to_string("requirement", specification, requirement)
            failures = list(requirement.failures)
            rule: dict[str, Any] = {
                "specification": specification.name,
                "requirement": text,
                "applicable": applicable,
                "failed": len(failures),
                "passed": not failures,
            }
            if failures:
                first = failures[0]
                rule["example"] = f"{entity_label(first['element'])}: {first.get('reason', '')}"
            report.rules.append(rule)
            for failure in failures:
                element = failure["element"]
                entry = report.failing.setdefault(element.id(), (element, []))
                entry[1].append(f"{specification.name}: {text} ({failure.get('reason', '')})")
        if applicable == 0 and specification.minOccurs not in (0, "0"):
            report.rules.append(
                {
                    "specification": specification.name,
                    "requirement": "applies to at least one element",
                    "applicable": 0,
                    "failed": 1,
                    "passed": False,
                }
            )
    return report


def write_bcf(report: IdsReport, path: str | Path) -> Path:
    """A BCF 2.1 file with one topic per failing element (title: class, name, GlobalId;
    description: every rule it fails), viewpoint on the element where it is placed."""
    from bcf.v2.bcfxml import BcfXml

    path = Path(path)
    bcf = BcfXml.create_new(f"{report.title}: {report.ids}")
    for element, reasons in report.failing.values():
        title = " - ".join(
            str(v) for v in (element.is_a(), getattr(element, "Name", None), element.GlobalId) if v
        )
        topic = bcf.add_topic(title[:255], "\n".join(reasons), "apprentice bim validate")
        if getattr(element, "ObjectPlacement", None) is not None and element.is_a("IfcElement"):
            try:
                topic.add_viewpoint(element)
            except Exception:
                pass
    bcf.save(path)
    return path
