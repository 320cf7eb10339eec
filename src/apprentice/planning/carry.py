"""Carrying a held board: transport limits and level Cartesian carry routes.

A carried board keeps level and low: its tilt and height are limited for the carry,
and the carry is first tried along level TCP routes (arcs round the robot's base,
straight lines, side detours, slid out from under the base), each looked at
coarsely (the board alone, then IK every ``screen_step``) before the dense,
edge-checked Cartesian pass that makes the path.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence

import mujoco
import numpy as np

from apprentice.cell.model import DeviceModel, matrix_pose, pose_matrix, rotation_error
from apprentice.planning.planner_core import PlannerCore, _slerp_matrix
from apprentice.scene.pose import Pose

#: How far (m) a carry route may first slide the board away from the robot's base.
SLIDE_OUT = 0.4


def _rz_matrix(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class CarryMoves(PlannerCore):
    """MotionPlanner's carries of a held board."""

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

    def _level_projection(self, device: DeviceModel, path: np.ndarray) -> np.ndarray | None:
        """``path`` projected onto the level manifold, or None where that is not free.

        Each waypoint (densified) keeps its TCP position; the held board is turned
        level by the smallest rotation (so it keeps its heading), the TCP with it, and
        the arm follows by IK seeded with the waypoint before. The projected path is
        checked, motion by motion, under the level transport limits; it fails where
        the IK has no solution, a joint jumps, or a motion is not free.
        """
        cfg = self.config
        checker = self.checker
        held = checker.held_part
        if held is None or len(path) < 2:
            return None
        solver = self.solvers[device.name]
        tilt, height = checker.tilt_limit_used, checker.height_limit
        relaxed = (math.inf, height)
        dense = np.vstack(
            [
                path[:1],
                *(
                    _steps(a, b, cfg.waypoint_spacing)
                    for a, b in zip(path[:-1], path[1:], strict=True)
                ),
            ]
        )
        out = [dense[0]]
        checker.limit_transport(tilt, height)
        try:
            for q in dense[1:]:
                pos, rot = solver.fk(q)
                board = rot @ held.rotation
                normal = board[:, 2]
                up = np.array([0.0, 0.0, 1.0 if normal[2] >= 0.0 else -1.0])
                axis = np.cross(normal, up)
                sin = float(np.linalg.norm(axis))
                if sin > 1e-9:
                    angle = math.atan2(sin, float(normal @ up))
                    quat = np.zeros(4)
                    mujoco.mju_axisAngle2Quat(quat, axis / sin, angle)
                    turn = np.zeros(9)
                    mujoco.mju_quat2Mat(turn, quat)
                    rot = turn.reshape(3, 3) @ rot
                solution = solver.solve_matrix(pos, rot, out[-1])
                if solution is None:
                    return None
                if float(np.max(np.abs(solution.q - out[-1]))) > cfg.max_joint_jump:
                    return None
                if checker.motion_valid(out[-1], solution.q, cfg.resolution) >= 0:
                    return None
                out.append(solution.q)
        finally:
            checker.limit_transport(*relaxed)
        if float(np.max(np.abs(out[-1] - path[-1]))) > 1e-3:
            return None  # it ended on another configuration than the path's
        out[-1] = path[-1]
        return np.array(out)


def _steps(a: np.ndarray, b: np.ndarray, spacing: float) -> np.ndarray:
    """Points after ``a`` up to ``b``, at most ``spacing`` apart in every joint."""
    n = max(1, math.ceil(float(np.max(np.abs(b - a))) / spacing))
    return np.array([a + (b - a) * (k / n) for k in range(1, n + 1)])
