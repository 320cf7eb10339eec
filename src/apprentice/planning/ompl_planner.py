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
maximum joint deviation from every rejected plan exceeds 0.2 rad. Seeds derive
from the configured seed and the request, and OMPL stops after a budget of state
checks rather than a time limit, so a seeded run is reproducible on any machine.
Trajectories are time-parameterised from the joint speed limits with trapezoidal
ramps, coming to rest where the path turns sharply.
"""

from __future__ import annotations

import math
import time
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from apprentice.errors import PlanningError
from apprentice.planning.checking import CollisionChecker, HeldPart
from apprentice.planning.ik import IKSolution, IKSolver
from apprentice.planning.ompl_search import PLANNERS, ompl_path
from apprentice.planning.timing import densify, time_parameterise, topp
from apprentice.scene.pose import Pose
from apprentice.twin.cell_model import (
    CellModel,
    DeviceModel,
    matrix_pose,
    pose_matrix,
    rotation_error,
)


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


#: How far (m) a carry route may first slide the board away from the robot's base.
SLIDE_OUT = 0.4


def max_deviation(a: np.ndarray, b: np.ndarray, samples: int = 64) -> float:
    """Maximum joint deviation (rad) between two paths compared at equal path fractions."""
    if len(a) == 0 or len(b) == 0:
        return math.inf
    sa, sb = _resample(a, samples), _resample(b, samples)
    return float(np.max(np.abs(sa - sb)))


def _resample(path: np.ndarray, samples: int) -> np.ndarray:
    if len(path) == 1:
        return np.repeat(path, samples, axis=0)
    lengths = np.concatenate(([0.0], np.cumsum(np.max(np.abs(np.diff(path, axis=0)), axis=1))))
    if lengths[-1] <= 0.0:
        return np.repeat(path[:1], samples, axis=0)
    u = np.linspace(0.0, lengths[-1], samples)
    return np.array([np.interp(u, lengths, path[:, j]) for j in range(path.shape[1])]).T


def _slerp_matrix(ra: np.ndarray, rb: np.ndarray, t: float) -> np.ndarray:
    vec = rotation_error(ra, rb) * t
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, vec / (np.linalg.norm(vec) or 1.0), float(np.linalg.norm(vec)))
    delta = np.zeros(9)
    mujoco.mju_quat2Mat(delta, quat)
    out: np.ndarray = delta.reshape(3, 3) @ ra
    return out


def _rz_matrix(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _stable_seed(*parts: object) -> int:
    text = "|".join(str(p) for p in parts)
    return (zlib.crc32(text.encode()) & 0x3FFFFFFF) + 1


# -- the planner -----------------------------------------------------------------
@dataclass
class _Candidate:
    branch: int
    via: float | None
    planner: str
    label: str


class MotionPlanner:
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

    def _via(
        self, device: DeviceModel, start: np.ndarray, goal: np.ndarray, lift: float
    ) -> np.ndarray | None:
        """A configuration whose TCP is ``lift`` metres above the middle of start and goal."""
        solver = self.solvers[device.name]
        pa, ra = solver.fk(start)
        pb, rb = solver.fk(goal)
        mid = (pa + pb) / 2.0 + np.array([0.0, 0.0, lift])
        rot = _slerp_matrix(ra, rb, 0.5)
        seed = (start + goal) / 2.0
        solution = solver.solve_matrix(mid, rot, seed)
        if solution is None or not self.checker.valid(solution.q):
            return None
        return solution.q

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
                    "a straight retreat has no alternative",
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
            if rejected and not all(self.differs(path, r) for r in rejected):
                failures.append((candidate.label, "too_close"))
                continue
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
                f"no plan for {device_name} differs by more than {cfg.min_deviation} rad from "
                f"the {len(rejected)} rejected",
                {"rejected": len(rejected), "tried": failures},
            )
        assert last_error is not None
        raise last_error

    # -- carrying ------------------------------------------------------------------------
    def _limit_transport(self, device: DeviceModel, start: np.ndarray, first: Pose) -> None:
        """Tilt and height limits of the held board for this carry (see PlannerConfig)."""
        cfg = self.config
        checker = self.checker
        held = checker.held_part
        assert held is not None
        tilt0, z0 = checker.held_tilt(start)
        rot = pose_matrix(first)
        board = rot @ held.rotation
        tilt1 = math.acos(min(1.0, abs(float(board[2, 2]))))
        z1 = float(first.z + (rot @ held.position)[2])
        checker.limit_transport(
            max(tilt0, tilt1) + cfg.level_tolerance, max(z0, z1) + cfg.transport_height
        )

    def _carry_routes(
        self, start: Pose, goal: Pose, q_start: np.ndarray | None = None
    ) -> Iterator[tuple[str, list[Pose]]]:
        """Level TCP routes from ``start`` to ``goal``, lowest and shortest first.

        Every route rises (if needed) to a transport height, travels level -- along an
        arc around the robot's base, straight, or through a side detour -- and comes
        down onto ``goal``; orientations are interpolated about the vertical only when
        both ends are level, so the board stays level throughout; the last ones are arcs
        on which it turns the long way round instead. Routes are built one at a time
        (most carries take the first or second, and a Pose per waypoint of all of them
        cost as much as checking one).
        """
        cfg = self.config
        base = np.array(self.checker.device_mount().position)
        pa, pb = np.array(start.position), np.array(goal.position)
        ra, rb = pose_matrix(start), pose_matrix(goal)
        low = max(pa[2], pb[2])
        heights = [low, low + 0.3, low + 0.6]
        heights = [h for h in heights if h - low <= cfg.transport_height]
        flat = pb[:2] - pa[:2]
        length = float(np.linalg.norm(flat))
        side = np.array([-flat[1], flat[0]]) / length if length > 1e-6 else np.array([1.0, 0.0])
        a0, b0 = pa[:2] - base[:2], pb[:2] - base[:2]
        t0, t1 = math.atan2(a0[1], a0[0]), math.atan2(b0[1], b0[0])
        sweep = (t1 - t0 + math.pi) % (2 * math.pi) - math.pi
        device = self.cell.devices[self.checker.device_name()]
        if q_start is not None and device.arm is not None:
            # an arc turns joint 1 by about the sweep: the short way round can run into
            # its limit (+-185 degrees behind the robot), then the arc goes the long way
            j1 = float(q_start[0]) + sweep
            if not device.lower[0] <= j1 <= device.upper[0]:
                sweep -= math.copysign(2.0 * math.pi, sweep)

        def arc(h: float, out: float = 0.0) -> list[np.ndarray]:
            r0, r1 = float(np.linalg.norm(a0)) + out, float(np.linalg.norm(b0)) + out
            n = max(2, math.ceil(abs(sweep) * max(r0, r1) / 0.3))
            pts = []
            for k in range(n + 1):
                u = k / n
                r, t = r0 + (r1 - r0) * u, t0 + sweep * u
                pts.append(np.array([base[0] + r * math.cos(t), base[1] + r * math.sin(t), h]))
            return pts

        # the board's turn about the vertical the other way round (a long board that
        # turns the short way can sweep through a post or the arm; the long way it turns
        # its other end past them): only when both ends are level alike, so that turning
        # the start about the vertical reaches the goal
        spin_d = rb @ ra.T
        yaw = math.atan2(spin_d[1, 0], spin_d[0, 0])
        long_way = yaw - math.copysign(2.0 * math.pi, yaw) if abs(yaw) > 1e-6 else 2.0 * math.pi
        level_alike = float(np.linalg.norm(rotation_error(_rz_matrix(yaw) @ ra, rb))) < 1e-6

        def slerped(points: list[np.ndarray], turn: float | None = None) -> list[Pose]:
            """``turn``: the board turns by this much (rad) about the vertical instead
            of the shortest way from the start's orientation to the goal's."""
            kept = [points[0]]
            for p in points[1:]:
                if float(np.linalg.norm(p - kept[-1])) > 1e-4:
                    kept.append(p)
            # the board turns (about the vertical) while it travels level, not on the
            # way up or down
            pairs = list(zip(kept[:-1], kept[1:], strict=True))
            total = sum(float(np.linalg.norm((b - a)[:2])) for a, b in pairs)
            run = 0.0
            poses: list[Pose] = [start]
            for a, b in pairs:
                run += float(np.linalg.norm((b - a)[:2]))
                t = run / total if total > 1e-6 else 1.0
                rot = _slerp_matrix(ra, rb, t) if turn is None else _rz_matrix(turn * t) @ ra
                poses.append(matrix_pose(b, rot, start if t < 0.5 else goal))
            poses[-1] = goal
            return poses

        def rigid(h: float, turn_first: bool) -> list[Pose]:
            """The arc with the board turning with the arm (fixed relative to it), and
            its turn to the goal's yaw made on the spot at one end: a long board that
            turns while it sweeps round the base swings its inner end through the
            arm's own foot and column."""
            up, down = np.array([pa[0], pa[1], h]), np.array([pb[0], pb[1], h])
            middle = arc(h)
            spin = _rz_matrix(sweep)
            r_first = spin.T @ rb if turn_first else ra
            items = [(pa, ra), (up, ra)]
            if turn_first:
                items.append((up, r_first))
            n = len(middle) - 1
            items.extend(
                (p, _rz_matrix(sweep * k / n) @ r_first) for k, p in enumerate(middle[1:-1], 1)
            )
            items.append((down, spin @ r_first))
            if not turn_first:
                items.append((down, rb))
            items.append((pb, rb))
            kept = items[:1]
            for p, r in items[1:]:
                last_p, last_r = kept[-1]
                moved = float(np.linalg.norm(p - last_p))
                if moved + float(np.linalg.norm(rotation_error(last_r, r))) > 1e-4:
                    kept.append((p, r))
            kept[-1] = (pb, rb)
            half = len(kept) // 2
            poses = [start]
            for k, (p, r) in enumerate(kept[1:-1], 1):
                poses.append(matrix_pose(p, r, start if k < half else goal))
            poses.append(goal)
            return poses

        for h in heights:
            up, down = np.array([pa[0], pa[1], h]), np.array([pb[0], pb[1], h])
            yield f"carry-arc-h{h - low:.1f}", slerped([pa, *arc(h), pb])
            yield f"carry-line-h{h - low:.1f}", slerped([pa, up, down, pb])
        for h in heights[:2]:
            for first in (True, False):
                yield (
                    f"carry-turn{'first' if first else 'last'}-h{h - low:.1f}",
                    rigid(h, first),
                )
        # a board picked next to the robot can lie under its foot (a cylinder on a riser):
        # it slides out away from the base before it rises or turns
        outward = a0 / (float(np.linalg.norm(a0)) or 1.0)
        for h in heights[:2]:
            slid = np.array([*(pa[:2] + SLIDE_OUT * outward), pa[2]])
            yield f"carry-out-arc-h{h - low:.1f}", slerped([pa, slid, *arc(h, SLIDE_OUT), pb])
        for h in heights[1:2] or heights[:1]:
            up, down = np.array([pa[0], pa[1], h]), np.array([pb[0], pb[1], h])
            for d in (0.7, -0.7, 1.4, -1.4):
                mid = np.array([*((pa[:2] + pb[:2]) / 2 + d * side), h])
                yield f"carry-detour{d:+.1f}-h{h - low:.1f}", slerped([pa, up, mid, down, pb])
        if level_alike:
            for h in heights:
                yield f"carry-arc-long-h{h - low:.1f}", slerped([pa, *arc(h), pb], long_way)
            for h in heights:
                slid = np.array([*(pa[:2] + SLIDE_OUT * outward), pa[2]])
                yield (
                    f"carry-out-arc-long-h{h - low:.1f}",
                    slerped([pa, slid, *arc(h, SLIDE_OUT), pb], long_way),
                )

    def _route_clear(self, device: DeviceModel, start: np.ndarray, route: Sequence[Pose]) -> bool:
        """A coarse look along a TCP route: is any state on it in collision (or out of the
        transport limits)?

        IK every ``screen_step`` with one state check there -- a quarter of the dense
        pass's waypoints and none of its edge checks -- so most blocked routes cost a few
        dozen checks instead of hundreds. Only a state that is certainly on the route
        rejects it: where the coarse IK fails or jumps, the dense pass decides.
        """
        key = (
            "look",
            self.checker.state_key(),
            start.tobytes(),
            tuple(p.as_tuple() for p in route),
        )
        known = self.checker.memo.get(key)
        if known is None:
            known = self._board_along(route) and self._look_along(device, start, route)
            self.checker.remember(key, known)
        return bool(known)

    def _board_along(self, route: Sequence[Pose]) -> bool:
        """The cheapest look: the held board alone along the route, every ``screen_step``,
        against what does not move with the arm (CollisionChecker.board_clear). Most
        blocked routes are blocked by a post, a wall or a stand, found here without IK."""
        for pa, pb, ra, rb, steps in self._screen_legs(route):
            for k in range(1, steps + 1):
                t = k / steps
                if not self.checker.board_clear(pa + (pb - pa) * t, _slerp_matrix(ra, rb, t)):
                    return False
        return True

    def _screen_legs(
        self, route: Sequence[Pose]
    ) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]]:
        """Each leg of ``route`` (positions, rotations) and how many samples the coarse
        looks take on it: one per ``screen_step`` of the dense Cartesian spacing."""
        cfg = self.config
        coarse = cfg.screen_step / cfg.cartesian_step
        for a, b in zip(route[:-1], route[1:], strict=True):
            pa, pb = np.array(a.position), np.array(b.position)
            ra, rb = pose_matrix(a), pose_matrix(b)
            angle = float(np.linalg.norm(rotation_error(ra, rb)))
            dense = max(
                float(np.linalg.norm(pb - pa)) / cfg.cartesian_step, angle / cfg.cartesian_angle
            )
            yield pa, pb, ra, rb, max(1, math.ceil(dense / coarse))

    def _look_along(self, device: DeviceModel, start: np.ndarray, route: Sequence[Pose]) -> bool:
        cfg = self.config
        solver = self.solvers[device.name]
        coarse = cfg.screen_step / cfg.cartesian_step  # dense waypoints per coarse one
        q = start
        for pa, pb, ra, rb, steps in self._screen_legs(route):
            for k in range(1, steps + 1):
                t = k / steps
                solution = solver.solve_matrix(pa + (pb - pa) * t, _slerp_matrix(ra, rb, t), q)
                if solution is None or float(np.max(np.abs(solution.q - q))) > (
                    cfg.max_joint_jump * coarse
                ):
                    # the long IK step may just have lost its way: the stretch is walked at
                    # the dense spacing, and the route is out only if that fails too (the
                    # dense pass would stop there as well)
                    fine = math.ceil(coarse)
                    for j in range(1, fine + 1):
                        u = (k - 1 + j / fine) / steps
                        solution = solver.solve_matrix(
                            pa + (pb - pa) * u, _slerp_matrix(ra, rb, u), q
                        )
                        if solution is None or (
                            float(np.max(np.abs(solution.q - q))) > cfg.max_joint_jump
                        ):
                            return False
                        q = solution.q
                else:
                    q = solution.q
                if not self.checker.valid(q):
                    return False
        return True

    def _cartesian_route(
        self, device: DeviceModel, start: np.ndarray, route: Sequence[Pose]
    ) -> np.ndarray | None:
        path = np.array([start])
        for a, b in zip(route[:-1], route[1:], strict=True):
            segment = self._cartesian(device, path[-1], a, b)
            if segment is None:
                return None
            path = np.vstack((path, segment[1:]))
        return path

    def differs(self, path: np.ndarray, rejected: np.ndarray) -> bool:
        """Is ``path`` another plan than ``rejected``: other arm joints or another tool path?

        A wrist flip (joints 4-6 only) over the same tool path is not another plan.
        """
        cfg = self.config
        if max_deviation(path[:, :3], rejected[:, :3]) > cfg.min_deviation:
            return True
        solver = self.solvers[self.checker.device_name()]
        a, b = _resample(path, 24), _resample(rejected, 24)
        gap = max(
            float(np.linalg.norm(solver.fk(qa)[0] - solver.fk(qb)[0]))
            for qa, qb in zip(a, b, strict=True)
        )
        return gap > cfg.min_workspace_deviation

    def _candidates(self, branches: int, alternatives: bool) -> list[_Candidate]:
        cfg = self.config
        out = [_Candidate(b, None, cfg.planner, f"b{b}") for b in range(branches)]
        if not alternatives:
            return out
        for lift in cfg.lifts:
            for b in range(min(branches, 2)):
                out.append(_Candidate(b, lift, cfg.planner, f"b{b}-via{lift}"))
        for name in cfg.alternatives:
            if name != cfg.planner:
                out.append(_Candidate(0, cfg.lifts[0] if cfg.lifts else None, name, f"b0-{name}"))
        return out

    def _route(
        self,
        device: DeviceModel,
        start: np.ndarray,
        first: IKSolution,
        poses: Sequence[Pose],
        candidate: _Candidate,
        seed: int,
        start_pose: Pose,
    ) -> np.ndarray:
        goal = first.q
        if not self.checker.valid(goal):
            raise self._blocked(device, goal, poses, 0, start_pose, "goal")
        if candidate.via is not None:
            via = self._via(device, start, goal, candidate.via)
            if via is None:
                raise PlanningError("collision", "no free via point", {"pose_index": 0})
            a = self._joint(device, start, via, candidate.planner, seed)
            b = self._joint(device, via, goal, candidate.planner, seed + 1)
            if a is None or b is None:
                raise self._blocked(device, goal, poses, 0, start_pose, "path")
            path = np.vstack((a, b[1:]))
        else:
            direct = self._joint(device, start, goal, candidate.planner, seed)
            if direct is None:
                raise self._blocked(device, goal, poses, 0, start_pose, "path")
            path = direct
        return self._follow(device, path, poses, candidate.planner, seed, start_pose)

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
        if len(device.accel):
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
