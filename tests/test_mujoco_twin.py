"""The MuJoCo twin: same sequencing figures as the kinematic twin, physics underneath."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import random
from typing import Any

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("ompl")

from apprentice import cli
from apprentice.jobs.run import run_site
from apprentice.knowledge import open_kb
from apprentice.reproduce.studies import _ours, load_inputs
from apprentice.scene.at import at
from apprentice.scene.pose import Pose
from apprentice.site.model import Fault, Noise, Simulation, Site
from apprentice.twin import BACKENDS, make_twin
from apprentice.twin.base import MotionRequest, Plan
from apprentice.twin.kinematic import KinematicTwin
from apprentice.twin.mujoco.backend import MujocoTwin

pytestmark = pytest.mark.mujoco
COUNTS = ("steps", "demonstrated", "learned", "default", "rejected")


@pytest.fixture(scope="module")
def inputs() -> tuple[Any, ...]:
    return load_inputs(None)


@pytest.fixture(scope="module")
def reproduced() -> dict[str, Any]:
    """`apprentice reproduce --json` on both twins; the MuJoCo twins are kept for inspection."""
    twins: list[MujocoTwin] = []

    def factory() -> MujocoTwin:
        twin = MujocoTwin()
        twins.append(twin)
        return twin

    out: dict[str, Any] = {"twins": twins}
    original = BACKENDS["mujoco"]
    BACKENDS["mujoco"] = factory
    try:
        for name in ("kinematic", "mujoco"):
            buffer = io.StringIO()
            with contextlib.redirect_stdout(buffer):
                status = cli.main(["reproduce", "--twin", name, "--json"])
            out[name] = json.loads(buffer.getvalue())
            out[f"{name}_status"] = status
    finally:
        BACKENDS["mujoco"] = original
    return out


def _counts(site: Site, teacher: Any, twin: Any) -> dict[str, Any]:
    result = run_site(site, teacher, open_kb(None), twin=twin)
    ours = _ours(result.metrics)
    return {
        "total": {k: ours[k] for k in COUNTS},
        "workpieces": [{k: w[k] for k in ("name", *COUNTS)} for w in ours["workpieces"]],
    }


def test_backend_is_registered() -> None:
    twin = make_twin("mujoco")
    assert isinstance(twin, MujocoTwin) and twin.name == "mujoco"


def test_reproduce_json_equals_the_kinematic_twin(reproduced: dict[str, Any]) -> None:
    assert reproduced["mujoco_status"] == reproduced["kinematic_status"] == 0
    assert reproduced["mujoco"] == reproduced["kinematic"]
    assert reproduced["mujoco"]["wooden_frame"]["ours"]["steps"] == 158
    assert len(reproduced["twins"]) == 4


def test_no_contact_but_the_intended_one_during_any_executed_motion(
    reproduced: dict[str, Any],
) -> None:
    twins: list[MujocoTwin] = reproduced["twins"]
    motions = 0
    for twin in twins:
        assert twin.collision_checks > 0  # collisions were really checked
        for log in twin.executions:
            if log.primitive in ("Reach", "Withdraw"):
                motions += 1
                assert log.steps > 0
            for contact in log.contacts:
                assert contact.intended, contact
                tip = contact.geom1 if contact.geom1.endswith("_tip") else contact.geom2
                other = contact.geom2 if tip == contact.geom1 else contact.geom1
                assert tip.endswith("_tip") and other.startswith("material/"), contact
            # the servos follow the plan within a few millimetres at the tool
            assert log.max_lag < 0.005  # a few mrad at most, carrying a 20 kg sheet
    assert motions > 100


def test_grasp_carry_release_withdraw(inputs: tuple[Any, ...]) -> None:
    frame: Site = inputs[1]
    twin = MujocoTwin()
    twin.setup(frame, rng=random.Random(0))
    world = twin.world

    def run(request: MotionRequest) -> Any:
        return twin.execute(twin.plan(request))

    stock = frame.component("stock-1")
    target = frame.component("base-1")
    # Grasp away from the material fails and changes nothing
    outcome = run(MotionRequest("Grasp", "kr120", "base-1", (), "stock-1"))
    assert not outcome.success and outcome.kind == "nothing_to_grasp"
    assert world.holding["kr120"] is None
    assert run(
        MotionRequest("Reach", "kr120", "base-1", stock.poses, "stock-1", None, "material")
    ).success
    assert at(world.tcp["kr120"], stock.pose)
    assert world.assigned["base-1"] == "stock-1"
    outcome = run(MotionRequest("Grasp", "kr120", "base-1", (), "stock-1"))
    assert outcome.success and outcome.data["material"] == "stock-1"
    assert run(
        MotionRequest("Reach", "kr120", "base-1", target.poses, "base-1", None, "target")
    ).success
    # the board came along: the world pose is the simulated body's
    assert at(world.poses["stock-1"], target.pose)
    box = twin.cell.materials["stock-1"]
    centre = world.poses["stock-1"].compose(box.centre)
    assert np.allclose(twin.data.xpos[box.body], centre.position, atol=1e-6)
    assert run(MotionRequest("Release", "kr120", "base-1", (), "stock-1")).success
    assert world.holding["kr120"] is None
    before = world.tcp["kr120"]
    assert run(MotionRequest("Withdraw", "kr120", "base-1")).success
    assert world.withdrawn_from["kr120"] == "base-1"
    assert world.tcp["kr120"].z == pytest.approx(before.z + 0.1, abs=1e-4)
    assert at(world.poses["stock-1"], target.pose)  # the board stays where it was put


def test_a_colliding_motion_fails_and_leaves_the_world_unchanged(
    inputs: tuple[Any, ...],
) -> None:
    frame: Site = inputs[1]
    twin = MujocoTwin()
    twin.setup(frame, rng=random.Random(0))
    request = MotionRequest(
        "Reach", "kr120", "base-1", frame.component("stock-1").poses, "stock-1", None, "material"
    )
    good = twin.plan(request)
    dm = twin.cell.devices["kr120"]
    # drive the arm down through the assembly table
    inside = twin.planner.solvers["kr120"].branches(Pose(1.5, 0.2, 0.6, 0, 3.14159265, 0))[0].q
    start = np.array(good.joint_trajectory[0])
    path = [tuple(start + (inside - start) * t) for t in np.linspace(0.0, 1.0, 30)]
    bad = Plan(
        request,
        good.tool_path[:1] * 30,
        tuple(np.linspace(0.0, 3.0, 30)),
        good.joint_names,
        tuple(path),
    )
    tcp = twin.world.tcp["kr120"]
    poses = dict(twin.world.poses)
    qpos = twin.data.qpos.copy()
    outcome = twin.execute(bad)
    assert not outcome.success and outcome.kind == "collision"
    assert any("table" in pair for pair in outcome.data["contacts"])
    assert twin.executions[-1].unintended
    assert twin.world.tcp["kr120"] == tcp and twin.world.poses == poses
    assert twin.world.assigned == {}
    assert np.allclose(twin.data.qpos[dm.qpos_adr], qpos[dm.qpos_adr])
    # and the next, valid plan still works
    assert twin.execute(twin.plan(request)).success


@pytest.mark.parametrize(
    "simulation",
    [
        Simulation(faults=(Fault("Grasp", "base-1", 1),)),  # slip: re-grasp after re-detection
        Simulation(faults=(Fault("Reach", "top-2", 1),)),  # unreachable once
        Simulation(noise=Noise(0.001, 0.0005), seed=3),  # detection noise
    ],
    ids=["slip", "unreachable", "noise"],
)
def test_faults_and_noise_count_like_the_kinematic_twin(
    inputs: tuple[Any, ...], simulation: Simulation
) -> None:
    frame: Site = inputs[1]
    teacher = inputs[3]
    site = dataclasses.replace(frame, simulation=simulation)
    kinematic = _counts(site, teacher, KinematicTwin())
    physics = _counts(site, teacher, MujocoTwin())
    assert physics == kinematic
    if simulation.faults:
        assert physics["total"]["steps"] == 159  # one failed step more than 158


def test_slip_is_recovered_by_regrasping(inputs: tuple[Any, ...]) -> None:
    frame: Site = inputs[1]
    site = dataclasses.replace(frame, simulation=Simulation(faults=(Fault("Grasp", "base-1"),)))
    twin = MujocoTwin()
    twin.setup(site, rng=random.Random(0))
    stock = site.component("stock-1")
    twin.execute(
        twin.plan(
            MotionRequest("Reach", "kr120", "base-1", stock.poses, "stock-1", None, "material")
        )
    )
    grasp = MotionRequest("Grasp", "kr120", "base-1", (), "stock-1")
    first = twin.execute(twin.plan(grasp))
    assert not first.success and first.kind == "slip" and first.data["injected"]
    assert twin.world.holding["kr120"] is None
    second = twin.execute(twin.plan(grasp))
    assert second.success and twin.world.holding["kr120"] == "stock-1"


def test_drift_on_release_moves_the_board_like_the_kinematic_twin(
    inputs: tuple[Any, ...],
) -> None:
    frame: Site = inputs[1]
    site = dataclasses.replace(
        frame, simulation=Simulation(faults=(Fault("Release", "base-1", kind="drift"),))
    )
    stock, target = site.component("stock-1"), site.component("base-1")
    steps = [
        MotionRequest("Reach", "kr120", "base-1", stock.poses, "stock-1", None, "material"),
        MotionRequest("Grasp", "kr120", "base-1", (), "stock-1"),
        MotionRequest("Reach", "kr120", "base-1", target.poses, "base-1", None, "target"),
        MotionRequest("Release", "kr120", "base-1", (), "stock-1"),
    ]
    results = []
    for twin in (KinematicTwin(), MujocoTwin()):
        twin.setup(site, rng=random.Random(0))
        outcomes = [twin.execute(twin.plan(r)) for r in steps]
        results.append((outcomes[-1].kind, twin.world.poses["stock-1"]))
    (kind_k, pose_k), (kind_m, pose_m) = results
    assert kind_k == kind_m == "drift"
    assert pose_m.x == pytest.approx(target.pose.x + 0.02, abs=1e-4)
    assert at(pose_m, pose_k)


def test_plan_preview_has_trajectory_and_tool_path(inputs: tuple[Any, ...]) -> None:
    frame: Site = inputs[1]
    twin = MujocoTwin()
    twin.setup(frame, rng=random.Random(0))
    nail = frame.component("top-1-nail-1")
    request = MotionRequest(
        "Reach", "kr120", "top-1", nail.poses, nail.name, nail.name, "indicator", "nailing"
    )
    plan = twin.plan(request)
    summary = plan.summary()
    assert summary["joints"] == 6 and summary["waypoints"] == len(plan.joint_trajectory)
    assert summary["duration"] > 0.2
    assert at(plan.tool_path[-1], nail.pose)
    # the lone indicator pose is approached straight along the tool axis
    approach = nail.pose.translated_local(0.0, 0.0, -0.1)
    assert any(at(p, approach) for p in plan.tool_path)
    assert plan.data["collision_checks"] > 0
    json.dumps(plan.summary())


def test_every_device_starts_at_its_home_pose(inputs: tuple[Any, ...]) -> None:
    scenarios, frame = inputs[0], inputs[1]
    for site in (*scenarios.values(), frame):
        twin = MujocoTwin()
        twin.setup(site, rng=random.Random(0))
        for device in site.cell:
            assert at(twin.world.tcp[device.name], device.home_pose), (site.name, device.name)
            data = twin.data
            twin.planner.prepare(data.qpos, data.mocap_pos, data.mocap_quat, device.name, None, ())
            assert twin.planner.checker.report(twin.configuration(device.name)) == []
