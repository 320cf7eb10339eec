"""What every kind of move of the motion planner is built from.

The planner's tuning (:class:`PlannerConfig`) and its answer (:class:`MotionPlan`),
and :class:`PlannerCore`, the base of the planner's parts (carry, tool moves,
alternatives; :class:`~apprentice.planning.ompl_planner.MotionPlanner` joins them):
straight Cartesian TCP segments with IK every few centimetres, OMPL joint-space
legs, following the rest of a pose sequence, the error for a blocked pose, and
finishing a joint path into a time-parameterised plan.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from apprentice.cell.model import (
    CellModel,
    DeviceModel,
    matrix_pose,
    pose_matrix,
    rotation_error,
)
from apprentice.errors import PlanningError
from apprentice.planning.checking import CollisionChecker
from apprentice.planning.dynamics import Dynamics
from apprentice.planning.executed import limit_ratios, parameterise
from apprentice.planning.ik import IKSolver
from apprentice.planning.ompl_search import ompl_path
from apprentice.planning.timing import densify, time_parameterise, topp
from apprentice.scene.pose import Pose


@dataclass(frozen=True, slots=True)
class PlannerConfig:
    """Tuning of the planner; the defaults meet the 50 ms median on the examples."""

    planner: str = "RRTConnect"
    #: alternative planners tried (after IK branches and via points) for "another plan"
    alternatives: tuple[str, ...] = ("RRT", "KPIECE1")
    #: OMPL stops after this many state checks (deterministic, unlike a time limit) ...
    max_checks: int = 60000
    #: ... or after this many seconds, whichever comes first (a safety net)
    timeout: float = 20.0
    #: joint-space distance (rad) between collision checks along a motion
    resolution: float = 0.02
    #: ... and between OMPL's own edge checks while it searches: every edge of its answer
    #: is then checked at ``resolution`` and the sweep bound (and the search made again
    #: at those where that finds a thin obstacle it stepped over)
    search_resolution: float = 0.04
    #: Cartesian step (m) and angular step (rad) between IK waypoints on straight segments
    cartesian_step: float = 0.025
    cartesian_angle: float = 0.05
    #: a carry route is first looked at coarsely -- one IK solution and state check
    #: every this far (m / rad, x4) -- so blocked routes are dropped before the dense,
    #: edge-checked pass (which alone makes the returned path)
    screen_step: float = 0.1
    #: consecutive BIM poses further apart than this (m) are joined in joint space
    cartesian_max: float = 0.75
    #: a joint may not jump more than this (rad) between Cartesian waypoints
    max_joint_jump: float = 0.35
    #: how far (m) from a contact point a tool tip may touch a board
    contact_radius: float = 0.05
    #: waypoint spacing (rad) of the time-parameterised trajectory
    waypoint_spacing: float = 0.04
    #: fraction of the rated joint speeds used, and the ramp time (s)
    speed_scale: float = 0.6
    #: fraction of the joint acceleration limits used by the time parameterisation (TOPP)
    accel_scale: float = 1.0
    #: fraction of the motors' torque limits the timing may use (the rest is the servo's
    #: feedback headroom)
    torque_scale: float = 0.8
    ramp: float = 0.3
    #: plans closer than this (max joint deviation, rad) to a rejected one are discarded
    min_deviation: float = 0.2
    #: heights (m) of the via points used for alternative routes
    lifts: tuple[float, ...] = (0.4, 0.8)
    seed: int = 0
    #: a carried board keeps this distance (m) from everything but its gripper, except
    #: near the pick and place points, where it may rest on its support (not sink in)
    held_clearance: float = 0.02
    #: between two collision checks no point of the arm or load moves more than this
    #: fraction of the thinnest obstacle (inflated by the moving geom's margin and width)
    edge_fraction: float = 0.5
    #: a carried board tilts at most this much (rad) beyond the tilt of its pick and place
    #: poses (level transport), ...
    level_tolerance: float = math.radians(3.0)
    #: ... and its centre stays at most this far (m) above the higher of the two
    transport_height: float = 1.0
    #: plans whose arm joints (1-3) and tool path both stay this close (rad / m) to a
    #: rejected plan are not alternatives (a wrist flip is not another plan)
    min_workspace_deviation: float = 0.1


@dataclass
class MotionPlan:
    """A collision-free, time-parameterised joint trajectory and the TCP path it follows."""

    device: str
    joint_names: tuple[str, ...]
    waypoints: np.ndarray
    times: np.ndarray
    tool_path: tuple[Pose, ...]
    planner: str
    branch: str
    seed: int
    checks: int
    planning_time: float
    data: dict[str, Any] = field(default_factory=dict)


def _slerp_matrix(ra: np.ndarray, rb: np.ndarray, t: float) -> np.ndarray:
    vec = rotation_error(ra, rb) * t
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, vec / (np.linalg.norm(vec) or 1.0), float(np.linalg.norm(vec)))
    delta = np.zeros(9)
    mujoco.mju_quat2Mat(delta, quat)
    out: np.ndarray = delta.reshape(3, 3) @ ra
    return out


#: An executed sample this close (rad, Euclidean in joint space) to the checked path is on it.
ON_PATH = 1e-3


def _off_path(samples: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Each sample's joint-space distance to the polyline ``path``."""
    if len(path) < 2:
        single: np.ndarray = np.linalg.norm(samples - path[:1], axis=1)
        return single
    a, b = path[:-1], path[1:]
    ab = b - a
    length2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
    out = np.empty(len(samples))
    for start in range(0, len(samples), 64):  # in blocks: samples x segments x dof
        s = samples[start : start + 64]
        rel = s[:, None, :] - a[None, :, :]
        t = np.clip(np.einsum("kij,ij->ki", rel, ab) / length2[None, :], 0.0, 1.0)
        gap = rel - t[:, :, None] * ab[None, :, :]
        out[start : start + 64] = np.sqrt(np.min(np.einsum("kij,kij->ki", gap, gap), axis=1))
    return out


class PlannerCore:
    """The state and building blocks MotionPlanner's parts share (set up by MotionPlanner)."""

    cell: CellModel
    config: PlannerConfig
    checker: CollisionChecker
    solvers: dict[str, IKSolver]
    dynamics: Dynamics
    #: the state-check budget of this plan's OMPL queries (0: ``config.max_checks``)
    _max_checks: int

    # -- building blocks -------------------------------------------------------------
    def _cartesian(
        self, device: DeviceModel, start_q: np.ndarray, a: Pose, b: Pose
    ) -> np.ndarray | None:
        """Joint waypoints that move the TCP straight from ``a`` to ``b`` (collision-checked)."""
        key = ("cartesian", self.checker.state_key(), start_q.tobytes(), a.as_tuple(), b.as_tuple())
        if key in self.checker.memo:  # the same segment in the same cell (see ompl_path)
            known = self.checker.memo[key]
            return None if known is None else np.array(known)
        path = self._cartesian_segment(device, start_q, a, b)
        self.checker.remember(key, None if path is None else path.copy())
        return path

    def _cartesian_segment(
        self, device: DeviceModel, start_q: np.ndarray, a: Pose, b: Pose
    ) -> np.ndarray | None:
        cfg = self.config
        solver = self.solvers[device.name]
        pa, pb = np.array(a.position), np.array(b.position)
        ra, rb = pose_matrix(a), pose_matrix(b)
        angle = float(np.linalg.norm(rotation_error(ra, rb)))
        steps = max(
            1,
            math.ceil(
                max(
                    float(np.linalg.norm(pb - pa)) / cfg.cartesian_step, angle / cfg.cartesian_angle
                )
            ),
        )
        qs = [start_q]
        for k in range(1, steps + 1):
            t = k / steps
            # the waypoints are evenly spaced: seeded with the last joint step repeated,
            # the IK starts a second-order error away and needs about one round less
            seed = qs[-1] if k == 1 else 2.0 * qs[-1] - qs[-2]
            solution = solver.solve_matrix(pa + (pb - pa) * t, _slerp_matrix(ra, rb, t), seed)
            if solution is None:
                return None
            if float(np.max(np.abs(solution.q - qs[-1]))) > cfg.max_joint_jump:
                return None
            if self.checker.motion_valid(qs[-1], solution.q, cfg.resolution) >= 0:
                return None
            qs.append(solution.q)
        return np.array(qs)

    def _joint(
        self,
        device: DeviceModel,
        start: np.ndarray,
        goal: np.ndarray,
        planner: str,
        seed: int,
    ) -> np.ndarray | None:
        """Joint path start -> goal: OMPL, after a check of the goal state."""
        if not self.checker.valid(goal):
            return None
        return ompl_path(
            self.checker,
            device,
            start,
            goal,
            planner=planner,
            seed=seed,
            max_checks=self._max_checks or self.config.max_checks,
            timeout=self.config.timeout,
            resolution=self.config.resolution,
            search_resolution=self.config.search_resolution,
        )

    def _follow(
        self,
        device: DeviceModel,
        path: np.ndarray,
        poses: Sequence[Pose],
        planner: str,
        seed: int,
        start_pose: Pose,
    ) -> np.ndarray:
        """``path`` (ending at pose 0) continued through the rest of the pose sequence."""
        cfg = self.config
        solver = self.solvers[device.name]
        for index in range(1, len(poses)):
            q = path[-1]
            here, there = poses[index - 1], poses[index]
            segment = None
            if here.distance_to(there) <= cfg.cartesian_max:
                segment = self._cartesian(device, q, here, there)
            if segment is None:
                options = solver.branches(there, prefer=q)
                if not options:
                    raise PlanningError(
                        "unreachable",
                        f"{device.name} has no inverse kinematics solution for pose {index}",
                        {
                            "pose_index": index,
                            "partial_path": [
                                start_pose.as_list(),
                                *(p.as_list() for p in poses[:index]),
                            ],
                            "device": device.name,
                        },
                    )
                for option in options:
                    segment = self._joint(device, q, option.q, planner, seed + index)
                    if segment is not None:
                        break
                if segment is None:
                    raise self._blocked(device, options[0].q, poses, index, start_pose, "path")
            path = np.vstack((path, segment[1:]))
        return path

    def _blocked(
        self,
        device: DeviceModel,
        q: np.ndarray,
        poses: Sequence[Pose],
        index: int,
        start_pose: Pose,
        what: str,
    ) -> PlanningError:
        pairs = self.checker.report(q)
        partial = [start_pose.as_list(), *(p.as_list() for p in poses[:index])]
        if what == "goal" or pairs:
            message = f"{device.name}: pose {index} is in collision" + (
                f" ({pairs[0][0]} with {pairs[0][1]})" if pairs else ""
            )
        else:
            message = f"{device.name}: no collision-free {what} to pose {index}"
        return PlanningError(
            "collision",
            message,
            {
                "pose_index": index,
                "colliding": [[a, b] for a, b, _ in pairs],
                "partial_path": partial,
                "device": device.name,
                "stage": what,
            },
        )

    def _time(
        self, device: DeviceModel, dense: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
        """TOPP-RA on the executed curve, torques with the held board (see ``executed``)."""
        cfg = self.config
        dynamics = self.dynamics
        dynamics.set_payload(device, self.checker.held_part)
        velocity = device.speed * cfg.speed_scale
        acceleration = device.accel * cfg.accel_scale
        torque = device.torque * cfg.torque_scale

        def torques(q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
            return dynamics.torques(device, q, v, a)

        # the servo follows a spline through the path, not its straight pieces: the
        # executed samples are checked as the path was (the held board included); where
        # the spline cuts a corner into something, it is fitted to a denser path
        for spacing in (0.0, 0.01, 0.0025):
            fitted = dense if spacing == 0.0 else densify(dense, spacing)
            samples, times = parameterise(fitted, velocity, acceleration, torques, torque)
            blocked = self._executed_blocked(samples, dense)
            if blocked < 0:
                break
        else:
            raise PlanningError(
                "collision",
                f"{device.name}: the executed trajectory comes into collision at sample "
                f"{blocked} of {len(samples)}",
                {"device": device.name, "sample": blocked, "stage": "executed"},
            )
        ratios = limit_ratios(samples, times, velocity, acceleration, torques, torque)
        return (
            samples,
            times,
            {
                "payload_kg": round(dynamics.payload, 2),
                "limit_ratios": {k: round(v, 4) for k, v in ratios.items()},
            },
        )

    def _executed_blocked(self, samples: np.ndarray, checked: np.ndarray) -> int:
        """The first executed sample whose motion from the one before is not free, or -1.

        Motions between samples that stay within :data:`ON_PATH` (rad) of the checked
        path ``checked`` (a polyline every motion of which was checked) are that path;
        the others are checked as it was.
        """
        checker, resolution = self.checker, self.config.resolution
        off = _off_path(samples, checked) > ON_PATH
        for k in np.flatnonzero(off[1:] | off[:-1]).tolist():
            if checker.motion_valid(samples[k], samples[k + 1], resolution) >= 0:
                return k + 1
        return -1

    def _finish(
        self,
        device: DeviceModel,
        path: np.ndarray,
        start_pose: Pose,
        poses: Sequence[Pose],
        planner: str,
        branch: str,
        seed: int,
        started: float,
        checks0: int,
        failures: Sequence[tuple[str, str]] = (),
    ) -> MotionPlan:
        cfg = self.config
        dense = densify(path, cfg.waypoint_spacing)
        timing: dict[str, Any] = {}
        if len(device.accel) and len(device.torque) and len(dense) > 1:
            dense, times, timing = self._time(device, dense)
        elif len(device.accel):
            times = topp(dense, device.speed * cfg.speed_scale, device.accel * cfg.accel_scale)
        else:
            times = time_parameterise(dense, device.speed * cfg.speed_scale, cfg.ramp)
        solver = self.solvers[device.name]
        frames = [solver.fk(q) for q in dense]  # the TCP along the path
        tool: list[Pose] = [start_pose]
        reference = start_pose
        for pos, rot in frames[1:-1]:
            reference = matrix_pose(pos, rot, reference)
            tool.append(reference)
        if len(dense) > 1:
            pos, rot = frames[-1]
            tool.append(matrix_pose(pos, rot, poses[-1] if poses else reference))
        data: dict[str, Any] = {"skipped": [list(f) for f in failures]} if failures else {}
        data.update(timing)
        held = self.checker.held_part
        if held is not None:
            # the board's tilt and centre height from the same TCP frames (what
            # CollisionChecker.held_tilt computes after placing the arm once more)
            tilts = [
                (
                    math.acos(min(1.0, abs(float((rot @ held.rotation)[2, 2])))),
                    float(pos[2] + (rot @ held.position)[2]),
                )
                for pos, rot in frames
            ]
            data["max_tilt"] = round(max(t for t, _ in tilts), 5)
            data["max_load_height"] = round(max(z for _, z in tilts), 4)
            data["level"] = bool(data["max_tilt"] <= self.checker.tilt_limit_used)
            data["carry"] = {
                "material": held.material,
                "tilt_deg": round(math.degrees(data["max_tilt"]), 1),
                "height": round(data["max_load_height"], 3),
                "level": data["level"],
            }
        return MotionPlan(
            device=device.name,
            joint_names=device.joint_names,
            waypoints=dense,
            times=times,
            tool_path=tuple(tool),
            planner=planner,
            branch=branch,
            seed=seed,
            checks=self.checker.checks - checks0,
            planning_time=time.perf_counter() - started,
            data=data,
        )
