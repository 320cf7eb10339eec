"""Offscreen snapshots of the generated cell (EGL or OSMesa)."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("ompl")

from apprentice.reproduce import load_inputs
from apprentice.site.model import Site
from apprentice.twin.mujoco.backend import MujocoTwin
from apprentice.twin.mujoco.snapshot import (
    SnapshotError,
    project,
    read_png,
    render,
    render_snapshot,
    write_png,
)

pytestmark = pytest.mark.mujoco
WIDTH, HEIGHT = 640, 480


@pytest.fixture(scope="module")
def frame() -> Site:
    return load_inputs(None)[1]


@pytest.fixture(scope="module")
def twin(frame: Site) -> MujocoTwin:
    twin = MujocoTwin()
    twin.setup(frame, rng=random.Random(0))
    return twin


@pytest.fixture(scope="module")
def snapshot(frame: Site, twin: MujocoTwin, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("snap") / "wooden_frame.png"
    try:
        return render_snapshot(frame, out, WIDTH, HEIGHT, twin=twin)
    except SnapshotError as error:  # pragma: no cover - a machine without EGL and OSMesa
        pytest.skip(str(error))


def test_png_round_trip(tmp_path: Path) -> None:
    pixels = (np.arange(4 * 5 * 3) % 251).astype(np.uint8).reshape(4, 5, 3)
    assert np.array_equal(read_png(write_png(tmp_path / "x.png", pixels)), pixels)


def test_snapshot_of_the_wooden_frame_is_a_png_of_the_cell(snapshot: Path) -> None:
    data = snapshot.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    image = read_png(snapshot)
    assert image.shape == (HEIGHT, WIDTH, 3)
    assert image.std() > 10  # not a blank frame


def test_the_robot_is_in_the_picture(snapshot: Path, twin: MujocoTwin) -> None:
    image = read_png(snapshot).astype(int)
    device = twin.cell.devices["kr120"]
    robot = sorted(device.geoms)
    background = render(twin.model, twin.data, twin.cell.xml, WIDTH, HEIGHT, hidden=robot).astype(
        int
    )
    changed = np.abs(image - background).sum(axis=2) > 30
    assert changed.any()
    # where the robot's links project, the picture differs from the one without it
    links = [g for g in robot if g not in device.tool_geoms]
    pixels = project(twin.model, twin.data, twin.data.geom_xpos[links], WIDTH, HEIGHT)
    inside = [(int(c), int(r)) for c, r in pixels if 0 <= c < WIDTH and 0 <= r < HEIGHT]
    assert len(inside) >= len(links) - 1
    hits = [changed[r, c] for c, r in inside]
    assert np.mean(hits) >= 0.8
    # and the difference is confined to a part of the frame (the robot, not everything)
    assert changed.mean() < 0.5


def test_obstacles_are_in_the_picture(frame: Site, tmp_path: Path) -> None:
    import dataclasses

    from apprentice.scene.pose import Pose
    from apprentice.site.model import Obstacle

    post = Obstacle("post", "cylinder", (0.15, 2.0), Pose(1.2, -1.3, 1.0))
    try:
        plain = read_png(render_snapshot(frame, tmp_path / "plain.png", WIDTH, HEIGHT))
        shown = read_png(
            render_snapshot(
                dataclasses.replace(frame, obstacles=(post,)), tmp_path / "post.png", WIDTH, HEIGHT
            )
        )
    except SnapshotError as error:  # pragma: no cover - a machine without EGL and OSMesa
        pytest.skip(str(error))

    def red(image: np.ndarray) -> int:
        r, g, b = (image[..., i].astype(int) for i in range(3))
        return int(((r > 150) & (g < 110) & (b < 110)).sum())

    assert red(shown) > red(plain) + 500  # the obstacle colour (0.75 0.3 0.3)
