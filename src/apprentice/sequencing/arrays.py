"""The state arrays of the three layers, computed from a sensed scene.

Upper layer (Table 1), transit layer (Table 2) and bottom layer (Table 7);
functions here are pure: they read a :class:`~apprentice.twin.base.SceneView`-
like object and the BIM, and never a record of which primitives ran.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

from apprentice.primitives.base import HIGH_LEVEL_OPERATIONS, BottomCell, Method
from apprentice.scene.at import Tolerance, at
from apprentice.scene.pose import Pose
from apprentice.scene.sda import UPPER_CELLS, CellSDA, TransitSDA
from apprentice.site.model import Component

BOTTOM_LAYER = "bottom"


class Sensed(Protocol):
    def pose(self, component: str) -> Pose: ...
    def tcp(self, device: str) -> Pose: ...
    def held_by(self, device: str) -> str | None: ...
    def withdrawn_from(self, device: str) -> str | None: ...
    def completed(self, instance: str) -> frozenset[str]: ...


def instance_done(scene: Sensed, instance: str, method: Method) -> bool:
    done = scene.completed(instance)
    return bool(done) and all(m in done for m in method.motions)


def upper_goal(workpiece: Component) -> dict[str, float]:
    """GSA of Table 1 for a target workpiece."""
    return {
        "MM": 1.0 if workpiece.processing_m else 0.0,
        "MT": 1.0,
        "MR": 0.0,
        "TT": 1.0 if workpiece.processing_t else 0.0,
        "RM": 0.0,
        "RT": 0.0,
        "RR": 1.0,
        "CC": 1.0 if workpiece.connection else 0.0,
    }


def upper_current(
    scene: Sensed,
    workpiece: Component,
    material: str | None,
    handler: str,
    fractions: dict[str, float],
    tolerance: Tolerance,
) -> dict[str, float]:
    """CSA of Table 1. ``fractions`` maps MM/TT/CC to the fraction of instances done."""
    tcp = scene.tcp(handler)
    current = {
        "MM": fractions.get("MM", 0.0),
        "TT": fractions.get("TT", 0.0),
        "CC": fractions.get("CC", 0.0),
    }
    if material is not None:
        material_pose = scene.pose(material)
        current["MT"] = 1.0 if at(material_pose, workpiece.pose, tolerance) else 0.0
        current["MR"] = 1.0 if scene.held_by(handler) == material else 0.0
        current["RM"] = 1.0 if at(tcp, material_pose, tolerance) else 0.0
    current["RT"] = 1.0 if at(tcp, workpiece.pose, tolerance) else 0.0
    current["RR"] = 1.0 if scene.withdrawn_from(handler) == workpiece.name else 0.0
    return current


def upper_sda(goal: dict[str, float], current: dict[str, float]) -> CellSDA:
    return CellSDA.difference("upper", UPPER_CELLS, goal, current)


def transit_rows(
    scene: Sensed,
    methods: Sequence[Method],
    instances: Sequence[Sequence[Component]],
) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """(current, goal) rows of Table 2: finished and needed instances per method id."""
    current: list[tuple[int, int]] = []
    goal: list[tuple[int, int]] = []
    for method, group in zip(methods, instances, strict=True):
        done = sum(1 for c in group if instance_done(scene, c.name, method))
        current.append((method.motion_id, done))
        goal.append((method.motion_id, len(group)))
    return current, goal


def transit_sda(current: list[tuple[int, int]], goal: list[tuple[int, int]]) -> TransitSDA:
    return TransitSDA.of(current, goal)


def bottom_goal(method: Method) -> dict[str, float]:
    return {cell.name: float(cell.value) for cell in method.cells}


def bottom_current(
    scene: Sensed,
    method: Method,
    instance: str,
    workpiece: str,
    tool: str,
    reached: bool,
) -> dict[str, float]:
    """CSA of Table 7 (or a custom bottom array). ``reached`` is the latched TR."""
    done = scene.completed(instance)
    all_motions = bool(done) and all(m in done for m in method.motions)
    current: dict[str, float] = {}
    for cell in method.cells:
        current[cell.name] = float(
            _cell_value(cell, scene, done, all_motions, workpiece, tool, reached)
        )
    return current


def _cell_value(
    cell: BottomCell,
    scene: Sensed,
    done: frozenset[str],
    all_motions: bool,
    workpiece: str,
    tool: str,
    reached: bool,
) -> int:
    if cell.kind == "reach":
        return 1 if reached else 0
    if cell.kind == "motion":
        return cell.value if cell.primitive in done else 0
    return 1 if all_motions and scene.withdrawn_from(tool) == workpiece else 0


def bottom_sda(method: Method, goal: dict[str, float], current: dict[str, float]) -> CellSDA:
    return CellSDA.difference("bottom", [c.name for c in method.cells], goal, current)


def operation_field(operation: str) -> str:
    return HIGH_LEVEL_OPERATIONS[operation]["field"]
