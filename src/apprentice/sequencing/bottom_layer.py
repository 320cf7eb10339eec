"""The bottom layer of the Scene Distance Array: one instance of a method (a nail, a cut).

``start_<method>`` puts the method's next pending instance on this layer; each step
senses the tool against the instance (TR latched), returns to the transit layer by
default transitions 1 and 3 when the instance is done, or asks for one of the
tool's motions.
"""

from __future__ import annotations

from typing import Any

import apprentice.sequencing.arrays as arrays
from apprentice.primitives.base import Method
from apprentice.scene.at import at
from apprentice.sequencing.safety import SafetyChecks
from apprentice.sequencing.session_state import _Bottom
from apprentice.twin.base import Outcome, SceneView


class BottomLayer(SafetyChecks):
    """The bottom layer's steps and options (a part of Session)."""

    def _bottom_parameters(self) -> dict[str, Any]:
        if self._bottom is None:
            return {}
        return {"instance": self._bottom.instance.name, "device": self._bottom.device}

    def _step_bottom(self, scene: SceneView) -> bool:
        assert self._upper is not None and self._bottom is not None
        bottom = self._bottom
        session = bottom.method.session
        if not bottom.reached:
            tolerance = self.site.tolerance_for(bottom.method.name)
            if at(scene.tcp(bottom.device), scene.pose(bottom.instance.name), tolerance):
                bottom.reached = True  # TR is latched
        goal = arrays.bottom_goal(bottom.method)
        current = arrays.bottom_current(
            scene,
            bottom.method,
            bottom.instance.name,
            self._upper.workpiece.name,
            bottom.device,
            bottom.reached,
        )
        sda = arrays.bottom_sda(bottom.method, goal, current)
        if sda.is_zero:
            # Default transitions 1 and 3: the instance is done; back to the transit layer.
            self._record(
                layer="bottom",
                session=session,
                sda=sda,
                decided_by="default",
                proposal=None,
                primitive="return_transit",
                parameters={"instance": bottom.instance.name},
            )
            assert self._transit is not None
            self._transit.last_method = bottom.method
            self._bottom = None
            return True
        self._ask("bottom", session, sda, self._bottom_options(scene))
        return False

    def _start_method(self, method: Method, scene: SceneView) -> Outcome:
        """start_<method>: create the bottom array of the next pending instance."""
        assert self._upper is not None
        for instance in self.site.instances_of(self._upper.workpiece.name, method.name):
            if not arrays.instance_done(scene, instance.name, method):
                self._bottom = _Bottom(method, instance, self._tool_device(method))
                return Outcome(True, data={"instance": instance.name})
        return Outcome(False, "not_applicable", f"no pending {method.name} instance")

    def _bottom_options(self, scene: SceneView) -> tuple[str, ...]:
        """The tool's motions on this instance; when a precondition blocks one of them
        (the board moved, the tool holds a board), ``return_transit`` too, so that a person
        can leave the instance and put things right on the upper layer."""
        assert self._bottom is not None
        device = self.site.device(self._bottom.device)
        options: list[str] = []
        if "Reach" in device.primitives:
            options.append("Reach(indicator)")
        options.extend(m for m in self._bottom.method.motions if m in device.primitives)
        if "Withdraw" in device.primitives:
            options.append("Withdraw")
        if self._blocked(options, "bottom", scene):
            options.append("return_transit")
        return tuple(options)
