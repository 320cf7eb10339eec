"""Preconditions and effects of primitives, as data.

A :class:`Condition` names one fact about the sensed scene, in a small fixed
vocabulary (:data:`CONDITION_KINDS`). A primitive lists what must hold before it
executes (``requires``) and what its execution makes true (``effects``); the
sequencing engine checks them against the scene it senses just before every
execution, whoever decided it (``apprentice.sequencing.preconditions``). Nothing
here reads a scene: these are values that say *what* is checked.

Words used by the kinds:

* the *acting device* executes the primitive: the handling robot on the upper
  layer, the method's tool device on the bottom layer;
* the *material* is the board picked for the workpiece; its *target* is the
  workpiece's installed pose;
* the *tool devices* of a ``start_<operation>`` or ``start_<method>`` are the
  devices that execute the pending methods of that operation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

#: What a condition can say, and its sentence when it holds (for docs and explanations).
CONDITION_KINDS: Final[dict[str, str]] = {
    "holds_nothing": "the acting device holds no material",
    "holds_material": "the acting device holds the workpiece's material",
    "material_at_target": "the workpiece's material is At its target",
    "material_secured": (
        "the workpiece's material is At its target or held by a device other than the acting one"
    ),
    "tools_free": "the tool devices of the operation hold no material",
    "end_effector": "the acting device carries the end effector named by the value",
    "completed": "the primitive is sensed complete on its operation instance",
    "withdrawn": "the acting device has withdrawn from the workpiece",
}

#: Kinds that only make sense as effects (what an execution leaves behind).
EFFECT_ONLY: Final[frozenset[str]] = frozenset({"completed", "withdrawn"})

_ROLES: Final[tuple[str, ...]] = ("material", "target", "indicator")


@dataclass(frozen=True, slots=True)
class Condition:
    """One fact about the sensed scene.

    ``value`` qualifies the kind: for ``end_effector`` the words an end effector's
    name may contain, separated by ``|`` (``"nail"`` matches ``nail-gun``). ``roles``
    limits the condition to actions with one of these parameter roles
    (``Reach(indicator)`` but not ``Reach(target)``); empty means every role.
    """

    kind: str
    value: str = ""
    roles: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in CONDITION_KINDS:
            raise ValueError(f"condition kind {self.kind!r} is not one of {tuple(CONDITION_KINDS)}")
        if self.kind == "end_effector" and not self.words:
            raise ValueError("an end_effector condition names the end effector (value)")
        for role in self.roles:
            if role not in _ROLES:
                raise ValueError(f"condition {self.kind}: role {role!r} is not one of {_ROLES}")

    @property
    def words(self) -> tuple[str, ...]:
        return tuple(w.strip().lower() for w in self.value.split("|") if w.strip())

    def applies_to(self, role: str | None) -> bool:
        return not self.roles or role in self.roles

    def __str__(self) -> str:
        text = CONDITION_KINDS[self.kind]
        if self.kind == "end_effector":
            text = f"the acting device carries a {' or '.join(self.words)} end effector"
        if self.roles:
            text += f" (for {', '.join(self.roles)})"
        return text


def conditions(*specs: str | Condition) -> tuple[Condition, ...]:
    """Conditions from short texts: ``"holds_nothing"``, ``"end_effector=nail"``."""
    out: list[Condition] = []
    for spec in specs:
        if isinstance(spec, Condition):
            out.append(spec)
            continue
        kind, _, value = spec.partition("=")
        out.append(Condition(kind.strip(), value.strip()))
    return tuple(out)


#: What a tool primitive of each high-level operation needs besides its end effector.
#: Connection and finishing work on a placed workpiece; material preparation works on
#: a board that is placed or held by another device (the case studies' handling arm
#: holds the timber while the saw cuts it and the tool arm drills it).
OPERATION_TOOL_REQUIRES: Final[dict[str, tuple[Condition, ...]]] = {
    "connection": conditions("holds_nothing", "material_at_target"),
    "finishing": conditions("holds_nothing", "material_at_target"),
    "material_processing": conditions("holds_nothing", "material_secured"),
}

#: What ``start_<operation>`` and every ``start_<method>`` of it need: the workpiece
#: placed (or secured, for preparation) and its tool devices free of material, so
#: that an operation is never opened that its tool motions could not execute.
OPERATION_START_REQUIRES: Final[dict[str, tuple[Condition, ...]]] = {
    "connection": conditions("material_at_target", "tools_free"),
    "finishing": conditions("material_at_target", "tools_free"),
    "material_processing": conditions("material_secured", "tools_free"),
}
