"""Fiducial sensing: ArUco markers on the boards, a rendered camera, poses from OpenCV.

The paper's physical path re-detects the scene with markers; this sensor does the
same in the twin. ``marker_cell(site)`` compiles the site's cell with one ArUco
marker (OpenCV's 4x4_50 dictionary, :data:`MARKER_SIZE` square, id = index of the
material) printed on the top face of every material and a ``markers`` camera
looking straight down on the cell. :class:`MarkerSensor` renders that camera
offscreen (``MUJOCO_GL=egl``, else ``osmesa``), finds the markers with
``cv2.aruco.ArucoDetector`` and recovers each board's pose with ``cv2.solvePnP``
(square planar markers, IPPE) from the camera's intrinsics (MuJoCo's ``fovy``)
and extrinsics. :func:`marker_errors` compares them with the simulation's ground
truth (position and angle errors).

Needs ``opencv-python-headless`` (``pip install -e '.[sim]'``).
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np

from apprentice.cell.model import (
    CellModel,
    box_size,
    build_cell,
    cell_xml,
    matrix_pose,
    pose_matrix,
    rotation_error,
)
from apprentice.scene.pose import Pose
from apprentice.site.model import Site

#: Side (m) of the printed marker (black square incl. its one-bit border).
MARKER_SIZE = 0.08
#: Camera resolution (px) and height above the highest board (m).
IMAGE = (2560, 1920)
CAMERA_HEIGHT = 2.0
CAMERA_FOVY = 60.0


def _cv2() -> Any:
    try:
        import cv2
    except ImportError as error:  # pragma: no cover - the sim extra installs it
        raise RuntimeError(
            "fiducial sensing needs OpenCV: pip install opencv-python-headless"
        ) from error
    return cv2


def _dictionary() -> Any:
    cv2 = _cv2()
    return cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)


def marker_xml(site: Site, folder: Path) -> str:
    """The cell's MJCF with a marker on every material and a top-down ``markers`` camera."""
    cv2 = _cv2()
    xml = cell_xml(site)
    dictionary = _dictionary()
    scale = site.units.length_scale
    assets: list[str] = []
    geoms: dict[str, str] = {}
    for index, material in enumerate(site.materials):
        image = cv2.aruco.generateImageMarker(dictionary, index, 240, borderBits=1)
        # a white quiet zone around the marker
        framed = np.full((300, 300), 255, dtype=np.uint8)
        framed[30:270, 30:270] = image
        path = folder / f"marker{index}.png"
        cv2.imwrite(str(path), cv2.cvtColor(framed, cv2.COLOR_GRAY2RGB))
        assets.append(
            f'    <texture name="marker{index}" type="2d" file="{path}"/>\n'
            f'    <material name="marker{index}" texture="marker{index}"/>\n'
        )
        size = box_size(material, scale, site)
        half = MARKER_SIZE * 300 / 240 / 2
        # on the top face (the pose frame's -z side of the box centre)
        geoms[material.name] = (
            f'      <geom name="marker/{material.name}" type="box" '
            f'size="{half:.6g} {half:.6g} 0.0004" pos="0 0 {-size[2] / 2 - 0.0004:.6g}" '
            f'euler="3.14159265 0 0" material="marker{index}" contype="0" conaffinity="0" '
            f'group="2"/>\n'
        )
    xml = xml.replace("  </asset>\n", "".join(assets) + "  </asset>\n", 1)
    lines = xml.splitlines(keepends=True)
    out: list[str] = []
    for line in lines:
        out.append(line)
        stripped = line.strip()
        if stripped.startswith('<freejoint name="material/'):
            name = stripped.split('"')[1].split("/", 1)[1]
            out.append(geoms[name])
    xml = "".join(out)
    points = [m.pose.position for m in site.materials] + [t.pose.position for t in site.targets]
    arr = np.array(points) if points else np.zeros((1, 3))
    centre = (arr.min(axis=0) + arr.max(axis=0)) / 2
    top = float(arr[:, 2].max()) + CAMERA_HEIGHT
    camera = (
        f'    <camera name="markers" pos="{centre[0]:.6g} {centre[1]:.6g} {top:.6g}" '
        f'xyaxes="1 0 0 0 1 0" fovy="{CAMERA_FOVY}"/>\n'
    )
    return xml.replace("  <worldbody>\n", "  <worldbody>\n" + camera, 1)


def marker_cell(site: Site) -> CellModel:
    """``build_cell`` of the site with the markers and the ``markers`` camera."""
    with tempfile.TemporaryDirectory(prefix="apprentice-markers-") as folder:
        xml = marker_xml(site, Path(folder))
        return build_cell(site, xml=xml)


@dataclass(frozen=True, slots=True)
class MarkerReading:
    """A board's pose as the camera saw it (its component frame)."""

    material: str
    marker: int
    pose: Pose
    pixels: float


class MarkerSensor:
    """Renders the ``markers`` camera of a marker cell and recovers the boards' poses."""

    def __init__(self, cell: CellModel, width: int = IMAGE[0], height: int = IMAGE[1]) -> None:
        cv2 = _cv2()
        self.cell = cell
        model = cell.model
        self.camera = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "markers")
        if self.camera < 0:
            raise ValueError("the cell has no markers camera (build it with marker_cell)")
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
        self.width, self.height = width, height
        self._renderer = mujoco.Renderer(model, height, width)
        fovy = math.radians(float(model.cam_fovy[self.camera]))
        focal = (height / 2.0) / math.tan(fovy / 2.0)
        self.intrinsics = np.array(
            [[focal, 0.0, width / 2.0], [0.0, focal, height / 2.0], [0.0, 0.0, 1.0]]
        )
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX  # sub-pixel corners
        self._detector = cv2.aruco.ArucoDetector(_dictionary(), params)
        self._names = list(cell.site.materials)

    def close(self) -> None:
        self._renderer.close()

    def image(self, data: mujoco.MjData) -> np.ndarray:
        self._renderer.update_scene(data, camera=self.camera)
        return np.array(self._renderer.render(), dtype=np.uint8)

    def read(self, data: mujoco.MjData) -> dict[str, MarkerReading]:
        """The boards whose markers the camera sees, with their recovered poses."""
        cv2 = _cv2()
        rgb = self.image(data)
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        corners, ids, _ = self._detector.detectMarkers(gray)
        if ids is None:
            return {}
        half = MARKER_SIZE / 2.0
        # marker corners in the marker frame (OpenCV order: top-left, clockwise)
        square = np.array(
            [[-half, half, 0.0], [half, half, 0.0], [half, -half, 0.0], [-half, -half, 0.0]]
        )
        cam_pos = data.cam_xpos[self.camera].copy()
        cam_rot = data.cam_xmat[self.camera].reshape(3, 3).copy()
        # OpenCV's camera looks along +z with y down; MuJoCo's along -z with y up
        flip = np.diag([1.0, -1.0, -1.0])
        out: dict[str, MarkerReading] = {}
        for found, marker in zip(corners, ids.ravel(), strict=True):
            index = int(marker)
            if index >= len(self._names):
                continue
            name = self._names[index].name
            ok, rvec, tvec = cv2.solvePnP(
                square,
                found.reshape(4, 2).astype(np.float64),
                self.intrinsics,
                None,
                flags=cv2.SOLVEPNP_IPPE_SQUARE,
            )
            if not ok:
                continue
            rot_cv, _ = cv2.Rodrigues(rvec)
            world_rot = cam_rot @ flip @ rot_cv
            world_pos = cam_pos + cam_rot @ flip @ tvec.ravel()
            # the marker frame: its z points out of the top face (up), x along the
            # board's image x; the board's pose frame has z down into the board
            board_rot = world_rot @ np.diag([1.0, -1.0, -1.0])
            pose = matrix_pose(world_pos, board_rot, self._reference(name, data))
            side = float(np.linalg.norm(found.reshape(4, 2)[0] - found.reshape(4, 2)[1]))
            out[name] = MarkerReading(name, index, pose, side)
        return out

    def _reference(self, name: str, data: mujoco.MjData) -> Pose:
        box = self.cell.materials[name]
        centre = matrix_pose(data.xpos[box.body], data.xmat[box.body].reshape(3, 3))
        return centre.compose(box.centre.inverse())


def true_pose(cell: CellModel, data: mujoco.MjData, name: str) -> Pose:
    """The simulation's ground truth of a board's pose (its component frame)."""
    box = cell.materials[name]
    centre = matrix_pose(data.xpos[box.body], data.xmat[box.body].reshape(3, 3))
    return centre.compose(box.centre.inverse())


def marker_errors(
    cell: CellModel, data: mujoco.MjData, readings: dict[str, MarkerReading]
) -> dict[str, Any]:
    """Median / max position (m) and angle (rad) error of readings against ground truth."""
    pos: list[float] = []
    ang: list[float] = []
    for name, reading in readings.items():
        truth = true_pose(cell, data, name)
        pos.append(reading.pose.distance_to(truth))
        ang.append(
            float(np.linalg.norm(rotation_error(pose_matrix(truth), pose_matrix(reading.pose))))
        )
    if not pos:
        return {"markers": 0}
    return {
        "markers": len(pos),
        "position_median_m": float(np.median(pos)),
        "position_max_m": float(np.max(pos)),
        "angle_median_rad": float(np.median(ang)),
        "angle_max_rad": float(np.max(ang)),
    }
