"""OMPL joint-space search for the motion planner, and greedy shortcutting.

:func:`ompl_path` sets up one OMPL query (bounds, validity checker, planner, a
budget of state checks instead of a time limit, so a seeded query is reproducible),
shortcuts its answer, checks every edge at the sweep-bounded resolution and
remembers the answer under the checker's state.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
import ompl.base as ob
import ompl.geometric as og
import ompl.util as ou

from apprentice.cell.model import DeviceModel
from apprentice.errors import PlanningError
from apprentice.planning.checking import CollisionChecker

ou.setLogLevel(ou.LOG_WARN)

#: OMPL geometric planners selectable by name.
PLANNERS: dict[str, Callable[[Any], Any]] = {
    "RRTConnect": og.RRTConnect,
    "RRT": og.RRT,
    "RRTstar": og.RRTstar,
    "KPIECE1": og.KPIECE1,
    "BKPIECE1": og.BKPIECE1,
    "LBKPIECE1": og.LBKPIECE1,
    "PRM": og.PRM,
    "PRMstar": og.PRMstar,
    "BITstar": og.BITstar,
}
#: Planners that keep improving until the time limit (they get a short one).
OPTIMISING = frozenset({"RRTstar", "PRM", "PRMstar", "BITstar"})


def _seed_ompl(seed: int) -> None:
    """Reseed OMPL's seed generator (quietly: it complains after the first plan)."""
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        ou.RNG.setSeed(max(1, seed))
    finally:
        ou.setLogLevel(level)


def ompl_path(
    checker: CollisionChecker,
    device: DeviceModel,
    start: np.ndarray,
    goal: np.ndarray,
    *,
    planner: str = "RRTConnect",
    seed: int = 1,
    max_checks: int = 60000,
    timeout: float = 20.0,
    resolution: float = 0.02,
    fine: bool = False,
    search_resolution: float | None = None,
) -> np.ndarray | None:
    """A shortcut collision-free joint path start -> goal, or ``None``.

    The planner stops after ``max_checks`` state validity checks, so a seeded
    query gives the same answer on a fast or a loaded machine (``timeout`` only
    guards against a runaway query). Every OMPL object lives in this function
    and is released before it returns; the callbacks hold no reference to them.

    The same query under the same checker state (:meth:`CollisionChecker.state_key`)
    has the same answer, so it is remembered: a path found within the first attempt's
    budget is the answer for any budget that reaches that far, anything else only for
    the same budget. Queries that hit the timeout are not remembered.
    """
    key = (
        "ompl",
        checker.state_key(),
        np.asarray(start, dtype=float).tobytes(),
        np.asarray(goal, dtype=float).tobytes(),
        planner,
        seed,
        resolution,
        fine,
        search_resolution,
    )
    known = checker.memo.get(key)
    if known is not None:
        path, found_within, budget = known
        if budget == max_checks or (found_within is not None and found_within <= max_checks):
            return None if path is None else path.copy()
    info: dict[str, Any] = {}
    result = _ompl_path(
        checker,
        device,
        start,
        goal,
        planner=planner,
        seed=seed,
        max_checks=max_checks,
        timeout=timeout,
        resolution=resolution,
        fine=fine,
        search=resolution if search_resolution is None else search_resolution,
        info=info,
    )
    if not info.get("timed_out", False):
        found_within = info.get("found_within")
        checker.remember(key, (None if result is None else result.copy(), found_within, max_checks))
    return result


def _ompl_path(
    checker: CollisionChecker,
    device: DeviceModel,
    start: np.ndarray,
    goal: np.ndarray,
    *,
    planner: str,
    seed: int,
    max_checks: int,
    timeout: float,
    resolution: float,
    fine: bool,
    search: float,
    info: dict[str, Any],
) -> np.ndarray | None:
    if planner not in PLANNERS:
        raise PlanningError(
            "bad_planner", f"unknown OMPL planner {planner!r}", {"valid": sorted(PLANNERS)}
        )
    n = device.ndof
    _seed_ompl(seed)
    space = ob.RealVectorStateSpace(n)
    bounds = ob.RealVectorBounds(n)
    for i in range(n):
        bounds.setLow(i, float(device.lower[i]))
        bounds.setHigh(i, float(device.upper[i]))
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    valid = checker.valid

    def is_valid(state: Any) -> bool:
        return valid(np.array([state[i] for i in range(n)]))

    setup.setStateValidityChecker(is_valid)
    space_info = setup.getSpaceInformation()
    # OMPL checks edges at the search resolution; the result is then verified (and
    # shortcut) at the sweep-bounded resolution, and planned again at that resolution
    # when the check finds a thin obstacle OMPL stepped over
    step = min(resolution, checker.joint_resolution) if fine else search
    space_info.setStateValidityCheckingResolution(step / space.getMaximumExtent())
    s = space.allocState()
    g = space.allocState()
    for i in range(n):
        s[i] = float(start[i])
        g[i] = float(goal[i])
    setup.setStartAndGoalStates(s, g)
    algorithm = PLANNERS[planner](space_info)
    if hasattr(algorithm, "setRange"):
        algorithm.setRange(1.5)
    setup.setPlanner(algorithm)
    budget = max_checks // 6 if planner in OPTIMISING else max_checks
    last = checker.checks + budget
    deadline = time.perf_counter() + timeout
    result: np.ndarray | None = None

    # evaluated on every planner iteration (OMPL's timed condition would run a
    # watcher thread that sleeps in steps of solveTime / 100)
    def exhausted() -> bool:
        return checker.checks >= last or time.perf_counter() > deadline

    stop = ob.PlannerTerminationCondition(exhausted)
    checks0 = checker.checks
    status = setup.solve(stop)
    if time.perf_counter() > deadline:
        info["timed_out"] = True
    used = checker.checks - checks0
    if bool(status) and setup.haveExactSolutionPath():
        path = setup.getSolutionPath()
        raw = np.array(
            [[path.getState(k)[i] for i in range(n)] for k in range(path.getStateCount())]
        )
        del path
        checked: list[bool] = []
        result = shortcut(checker, raw, resolution, checked)
        # every edge of the answer is checked at the sweep-bounded resolution once: the
        # shortcuts were, just now; the edges OMPL made (at its coarser one) are here
        if any(
            checker.motion_valid(a, b, resolution) >= 0
            for a, b, done in zip(result[:-1], result[1:], checked, strict=True)
            if not done
        ):
            result = None
            retry = not fine
        else:
            retry = False
            if not fine:  # found before any budget of at least `used` checks runs out
                info["found_within"] = used
    else:
        retry = False
    del status, stop, algorithm, space_info, setup, s, g, bounds, space
    if retry:
        return _ompl_path(
            checker,
            device,
            start,
            goal,
            planner=planner,
            seed=seed,
            max_checks=max_checks * 4,
            timeout=timeout,
            resolution=resolution,
            fine=True,
            search=search,
            info=info,
        )
    return result


def shortcut(
    checker: CollisionChecker,
    path: np.ndarray,
    resolution: float,
    checked: list[bool] | None = None,
) -> np.ndarray:
    """Greedy deterministic shortcutting: from each vertex, jump to the farthest one
    reachable by a collision-free straight joint motion.

    ``checked`` (if given) gets one flag per edge of the result: True for a shortcut,
    whose motion was just found free at the full (sweep-bounded) resolution, False for
    an original edge kept as it was (not checked here).
    """
    if len(path) <= 2:
        if checked is not None:
            checked.extend([False] * (len(path) - 1))
        return path
    out = [path[0]]
    i = 0
    last = len(path) - 1
    while i < last:
        j = last
        while j > i + 1 and not checker.motion_free(path[i], path[j], resolution):
            j -= 1
        if checked is not None:
            checked.append(j > i + 1)
        out.append(path[j])
        i = j
    return np.array(out)
