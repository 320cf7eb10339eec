"""IK, OMPL planning and collision checking on the generated MuJoCo cells."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("ompl")

from apprentice.cell.model import (
    box_size,
    build_cell,
    matrix_pose,
    pose_matrix,
    riser_height,
)
from apprentice.errors import PlanningError
from apprentice.planning.ik import IKSolver, arm_seeds
from apprentice.planning.ompl_planner import (
    PLANNERS,
    MotionPlanner,
    PlannerConfig,
    max_deviation,
    time_parameterise,
)
from apprentice.reproduce import load_inputs
from apprentice.scene.at import DEFAULT_TOLERANCE, at
from apprentice.scene.pose import Pose
from apprentice.site.model import Component, Device, Site
from apprentice.twin.base import MotionRequest
from apprentice.twin.mujoco.backend import MujocoTwin

pytestmark = pytest.mark.mujoco
PI = math.pi


@pytest.fixture(scope="module")
def examples() -> dict[str, Site]:
    scenarios, frame, _, _ = load_inputs(None)
    return {**scenarios, "wooden_frame": frame}


@pytest.fixture(scope="module")
def frame_twin(examples: dict[str, Site]) -> MujocoTwin:
    twin = MujocoTwin()
    twin.setup(examples["wooden_frame"], rng=random.Random(0))
    return twin


def _reach_poses(site: Site) -> list[tuple[str, Pose]]:
    """Every pose a device of the site is asked to reach (instances where they are)."""
    handler = next(d.name for d in site.cell if "Grasp" in d.primitives)
    out: list[tuple[str, Pose]] = []
    for c in site.components:
        if c.family == "workpiece":
            out.extend((handler, p) for p in c.poses)
        elif c.method in ("nailing", "screwing"):
            motion = {"nailing": "Nail", "screwing": "Screw"}[c.method]
            device = next(d.name for d in site.cell if motion in d.primitives)
            out.extend((device, p) for p in c.poses)
    return out


# -- the cell model --------------------------------------------------------------
def test_cell_has_a_kr120_sized_arm_per_arm_and_a_machine(examples: dict[str, Site]) -> None:
    cell = build_cell(examples["timber"])
    assert set(cell.devices) == {"handling-arm", "tool-arm", "cnc"}
    arm = cell.devices["handling-arm"]
    assert arm.arm is not None and 2.6 <= arm.arm.reach <= 2.8
    assert arm.ndof == 6 and np.all(arm.lower < arm.upper)
    assert cell.devices["cnc"].arm is None and cell.devices["cnc"].tool == "spindle"
    assert cell.devices["handling-arm"].tool == "gripper"
    assert set(cell.materials) == {"stud-stock-1"} and set(cell.targets) == {"stud-1"}
    # targets are ghosts, materials collide
    assert cell.model.geom_contype[cell.targets["stud-1"].geom] == 0
    assert cell.model.geom_contype[cell.materials["stud-stock-1"].geom] != 0
    assert len(cell.devices["handling-arm"].tip_geoms) >= 1


def test_sizes_come_from_the_bim(examples: dict[str, Site]) -> None:
    site = examples["sheathing"]
    assert box_size(site.component("panel-1"), 1.0, site) == pytest.approx((2.4, 1.2, 0.011))
    # the material has no size of its own: the target of its type gives it
    assert box_size(site.component("osb-stack-1"), 1.0, site) == pytest.approx((2.4, 1.2, 0.011))
    timber = examples["timber"]
    assert box_size(timber.component("stud-1"), 1.0, timber) == pytest.approx((2.4, 0.089, 0.038))


def test_an_arm_next_to_the_table_stands_on_a_riser(examples: dict[str, Site]) -> None:
    site = examples["sheathing"]
    assert riser_height(site, site.device("handling-arm")) > 1.0  # the panel edge is 0.3 m away
    assert riser_height(site, site.device("tool-arm")) == 0.0


def test_tcp_site_honours_tcp_offset() -> None:
    offset = Pose(0.0, 0.05, 0.4)
    site = Site(
        "offset",
        (Component("t", "workpiece", (Pose(1.5, 0, 1.0, 0, PI, 0),), layer="target"),),
        (Device("arm", "arm", ("Reach",), tcp_offset=offset),),
    )
    cell = build_cell(site)
    dm = cell.devices["arm"]
    solver = IKSolver(cell.model, dm)
    q = np.array([0.3, 0.2, 0.1, 0.4, 1.0, -0.2])
    tcp_p, tcp_r = solver.fk(q)
    ee = cell.model.body("arm/ee").id
    solver.set(q)
    flange = matrix_pose(solver.data.xpos[ee], solver.data.xmat[ee].reshape(3, 3))
    expected = flange.compose(offset)
    assert np.allclose(tcp_p, expected.position, atol=1e-9)
    assert np.allclose(tcp_r, pose_matrix(expected), atol=1e-9)


def test_rpy_of_a_sensed_pose_stays_in_the_reference_chart() -> None:
    tool_down = Pose(1.0, 0.2, 0.9, 0.0, PI, 0.3)
    rot = pose_matrix(tool_down)
    plain = matrix_pose(tool_down.position, rot)
    assert abs(plain.pitch) < 1.0  # the standard chart flips to (pi, 0, yaw + pi)
    near = matrix_pose(tool_down.position, rot, tool_down)
    assert at(near, tool_down)
    # near gimbal lock (pitch pi/2) the roll/yaw split follows the reference
    side = Pose(0.0, 0.0, 1.0, 0.2, PI / 2, -0.1)
    assert at(matrix_pose(side.position, pose_matrix(side), side), side)


# -- IK ------------------------------------------------------------------------------
def test_ik_reaches_every_pose_of_the_examples_to_eq3(examples: dict[str, Site]) -> None:
    for site in examples.values():
        cell = build_cell(site)
        solvers = {name: IKSolver(cell.model, d) for name, d in cell.devices.items()}
        for device, pose in _reach_poses(site):
            solutions = solvers[device].branches(pose)
            assert solutions, f"{site.name}: {device} cannot reach {pose}"
            for solution in solutions:
                p, r = solvers[device].fk(solution.q)
                assert at(
                    matrix_pose(p, r, pose), pose, DEFAULT_TOLERANCE.__class__(0.0001, 0.00005)
                )


def test_ik_gives_several_branches(frame_twin: MujocoTwin) -> None:
    dm = frame_twin.cell.devices["kr120"]
    pose = Pose(1.5, 0.6, 0.9, 0.0, PI, 0.0)
    seeds = arm_seeds(dm, pose)
    labels = {label for label, _ in seeds}
    assert any("flip" in label for label in labels) and any("noflip" in label for label in labels)
    solutions = IKSolver(frame_twin.model, dm).branches(pose)
    assert len(solutions) >= 2
    for a in solutions:
        for b in solutions:
            if a is not b:
                assert np.max(np.abs(a.q - b.q)) > 0.05
    # a pose out of reach has no solution
    assert IKSolver(frame_twin.model, dm).branches(Pose(6.0, 0.0, 1.0, 0.0, PI, 0.0)) == []


# -- planning ------------------------------------------------------------------------
def _reach(twin: MujocoTwin, component: str, role: str = "material") -> MotionRequest:
    site = twin.world.site
    return MotionRequest(
        "Reach", "kr120", "base-1", site.component(component).poses, component, None, role
    )


def test_reach_plan_is_collision_free_timed_and_ends_at_the_bim_pose(
    frame_twin: MujocoTwin,
) -> None:
    request = _reach(frame_twin, "stock-1")
    plan = frame_twin.plan(request)
    assert plan.joint_names == frame_twin.cell.devices["kr120"].joint_names
    assert len(plan.joint_trajectory) == len(plan.times) == len(plan.tool_path)
    assert all(b > a for a, b in zip(plan.times, plan.times[1:], strict=False))
    assert plan.tool_path[0] == frame_twin.world.tcp["kr120"]
    assert at(plan.tool_path[-1], request.poses[-1])
    # the approach pose of the BIM sequence is on the path too
    assert any(at(p, request.poses[0], DEFAULT_TOLERANCE) for p in plan.tool_path)
    checker = frame_twin.planner.checker
    path = np.array(plan.joint_trajectory)
    for a, b in zip(path[:-1], path[1:], strict=True):
        assert checker.motion_valid(a, b, 0.01) < 0
    # joint speeds within the scaled limits
    speed = frame_twin.cell.devices["kr120"].speed
    v = np.abs(np.diff(path, axis=0)) / np.diff(np.array(plan.times))[:, None]
    assert np.all(v <= speed * 1.01)
    assert plan.planner == "RRTConnect"


def test_seeded_plans_are_reproducible(examples: dict[str, Site]) -> None:
    site = examples["wooden_frame"]
    plans = []
    for _ in range(2):
        twin = MujocoTwin()
        twin.setup(site, rng=random.Random(0))
        plans.append(twin.plan(_reach(twin, "stock-3")))
    assert plans[0].joint_trajectory == plans[1].joint_trajectory
    assert plans[0].times == plans[1].times


def test_three_rejections_give_pairwise_different_plans_or_no_alternative(
    frame_twin: MujocoTwin,
) -> None:
    request = _reach(frame_twin, "stock-2")
    plans = [frame_twin.plan(request)]
    try:
        for k in range(1, 4):
            plan = frame_twin.plan(request, rejected=plans)
            assert plan.alternative == k
            plans.append(plan)
    except PlanningError as error:
        assert error.kind == "no_alternative"
        assert "rejected" in error.data
    for i, a in enumerate(plans):
        for b in plans[i + 1 :]:
            assert max_deviation(np.array(a.joint_trajectory), np.array(b.joint_trajectory)) > 0.2
        assert at(a.tool_path[-1], request.poses[-1])
    assert len(plans) == 4  # on this open rack all four exist


def test_motions_without_alternatives_say_so(frame_twin: MujocoTwin) -> None:
    grasp = MotionRequest("Grasp", "kr120", "base-1", (), "stock-1")
    plan = frame_twin.plan(grasp)
    with pytest.raises(PlanningError) as info:
        frame_twin.plan(grasp, rejected=[plan])
    assert info.value.kind == "no_alternative"


def test_unreachable_pose_reports_its_index_and_partial_path(frame_twin: MujocoTwin) -> None:
    poses = (Pose(1.5, 0.0, 1.1, 0, PI, 0), Pose(4.0, 0.0, 1.0, 0, PI, 0))
    request = MotionRequest("Reach", "kr120", "base-1", poses, "far", None, "target")
    with pytest.raises(PlanningError) as info:
        frame_twin.plan(request)
    assert info.value.kind == "unreachable"
    assert info.value.data["pose_index"] == 1
    assert len(info.value.data["partial_path"]) == 2


def test_pose_in_collision_reports_the_colliding_geoms(frame_twin: MujocoTwin) -> None:
    inside = Pose(1.5, 0.2, 0.5, 0, PI, 0)  # inside the assembly table
    request = MotionRequest("Reach", "kr120", "base-1", (inside,), "x", None, "target")
    with pytest.raises(PlanningError) as info:
        frame_twin.plan(request)
    error = info.value
    assert error.kind == "collision"
    assert error.data["pose_index"] == 0
    pairs = {tuple(p) for p in error.data["colliding"]}
    assert any("table" in pair for pair in pairs)


def test_ik_failure_beyond_the_arm_is_unreachable_not_a_crash() -> None:
    site = Site(
        "tiny",
        (Component("t", "workpiece", (Pose(0.0, 0.0, 0.25, 0, PI, 0),), layer="target"),),
        (Device("arm", "arm", ("Reach",), base=Pose(3.0, 0, 0)),),
    )
    twin = MujocoTwin()
    twin.setup(site)
    request = MotionRequest(
        "Reach", "arm", "t", (Pose(3.0, 0.0, 4.5, 0, PI, 0),), "t", None, "target"
    )
    with pytest.raises(PlanningError) as info:
        twin.plan(request)
    assert info.value.kind == "unreachable"


def test_planner_is_configurable(examples: dict[str, Site]) -> None:
    assert "RRTConnect" in PLANNERS and "KPIECE1" in PLANNERS
    twin = MujocoTwin(config=PlannerConfig(planner="RRT", seed=7))
    twin.setup(examples["wooden_frame"])
    plan = twin.plan(_reach(twin, "stock-1"))
    assert plan.planner == "RRT"
    with pytest.raises(PlanningError) as info:
        MotionPlanner(twin.cell, PlannerConfig(planner="NoSuchPlanner"))
    assert info.value.kind == "bad_planner"


def test_time_parameterisation_rests_at_sharp_corners() -> None:
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.5, 1.0]])
    speed = np.array([1.0, 1.0])
    times = time_parameterise(path, speed, ramp=0.2)
    assert np.all(np.diff(times) > 0)
    # three rest-to-rest moves of 1, 1 and 0.5 rad at 1 rad/s with 0.2 s ramps
    assert times[-1] == pytest.approx(1.2 + 1.2 + 0.7)
    assert max_deviation(path, path) == 0.0
    assert max_deviation(path, path + 0.3) == pytest.approx(0.3)
