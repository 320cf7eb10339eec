"""End-effector steps of ``--twin ros2``: grippers and tools driven as the site file says
(:mod:`apprentice.ros2.tools`), success from the driver's answer and the sensed scene. A
mixin of :class:`~apprentice.ros2.twin.Ros2Twin`."""

from __future__ import annotations

import time
from typing import Any

from apprentice.ros2 import SensingError
from apprentice.twin.base import Outcome, Plan


class Acting:
    """Grasp, Release and tool triggers (the twin's state lives in the twin)."""

    _tools: Any
    _dead: str | None
    timings: dict[str, float]
    stale_after: float
    wire: Any
    world: Any

    def _announce(self, request: Any) -> None:
        raise NotImplementedError

    def _wait_fresh(self, *args: Any, **kwargs: Any) -> None:
        raise NotImplementedError

    def _refresh(self) -> None:
        raise NotImplementedError

    def _slipped(self, device: str) -> Outcome | None:
        """After a motion: a held board that did not follow the tool (the sensed scene
        disagrees with the grasp) is dropped from the hand and the motion fails as ``slip``."""
        world = self.world
        held = world.holding.get(device)
        if held is None:
            return None
        from apprentice.scene.at import at

        expected = world.tcp[device].compose(world.grip[device])
        if at(world.poses[held], expected, world.site.tolerance):
            return None
        off = world.poses[held].distance_to(expected)
        world.detach(device)
        return Outcome(
            False,
            "slip",
            f"{held} did not follow the tool of {device} (sensed {off:.3f} m from the grip)",
            {"material": held, "distance": round(off, 6)},
        )

    def _act(self, plan: Plan) -> Outcome:
        request = plan.request
        device = request.device
        world = self.world
        wire = self.wire.devices[device]
        primitive = request.primitive
        tolerance = world.site.tolerance_for(request.method)
        entry = wire.tool_for(primitive)
        if entry is None:
            return Outcome(False, "no_service", f"{primitive} has no ROS 2 service")
        _, tool, value = entry
        # Refuse here what must not be attempted (the world as this twin senses it).
        material: str | None = None
        if primitive == "Grasp":
            if world.holding.get(device) is not None:
                return Outcome(
                    False, "gripper_full", f"{device} already holds {world.holding[device]}"
                )
            material = world.material_under(device, request.component, tolerance)
            if material is None:
                return Outcome(
                    False, "nothing_to_grasp", f"no material sensed under the gripper of {device}"
                )
        if primitive == "Release" and world.holding.get(device) is None:
            return Outcome(False, "nothing_held", f"{device} holds nothing")
        if value is None:
            refusal = world.tool_refusal(device, request.instance, primitive, tolerance)
            if refusal is not None or request.instance is None:
                return refusal or Outcome(False, "no_instance")
        if self._dead is not None:
            raise SensingError(f"{world.site.source}: {primitive}: {self._dead}")
        self._announce(request)
        self._tools.timings = {}
        answer = self._tools.send(tool, value)
        done = time.monotonic()
        if "on_wire" in self._tools.timings:
            self.timings["on_wire"] = self._tools.timings["on_wire"]
        self.timings["arrived"] = done
        if isinstance(answer, Outcome):
            return answer
        success, message = answer
        self._wait_fresh(done, self.stale_after, f"re-detection after {primitive}")
        self._refresh()
        self.timings["sensed"] = time.monotonic()
        if not success:
            # the driver said no: its message explains (a "kind: text" answer names the kind)
            kind, _, text = message.partition(": ")
            if not text or not kind.isidentifier():
                kind, text = "failed", message
            return Outcome(False, kind, f"{tool.name}: {text}")
        if primitive == "Grasp":
            assert material is not None
            # success is the driver's answer; which board is held, the sensed scene (it must
            # follow the tool on the next motion, else that motion fails as a slip)
            world.attach(device, material)
            return Outcome(True, data={"material": material})
        if primitive == "Release":
            released = world.detach(device)
            target = next((t for t, m in world.assigned.items() if m == released), None)
            if released is not None and target is not None:
                from apprentice.scene.at import at

                goal = world.site.component(target).pose
                pose = world.poses[released]
                if not at(pose, goal, tolerance):  # sensed off its target after the release
                    off = pose.distance_to(goal)
                    return Outcome(
                        True,
                        "drift",
                        f"{released} sensed {off:.3f} m from {target} after the release",
                        {"material": released},
                    )
            return Outcome(True, data={"material": released})
        assert request.instance is not None
        world.complete(request.instance, primitive)
        return Outcome(True, data={"instance": request.instance})
