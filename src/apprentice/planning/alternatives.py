"""The candidates walked for "another plan", and what counts as another plan.

Other IK branches first, then routes through a lifted via point, then other
planners; a plan is another one when its arm joints' route (joints 1-3) lies more
than ``min_deviation`` from every rejected plan's, or its TCP route more than
``min_workspace_deviation`` (both as Hausdorff distances between the routes, so a
wrist flip, another timing or another waypoint spacing is not another plan).
"""

from __future__ import annotations

import math

import numpy as np

from apprentice.planning.planner_core import PlannerCore
from apprentice.planning.tool_moves import _Candidate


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


def hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    """The symmetric Hausdorff distance between two point sequences (rows)."""
    if len(a) == 0 or len(b) == 0:
        return math.inf
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    return float(max(d.min(axis=1).max(), d.min(axis=0).max()))


class Alternatives(PlannerCore):
    """MotionPlanner's candidate list and its test for another plan."""

    def differs(self, path: np.ndarray, rejected: np.ndarray) -> bool:
        """Is ``path`` another plan than ``rejected``: other arm joints or another tool path?

        A wrist flip (joints 4-6 only) over the same tool path is not another plan.
        """
        cfg = self.config
        # compared as routes, not as timings: the Hausdorff distance between the arm
        # joints' curves and between the TCP's, so a route traversed with another
        # timing, wrist turn or waypoint spacing is the same route
        if hausdorff(_resample(path[:, :3], 96), _resample(rejected[:, :3], 96)) > (
            cfg.min_deviation
        ):
            return True
        solver = self.solvers[self.checker.device_name()]
        a = np.array([solver.fk(q)[0] for q in _resample(path, 96)])
        b = np.array([solver.fk(q)[0] for q in _resample(rejected, 96)])
        return hausdorff(a, b) > cfg.min_workspace_deviation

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
