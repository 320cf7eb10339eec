"""Plans execute as approved: limits on the executed curve, payload, retries, level carry."""

from __future__ import annotations

import dataclasses
import random
from typing import Any

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("ompl")
pytest.importorskip("toppra")

from apprentice.errors import PlanningError
from apprentice.jobs.run import run_site
from apprentice.knowledge import open_kb
from apprentice.planning.alternatives import max_deviation
from apprentice.planning.executed import hermite_reference, limit_ratios, parameterise
from apprentice.reproduce.studies import _ours, load_inputs
from apprentice.scene.pose import Pose
from apprentice.sequencing.execution import MotionExecution
from apprentice.site.model import Obstacle, Site
from apprentice.twin.base import MotionRequest, Plan
from apprentice.twin.mujoco.backend import MujocoTwin

pytestmark = pytest.mark.mujoco


@pytest.fixture(scope="module")
def inputs() -> tuple[Any, ...]:
    return load_inputs(None)


def _sheathing(inputs: tuple[Any, ...], mass: str | None = None) -> Site:
    site: Site = next(iter(inputs[0].values()))
    if mass is None:
        return site
    (sheet,) = site.materials
    heavy = dataclasses.replace(sheet, attributes={**sheet.attributes, "mass": mass})
    return dataclasses.replace(
        site, components=tuple(heavy if c.name == sheet.name else c for c in site.components)
    )


def _grasped(site: Site) -> tuple[MujocoTwin, MotionRequest]:
    twin = MujocoTwin()
    twin.setup(site, rng=random.Random(0))
    (sheet,) = site.materials
    (target,) = site.targets
    arm = "handling-arm"
    for request in (
        MotionRequest("Reach", arm, target.name, sheet.poses, sheet.name, None, "material"),
        MotionRequest("Grasp", arm, target.name, (), sheet.name),
    ):
        outcome = twin.execute(twin.plan(request))
        assert outcome.success, outcome
    carry = MotionRequest("Reach", arm, target.name, target.poses, target.name, None, "target")
    return twin, carry


def _dense_ratios(twin: MujocoTwin, plan: Plan) -> dict[str, float]:
    """The servo's reference sampled every millisecond, against the planning limits."""
    dm = twin.cell.devices[plan.request.device]
    cfg = twin.planner.config
    path, times = np.array(plan.joint_trajectory), np.array(plan.times)
    grid = np.arange(0.0, times[-1], 0.001)
    q, v, a = hermite_reference(path, times, grid)
    dynamics = twin.planner.dynamics
    dynamics.set_payload(dm, twin.planner.checker.held_part)
    tau = dynamics.torques(dm, q, v, a)
    return {
        "velocity": float(np.max(np.abs(v) / (dm.speed * cfg.speed_scale))),
        "acceleration": float(np.max(np.abs(a) / (dm.accel * cfg.accel_scale))),
        "torque": float(np.max(np.abs(tau) / (dm.torque * cfg.torque_scale))),
    }


@pytest.mark.parametrize("mass", [None, "119"], ids=["osb", "119kg"])
def test_limits_hold_on_the_executed_samples(inputs: tuple[Any, ...], mass: str | None) -> None:
    twin, carry = _grasped(_sheathing(inputs, mass))
    plan = twin.plan(carry)
    if mass is not None:
        assert plan.data["payload_kg"] == pytest.approx(119.0)
    ratios = _dense_ratios(twin, plan)
    for kind, ratio in ratios.items():
        assert ratio <= 1.0 + 1e-3, (kind, ratio)
    # the plan's own figures say the same (checked at the Hermite's exact extremes)
    assert plan.data["limit_ratios"]["acceleration"] <= 1.0 + 1e-6
    assert ratios["acceleration"] > 0.5  # TOPP-RA uses the limits, it does not crawl
    outcome = twin.execute(plan)
    assert outcome.success, outcome
    # and the arm followed it: the simulated joint speeds stay at the limits' scale
    assert twin.executions[-1].max_lag < 0.05


def test_hermite_extremes_are_exact() -> None:
    rng = np.random.default_rng(3)
    path = np.cumsum(rng.normal(size=(12, 3)) * 0.1, axis=0)
    times = np.cumsum(np.concatenate(([0.0], rng.uniform(0.05, 0.2, 11))))
    vel, acc = np.ones(3), np.ones(3)
    ratios = limit_ratios(path, times, vel, acc)
    _, v, a = hermite_reference(path, times, np.linspace(0.0, times[-1], 200001))
    assert float(np.max(np.abs(v))) == pytest.approx(ratios["velocity"], rel=1e-3)
    assert float(np.max(np.abs(a))) == pytest.approx(ratios["acceleration"], rel=1e-3)
    samples, timed = parameterise(path, vel, acc)
    after = limit_ratios(samples, timed, vel, acc)
    assert after["velocity"] <= 1.0 + 1e-6 and after["acceleration"] <= 1.0 + 1e-6


def test_a_load_the_motors_cannot_hold_is_refused_when_planning(inputs: tuple[Any, ...]) -> None:
    site = _sheathing(inputs, "119")
    twin, carry = _grasped(site)
    (sheet,) = site.materials
    # the same board, 30 times heavier in the inverse dynamics than the motors can hold
    box = twin.cell.materials[sheet.name]
    twin.planner.dynamics.model.body_mass[box.body] = 119.0 * 30
    with pytest.raises(PlanningError) as error:
        twin.plan(carry)
    assert error.value.kind == "payload"
    assert "cannot hold the load" in str(error.value)
    assert twin.world.holding["handling-arm"] == sheet.name  # nothing moved


def test_the_119_kg_board_builds_to_the_end(inputs: tuple[Any, ...]) -> None:
    twin = MujocoTwin()
    result = run_site(_sheathing(inputs, "119"), inputs[2], open_kb(None), twin=twin)
    ours = _ours(result.metrics)
    assert (ours["steps"], ours["demonstrated"], ours["learned"], ours["default"]) == (
        29,
        9,
        9,
        11,
    )


def test_a_2_m_post_beside_the_table_is_built_around(inputs: tuple[Any, ...]) -> None:
    site = _sheathing(inputs)
    post = Obstacle("post", "cylinder", (0.1, 2.0), Pose(1.0, 0.95, 1.0))
    twin = MujocoTwin()
    result = run_site(
        dataclasses.replace(site, obstacles=(*site.obstacles, post)),
        inputs[2],
        open_kb(None),
        twin=twin,
    )
    ours = _ours(result.metrics)
    assert (ours["steps"], ours["demonstrated"], ours["learned"], ours["default"]) == (
        29,
        9,
        9,
        11,
    )
    for log in twin.executions:
        assert not log.unintended, log


def test_a_retry_after_a_failed_execution_plans_differently(inputs: tuple[Any, ...]) -> None:
    twin, carry = _grasped(_sheathing(inputs))
    first = twin.plan(carry)
    # the twin remembers a plan whose execution touched something (as _simulate reports)
    key = twin._request_key(carry, first.joint_trajectory[0])
    twin._failed[key] = [np.array(first.joint_trajectory)]
    retry = twin.plan(carry)
    assert retry.data["retry_after_failures"] == 1
    a, b = np.array(first.joint_trajectory), np.array(retry.joint_trajectory)
    assert twin.planner.differs(b, a)  # by the planner's own rule (0.2 rad / 0.1 m)
    assert max_deviation(b, a) > 0.01


def test_a_carry_that_cannot_stay_level_is_put_to_a_person() -> None:
    request = MotionRequest("Reach", "handling-arm", "panel-1", (), "panel-1", None, "target")
    tilted = {"material": "osb-stack-1", "tilt_deg": 58.2, "height": 1.92, "level": False}
    plan = Plan(request, (Pose(),), data={"carry": tilted})
    refusal = MotionExecution._not_level(plan)
    assert refusal is not None and refusal.startswith("carries panel-1 tilted 58°, 1.9 m high")
    level = Plan(request, (Pose(),), data={"carry": {**tilted, "level": True}})
    assert MotionExecution._not_level(level) is None
    assert plan.summary()["carry"] == tilted


def test_lost_suction_mid_carry_drops_the_board_and_the_next_sda_shows_it(
    inputs: tuple[Any, ...],
) -> None:
    from apprentice.errors import InputError
    from apprentice.sequencing.events import DecisionRequested, StepRecorded
    from apprentice.site.model import Fault

    site = _sheathing(inputs)
    lost = Fault("Reach", "panel-1", kind="slip")  # on the carry: the first holding Reach
    site = dataclasses.replace(
        site, simulation=dataclasses.replace(site.simulation, faults=(lost,))
    )
    twin = MujocoTwin()
    events: list[Any] = []
    # the teacher's list cannot go on without the sheet on the frame: the job stops
    with pytest.raises(InputError):
        run_site(site, inputs[2], open_kb(None), twin=twin, observers=[events.append])
    steps = [i for i, e in enumerate(events) if isinstance(e, StepRecorded)]
    (dropped,) = [i for i in steps if events[i].record.outcome == "dropped"]
    record = events[dropped].record
    assert "lost suction" in record.message and "osb-stack-1 fell" in record.message
    before = events[dropped - 1]
    after = next(e for e in events[dropped:] if isinstance(e, DecisionRequested))
    # held (material at the robot) before, not after: the SDA shows the board is gone
    assert "MR" in before.decision.sda.key and "MR" not in after.decision.sda.key
    (sheet,) = site.materials
    rest = twin.world.poses[sheet.name]
    box = twin.cell.materials[sheet.name]
    # no rewinding: the board lies where physics put it, far from the stack and the frame
    assert twin.data.xpos[box.body][2] == pytest.approx(
        twin.material_pose(sheet.name, rest).z, abs=0.05
    )
    assert rest.distance_to(sheet.poses[-1]) > 0.3
    assert rest.distance_to(site.targets[0].pose) > 0.3


def test_a_target_that_intersects_an_obstacle_is_refused_when_the_site_loads(
    inputs: tuple[Any, ...],
) -> None:
    from apprentice.errors import InputError

    site = _sheathing(inputs)
    (target,) = site.targets
    p = target.pose
    post = Obstacle("post", "cylinder", (0.1, 2.0), Pose(p.x + 0.5, p.y, 1.0))
    with pytest.raises(InputError) as error:
        MujocoTwin().setup(dataclasses.replace(site, obstacles=(post,)))
    text = str(error.value)
    assert "panel-1 intersects obstacle post" in text and "sheathing.yaml" in text
    assert error.value.field == "pose"
    # beside it, not in it: the same post 0.3 m off the sheet's long edge loads
    beside = dataclasses.replace(post, pose=Pose(p.x + 0.5, p.y + 0.6 + 0.1 + 0.3, 1.0))
    MujocoTwin().setup(dataclasses.replace(site, obstacles=(beside,)))
