"""Joint-space motion planning with OMPL and MuJoCo collision checking.

A Reach follows its whole BIM pose sequence: the first pose is reached by an OMPL
plan (RRTConnect unless configured otherwise) from the current configuration to
an IK solution of that pose, shortcut greedily afterwards; each further pose of
the sequence is approached along a straight Cartesian segment (IK every few
centimetres, the way MoveIt's Cartesian paths do), or by another OMPL plan when
the segment is long. A carried board is first lifted straight off its support.

Every state and every motion is checked on a private copy of the MuJoCo model
with per-geom margins (robot links 12 mm, tool bodies 6 mm, tool tips 4 mm;
cylinders become their bounding boxes, which MuJoCo collides much faster). Only
the moving device looks for contacts; the other devices are obstacles. The board
a gripper holds moves with the TCP and is checked pair by pair (``mj_geomDistance``
after a box-vs-sphere broad phase) against the scene, the other boards and every
robot link.

Contacts are allowed in two cases only: a held board touching its own gripper,
and a tool tip (suction cup, nail-gun nose, screw bit) touching a board within a
few centimetres of a *contact point* -- the final pose of a Reach to a material or
an operation instance, or the start of a motion. Everything else is a collision.

"Another plan" walks a fixed list of candidates (other IK branches first, then
routes through a lifted via point, then other planners) and keeps the first whose
route differs from every rejected plan's (``Alternatives.differs``: joints 1-3 by
0.2 rad or the TCP by 0.1 m, Hausdorff); none such is "no different plan". Seeds
derive from the configured seed and the request, and OMPL stops after a budget of
state checks rather than a time limit, so a seeded run is reproducible on any
machine. Trajectories are timed by TOPP-RA on the curve the servo follows, with the
held board's torques (:mod:`apprentice.planning.executed`), and their samples are
collision-checked; a carry found in joint space is projected onto the level
manifold where that is free, else its plan says it is not level.
"""

from __future__ import annotations

import math
import time
import zlib
from collections.abc import Sequence

import numpy as np

from apprentice.cell.model import CellModel, DeviceModel
from apprentice.errors import PlanningError
from apprentice.planning.alternatives import Alternatives, max_deviation
from apprentice.planning.carry import CarryMoves
from apprentice.planning.checking import CollisionChecker, HeldPart
from apprentice.planning.dynamics import Dynamics
from apprentice.planning.ik import IKSolver
from apprentice.planning.ompl_search import PLANNERS, ompl_path
from apprentice.planning.planner_core import MotionPlan, PlannerConfig
from apprentice.planning.timing import time_parameterise
from apprentice.planning.tool_moves import ToolMoves
from apprentice.scene.pose import Pose

__all__ = [
    "PLANNERS",
    "HeldPart",
    "MotionPlan",
    "MotionPlanner",
    "PlannerConfig",
    "max_deviation",
    "ompl_path",
    "time_parameterise",
]


def _stable_seed(*parts: object) -> int:
    text = "|".join(str(p) for p in parts)
    return (zlib.crc32(text.encode()) & 0x3FFFFFFF) + 1


# -- the planner -----------------------------------------------------------------
class MotionPlanner(CarryMoves, ToolMoves, Alternatives):
    """Plans Reach / Withdraw motions of the cell's devices (IK + OMPL + Cartesian)."""

    def __init__(self, cell: CellModel, config: PlannerConfig | None = None) -> None:
        self.cell = cell
        self.config = config or PlannerConfig()
        if self.config.planner not in PLANNERS:
            raise PlanningError(
                "bad_planner",
                f"unknown OMPL planner {self.config.planner!r}",
                {"valid": sorted(PLANNERS)},
            )
        self._max_checks = 0
        self.checker = CollisionChecker(
            cell,
            held_clearance=self.config.held_clearance,
            edge_fraction=self.config.edge_fraction,
        )
        self.solvers = {name: IKSolver(cell.model, d) for name, d in cell.devices.items()}
        self.dynamics = Dynamics(cell)

    # -- public API ------------------------------------------------------------------
    def prepare(
        self,
        qpos: np.ndarray,
        mocap_pos: np.ndarray,
        mocap_quat: np.ndarray,
        device: str,
        held: HeldPart | None,
        contact_points: Sequence[Sequence[float]],
    ) -> DeviceModel:
        model = self.cell.devices[device]
        self.checker.sync(qpos, mocap_pos, mocap_quat)
        self.checker.begin(model, held, contact_points, self.config.contact_radius)
        return model

    def plan_poses(
        self,
        device_name: str,
        start: np.ndarray,
        poses: Sequence[Pose],
        *,
        start_pose: Pose,
        rejected: Sequence[np.ndarray] = (),
        key: str = "",
        cartesian_only: bool = False,
        lift: float = 0.0,
        free_transport: bool = False,
        prefix_path: np.ndarray | None = None,
    ) -> MotionPlan:
        """A motion through ``poses`` from configuration ``start`` (checker prepared).

        ``cartesian_only``: a straight TCP move (Withdraw). ``rejected``: joint
        paths the new plan must differ from by more than ``min_deviation``.
        ``lift``: first back the TCP off this far along its tool axis when that
        straight move is free (a board is lifted off its stack before it travels).
        """
        started = time.perf_counter()
        checks0 = self.checker.checks
        cfg = self.config
        device = self.cell.devices[device_name]
        solver = self.solvers[device_name]
        if not poses:
            return self._finish(
                device, np.array([start]), start_pose, (), "none", "current", 0, started, checks0
            )
        if cartesian_only:
            path = self._cartesian(device, start, start_pose, poses[-1])
            if path is None:
                raise self._blocked(device, start, poses, 0, start_pose, "cartesian")
            if rejected and all(max_deviation(path, r) <= cfg.min_deviation for r in rejected):
                raise PlanningError(
                    "no_alternative",
                    "no different plan: a straight retreat has no alternative",
                    {"rejected": len(rejected)},
                )
            return self._finish(
                device, path, start_pose, poses, "cartesian", "current", 0, started, checks0
            )
        # prefix_path: the lift already made (``start`` is its end), for the last resort
        prefix: np.ndarray | None = prefix_path
        if lift > 0.0:
            prefix = self._cartesian(
                device, start, start_pose, start_pose.translated_local(0.0, 0.0, -lift)
            )
            if prefix is not None:
                start = prefix[-1]
        first = poses[0]
        failures: list[tuple[str, str]] = []
        last_error: PlanningError | None = None
        carrying = self.checker.held_part is not None and not free_transport
        if carrying:
            # level, low transport: the board's tilt and height are limited, and the
            # carry is first tried as level Cartesian routes (arc / straight / detours)
            self._limit_transport(device, start, first)
            lifted = start_pose.translated_local(0.0, 0.0, -lift) if prefix is not None else None
            for label, route in self._carry_routes(lifted or start_pose, first, start):
                seed = _stable_seed(cfg.seed, key, label)
                if not self._route_clear(device, start, route):
                    failures.append((label, "blocked"))
                    continue
                path = self._cartesian_route(device, start, route)
                if path is None:
                    failures.append((label, "blocked"))
                    continue
                try:
                    path = self._follow(device, path, poses, cfg.planner, seed, start_pose)
                except PlanningError as error:
                    last_error = error
                    failures.append((label, error.kind))
                    continue
                if prefix is not None:
                    path = np.vstack((prefix, path[1:]))
                if rejected and not all(self.differs(path, r) for r in rejected):
                    failures.append((label, "too_close"))
                    continue
                try:
                    return self._finish(
                        device,
                        path,
                        start_pose,
                        poses,
                        "cartesian",
                        label,
                        seed,
                        started,
                        checks0,
                        failures,
                    )
                except PlanningError as error:  # its executed curve is not free
                    last_error = error
                    failures.append((label, error.kind))
                    continue
            # no level route is free (another arm parked in the board's sweep, say): plan
            # in joint space under the height limit only, and say so in the plan
            self.checker.limit_transport(math.inf, self.checker.height_limit)
        branches = solver.branches(first, prefer=start)
        if not branches:
            raise PlanningError(
                "unreachable",
                f"{device_name} has no inverse kinematics solution for pose 0",
                {"pose_index": 0, "partial_path": [start_pose.as_list()], "device": device_name},
            )
        candidates = self._candidates(len(branches), bool(rejected))
        self._max_checks = 0
        if self.checker.held_part is not None and not free_transport:
            # a carry no level route could make: joint-space planning of the two
            # nearest branches on a quarter of the budget, not all eight on the full one;
            # another plan for it goes on through the other candidates on that budget
            # (and then on to the last resort below, as the first plan does)
            if not rejected:
                candidates = candidates[:2]
            self._max_checks = cfg.max_checks // 4
        for candidate in candidates:
            seed = _stable_seed(cfg.seed, key, candidate.label)
            goal = branches[candidate.branch].q
            if candidate.via is None and any(
                float(np.max(np.abs(goal[:3] - r[-1][:3]))) <= cfg.min_deviation and len(r) == 2
                for r in rejected
            ):
                failures.append((candidate.label, "wrist_flip"))
                continue
            try:
                path = self._route(
                    device, start, branches[candidate.branch], poses, candidate, seed, start_pose
                )
            except PlanningError as error:
                last_error = error
                failures.append((candidate.label, error.kind))
                continue
            if prefix is not None:
                path = np.vstack((prefix, path[1:]))
            if self.checker.held_part is not None:
                # a carry found in joint space: projected onto the level manifold where
                # that is free (else it stays as found, and its plan says it is not level)
                level = self._level_projection(device, path)
                if level is not None:
                    path = level
            if rejected and not all(self.differs(path, r) for r in rejected):
                failures.append((candidate.label, "too_close"))
                continue
            try:
                return self._finish(
                    device,
                    path,
                    start_pose,
                    poses,
                    candidate.planner,
                    branches[candidate.branch].branch
                    + (f"+via{candidate.via}" if candidate.via else ""),
                    seed,
                    started,
                    checks0,
                    failures,
                )
            except PlanningError as error:  # its executed curve is not free
                last_error = error
                failures.append((candidate.label, error.kind))
                continue
        if carrying and self.checker.height_limit != math.inf:
            # The last resort, an unconstrained carry marked "level": false in the plan:
            # the cell leaves no carry under the height limit either (the sheathing cell's
            # tool arm and CNC canopy); and another plan than an unconstrained carry is
            # looked for where that was found (the lift prefix goes into that search).
            self.checker.limit_transport(math.inf, math.inf)
            try:
                plan = self.plan_poses(
                    device_name,
                    start,
                    poses,
                    start_pose=start_pose,
                    rejected=rejected,
                    key=key + "|free",
                    free_transport=True,
                    prefix_path=prefix if rejected else None,
                )
            except PlanningError:
                pass
            else:
                if prefix is not None and not rejected:
                    plan = self._finish(
                        device,
                        np.vstack((prefix, plan.waypoints[1:])),
                        start_pose,
                        poses,
                        plan.planner,
                        plan.branch,
                        plan.seed,
                        started,
                        checks0,
                        failures,
                    )
                plan.data["transport"] = "unconstrained"
                return plan
        if last_error is None and not rejected:
            last_error = PlanningError(
                "collision",
                f"{device_name}: no collision-free, level carry to pose 0",
                {"pose_index": 0, "tried": failures, "device": device_name},
            )
        if rejected:
            raise PlanningError(
                "no_alternative",
                f"no different plan: none for {device_name} differs by more than "
                f"{cfg.min_deviation} rad (arm joints) or {cfg.min_workspace_deviation} m "
                f"(TCP route) from the {len(rejected)} rejected",
                {"rejected": len(rejected), "tried": failures},
            )
        assert last_error is not None
        raise last_error
