"""Validation of a knowledge export before anything of it is counted.

``kb import`` and ``kb merge`` add another robot's knowledge to a KB. An export is
checked here completely first, so a bad one is refused (exit 2, naming the file,
the entry and the field) and the target KB stays byte-identical:

* the top level: ``format``, ``version`` (the integer 1), ``entries``, ``provenance``;
* every entry: a known session, an SDA key of that session's grammar (upper cells
  in Table 1's order, transit rows ``id:remaining``, bottom cells ``NAME=value``),
  the transit method set matching its key, a registered primitive, an integer count
  in ``1 .. MAX_COUNT`` and an integer ``last_seq`` in ``0 .. MAX_SEQ``;
* every provenance line: a known session, its SDA key and primitive as above, text
  fields as text.

Unknown keys are refused with the valid ones listed (a typo would otherwise drop
data silently).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any, NoReturn

from apprentice.errors import InputError
from apprentice.knowledge.base import SESSIONS, TRANSIT_SESSIONS
from apprentice.primitives.base import Action
from apprentice.primitives.registry import Registry, default_registry
from apprentice.scene.sda import UPPER_CELLS, methods_key

#: What a knowledge export says it is (``kb export`` writes it, ``kb import`` checks it).
EXPORT_FORMAT = "apprentice-knowledge"
EXPORT_VERSION = 1

__all__ = ["MAX_COUNT", "MAX_SEQ", "check_export", "check_sda_key"]

#: No robot executes one step under one SDA a trillion times; a larger count is damage
#: (and sums of such counts stay far below SQLite's 2**63).
MAX_COUNT = 2**40
MAX_SEQ = 2**53
MAX_KEY = 4096

_TOP_KEYS = ("format", "version", "entries", "provenance")
_ENTRY_KEYS = ("session", "sda", "methods", "primitive", "count", "last_seq")
_PROVENANCE_KEYS = (
    "session",
    "sda",
    "primitive",
    "robot",
    "coworker",
    "decided_by",
    "outcome",
    "time",
    "source",
    "decision_id",
    "site",
    "cell",
)
_BOTTOM_SESSIONS = frozenset(SESSIONS) - TRANSIT_SESSIONS - {"M"}
_CELL_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")
_NUMBER = re.compile(r"-?[0-9]+(?:\.[0-9]+)?(?:e[-+]?[0-9]+)?\Z")
_ROW = re.compile(r"([0-9]{1,9}):(-?[0-9]{1,9})\Z")


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def check_sda_key(session: str, key: str) -> str | None:
    """Why ``key`` is not an SDA key of ``session``, or None if it is one."""
    if len(key) > MAX_KEY:
        return f"an SDA key of {len(key)} characters (at most {MAX_KEY})"
    if key == "0":
        return None
    if session in TRANSIT_SESSIONS:
        rows: list[tuple[int, int]] = []
        for row in key.split(","):
            match = _ROW.match(row)
            if match is None:
                return f"transit row {_short(row)} is not 'method id:remaining'"
            rows.append((int(match.group(1)), int(match.group(2))))
        if rows != sorted(rows):
            return "transit rows are not in sorted order"
        return None
    seen: list[str] = []
    for cell in key.split(","):
        name, equals, value = cell.partition("=")
        if not equals or not _CELL_NAME.match(name) or not _NUMBER.match(value):
            return f"cell {_short(cell)} is not 'NAME=number'"
        number = float(value)
        if number == 0 or not math.isfinite(number):
            return f"cell {name} is {value}: zero cells are not written, values are finite"
        if name in seen:
            return f"cell {name} appears twice"
        seen.append(name)
    if session == "M":
        unknown = [n for n in seen if n not in UPPER_CELLS]
        if unknown:
            return f"{unknown[0]!r} is not an upper-layer cell ({', '.join(UPPER_CELLS)})"
        if seen != [c for c in UPPER_CELLS if c in seen]:
            return f"upper cells are not in Table 1's order ({', '.join(UPPER_CELLS)})"
    return None


def _transit_methods(key: str) -> str:
    if key == "0":
        return ""
    pending = []
    for row in key.split(","):
        method, _, number = row.partition(":")
        if method != "0" and number != "0":
            pending.append(int(method))
    return methods_key(pending)


class _Checker:
    def __init__(self, file: str, registry: Registry) -> None:
        self.file = file
        self.registry = registry

    def fail(
        self,
        message: str,
        component: str | None = None,
        field: str | None = None,
        valid: Any = None,
    ) -> NoReturn:
        raise InputError(message, file=self.file, component=component, field=field, valid=valid)

    def keys(self, item: Mapping[Any, Any], allowed: tuple[str, ...], where: str) -> None:
        for key in item:
            if key not in allowed:
                self.fail(f"unknown key {_short(key)}", where, None, allowed)

    def text(self, item: Mapping[str, Any], name: str, where: str, *, required: bool) -> str:
        if name not in item:
            if required:
                self.fail(f"missing field {name!r}", where, name)
            return ""
        value = item[name]
        if not isinstance(value, str):
            self.fail(f"expected text, got {_short(value)}", where, name)
        return value

    def integer(
        self, item: Mapping[str, Any], name: str, where: str, low: int, high: int
    ) -> int | None:
        if name not in item:
            return None
        value = item[name]
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(f"expected an integer, got {_short(value)}", where, name)
        if not low <= value <= high:
            shown = (
                str(value) if abs(value) < 10**20 else f"an integer of {value.bit_length()} bits"
            )
            self.fail(f"must be between {low} and {high}, got {shown}", where, name)
        return value

    def session_key_primitive(self, item: Mapping[str, Any], where: str) -> tuple[str, str]:
        session = self.text(item, "session", where, required=True)
        if session not in SESSIONS:
            self.fail(f"unknown session {_short(session)}", where, "session", SESSIONS)
        sda = self.text(item, "sda", where, required=True)
        problem = check_sda_key(session, sda)
        if problem is not None:
            self.fail(f"not an SDA key of session {session}: {problem}", where, "sda")
        primitive = self.text(item, "primitive", where, required=True)
        try:
            action = Action.parse(primitive)
        except ValueError:
            self.fail(f"{_short(primitive)} is not a primitive", where, "primitive")
        if not self.registry.has_primitive(action.primitive):
            self.fail(
                f"unknown primitive {_short(action.primitive)}",
                where,
                "primitive",
                [p.name for p in self.registry.primitives()],
            )
        return session, sda


def check_export(data: object, *, file: str, registry: Registry | None = None) -> None:
    """Raise :class:`InputError` at the first problem of a decoded knowledge export."""
    check = _Checker(file, registry if registry is not None else default_registry())
    if not isinstance(data, dict):
        check.fail(f"not an apprentice knowledge export (format {EXPORT_FORMAT!r})")
    check.keys(data, _TOP_KEYS, "")
    if data.get("format") != EXPORT_FORMAT:
        check.fail(f"not an apprentice knowledge export (format {EXPORT_FORMAT!r})", None, "format")
    version = data.get("version")
    if isinstance(version, bool) or version != EXPORT_VERSION:
        check.fail(f"unsupported version {_short(version)}", None, "version", [str(EXPORT_VERSION)])
    for name in ("entries", "provenance"):
        if not isinstance(data.get(name, []), list):
            check.fail(f"expected a list, got {_short(data.get(name))}", None, name)
    for index, item in enumerate(data.get("entries", [])):
        where = f"entries[{index}]"
        if not isinstance(item, dict):
            check.fail("expected a mapping", where)
        check.keys(item, _ENTRY_KEYS, where)
        session, sda = check.session_key_primitive(item, where)
        methods = check.text(item, "methods", where, required=False)
        if session in TRANSIT_SESSIONS:
            expected = _transit_methods(sda)
            if "methods" in item and methods != expected:
                check.fail(
                    f"methods {_short(methods)} do not match the key's pending methods "
                    f"{expected!r}",
                    where,
                    "methods",
                )
        elif methods:
            check.fail(f"only transit sessions have methods, got {_short(methods)}", where)
        if "count" not in item:
            check.fail("missing field 'count'", where, "count")
        check.integer(item, "count", where, 1, MAX_COUNT)
        check.integer(item, "last_seq", where, 0, MAX_SEQ)
    for index, item in enumerate(data.get("provenance", [])):
        where = f"provenance[{index}]"
        if not isinstance(item, dict):
            check.fail("expected a mapping", where)
        check.keys(item, _PROVENANCE_KEYS, where)
        check.session_key_primitive(item, where)
        for name in _PROVENANCE_KEYS[3:]:
            check.text(item, name, where, required=False)
