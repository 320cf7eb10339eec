"""Motion planning on the MuJoCo twin over seeded random queries, every plan executed.

Run:  .venv/bin/python benchmarks/planning.py [--queries 500] [--seed 1] [--json]

Queries alternate between two cells and two picking arms:

* **studs**: the wooden frame's KR 120 R2700 (vacuum gripper + nail gun) picks a stud;
* **sheets**: the sheathing cell's handling arm picks a 2.4 x 1.2 m OSB sheet (the
  tool arm and the CNC station stand where the site has them); the tool arm also
  makes a free move (a Reach 0.1-0.3 m off its home pose), timed as ``tool``.

Each query places the stack and the target at random (positions, heights, yaws; a
stand under the stack and a table under the target) and 0-3 posts (2 m cylinders)
and 0-2 walls, placed so that the stack, the target and every device's foot stay
free (an obstacle is drawn again while it comes within the board's half diagonal
plus 0.3 m of the stack or the target, or 0.7 m of a device base). Per query:

* ``tool``: the Reach to the stack (no load), then executed, and the Grasp;
* ``carry``: the Reach carrying the board to the target; success means a *level*
  plan that then executes without a failure (an unplanned contact, a deviation, a
  motion that does not arrive); ``non_level`` counts the plans that are not level,
  ``non_level_unannounced`` those of them the session would not put to a person
  with their tilt and height (``MotionExecution._not_level``, the session's rule);
* ``alternative``: "another plan" for that carry; success means one that is
  distinct from the carry by the planner's rule (joints 1-3 0.2 rad or the TCP route
  0.1 m apart, ``MotionPlanner.differs``) and executes; ``distinct`` is the share of
  the alternatives returned that are distinct. An honest "no different plan" is
  counted on stderr (``no_alternative``), not as a success.

Every plan is executed in MuJoCo (the alternative from the same state, which is then
restored, before the carry). ``executed`` gives the largest ratios, over every executed
motion, of the servo's reference (sampled at the physics step) to the planner's joint
velocity and acceleration limits, of its inverse-dynamics torques (with the held
board) to the motors' rated torques, and the number of failed executions.

A query is *infeasible* (reported apart, on stderr) when a pose of it is unreachable
or in collision by itself (every IK branch of it, checked once under the rules of
the Reach through it), or the stack was pushed off its place as the cell settled.
``cpu_median_ms`` is the median process CPU time per call (wall times are noisy on a
shared machine). Goals (issue 19): carry median <= 50 ms, p95 <= 250 ms, alternative
p95 <= 200 ms, success >= 99 %; executed velocity and acceleration ratios <= 1.0.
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

import numpy as np

from apprentice.errors import PlanningError
from apprentice.planning.executed import hermite_reference
from apprentice.reproduce import load_inputs
from apprentice.scene.pose import Pose
from apprentice.sequencing.execution import MotionExecution
from apprentice.site.model import Obstacle, Site
from apprentice.twin.base import MotionRequest, Plan
from apprentice.twin.mujoco.backend import MujocoTwin

GOALS = {"carry_median_ms": 50.0, "carry_p95_ms": 250.0, "alternative_p95_ms": 200.0}
GOAL_SUCCESS = 0.99
DOWN = math.pi


@dataclass
class Kind:
    ms: list[float] = field(default_factory=list)
    cpu: list[float] = field(default_factory=list)
    ok: int = 0
    tried: int = 0
    infeasible: int = 0

    def add(self, wall: float, cpu: float) -> None:
        self.ms.append(wall * 1000.0)
        self.cpu.append(cpu * 1000.0)

    def figures(self) -> dict[str, Any]:
        return {
            "median_ms": round(statistics.median(self.ms), 2) if self.ms else None,
            "p95_ms": round(percentile(self.ms, 0.95), 2) if self.ms else None,
            "success": round(self.ok / self.tried, 4) if self.tried else None,
            "cpu_median_ms": round(statistics.median(self.cpu), 2) if self.cpu else None,
        }


@dataclass
class Executed:
    velocity: float = 0.0
    acceleration: float = 0.0
    torque: float = 0.0
    failures: int = 0
    motions: int = 0
    #: from the simulation itself: joint speed / rated, motor command / rated torque
    simulated_speed: float = 0.0
    command: float = 0.0


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    k = (len(ordered) - 1) * q
    lo, hi = int(k), min(int(k) + 1, len(ordered) - 1)
    return ordered[lo] + (ordered[hi] - ordered[lo]) * (k - lo)


def _place(rng: random.Random, rmin: float, rmax: float) -> tuple[float, float]:
    radius, angle = rng.uniform(rmin, rmax), rng.uniform(-math.pi, math.pi)
    return radius * math.cos(angle), radius * math.sin(angle)


def _obstacles(
    rng: random.Random, keep: Sequence[tuple[float, float, float]]
) -> tuple[Obstacle, ...]:
    """0-3 posts and 0-2 walls, none within ``keep`` (x, y, radius) of what must stay free."""

    def free(x: float, y: float, size: float) -> bool:
        return all(math.hypot(x - kx, y - ky) > r + size for kx, ky, r in keep)

    out: list[Obstacle] = []
    for i in range(rng.randint(0, 3)):
        radius = rng.uniform(0.05, 0.15)
        for _ in range(50):
            x, y = _place(rng, 0.9, 2.6)
            if free(x, y, radius):
                out.append(Obstacle(f"post-{i}", "cylinder", (radius, 2.0), Pose(x, y, 1.0)))
                break
    for i in range(rng.randint(0, 2)):
        length, height = rng.uniform(0.5, 1.5), rng.uniform(0.5, 1.5)
        yaw = rng.uniform(-math.pi, math.pi)
        for _ in range(50):
            x, y = _place(rng, 1.0, 2.6)
            if free(x, y, length / 2):
                pose = Pose(x, y, height / 2, 0, 0, yaw)
                out.append(Obstacle(f"wall-{i}", "box", (length, 0.1, height), pose))
                break
    return tuple(out)


def random_site(base: Site, rng: random.Random, sheet: bool) -> Site:
    """``base``'s cell with one random stack, target and obstacle field."""
    stock, target = base.materials[0], base.targets[0]
    half = 1.35 if sheet else 1.25  # the board's half diagonal (m)
    lo, hi = (1.5, 2.2) if sheet else (1.3, 2.2)
    bases = [(d.base.x, d.base.y) for d in base.cell if d.name != "handling-arm"]
    for _ in range(200):
        sx, sy = _place(rng, lo, hi)
        tx, ty = _place(rng, lo, hi)
        apart = math.hypot(tx - sx, ty - sy) >= 2.0 * half + 0.1 if sheet else True
        if (
            math.hypot(tx - sx, ty - sy) >= 1.2
            and apart
            and all(math.hypot(sx - bx, sy - by) > half + 0.6 for bx, by in bases)
            and all(math.hypot(tx - bx, ty - by) > half + 0.6 for bx, by in bases)
        ):
            break
    low, high = (0.4, 0.8) if sheet else (0.45, 1.0)
    grip = Pose(sx, sy, rng.uniform(low, high), 0.0, DOWN, rng.uniform(-math.pi, math.pi))
    place = Pose(tx, ty, rng.uniform(0.6, 1.0), 0.0, DOWN, rng.uniform(-math.pi, math.pi))
    material = replace(stock, poses=(grip.translated_local(0, 0, -0.15), grip))
    goal = replace(
        target,
        poses=(
            place.translated_local(0, 0, -0.15),
            place.translated_local(0, 0, -0.02),
            place,
        ),
        connection=(),
    )
    keep = [(sx, sy, half + 0.3), (tx, ty, half + 0.3)]
    keep += [(d.base.x, d.base.y, 0.7) for d in base.cell]
    return replace(base, components=(material, goal), obstacles=_obstacles(rng, keep))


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
    points = [twin.world.tcp[device].position, poses[-1].position]
    for index, pose in enumerate(poses):
        problem = _pose_problem(twin, device, pose, points)
        if problem is not None:
            return f"{what}:pose{index}:{problem}"
    return None


def _timed(
    name: str, kinds: dict[str, Kind], failures: dict[str, int], call: Callable[[], Plan]
) -> Plan | None:
    """Time one planning call as ``name``; None when it failed (its kind is counted)."""
    wall, cpu = time.perf_counter(), time.process_time()
    try:
        plan = call()
    except PlanningError as error:
        kinds[name].add(time.perf_counter() - wall, time.process_time() - cpu)
        failures[f"{name}:{error.kind}"] = failures.get(f"{name}:{error.kind}", 0) + 1
        return None
    kinds[name].add(time.perf_counter() - wall, time.process_time() - cpu)
    return plan


def _measure(twin: MujocoTwin, plan: Plan, executed: Executed) -> None:
    """The servo's reference of ``plan`` at the physics step, against the limits."""
    if len(plan.joint_trajectory) < 2:
        return
    dm = twin.cell.devices[plan.request.device]
    cfg = twin.planner.config
    path, times = np.array(plan.joint_trajectory), np.array(plan.times)
    grid = np.arange(1, math.ceil(times[-1] / twin.model.opt.timestep) + 1)
    q, v, a = hermite_reference(path, times, grid * twin.model.opt.timestep)
    dynamics = twin.planner.dynamics
    dynamics.set_payload(dm, twin._held_part(dm.name))
    tau = dynamics.torques(dm, q, v, a)
    executed.velocity = max(
        executed.velocity, float(np.max(np.abs(v) / (dm.speed * cfg.speed_scale)))
    )
    executed.acceleration = max(
        executed.acceleration, float(np.max(np.abs(a) / (dm.accel * cfg.accel_scale)))
    )
    executed.torque = max(executed.torque, float(np.max(np.abs(tau) / dm.torque)))


def _execute(twin: MujocoTwin, plan: Plan, executed: Executed) -> bool:
    _measure(twin, plan, executed)
    outcome = twin.execute(plan)
    executed.motions += 1
    if twin.executions:
        log = twin.executions[-1]
        executed.simulated_speed = max(executed.simulated_speed, log.max_speed_ratio)
        executed.command = max(executed.command, log.max_command_ratio)
    if not outcome.success:
        executed.failures += 1
    return outcome.success


def _try_alternative(twin: MujocoTwin, plan: Plan, executed: Executed) -> bool:
    """Execute ``plan`` from the current state, then put the simulation back."""
    _measure(twin, plan, executed)
    saved = twin._save()
    log, failed = twin._simulate(plan)
    twin._restore(saved)
    twin.executions.pop()
    executed.motions += 1
    executed.simulated_speed = max(executed.simulated_speed, log.max_speed_ratio)
    executed.command = max(executed.command, log.max_command_ratio)
    if failed is not None:
        executed.failures += 1
    return failed is None


def run_query(
    site: Site,
    arm: str,
    kinds: dict[str, Kind],
    counts: dict[str, int],
    failures: dict[str, int],
    reasons: dict[str, int],
    executed: Executed,
    rng: random.Random,
) -> None:
    twin = MujocoTwin()
    twin.setup(site, rng=random.Random(0))
    stack, target = site.materials[0], site.targets[0]
    settled = twin.world.poses[stack.name]
    reason = (
        "stack:misplaced"
        if settled.distance_to(stack.pose) > 0.005
        else _infeasible(twin, arm, "stack", stack.poses)
    )
    if reason is not None:
        reasons[reason] = reasons.get(reason, 0) + 1
        for kind in kinds.values():
            kind.infeasible += 1
        return
    if "tool-arm" in twin.cell.devices:  # the sheet cell's second arm: a free move
        home = twin.world.tcp["tool-arm"]
        dx, dy = _place(rng, 0.1, 0.3)
        goal = Pose(home.x + dx, home.y + dy, home.z, home.roll, home.pitch, home.yaw)
        move = MotionRequest("Reach", "tool-arm", target.name, (goal,), None, None, None)
        kinds["tool"].tried += 1
        moved = _timed("tool", kinds, failures, lambda: twin.plan(move))
        if moved is not None and _execute(twin, moved, executed):
            kinds["tool"].ok += 1
    reach = MotionRequest("Reach", arm, target.name, stack.poses, stack.name, None, "material")
    kinds["tool"].tried += 1
    plan = _timed("tool", kinds, failures, lambda: twin.plan(reach))
    if plan is None:
        return
    if not _execute(twin, plan, executed):
        return
    kinds["tool"].ok += 1
    grasp = twin.execute(twin.plan(MotionRequest("Grasp", arm, target.name, (), stack.name)))
    if not grasp.success:
        failures[f"grasp:{grasp.kind}"] = failures.get(f"grasp:{grasp.kind}", 0) + 1
        return
    reason = _infeasible(twin, arm, "target", target.poses)
    if reason is not None:
        reasons[reason] = reasons.get(reason, 0) + 1
        kinds["carry"].infeasible += 1
        kinds["alternative"].infeasible += 1
        return
    carry = MotionRequest("Reach", arm, target.name, target.poses, target.name, None, "target")
    kinds["carry"].tried += 1
    carried = _timed("carry", kinds, failures, lambda: twin.plan(carry))
    if carried is None:
        return
    level = bool(carried.data.get("level", False))
    if not level:
        counts["non_level"] += 1
        if MotionExecution._not_level(carried) is None:
            counts["non_level_unannounced"] += 1
    kinds["alternative"].tried += 1
    wall, cpu = time.perf_counter(), time.process_time()
    try:
        other: Plan | None = twin.plan(carry, rejected=[carried])
    except PlanningError as error:
        other = None
        key = "no_alternative" if error.kind == "no_alternative" else f"alternative:{error.kind}"
        counts[key] = counts.get(key, 0) + 1
    kinds["alternative"].add(time.perf_counter() - wall, time.process_time() - cpu)
    if other is not None:
        counts["alternatives"] += 1
        a, b = np.array(other.joint_trajectory), np.array(carried.joint_trajectory)
        twin.planner.prepare(
            twin.data.qpos, twin.data.mocap_pos, twin.data.mocap_quat, arm, None, ()
        )
        distinct = twin.planner.differs(a, b)
        counts["distinct"] += int(distinct)
        if _try_alternative(twin, other, executed) and distinct:
            kinds["alternative"].ok += 1
    if _execute(twin, carried, executed) and level:
        kinds["carry"].ok += 1


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--queries", type=int, default=500)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--progress", type=int, default=0, help="print running figures every N queries"
    )
    args = parser.parse_args(argv)
    scenarios, frame, *_ = load_inputs(None)
    sheathing = scenarios["sheathing"]
    rng = random.Random(args.seed)
    kinds = {"carry": Kind(), "tool": Kind(), "alternative": Kind()}
    counts = {"non_level": 0, "non_level_unannounced": 0, "alternatives": 0, "distinct": 0}
    failures: dict[str, int] = {}
    reasons: dict[str, int] = {}
    executed = Executed()
    started = time.perf_counter()
    for done in range(1, args.queries + 1):
        sheet = done % 2 == 0
        base, arm = (sheathing, "handling-arm") if sheet else (frame, "kr120")
        site = random_site(base, rng, sheet)
        run_query(site, arm, kinds, counts, failures, reasons, executed, rng)
        if args.progress and done % args.progress == 0:  # running figures, to stderr
            partial = {name: kinds[name].figures() for name in kinds}
            print(json.dumps({"done": done, **partial, **counts}), file=sys.stderr, flush=True)
    out: dict[str, Any] = {"queries": args.queries}
    for name in ("carry", "tool", "alternative"):
        out[name] = kinds[name].figures()
    out["carry"]["non_level"] = counts["non_level"]
    out["carry"]["non_level_unannounced"] = counts["non_level_unannounced"]
    out["alternative"]["distinct"] = (
        round(counts["distinct"] / counts["alternatives"], 4) if counts["alternatives"] else None
    )
    out["executed"] = {
        "max_velocity_ratio": round(executed.velocity, 4),
        "max_acceleration_ratio": round(executed.acceleration, 4),
        "max_torque_ratio": round(executed.torque, 4),
        "failures": executed.failures,
    }
    carry, alt = out["carry"], out["alternative"]
    met = bool(
        carry["median_ms"] is not None
        and carry["median_ms"] <= GOALS["carry_median_ms"]
        and carry["p95_ms"] <= GOALS["carry_p95_ms"]
        and alt["p95_ms"] is not None
        and alt["p95_ms"] <= GOALS["alternative_p95_ms"]
        and all((out[k]["success"] or 0.0) >= GOAL_SUCCESS for k in ("carry", "tool"))
        and executed.velocity <= 1.0
        and executed.acceleration <= 1.0
    )
    infeasible = {name: kinds[name].infeasible for name in kinds}
    apart = {
        "infeasible": infeasible,
        "infeasible_by_reason": dict(sorted(reasons.items())),
        "tried": {name: kinds[name].tried for name in kinds},
        "no_alternative": counts.get("no_alternative", 0),
        "alternatives_returned": counts["alternatives"],
        "executed_motions": executed.motions,
        "simulated_speed_ratio": round(executed.simulated_speed, 4),
        "motor_command_ratio": round(executed.command, 4),
        "failures_by_kind": failures,
        "wall_s": round(time.perf_counter() - started, 1),
    }
    if args.json:
        # Exactly the keys on stdout; the rest is reported apart, on stderr.
        print(json.dumps(out))
        print(json.dumps(apart), file=sys.stderr)
        return 0 if met else 1
    print(f"Planning benchmark: {args.queries} seeded random queries (seed {args.seed}), ", end="")
    print(f"{apart['wall_s']:.0f} s wall")
    for name in ("carry", "tool", "alternative"):
        f = out[name]
        print(
            f"  {name:<12} median {f['median_ms']} ms (cpu {f['cpu_median_ms']})  p95 "
            f"{f['p95_ms']} ms  success {f['success']}  ({kinds[name].tried} feasible, "
            f"{kinds[name].infeasible} infeasible)"
        )
    print(
        f"  carry non-level {counts['non_level']} (unannounced {counts['non_level_unannounced']})"
    )
    print(
        f"  alternatives distinct {out['alternative']['distinct']}, none {apart['no_alternative']}"
    )
    print(f"  executed {out['executed']} over {executed.motions} motions")
    print(f"  goals {GOALS}, success >= {GOAL_SUCCESS}: {'met' if met else 'MISSED'}")
    print(f"  infeasible queries by reason: {apart['infeasible_by_reason'] or '-'}")
    print(f"  failures by kind: {failures or '-'}")
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
