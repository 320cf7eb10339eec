"""Fiducial sensing: ArUco markers rendered on the boards, poses recovered with OpenCV."""

from __future__ import annotations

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
    assert len(readings) >= 4  # of the five stud blanks on the rack
    errors = marker_errors(cell, data, readings)
    # a 80 mm marker seen from ~2.3 m at ~50 px: a few cm in position, mrad in angle
    assert errors["position_median_m"] < 0.06
    assert errors["angle_median_rad"] < 0.01
    assert errors["position_max_m"] < 0.08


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
