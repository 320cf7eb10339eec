"""``bim validate``: is an IFC (or a site file) valid and robot-ready?

:func:`validate_file` checks an IFC's STEP text (:mod:`apprentice.bim.ifc_integrity`),
its schema with express rules (IfcOpenShell's validator), and the robot attributes by
reading it as a site (every pose within reach of its device); a site file is read and
checked for reach. It returns what was found; the command prints it.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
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


def _schema_errors(target: Any) -> list[dict[str, Any]]:
    """IfcOpenShell's schema validation with express (where-) rules of a path or model."""
    import ifcopenshell.validate

    validate: Any = ifcopenshell.validate
    logger = validate.json_logger()
    with _compiled_rules_cached():
        validate.validate(target, logger, express_rules=True)
    return [dict(s) for s in logger.statements if s.get("level", "error") == "error"]


@contextmanager
def _compiled_rules_cached() -> Iterator[None]:
    """Reuse the compiled where-rules between runs.

    IfcOpenShell's rule executor parses its generated ``rules/IFC4.py``, rewrites every
    assert with pytest's assertion rewriter and compiles it on every call: 10-12 s of a
    validation, the same each time. The code object is cached (marshal, keyed by the
    rules' source, Python and pytest versions) under ``$XDG_CACHE_HOME/apprentice``;
    the executor runs unchanged on it."""
    import ast
    import builtins
    import hashlib
    import marshal
    import os
    import sys
    import types

    import _pytest
    import ifcopenshell.express.rule_executor as executor
    from _pytest.assertion import rewrite

    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "apprentice"

    class Cached:
        def __init__(self, code: Any, cache: Path | None) -> None:
            self.code, self.cache = code, cache

    def cache_file(source: str) -> Path:
        key = f"{sys.version}|{_pytest.__version__}|{source}".encode()
        return base / f"ifc-rules-{hashlib.sha256(key).hexdigest()[:24]}.marshal"

    def parse(source: str, *args: Any, **kwargs: Any) -> Any:
        cache = cache_file(source)
        try:
            return Cached(marshal.loads(cache.read_bytes()), None)
        except (OSError, ValueError, EOFError, TypeError):
            tree = ast.parse(source, *args, **kwargs)
            setattr(tree, "_apprentice_cache", cache)  # noqa: B010 (an ast node takes it)
            return tree

    real_rewrite = rewrite.rewrite_asserts

    def rewrite_asserts(mod: Any, *args: Any, **kwargs: Any) -> None:
        if not isinstance(mod, Cached):
            real_rewrite(mod, *args, **kwargs)

    def compile_(tree: Any, *args: Any, **kwargs: Any) -> Any:
        if isinstance(tree, Cached):
            return tree.code
        code = builtins.compile(tree, *args, **kwargs)
        cache = getattr(tree, "_apprentice_cache", None)
        if cache is not None:
            try:
                cache.parent.mkdir(parents=True, exist_ok=True)
                tmp = cache.with_suffix(f".{os.getpid()}.tmp")
                tmp.write_bytes(marshal.dumps(code))
                tmp.replace(cache)
            except OSError:
                pass  # a read-only home: no cache, the same result
        return code

    saved = (executor.__dict__.get("ast"), executor.__dict__.get("compile"))
    setattr(executor, "ast", types.SimpleNamespace(parse=parse))  # noqa: B010
    setattr(executor, "compile", compile_)  # noqa: B010
    setattr(rewrite, "rewrite_asserts", rewrite_asserts)  # noqa: B010
    try:
        yield
    finally:
        setattr(rewrite, "rewrite_asserts", real_rewrite)  # noqa: B010
        setattr(executor, "ast", saved[0])  # noqa: B010
        if saved[1] is None:
            delattr(executor, "compile")
        else:
            setattr(executor, "compile", saved[1])  # noqa: B010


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


def group_problems(problems: list[str]) -> list[str]:
    """Schema problems grouped by rule: the same text on many entities is one line with
    how many entities break it and the first of them (735 lines said less than 12)."""
    kinds: dict[str, list[str]] = {}
    for text in problems:
        where, _, rest = text.partition(": ") if text.startswith("component ") else ("", "", text)
        kinds.setdefault(rest, []).append(where.removeprefix("component "))
    out = []
    for rest, wheres in kinds.items():
        named = [w for w in wheres if w]
        if len(wheres) == 1:
            out.append(f"component {named[0]}: {rest}" if named else rest)
        else:
            first = f", e.g. {named[0]}" if named else ""
            out.append(f"{len(wheres)} entities: {rest}{first}")
    return out


def validate_file(
    path: str | Path, *, ids: str | Path | None = None, bcf: str | Path | None = None
) -> Validation:
    """Check an IFC against its schema and the robot attributes (or check a site file).

    A site file that cannot be read, or whose poses are out of reach, raises
    InputError as any bad input does. ``ids`` (a path) checks an IFC against an
    IDS file too (``bcf`` alone: the shipped robot-ready IDS), ``bcf`` writes its failures
    as BCF (one topic per failing element)."""
    from apprentice.site.reach import check_sites_runnable

    path = Path(path)
    found = Validation({"file": str(path), "valid": False})
    report = found.report
    if path.suffix.lower() == ".ifc":
        from apprentice.bim.ifc_import import open_ifc, site_of
        from apprentice.bim.ifc_integrity import check_ifc_file

        try:
            check_ifc_file(path)  # truncated or damaged STEP text, reported like the rest
        except InputError as error:
            report["integrity_error"] = str(error)
            found.problems.append(str(error))
            found.damaged = True
            return found
        notes: list[str] = []
        model = open_ifc(path, notes)  # schema check (IFC4 / IFC4X3) and parse, once
        report["schema"] = str(model.schema_identifier)
        errors = _schema_errors(path if notes else model)  # a migrated file: as written
        report["schema_errors"] = [_describe_statement(s) for s in errors]
        found.problems += [f"{path}: {text}" for text in group_problems(report["schema_errors"])]
        if ids is not None or bcf is not None:
            from apprentice.bim.ids_check import check_ids, write_bcf

            checked = check_ids(model, ids)
            report["ids"] = checked.to_json()
            found.problems += [f"{path}: {line}" for line in checked.lines()]
            if bcf is not None:
                write_bcf(checked, bcf)
                report["bcf"] = {"file": str(bcf), "topics": len(checked.failing)}
        try:
            found.site = site_of(model, path)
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
