"""Checking a primitive's preconditions and effects against the sensed scene.

The conditions are data on each primitive (:mod:`apprentice.primitives.conditions`);
here they meet a :class:`Situation`: the scene as the twin senses it now, the
device that would act, the workpiece and its material. :func:`failed_condition`
gives the first condition that does not hold, in plain words naming the devices,
boards and distances involved, or None when all hold. The session asks it for
every option it offers, before it plans a chosen motion, and again just before
anything executes, whoever decided the step.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from apprentice.primitives.base import Primitive
from apprentice.primitives.conditions import Condition
from apprentice.scene.at import Tolerance, at
from apprentice.site.model import Component, Device
from apprentice.twin.base import SceneView


@dataclass(frozen=True, slots=True)
class Situation:
    """What a condition is evaluated on.

    ``device`` acts (the handler on the upper layer, the tool device below);
    ``tools`` are the devices that execute the pending methods of the operation a
    ``start_*`` primitive opens (empty otherwise); ``material`` is the board picked
    for the workpiece (None before one is picked); ``cell`` every device of the cell
    (who else may hold the board).
    """

    scene: SceneView
    device: Device
    workpiece: Component
    material: str | None
    tolerance: Tolerance
    cell: tuple[Device, ...] = ()
    tools: tuple[Device, ...] = ()
    instance: str | None = None


def failed_condition(
    primitive: Primitive,
    role: str | None,
    situation: Situation,
    conditions: Iterable[Condition] | None = None,
) -> str | None:
    """The first of ``primitive``'s preconditions (or of ``conditions``) that does not
    hold in ``situation``, as one plain sentence; None when every one holds."""
    for condition in primitive.requires if conditions is None else conditions:
        if not condition.applies_to(role):
            continue
        problem = _problem(condition, primitive.name, situation)
        if problem is not None:
            return problem
    return None


def missing_effect(primitive: Primitive, role: str | None, situation: Situation) -> str | None:
    """The first of ``primitive``'s effects not sensed after it executed, or None."""
    return failed_condition(primitive, role, situation, primitive.effects)


def _distance(situation: Situation, material: str) -> str:
    pose = situation.scene.pose(material)
    target = situation.workpiece.pose
    metres = math.dist((pose.x, pose.y, pose.z), (target.x, target.y, target.z))
    return f"{metres:.3f} m from it"


def _problem(condition: Condition, name: str, s: Situation) -> str | None:
    kind = condition.kind
    device = s.device.name
    scene = s.scene
    if kind == "holds_nothing":
        held = scene.held_by(device)
        if held is not None:
            return f"{name} needs {device} to hold no material, but {device} holds {held}"
        return None
    if kind == "holds_material":
        held = scene.held_by(device)
        if s.material is None or held != s.material:
            what = "nothing" if held is None else held
            board = s.material or f"a board for {s.workpiece.name}"
            return f"{name} needs {device} to hold {board}, but {device} holds {what}"
        return None
    if kind in ("material_at_target", "material_secured"):
        if s.material is None:
            return f"{name} needs a board for {s.workpiece.name}, and none has been picked yet"
        if at(scene.pose(s.material), s.workpiece.pose, s.tolerance):
            return None
        if kind == "material_secured":
            working = {d.name for d in s.tools} if s.tools else {device}
            holder = _holder(s, s.material)
            if holder is not None and holder not in working:
                return None
            return (
                f"{name} needs {s.material} At its target {s.workpiece.name} or held by "
                f"another device than {' and '.join(sorted(working))}; it is "
                f"{_distance(s, s.material)}"
                + (f" and held by {holder}" if holder else " and held by none")
            )
        return (
            f"{name} needs {s.material} At its target {s.workpiece.name}, but it is "
            f"{_distance(s, s.material)}"
        )
    if kind == "tools_free":
        for tool in s.tools:
            held = scene.held_by(tool.name)
            if held is not None:
                return (
                    f"{name} needs its tool device {tool.name} to hold no material, but "
                    f"{tool.name} holds {held}"
                )
        return None
    if kind == "end_effector":
        carried = s.device.end_effectors
        if not carried:
            return None  # a device that lists none carries what its primitives need
        words = condition.words
        if any(w in e.lower() for e in carried for w in words):
            return None
        return (
            f"{name} needs {device} to carry a {' or '.join(words)} end effector, but it "
            f"carries {', '.join(carried)}"
        )
    if kind == "completed":
        if s.instance is None or name in scene.completed(s.instance):
            return None
        return f"{name} on {s.instance} is not sensed complete"
    # the last kind of CONDITION_KINDS: "withdrawn"
    if scene.withdrawn_from(device) == s.workpiece.name:
        return None
    return f"{device} is not sensed withdrawn from {s.workpiece.name} after {name}"


def _holder(s: Situation, material: str) -> str | None:
    for device in (s.device, *s.tools, *s.cell):
        if s.scene.held_by(device.name) == material:
            return device.name
    return None
