"""Sensing in the MuJoCo twin: TCPs and boards re-sensed from the simulation.

The TCPs are read from their sites (angles kept near the planned pose's), the
boards from their bodies, or, with ``sensing="markers"``, from the ArUco marker
camera (:mod:`apprentice.twin.mujoco.markers`). The sensed poses go into the shared
:class:`~apprentice.twin.world.WorldState`; :meth:`MujocoSensing.sense` applies
the site's detection noise through :class:`~apprentice.twin.world.WorldScene`.
Placing boards (a drift fault, a test, the ROS 2 cell's world) lives here too.
"""

from __future__ import annotations

import mujoco

from apprentice.cell.model import DeviceModel, matrix_pose, pose_quat
from apprentice.scene.pose import Pose
from apprentice.twin.base import SceneView
from apprentice.twin.mujoco.state import MujocoState
from apprentice.twin.world import WorldScene

#: Pose sensing of the boards: the simulation's truth, or ArUco markers on a camera.
SENSING = ("truth", "markers")
#: A board whose marker no camera has seen for this long (s) has a stale pose.
STALE_AFTER = 2.0
#: How long (s) a step that needs a stale board waits for a fresh sighting.
STALE_WAIT = 0.5


class MujocoSensing(MujocoState):
    """Sensed TCPs and board poses, and placing boards, for the MuJoCo twin."""

    # -- sensing ----------------------------------------------------------------------
    def sense(self) -> SceneView:
        return WorldScene(self.world, self._rng)

    def _sensed_tcp(self, dm: DeviceModel, reference: Pose) -> Pose:
        data = self.data
        site = dm.tcp_site
        return matrix_pose(data.site_xpos[site], data.site_xmat[site].reshape(3, 3), reference)

    def material_pose(self, name: str, reference: Pose | None = None) -> Pose:
        """Where the simulation has material ``name`` (its component frame)."""
        box = self.cell.materials[name]
        data = self.data
        centre = matrix_pose(
            data.xpos[box.body],
            data.xmat[box.body].reshape(3, 3),
            None if reference is None else reference.compose(box.centre),
        )
        return centre.compose(box.centre.inverse())

    def _sense_materials(self) -> None:
        """The world's material poses are what the simulation shows (where boards rest).

        With marker sensing, a board the camera sees (and nobody holds) is where its
        marker says; one it does not see keeps its last sensed pose.
        """
        world = self.world
        if self._markers is not None:
            from apprentice.twin.mujoco.markers import marker_errors

            readings = self._markers.read(self.data)
            self.marker_report = marker_errors(self.cell, self.data, readings)
            held = {h.material for h in self._held.values()}
            now = float(self.data.time)
            seen = self._last_seen
            for name in self.cell.materials:
                # a board set up where the site file says, or held, is known
                if name in held or name not in seen:
                    seen[name] = now
                if name in held or name not in readings:
                    if name in held:
                        world.poses[name] = self.material_pose(name, world.poses[name])
                    continue
                seen[name] = now
                world.poses[name] = readings[name].pose
            self.marker_report["stale"] = sorted(self.stale_materials())
            return
        for name in self.cell.materials:
            world.poses[name] = self.material_pose(name, world.poses[name])

    def stale_materials(self) -> dict[str, float]:
        """Boards whose marker no camera has seen for more than :data:`STALE_AFTER`
        seconds, with that time: their poses are the last sensed ones, maybe wrong."""
        seen = self._last_seen
        now = float(self.data.time)
        return {n: now - t for n, t in seen.items() if now - t > STALE_AFTER}

    def _place_material(self, name: str, pose: Pose) -> None:
        """Put a free board at ``pose`` at rest (an injected drift)."""
        box = self.cell.materials[name]
        data = self.data
        centre = pose.compose(box.centre)
        data.qpos[box.qpos_adr : box.qpos_adr + 3] = centre.position
        data.qpos[box.qpos_adr + 3 : box.qpos_adr + 7] = pose_quat(centre)
        data.qvel[box.dof_adr : box.dof_adr + 6] = 0.0
        mujoco.mj_forward(self.model, data)

    def _sync_materials(self) -> None:
        """Boards nobody holds to the world's poses, at rest (the ROS 2 cell and planner).

        The ROS 2 cell keeps its world as the cell reports it and uses this twin to
        simulate and plan; held boards follow their gripper's weld.
        """
        held = {h.material for h in self._held.values()}
        for name in self.cell.materials:
            if name not in held and name in self.world.poses:
                self._place_material(name, self.world.poses[name])
        mujoco.mj_kinematics(self.cell.model, self.data)

    def put_material(self, name: str, pose: Pose) -> None:
        """Place a free board at ``pose`` (tests, drift faults); nothing else moves."""
        self._place_material(name, pose)
        self._sense_materials()
