"""Value types of the primitive registry."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Literal

from apprentice.primitives.conditions import EFFECT_ONLY, Condition

PrimitiveKind = Literal["motion", "sensing", "reasoning"]
Role = Literal["material", "target", "indicator"]

PRIMITIVE_KINDS: tuple[str, ...] = ("motion", "sensing", "reasoning")
ROLES: tuple[str, ...] = ("material", "target", "indicator")

#: High-level operations, the workpiece field that lists their methods, the
#: upper-layer cell they fill, and their transit and bottom KB sessions.
HIGH_LEVEL_OPERATIONS: dict[str, dict[str, str]] = {
    "material_processing": {
        "field": "processing_m",
        "cell": "MM",
        "transit": "TM",
        "bottom": "MP",
        "start": "start_material_processing",
        "family": "processing",
    },
    "connection": {
        "field": "connection",
        "cell": "CC",
        "transit": "TC",
        "bottom": "C",
        "start": "start_connection",
        "family": "connection",
    },
    "finishing": {
        "field": "processing_t",
        "cell": "TT",
        "transit": "TF",
        "bottom": "F",
        "start": "start_finishing",
        "family": "processing",
    },
}

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")


@dataclass(frozen=True, slots=True)
class Primitive:
    """A skill primitive: a reusable motion, sensing or reasoning skill.

    ``roles`` are the parameter roles it accepts (a Reach takes the poses of a
    ``material``, ``target`` or ``indicator``); ``irreversible`` marks primitives
    whose effect cannot be undone (Nail, Screw, Cut, Drill, Caulk, Paint).

    ``requires`` are its preconditions and ``effects`` what its execution makes true
    (:mod:`apprentice.primitives.conditions`): the session checks both against the
    sensed scene, the preconditions just before every execution.
    """

    name: str
    kind: PrimitiveKind
    roles: tuple[Role, ...] = ()
    irreversible: bool = False
    description: str = ""
    requires: tuple[Condition, ...] = ()
    effects: tuple[Condition, ...] = ()

    def __post_init__(self) -> None:
        if not _NAME.match(self.name):
            raise ValueError(f"primitive name {self.name!r} is not an identifier")
        if self.kind not in PRIMITIVE_KINDS:
            raise ValueError(
                f"primitive {self.name}: kind {self.kind!r} is not one of {PRIMITIVE_KINDS}"
            )
        for role in self.roles:
            if role not in ROLES:
                raise ValueError(f"primitive {self.name}: role {role!r} is not one of {ROLES}")
        if self.irreversible and self.kind != "motion":
            raise ValueError(f"primitive {self.name}: only motion primitives can be irreversible")
        object.__setattr__(self, "requires", tuple(self.requires))
        object.__setattr__(self, "effects", tuple(self.effects))
        for condition in (*self.requires, *self.effects):
            if not isinstance(condition, Condition):
                raise ValueError(
                    f"primitive {self.name}: {condition!r} is not a Condition "
                    "(apprentice.primitives.conditions)"
                )
        for condition in self.requires:
            if condition.kind in EFFECT_ONLY:
                raise ValueError(
                    f"primitive {self.name}: {condition.kind!r} is an effect, not a precondition"
                )

    @property
    def is_motion(self) -> bool:
        return self.kind == "motion"


@dataclass(frozen=True, slots=True)
class Action:
    """What is decided at a step: a primitive and, for Reach-like ones, a parameter role.

    Knowledge is stored against actions (``Reach(material)`` and ``Reach(target)``
    are different decisions). The text form is ``Name`` or ``Name(role)``;
    ``Grasp`` and ``Grasp()`` are the same action.
    """

    primitive: str
    role: Role | None = None

    def __str__(self) -> str:
        return self.primitive if self.role is None else f"{self.primitive}({self.role})"

    @classmethod
    def parse(cls, text: str) -> Action:
        if cls is Action:
            # A session parses the same few action texts at every step: Actions are
            # immutable values, so one parse per text serves them all.
            return _parse_action(text)
        return cls._parse(text)

    @classmethod
    def _parse(cls, text: str) -> Action:
        text = text.strip()
        match = re.fullmatch(r"([A-Za-z_][A-Za-z0-9_\-]*)\s*(?:\(\s*([A-Za-z_]*)\s*\))?", text)
        if match is None:
            raise ValueError(f"{text!r} is not a primitive like 'Grasp' or 'Reach(material)'")
        name, role = match.group(1), match.group(2) or None
        if role is not None and role not in ROLES:
            raise ValueError(f"{text!r}: parameter role {role!r} is not one of {ROLES}")
        return cls(name, role)  # type: ignore[arg-type]


@lru_cache(maxsize=1024)
def _parse_action(text: str) -> Action:
    return Action._parse(text)


@dataclass(frozen=True, slots=True)
class BottomCell:
    """One cell of a bottom-layer array.

    ``kind`` says how the cell is sensed: ``reach`` is 1 once the tool robot has
    been At the instance's start point (latched); ``motion`` is ``value`` once
    ``primitive`` has completed on the instance; ``withdraw`` is 1 once the tool
    robot has withdrawn after all motions of the instance.
    """

    name: str
    kind: Literal["reach", "motion", "withdraw"]
    primitive: str | None = None
    value: int = 1

    def __post_init__(self) -> None:
        if self.kind not in ("reach", "motion", "withdraw"):
            raise ValueError(
                f"bottom cell {self.name}: kind {self.kind!r} is not reach|motion|withdraw"
            )
        if self.kind == "motion" and not self.primitive:
            raise ValueError(f"bottom cell {self.name}: a motion cell names its primitive")
        if self.value == 0:
            raise ValueError(f"bottom cell {self.name}: goal value must be non-zero")


@dataclass(frozen=True, slots=True)
class Method:
    """A low-level operation method (nailing, screwing, cutting, ...).

    ``motion_id`` is its id within its high-level operation's session (the
    transit rows and the bottom TT cell). ``cells`` is the bottom-layer array:
    the standard TR/TT/RR of Table 7 unless a custom array is declared.
    """

    name: str
    operation: str
    motion_id: int
    motion: str
    cells: tuple[BottomCell, ...] = field(default=())

    def __post_init__(self) -> None:
        if not _NAME.match(self.name):
            raise ValueError(f"method name {self.name!r} is not an identifier")
        if self.operation not in HIGH_LEVEL_OPERATIONS:
            raise ValueError(
                f"method {self.name}: operation {self.operation!r} is not one of "
                f"{tuple(HIGH_LEVEL_OPERATIONS)}"
            )
        if self.motion_id <= 0:
            raise ValueError(f"method {self.name}: motion_id must be a positive integer")
        if not self.cells:
            standard = (
                BottomCell("TR", "reach"),
                BottomCell("TT", "motion", self.motion, self.motion_id),
                BottomCell("RR", "withdraw"),
            )
            object.__setattr__(self, "cells", standard)
        names = [c.name for c in self.cells]
        if len(set(names)) != len(names):
            raise ValueError(f"method {self.name}: bottom cells must have distinct names")
        if not any(c.kind == "motion" for c in self.cells):
            raise ValueError(f"method {self.name}: a bottom array needs at least one motion cell")

    @property
    def start_primitive(self) -> str:
        return f"start_{self.name}"

    @property
    def motions(self) -> tuple[str, ...]:
        """The motion primitives that must complete for an instance to be done."""
        return tuple(c.primitive for c in self.cells if c.kind == "motion" and c.primitive)

    @property
    def session(self) -> str:
        return HIGH_LEVEL_OPERATIONS[self.operation]["bottom"]
