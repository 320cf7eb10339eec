"""Fiducial sensing: ArUco markers rendered on the boards, poses recovered with OpenCV."""

from __future__ import annotations

import dataclasses
import random
from typing import Any

import pytest

pytest.importorskip("mujoco")
pytest.importorskip("cv2")

import mujoco

from apprentice.reproduce import load_inputs
from apprentice.twin.mujoco.backend import MujocoTwin
from apprentice.twin.mujoco.markers import MarkerSensor, marker_cell, marker_errors

pytestmark = pytest.mark.mujoco


@pytest.fixture(scope="module")
def frame() -> Any:
    return load_inputs(None)[1]


def test_markers_give_board_poses_close_to_the_truth(frame: Any) -> None:
    cell = marker_cell(frame)
    data = mujoco.MjData(cell.model)
    mujoco.mj_forward(cell.model, data)
    sensor = MarkerSensor(cell)
    try:
        readings = sensor.read(data)
    finally:
        sensor.close()
    assert len(readings) == 5  # every stud blank on the rack, one at the overview's edge
    assert len(sensor.cameras) == 2  # ... by a second camera above it
    errors = marker_errors(cell, data, readings)
    # calibrated principal point and marker sizes: within the bounds
    assert errors["position_median_m"] <= 0.010
    assert errors["position_max_m"] <= 0.020
    assert errors["angle_median_rad"] < 0.01
    assert sensor.calibration["poses"] >= 3


@pytest.mark.parametrize("study", [0, 1, 2], ids=["sheathing", "drywall", "timber"])
def test_every_case_study_board_is_seen_within_the_bounds(study: int) -> None:
    site = list(load_inputs(None)[0].values())[study]
    cell = marker_cell(site)
    data = mujoco.MjData(cell.model)
    mujoco.mj_forward(cell.model, data)
    sensor = MarkerSensor(cell)
    try:
        readings = sensor.read(data)
    finally:
        sensor.close()
    assert set(readings) == {m.name for m in site.materials}
    errors = marker_errors(cell, data, readings)
    assert errors["position_max_m"] <= 0.010


def test_an_occluded_board_goes_stale_and_its_reach_waits_then_asks(frame: Any) -> None:
    from apprentice.errors import PlanningError
    from apprentice.scene.pose import Pose
    from apprentice.site.model import Obstacle
    from apprentice.twin.base import MotionRequest
    from apprentice.twin.mujoco.sensing import STALE_AFTER

    stud = frame.component("stock-2")
    p = stud.pose
    # a cap 8 cm above the stud: no camera sees its marker
    plate = Obstacle("cap", "box", (0.3, 0.3, 0.01), Pose(p.x, p.y, p.z + 0.08), kind="fixture")
    twin = MujocoTwin(sensing="markers")
    twin.setup(dataclasses.replace(frame, obstacles=(plate,)), rng=random.Random(0))
    try:
        readings = twin._markers.read(twin.data)
        assert "stock-2" not in readings
        assert twin.stale_materials() == {}  # where the site file put it: known
        # it is moved 10 cm while nobody sees it
        box = twin.cell.materials["stock-2"]
        twin.data.qpos[box.qpos_adr] += 0.10
        twin.settle(STALE_AFTER + 0.2)
        stale = twin.stale_materials()
        # stock-2 and whatever else the plate hides, none a camera sees
        assert "stock-2" in stale and stale["stock-2"] > STALE_AFTER
        assert not set(stale) & set(readings)
        assert twin.marker_report["stale"] == sorted(stale)
        # its last sensed pose is kept (10 cm off), and flagged, not used silently
        assert twin.world.poses["stock-2"].distance_to(twin.material_pose("stock-2")) > 0.09
        reach = MotionRequest("Reach", "kr120", "base-1", stud.poses, "stock-2", None, "material")
        with pytest.raises(PlanningError) as error:
            twin.plan(reach)
        assert error.value.kind == "stale"
        assert "stock-2's marker has not been seen for" in str(error.value)
        # a board in view is not stale and is planned for as before
        name = sorted(readings)[0]
        other = frame.component(name)
        seen = MotionRequest("Reach", "kr120", "base-1", other.poses, name, None, "material")
        assert twin.plan(seen).joint_trajectory
    finally:
        twin.close()


def test_marker_sensing_in_the_twin_reports_its_error(frame: Any) -> None:
    twin = MujocoTwin(sensing="markers")
    twin.setup(frame, rng=random.Random(0))
    try:
        report = twin.marker_report
        assert report["markers"] >= 4
        seen = twin.world.poses["stock-2"]
        truth = twin.material_pose("stock-2")
        assert seen.distance_to(truth) == pytest.approx(report["position_median_m"], abs=0.03)
    finally:
        twin.close()
    with pytest.raises(ValueError):
        MujocoTwin(sensing="sonar")
