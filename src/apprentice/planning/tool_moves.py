"""Joint-space moves of the tool to the first pose of a Reach.

A candidate (an IK branch of pose 0, optionally a lifted via point, a planner) is
planned with OMPL from the current configuration, after a check of its goal, and
followed through the rest of the pose sequence.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from apprentice.cell.model import DeviceModel
from apprentice.errors import PlanningError
from apprentice.planning.ik import IKSolution
from apprentice.planning.planner_core import PlannerCore, _slerp_matrix
from apprentice.scene.pose import Pose


@dataclass
class _Candidate:
    branch: int
    via: float | None
    planner: str
    label: str


class ToolMoves(PlannerCore):
    """MotionPlanner's joint-space routes to pose 0 (see :class:`_Candidate`)."""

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
