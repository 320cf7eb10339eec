"""Physics of the MuJoCo twin: boards are bodies, gravity acts, limits are real."""

from __future__ import annotations

import dataclasses
import math
import random
from typing import Any

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("ompl")

from apprentice.cell.model import build_cell, material_mass
from apprentice.errors import ExecutionFault, PlanningError
from apprentice.jobs.run import run_site
from apprentice.knowledge import open_kb
from apprentice.reproduce.studies import _ours, load_inputs
from apprentice.scene.pose import Pose
from apprentice.site.model import Obstacle, Site
from apprentice.twin.base import MotionRequest
from apprentice.twin.mujoco.backend import MujocoTwin

pytestmark = pytest.mark.mujoco
DOWN = math.pi


@pytest.fixture(scope="module")
def inputs() -> tuple[Any, ...]:
    return load_inputs(None)


def _twin(site: Site) -> MujocoTwin:
    twin = MujocoTwin()
    twin.setup(site, rng=random.Random(0))
    return twin


def _pick(twin: MujocoTwin, site: Site, stock: str = "stock-1", target: str = "base-1") -> None:
    material = site.component(stock)
    for request in (
        MotionRequest("Reach", "kr120", target, material.poses, stock, None, "material"),
        MotionRequest("Grasp", "kr120", target, (), stock),
    ):
        outcome = twin.execute(twin.plan(request))
        assert outcome.success, outcome


def test_material_mass_comes_from_size_and_density(inputs: tuple[Any, ...]) -> None:
    scenarios = inputs[0]
    sheathing = next(iter(scenarios.values()))
    cell = build_cell(sheathing)
    (box,) = cell.materials.values()
    # a 2.4 x 1.2 m OSB sheet, 11 mm thick, 620 kg/m^3
    assert box.mass == pytest.approx(2.4 * 1.2 * box.size[2] * 620.0, rel=1e-6)
    stud = inputs[1].component("stock-1")
    heavy = dataclasses.replace(stud, attributes={"density": "840"})
    assert material_mass(heavy, (2.4, 0.089, 0.038)) == pytest.approx(2.4 * 0.089 * 0.038 * 840)


def _carry_sheet(
    twin: MujocoTwin, site: Site, lift: float = 0.0, out: float = 0.0
) -> tuple[Any, Any]:
    """Pick the sheet off its stack with the handling arm; the plan of its carry to the
    target, raised by ``lift`` and moved ``out`` (m, away from the arm's base); the twin
    executes nothing of that carry yet."""
    (sheet,) = site.materials
    (target,) = site.targets
    for request in (
        MotionRequest(
            "Reach", "handling-arm", target.name, sheet.poses, sheet.name, None, "material"
        ),
        MotionRequest("Grasp", "handling-arm", target.name, (), sheet.name),
    ):
        outcome = twin.execute(twin.plan(request))
        assert outcome.success, outcome
    # local axes of a tool-down pose: z points down, x is world -x
    poses = tuple(p.translated_local(-out, 0.0, -lift) for p in target.poses)
    carry = MotionRequest("Reach", "handling-arm", target.name, poses, target.name, None, "target")
    return twin.plan(carry), target


def test_a_sheet_released_075_m_above_the_table_falls_and_lands_on_it(
    inputs: tuple[Any, ...],
) -> None:
    sheathing = next(iter(inputs[0].values()))
    twin = _twin(sheathing)
    (sheet,) = sheathing.materials
    # 0.3 m further out than the target: 0.75 m up, the sheet's near edge would meet the
    # arm's own column
    plan, target = _carry_sheet(twin, sheathing, lift=0.75, out=0.3)
    assert twin.execute(plan).success
    held = twin.world.poses[sheet.name]
    assert held.z == pytest.approx(target.pose.z + 0.75, abs=0.005)
    # the gripper lets go 0.75 m up: the sheet falls under gravity and settles
    outcome = twin.execute(
        twin.plan(MotionRequest("Release", "handling-arm", target.name, (), sheet.name))
    )
    assert outcome.success, outcome
    rest = twin.world.poses[sheet.name]
    table = twin.model.geom("table")
    table_top = float(twin.data.geom_xpos[table.id][2] + table.size[2])
    # its top face rests one thickness above the table top, level, under where it fell
    thickness = twin.cell.materials[sheet.name].size[2]
    assert rest.z == pytest.approx(table_top + thickness, abs=0.002)
    assert math.hypot(rest.x - held.x, rest.y - held.y) < 0.01
    normal = twin.data.xmat[twin.cell.materials[sheet.name].body].reshape(3, 3)[:, 2]
    assert abs(normal[2]) > math.cos(math.radians(0.5))
    assert outcome.data["rest"][2] == pytest.approx(rest.z, abs=1e-4)  # sensed where it lies


@pytest.mark.parametrize("study", [0, 1], ids=["sheathing", "drywall"])
def test_the_carried_sheet_stays_level_and_low(inputs: tuple[Any, ...], study: int) -> None:
    site = list(inputs[0].values())[study]
    twin = _twin(site)
    (sheet,) = site.materials
    plan, target = _carry_sheet(twin, site)
    cfg = twin.planner.config
    # picked level, placed level: level all the way, within the tolerance
    assert plan.data["level"] is True, plan.data
    assert "transport" not in plan.data  # not the unconstrained last resort
    assert plan.data["max_tilt"] <= cfg.level_tolerance
    assert plan.data["max_load_height"] <= target.pose.z + cfg.transport_height + 0.01
    box = twin.cell.materials[sheet.name]
    tilts: list[float] = []
    heights: list[float] = []
    original = twin._step

    def watched(references: Any) -> None:
        original(references)
        tilts.append(float(twin.data.xmat[box.body].reshape(3, 3)[2, 2]))
        heights.append(float(twin.data.xpos[box.body][2]))

    twin._step = watched  # type: ignore[method-assign]
    assert twin.execute(plan).success
    # and so it is in the simulation, at every step of the carry
    assert min(abs(z) for z in tilts) > math.cos(cfg.level_tolerance + 0.01)
    assert max(heights) <= target.pose.z + cfg.transport_height + 0.02


def test_released_board_falls_and_is_sensed_where_it_came_to_rest(
    inputs: tuple[Any, ...],
) -> None:
    frame: Site = inputs[1]
    twin = _twin(frame)
    _pick(twin, frame)
    target = frame.component("base-1")
    high = tuple(p.translated_local(0.0, 0.0, -0.2) for p in target.poses)  # 0.2 m too high
    assert twin.execute(
        twin.plan(MotionRequest("Reach", "kr120", "base-1", high, "base-1", None, "target"))
    ).success
    outcome = twin.execute(twin.plan(MotionRequest("Release", "kr120", "base-1", (), "stock-1")))
    assert outcome.success
    rest = twin.world.poses["stock-1"]
    assert rest.z == pytest.approx(target.pose.z - 0.003, abs=0.003)  # on the table
    assert outcome.data["rest"][2] == pytest.approx(rest.z, abs=1e-4)


def test_a_buried_sheet_is_a_collision(inputs: tuple[Any, ...]) -> None:
    frame: Site = inputs[1]
    twin = _twin(frame)
    _pick(twin, frame)
    target = frame.component("base-1")
    buried = tuple(p.translated_local(0.0, 0.0, 0.39) for p in target.poses)  # 0.39 m down
    with pytest.raises(PlanningError) as error:
        twin.plan(MotionRequest("Reach", "kr120", "base-1", buried, "base-1", None, "target"))
    assert error.value.kind == "collision"
    assert "table" in str(error.value)
    # and in the simulation a board pushed into the table is in contact with it
    twin2 = _twin(frame)
    twin2.put_material("stock-1", buried[-1])
    import mujoco

    mujoco.mj_forward(twin2.model, twin2.data)
    box = twin2.cell.materials["stock-1"].geom
    table = twin2.model.geom("table").id
    depths = [
        c.dist
        for c in twin2.data.contact[: twin2.data.ncon]
        if {int(c.geom[0]), int(c.geom[1])} == {box, table}
    ]
    assert depths and min(depths) < -0.03


def test_the_held_sheet_stays_level_and_low(inputs: tuple[Any, ...]) -> None:
    frame: Site = inputs[1]
    twin = _twin(frame)
    _pick(twin, frame)
    target = frame.component("base-1")
    request = MotionRequest("Reach", "kr120", "base-1", target.poses, "base-1", None, "target")
    plan = twin.plan(request)
    assert plan.data["level"] is True
    assert plan.data["max_tilt"] <= twin.planner.config.level_tolerance
    high = max(target.pose.z, frame.component("stock-1").pose.z)
    assert plan.data["max_load_height"] <= high + twin.planner.config.transport_height
    # and so it is in the simulation, at every step of the carry
    box = twin.cell.materials["stock-1"]
    tilts: list[float] = []
    original = twin._step

    def watched(references: Any) -> None:
        original(references)
        tilts.append(float(twin.data.xmat[box.body].reshape(3, 3)[2, 2]))

    twin._step = watched  # type: ignore[method-assign]
    assert twin.execute(plan).success
    assert min(abs(z) for z in tilts) > math.cos(twin.planner.config.level_tolerance + 0.01)


def test_a_200_kg_stack_cannot_be_grasped(inputs: tuple[Any, ...]) -> None:
    frame: Site = inputs[1]
    stock = frame.component("stock-1")
    heavy = dataclasses.replace(stock, attributes={**stock.attributes, "mass": "200"})
    site = dataclasses.replace(
        frame, components=tuple(heavy if c.name == "stock-1" else c for c in frame.components)
    )
    twin = _twin(site)
    assert twin.cell.devices["kr120"].payload == 120.0  # Device.spec.payload
    reach = MotionRequest("Reach", "kr120", "base-1", stock.poses, "stock-1", None, "material")
    assert twin.execute(twin.plan(reach)).success
    outcome = twin.execute(twin.plan(MotionRequest("Grasp", "kr120", "base-1", (), "stock-1")))
    assert not outcome.success and outcome.kind == "payload"
    assert "200.0 kg" in outcome.message and "120 kg" in outcome.message
    assert twin.world.holding["kr120"] is None


def test_a_post_between_stack_and_target_is_built_around(inputs: tuple[Any, ...]) -> None:
    frame: Site = inputs[1]
    teacher = inputs[3]
    post = Obstacle("post", "cylinder", (0.1, 2.0), Pose(1.2, -1.3, 1.0))
    site = dataclasses.replace(frame, obstacles=(post,))
    twin = MujocoTwin()
    result = run_site(site, teacher, open_kb(None), twin=twin)
    assert _ours(result.metrics)["steps"] == 158  # the whole frame, no failed step
    assert "obstacle/post" in {twin.cell.geom_name(g) for g in twin.cell.scene_geoms}
    for log in twin.executions:
        assert all(c.intended for c in log.contacts), log


def test_a_target_enclosed_by_obstacles_is_a_failed_step_with_a_reason(
    inputs: tuple[Any, ...],
) -> None:
    frame: Site = inputs[1]
    target = frame.component("base-1")
    x, y = target.pose.x, target.pose.y
    walls = (
        Obstacle("wall-n", "box", (2.8, 0.05, 1.2), Pose(x, y + 0.2, 1.5)),
        Obstacle("wall-s", "box", (2.8, 0.05, 1.2), Pose(x, y - 0.2, 1.5)),
        Obstacle("wall-e", "box", (0.05, 0.45, 1.2), Pose(x + 1.35, y, 1.5)),
        Obstacle("wall-w", "box", (0.05, 0.45, 1.2), Pose(x - 1.35, y, 1.5)),
        Obstacle("lid", "box", (2.8, 0.45, 0.05), Pose(x, y, 2.12)),
    )
    site = dataclasses.replace(frame, obstacles=walls)
    with pytest.raises(ExecutionFault) as error:
        run_site(site, inputs[3], open_kb(None), twin=MujocoTwin())
    message = str(error.value)
    assert "Reach" in message and "collision" in message and "obstacle/" in message


def test_a_4_mm_plate_is_never_tunnelled(inputs: tuple[Any, ...]) -> None:
    frame: Site = inputs[1]
    radius, theta, zp = 2.2, 0.6, 1.2
    phi = theta + 0.01  # between two samples of the old 0.02 rad joint resolution
    plate = Obstacle(
        "plate",
        "box",
        (0.06, 0.004, 0.036),
        Pose(radius * math.cos(phi), radius * math.sin(phi), zp, 0.0, 0.0, phi),
        kind="fixture",
    )
    twin = _twin(dataclasses.replace(frame, obstacles=(plate,)))
    planner, data = twin.planner, twin.data
    dm = planner.prepare(data.qpos, data.mocap_pos, data.mocap_quat, "kr120", None, ())
    checker = planner.checker
    assert checker.thinnest == pytest.approx(0.004)
    solver = planner.solvers["kr120"]
    heights = [zp + dz for dz in np.linspace(-0.025, 0.015, 52)]
    tunnelled = coarse = 0
    for z in heights:  # the tool tip sweeps through the plate at 52 heights
        tcp = Pose(radius * math.cos(theta), radius * math.sin(theta), z, 0.0, DOWN, theta)
        q = solver.branches(tcp, prefer=dm.home_q)[0].q
        qa, qb = q.copy(), q.copy()
        qa[0] -= 0.1
        qb[0] += 0.1
        assert checker.valid(qa) and checker.valid(qb)
        if checker.motion_valid(qa, qb, planner.config.resolution) < 0:
            tunnelled += 1
        samples = [qa + (qb - qa) * (k / 10) for k in range(1, 11)]  # the old 0.02 rad steps
        if all(checker.valid(s) for s in samples):
            coarse += 1
    assert tunnelled == 0
    assert coarse > 0  # the joint resolution alone would have stepped over it
