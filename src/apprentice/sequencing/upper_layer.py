"""The upper layer of the Scene Distance Array: one workpiece, from Start to Finish.

Default transition 5 takes the next target and builds its upper arrays (material,
target, how far each high-level operation is); default transition 6 finishes it.
In between the co-worker chooses one of the handling robot's motions or a
high-level operation still to do.
"""

from __future__ import annotations

import apprentice.sequencing.arrays as arrays
from apprentice.primitives.base import HIGH_LEVEL_OPERATIONS
from apprentice.scene.sda import CellSDA
from apprentice.sequencing.events import WorkpieceFinished, WorkpieceStarted
from apprentice.sequencing.safety import SafetyChecks
from apprentice.sequencing.session_state import _Upper
from apprentice.site.model import Component
from apprentice.twin.base import SceneView

OPERATION_ORDER: tuple[str, ...] = ("material_processing", "connection", "finishing")


class UpperLayer(SafetyChecks):
    """The upper layer's steps and options (a part of Session)."""

    def _start_workpiece(self, workpiece: Component) -> None:
        """Default transition 5: take the next target and build its upper arrays."""
        self._pending = None
        self._upper = _Upper(workpiece)
        self.budget.start_workpiece(len(self.site.instances_of(workpiece.name)))
        self.bus.emit(WorkpieceStarted(workpiece.name, self._index, self.site.name))
        scene = self.twin.sense()
        sda = self._upper_sda(scene)
        self._record(
            layer="upper",
            session="M",
            sda=sda,
            decided_by="default",
            proposal=None,
            primitive="Start",
            parameters={"target": workpiece.name},
        )

    # -- the upper array ----------------------------------------------------
    def _fractions(self, scene: SceneView, workpiece: Component) -> dict[str, float]:
        cached = self._fractions_cache
        if cached is not None and cached[0] is scene and cached[1] is workpiece:
            return cached[2]
        fractions: dict[str, float] = {}
        for operation in OPERATION_ORDER:
            info = HIGH_LEVEL_OPERATIONS[operation]
            names = workpiece.methods_of(info["field"])
            if not names:
                continue
            total = done = 0
            for name in dict.fromkeys(names):
                method = self.registry.method(name)
                for instance in self.site.instances_of(workpiece.name, name):
                    total += 1
                    if arrays.instance_done(scene, instance.name, method):
                        done += 1
            fractions[info["cell"]] = done / total if total else 1.0
        self._fractions_cache = (scene, workpiece, fractions)
        return fractions

    def _upper_sda(self, scene: SceneView) -> CellSDA:
        assert self._upper is not None
        workpiece = self._upper.workpiece
        current = arrays.upper_current(
            scene,
            workpiece,
            self._upper.material,
            self.handler,
            self._fractions(scene, workpiece),
            self.site.tolerance,
        )
        return arrays.upper_sda(arrays.upper_goal(workpiece), current)

    def _step_upper(self, scene: SceneView) -> bool:
        assert self._upper is not None
        sda = self._upper_sda(scene)
        if sda.is_zero:
            # Default transition 6: the workpiece is done.
            workpiece = self._upper.workpiece
            self._record(
                layer="upper",
                session="M",
                sda=sda,
                decided_by="default",
                proposal=None,
                primitive="Finish",
                parameters={"target": workpiece.name},
            )
            material = self._upper.material
            if material is not None:
                self._available.get(workpiece.type or "", {}).pop(material, None)
            self._upper = None
            self._index += 1
            self.bus.emit(WorkpieceFinished(workpiece.name, self.site.name))
            return True
        self._ask("upper", "M", sda, self._upper_options(scene))
        return False

    # -- options and proposals ---------------------------------------------
    def _motion_options(self) -> tuple[str, ...]:
        """The handling robot's upper-layer motions (tool motions need an instance)."""
        if self._handler_options is not None:
            return self._handler_options
        device = self.site.device(self.handler)
        tool_only = {m for method in self.registry.methods() for m in method.motions}
        options: list[str] = []
        for name in device.primitives:
            primitive = self.registry.primitive(name)
            if not primitive.is_motion or name in tool_only:
                continue
            if primitive.roles:
                options.extend(
                    f"{name}({r})" for r in ("material", "target") if r in primitive.roles
                )
            else:
                options.append(name)
        self._handler_options = tuple(options)
        return self._handler_options

    def _upper_options(self, scene: SceneView) -> tuple[str, ...]:
        assert self._upper is not None
        options = list(self._motion_options())
        fractions = self._fractions(scene, self._upper.workpiece)
        for operation in OPERATION_ORDER:
            info = HIGH_LEVEL_OPERATIONS[operation]
            if (
                self._upper.workpiece.methods_of(info["field"])
                and fractions.get(info["cell"], 1.0) < 1.0
            ):
                options.append(info["start"])
        return tuple(options)
