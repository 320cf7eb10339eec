"""Motion planning on the MuJoCo twin over seeded random queries in random obstacle fields.

Run:  .venv/bin/python benchmarks/planning.py [--queries 500] [--seed 1] [--json]

Every query is a fresh cell: one KR 120 R2700 with the vacuum gripper + nail gun
(the wooden frame's robot), a stud stack and a target at random places within
reach (random positions, heights, yaws; a stand under the stack and a table under
the target), and a random obstacle field -- 0-3 posts (2 m cylinders) and 0-2
walls (boxes up to 1.5 m long and high) -- anywhere in the cell except on the
robot's foot. Per query it times, as the session asks for them:

* ``tool``: the Reach to the stack (no load; IK branches + OMPL + checks),
* ``carry``: after the grasp, the Reach carrying the stud to the target (level,
  low Cartesian routes first; held clearance 20 mm),
* ``alternative``: "another plan" for that carry (must differ in the arm joints
  or the workspace, not be a wrist flip).

A query is *infeasible* (reported apart) when a pose of it is unreachable or in
collision by itself -- some pose of the stack's sequence (pre-grasp, grasp) has no
collision-free IK solution, or some pose of the target's (approach, pre-place,
place) has none with the stud in the gripper -- or the stack overlaps an obstacle
or the parked arm (it is pushed off its place when the cell settles under
gravity), so no planner could succeed; every other failure counts against the
success rate. A pose is checked by itself, independently of the planner under
test: every IK branch of it, each checked once for collisions under the rules of
the Reach that goes through it (held clearance included; a tool tip may touch a
board, and a carried board rest, only near where the Reach starts and ends), so a
pose found infeasible is one that every plan of the Reach has to pass and none
can. The infeasible queries are counted by reason (which sequence, which pose,
unreachable or in collision).
Times are wall-clock on this machine (noisy when the CPU is shared). Goals
(issue 10): carry median <= 50 ms and p95 <= 250 ms, alternative p95 <= 200 ms,
success >= 99 % on feasible queries.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from apprentice.errors import PlanningError
from apprentice.reproduce import load_inputs
from apprentice.scene.pose import Pose
from apprentice.site.model import Obstacle, Site
from apprentice.twin.base import MotionRequest
from apprentice.twin.mujoco.backend import MujocoTwin

GOALS = {"carry_median_ms": 50.0, "carry_p95_ms": 250.0, "alternative_p95_ms": 200.0}
GOAL_SUCCESS = 0.99
DOWN = math.pi


@dataclass
class Kind:
    ms: list[float] = field(default_factory=list)
    ok: int = 0
    tried: int = 0
    infeasible: int = 0

    def add(self, seconds: float, ok: bool) -> None:
        self.tried += 1
        self.ok += int(ok)
        if ok:
            self.ms.append(seconds * 1000.0)

    def figures(self) -> dict[str, Any]:
        return {
            "median_ms": round(statistics.median(self.ms), 2) if self.ms else None,
            "p95_ms": round(percentile(self.ms, 0.95), 2) if self.ms else None,
            "success": round(self.ok / self.tried, 4) if self.tried else None,
        }


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    k = (len(ordered) - 1) * q
    lo, hi = int(k), min(int(k) + 1, len(ordered) - 1)
    return ordered[lo] + (ordered[hi] - ordered[lo]) * (k - lo)


def _place(rng: random.Random, rmin: float, rmax: float) -> tuple[float, float]:
    radius, angle = rng.uniform(rmin, rmax), rng.uniform(-math.pi, math.pi)
    return radius * math.cos(angle), radius * math.sin(angle)


def random_site(base: Site, rng: random.Random) -> Site:
    """The wooden frame's robot with one random stack, target and obstacle field."""
    stud = base.component("stock-1")
    target = base.component("base-1")
    sx, sy = _place(rng, 1.3, 2.2)
    tx, ty = _place(rng, 1.3, 2.2)
    while math.hypot(tx - sx, ty - sy) < 1.2:
        tx, ty = _place(rng, 1.3, 2.2)
    grip = Pose(sx, sy, rng.uniform(0.45, 1.0), 0.0, DOWN, rng.uniform(-math.pi, math.pi))
    place = Pose(tx, ty, rng.uniform(0.6, 1.1), 0.0, DOWN, rng.uniform(-math.pi, math.pi))
    material = replace(stud, poses=(grip.translated_local(0, 0, -0.15), grip))
    goal = replace(
        target,
        poses=(
            place.translated_local(0, 0, -0.15),
            place.translated_local(0, 0, -0.02),
            place,
        ),
        connection=(),
    )
    obstacles: list[Obstacle] = []
    for i in range(rng.randint(0, 3)):
        x, y = _place(rng, 0.9, 2.6)
        obstacles.append(
            Obstacle(f"post-{i}", "cylinder", (rng.uniform(0.05, 0.15), 2.0), Pose(x, y, 1.0))
        )
    for i in range(rng.randint(0, 2)):
        x, y = _place(rng, 1.0, 2.6)
        length, height = rng.uniform(0.5, 1.5), rng.uniform(0.5, 1.5)
        yaw = rng.uniform(-math.pi, math.pi)
        obstacles.append(
            Obstacle(f"wall-{i}", "box", (length, 0.1, height), Pose(x, y, height / 2, 0, 0, yaw))
        )
    components = (material, goal)
    return replace(base, components=components, obstacles=tuple(obstacles))


def _pose_problem(
    twin: MujocoTwin, device: str, pose: Pose, contact_points: Sequence[Sequence[float]]
) -> str | None:
    """Why no plan can reach ``pose`` (with whatever is held): "unreachable" (no IK
    branch) or "collision" (every branch in collision); None if some branch is free."""
    planner, data = twin.planner, twin.data
    held = twin._held_part(device)
    planner.prepare(data.qpos, data.mocap_pos, data.mocap_quat, device, held, contact_points)
    branches = planner.solvers[device].branches(pose, prefer=twin.configuration(device))
    if not branches:
        return "unreachable"
    return None if any(planner.checker.valid(b.q) for b in branches) else "collision"


def _infeasible(twin: MujocoTwin, device: str, what: str, poses: Sequence[Pose]) -> str | None:
    """The reason (``what:pose<i>:<problem>``) the first infeasible pose of ``poses``
    gives, under the contact points of the Reach through them: where it starts and
    where it ends, the only places a tool tip may touch a board or a carried one rest."""
    points = [twin.world.tcp[device].position, poses[-1].position]
    for index, pose in enumerate(poses):
        problem = _pose_problem(twin, device, pose, points)
        if problem is not None:
            return f"{what}:pose{index}:{problem}"
    return None


def _timed(
    name: str,
    kinds: dict[str, Kind],
    failures: dict[str, int],
    call: Callable[[], Any],
    answers: tuple[str, ...] = (),
) -> Any:
    """Time one planning call as ``name``; None when it failed (its kind is counted).
    A failure whose kind is in ``answers`` is an honest answer, not a failure."""
    started = time.perf_counter()
    try:
        plan = call()
    except PlanningError as error:
        kinds[name].add(time.perf_counter() - started, error.kind in answers)
        failures[f"{name}:{error.kind}"] = failures.get(f"{name}:{error.kind}", 0) + 1
        return None
    kinds[name].add(time.perf_counter() - started, True)
    return plan


def run_query(
    site: Site, kinds: dict[str, Kind], failures: dict[str, int], reasons: dict[str, int]
) -> None:
    twin = MujocoTwin()
    twin.setup(site, rng=random.Random(0))
    arm = "kr120"
    stack, target = site.materials[0], site.targets[0]
    # a stack dropped into a post, a wall or the parked arm is pushed away as the cell
    # settles: the query does not describe a possible cell
    settled = twin.world.poses[stack.name]
    if settled.distance_to(stack.pose) > 0.005:
        reason: str | None = "stack:misplaced"
    else:
        reason = _infeasible(twin, arm, "stack", stack.poses)
    if reason is not None:
        reasons[reason] = reasons.get(reason, 0) + 1
        for kind in kinds.values():
            kind.infeasible += 1
        return
    reach = MotionRequest("Reach", arm, target.name, stack.poses, stack.name, None, "material")
    plan = _timed("tool", kinds, failures, lambda: twin.plan(reach))
    if plan is None:
        return
    moved = twin.execute(plan)
    grasped = moved.success and twin.execute(
        twin.plan(MotionRequest("Grasp", arm, target.name, (), stack.name))
    )
    if not grasped or not getattr(grasped, "success", False):
        failures["execution"] = failures.get("execution", 0) + 1
        return
    reason = _infeasible(twin, arm, "target", target.poses)
    if reason is not None:
        reasons[reason] = reasons.get(reason, 0) + 1
        kinds["carry"].infeasible += 1
        kinds["alternative"].infeasible += 1
        return
    carry = MotionRequest("Reach", arm, target.name, target.poses, target.name, None, "target")
    carried = _timed("carry", kinds, failures, lambda: twin.plan(carry))
    if carried is None:
        return
    if not carried.data.get("level", False):
        failures["carry:not_level"] = failures.get("carry:not_level", 0) + 1
    # an honest "there is none" is an answer
    _timed(
        "alternative",
        kinds,
        failures,
        lambda: twin.plan(carry, rejected=[carried]),
        answers=("no_alternative",),
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--queries", type=int, default=500)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--progress", type=int, default=0, help="print running figures every N queries"
    )
    args = parser.parse_args(argv)
    _, frame, *_ = load_inputs(None)
    rng = random.Random(args.seed)
    kinds = {"carry": Kind(), "tool": Kind(), "alternative": Kind()}
    failures: dict[str, int] = {}
    reasons: dict[str, int] = {}
    started = time.perf_counter()
    for done in range(1, args.queries + 1):
        run_query(random_site(frame, rng), kinds, failures, reasons)
        if args.progress and done % args.progress == 0:  # running figures, to stderr
            partial = {name: kinds[name].figures() for name in kinds}
            print(json.dumps({"done": done, **partial}), file=sys.stderr, flush=True)
    out: dict[str, Any] = {"queries": args.queries}
    for name in ("carry", "tool", "alternative"):
        out[name] = kinds[name].figures()
    infeasible = {name: kinds[name].infeasible for name in kinds}
    carry, alt = out["carry"], out["alternative"]
    met = bool(
        carry["median_ms"] is not None
        and carry["median_ms"] <= GOALS["carry_median_ms"]
        and carry["p95_ms"] <= GOALS["carry_p95_ms"]
        and alt["p95_ms"] is not None
        and alt["p95_ms"] <= GOALS["alternative_p95_ms"]
        and all((out[k]["success"] or 0.0) >= GOAL_SUCCESS for k in ("carry", "tool"))
    )
    if args.json:
        # Exactly the keys on stdout; the infeasible queries are reported apart.
        print(json.dumps(out))
        print(
            json.dumps(
                {"infeasible": infeasible, "infeasible_by_reason": dict(sorted(reasons.items()))}
            ),
            file=sys.stderr,
        )
        return 0 if met else 1
    print(f"Planning benchmark: {args.queries} seeded random queries (seed {args.seed}), ", end="")
    print(f"{time.perf_counter() - started:.0f} s wall")
    for name in ("carry", "tool", "alternative"):
        f = out[name]
        print(
            f"  {name:<12} median {f['median_ms']} ms  p95 {f['p95_ms']} ms  success "
            f"{f['success']}  ({kinds[name].tried} feasible, {kinds[name].infeasible} infeasible)"
        )
    print(f"  goals {GOALS}, success >= {GOAL_SUCCESS}: {'met' if met else 'MISSED'}")
    print(f"  infeasible queries by reason: {dict(sorted(reasons.items())) or '-'}")
    print(f"  failures by kind: {failures or '-'}")
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
