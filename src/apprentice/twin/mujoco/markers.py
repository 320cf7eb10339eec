"""Fiducial sensing: ArUco markers on the boards, a rendered camera, poses from OpenCV.

The paper's physical path re-detects the scene with markers; this sensor does the
same in the twin. ``marker_cell(site)`` compiles the site's cell with one ArUco
marker (OpenCV's 4x4_50 dictionary, :data:`MARKER_SIZE` square, id = index of the
material) printed on the top face of every material and a ``markers`` camera
looking straight down on the cell. :class:`MarkerSensor` renders that camera
offscreen (``MUJOCO_GL=egl``, else ``osmesa``), finds the markers with
``cv2.aruco.ArucoDetector`` and recovers each board's pose with ``cv2.solvePnP``
(square planar markers, IPPE) from the camera's intrinsics (MuJoCo's ``fovy``, the
principal point calibrated) and extrinsics. Markers are sized to their board
(:func:`marker_size`), their effective sizes calibrated against a calibration plate
held at known poses (:meth:`MarkerSensor._calibrate`); where the overview camera
cannot hold a board's whole marker, another camera looks down on it.
:func:`marker_errors` compares them with the simulation's ground truth (position
and angle errors).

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
#: A board gets the largest marker that fits this fraction of its top face's smaller
#: side, between MARKER_SIZE and MARKER_MAX (m): a sheet carries a bigger one than a stud.
MARKER_FILL = 0.8
MARKER_MAX = 0.24


def marker_size(site: Site, material: Any) -> float:
    """The side (m) of the marker printed on ``material``."""
    size = box_size(material, site.units.length_scale, site)
    return float(min(MARKER_MAX, max(MARKER_SIZE, MARKER_FILL * min(size[0], size[1]))))


#: Camera resolution (px) and height above the highest board (m).
IMAGE = (2560, 1920)
CAMERA_HEIGHT = 2.0
CAMERA_FOVY = 60.0
#: A board is in a camera's view when it lies within this fraction of the image's
#: half width and height from its centre (its marker then lies wholly inside).
VIEW_MARGIN = 0.85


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
        half = marker_size(site, material) * 300 / 240 / 2
        # on the top face (the pose frame's -z side of the box centre)
        geoms[material.name] = (
            f'      <geom name="marker/{material.name}" type="box" '
            f'size="{half:.6g} {half:.6g} 0.0004" pos="0 0 {-size[2] / 2 - 0.0004:.6g}" '
            f'euler="3.14159265 0 0" material="marker{index}" contype="0" conaffinity="0" '
            f'group="2"/>\n'
        )
    png = _marker_png(folder, CALIBRATION_ID)
    assets.append(
        f'    <texture name="calibration" type="2d" file="{png}"/>\n'
        '    <material name="calibration" texture="calibration"/>\n'
    )
    plate = MARKER_SIZE * 300 / 240 / 2
    calibration = (
        f'    <body name="calibration" mocap="true" pos="{PARKED[0]} {PARKED[1]} {PARKED[2]}">'
        f'<geom name="calibration" type="box" size="{plate:.6g} {plate:.6g} 0.0004" '
        'material="calibration" contype="0" conaffinity="0" group="2"/></body>\n'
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
    # more cameras where the overview camera's image would not hold a whole marker:
    # one above each such board, at the same height (a board under it is seen too)
    aspect = IMAGE[0] / IMAGE[1]
    views: list[tuple[float, float]] = [(float(centre[0]), float(centre[1]))]
    for material in site.materials:
        x, y, z = material.pose.position
        reach = math.tan(math.radians(CAMERA_FOVY) / 2.0) * (top - z) * VIEW_MARGIN
        if not any(abs(x - cx) <= reach * aspect and abs(y - cy) <= reach for cx, cy in views):
            views.append((x, y))
            camera += (
                f'    <camera name="markers-{len(views) - 1}" pos="{x:.6g} {y:.6g} {top:.6g}" '
                f'xyaxes="1 0 0 0 1 0" fovy="{CAMERA_FOVY}"/>\n'
            )
    return xml.replace("  <worldbody>\n", "  <worldbody>\n" + camera + calibration, 1)


def marker_cell(site: Site) -> CellModel:
    """``build_cell`` of the site with the markers and the ``markers`` camera."""
    with tempfile.TemporaryDirectory(prefix="apprentice-markers-") as folder:
        xml = marker_xml(site, Path(folder))
        return build_cell(site, xml=xml)


def _marker_png(folder: Path, index: int) -> Path:
    cv2 = _cv2()
    image = cv2.aruco.generateImageMarker(_dictionary(), index, 240, borderBits=1)
    framed = np.full((300, 300), 255, dtype=np.uint8)  # a white quiet zone around it
    framed[30:270, 30:270] = image
    path = folder / f"marker{index}.png"
    cv2.imwrite(str(path), cv2.cvtColor(framed, cv2.COLOR_GRAY2RGB))
    return path


#: Calibration: a marker plate held flat, facing the camera, this far (m) above where
#: each board lies in the site file, as a calibration target is held in a camera's view.
RIG_ABOVE = 0.03
#: The calibration plate's marker id (the dictionary's last) and where it is parked.
CALIBRATION_ID = 49
PARKED = (0.0, 0.0, -50.0)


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
        #: printed marker size (m) -> effective size (m), from the calibration
        self._effective: dict[float, float] = {}
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX  # sub-pixel corners
        self._detector = cv2.aruco.ArucoDetector(_dictionary(), params)
        self._names = list(cell.site.materials)
        self._sizes = {m.name: marker_size(cell.site, m) for m in self._names}
        #: the overview camera first, then the ones added over boards it cannot see
        self.cameras = [self.camera] + [
            c
            for c in range(model.ncam)
            if (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, c) or "").startswith(
                "markers-"
            )
        ]
        self.calibration = self._calibrate()

    def _calibrate(self) -> dict[str, Any]:
        """Principal point and effective marker sizes from the calibration plate.

        As a camera is calibrated against a target of known geometry: the plate
        (:data:`CALIBRATION_ID`, printed at each marker size the boards use) is put
        at known poses -- facing the overview camera, :data:`RIG_ABOVE` above where
        each board of that size lies in the site file -- and rendered with the rest
        of the cell as built. The principal point is where the plate centres'
        known rays meet the image; a marker's effective size is its printed size
        times how large it looks against how large it is (rendering and corner
        detection shrink the black square by a fraction of a pixel, which reads as a
        1-2 % farther marker). Readings use both.
        """
        cv2 = _cv2()
        model = self.cell.model
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "calibration")
        geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "calibration")
        if body < 0 or geom < 0:
            return {"poses": 0}
        mocap = int(model.body_mocapid[body])
        printed = model.geom_size[geom].copy()
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        focal = float(self.intrinsics[0, 0])
        cam_pos = data.cam_xpos[self.camera].copy()
        cam_rot = data.cam_xmat[self.camera].reshape(3, 3).copy()
        us: list[float] = []
        vs: list[float] = []
        by_size: dict[float, list[np.ndarray]] = {}
        for material in self._names:
            by_size.setdefault(self._sizes[material.name], []).append(
                np.array(material.pose.position) + np.array([0.0, 0.0, RIG_ABOVE])
            )
        try:
            for size, places in sorted(by_size.items()):
                model.geom_size[geom][:2] = size * 300 / 240 / 2
                ratios: list[float] = []
                for place in places:
                    x, y, z = cam_rot.T @ (place - cam_pos)
                    depth = -float(z)
                    data.mocap_pos[mocap] = place
                    mujoco.mju_mat2Quat(data.mocap_quat[mocap], cam_rot.reshape(9))
                    mujoco.mj_forward(model, data)
                    gray = cv2.cvtColor(self.image(data), cv2.COLOR_RGB2GRAY)
                    corners, ids, _ = self._detector.detectMarkers(gray)
                    if ids is None or CALIBRATION_ID not in ids.ravel():
                        continue
                    found = corners[list(ids.ravel()).index(CALIBRATION_ID)].reshape(4, 2)
                    sides = np.linalg.norm(found - np.roll(found, 1, axis=0), axis=1)
                    face = depth - float(printed[2])  # the plate's top face
                    ratios.append(float(np.mean(sides)) / (focal * size / face))
                    centre = found.mean(axis=0)  # image x right, y down
                    us.append(float(centre[0] - focal * x / face))
                    vs.append(float(centre[1] + focal * y / face))
                if ratios:
                    self._effective[size] = size * float(np.mean(ratios))
        finally:
            model.geom_size[geom] = printed
        if us:
            self.intrinsics[0, 2], self.intrinsics[1, 2] = float(np.mean(us)), float(np.mean(vs))
        return {
            "cx": round(float(self.intrinsics[0, 2]), 3),
            "cy": round(float(self.intrinsics[1, 2]), 3),
            "marker_sizes": {f"{k:.3f}": round(v, 5) for k, v in self._effective.items()},
            "poses": len(us),
        }

    def close(self) -> None:
        self._renderer.close()

    def image(self, data: mujoco.MjData, camera: int | None = None) -> np.ndarray:
        self._renderer.update_scene(data, camera=self.camera if camera is None else camera)
        return np.array(self._renderer.render(), dtype=np.uint8)

    def read(self, data: mujoco.MjData) -> dict[str, MarkerReading]:
        """The boards whose markers some camera sees, each from the camera that sees
        it largest (most pixels), with their recovered poses."""
        out: dict[str, MarkerReading] = {}
        for camera in self.cameras:
            for name, reading in self._read_camera(data, camera).items():
                if name not in out or reading.pixels > out[name].pixels:
                    out[name] = reading
        return out

    def _read_camera(self, data: mujoco.MjData, camera: int) -> dict[str, MarkerReading]:
        cv2 = _cv2()
        rgb = self.image(data, camera)
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        corners, ids, _ = self._detector.detectMarkers(gray)
        if ids is None:
            return {}
        # marker corners in the marker frame (OpenCV order: top-left, clockwise)
        unit = np.array([[-0.5, 0.5, 0.0], [0.5, 0.5, 0.0], [0.5, -0.5, 0.0], [-0.5, -0.5, 0.0]])
        cam_pos = data.cam_xpos[camera].copy()
        cam_rot = data.cam_xmat[camera].reshape(3, 3).copy()
        # OpenCV's camera looks along +z with y down; MuJoCo's along -z with y up
        flip = np.diag([1.0, -1.0, -1.0])
        out: dict[str, MarkerReading] = {}
        for found, marker in zip(corners, ids.ravel(), strict=True):
            index = int(marker)
            if index >= len(self._names):
                continue
            name = self._names[index].name
            size = self._sizes[name]
            square = unit * self._effective.get(size, size)
            pixels = found.reshape(4, 2).astype(np.float64)
            ok, rvec, tvec = cv2.solvePnP(
                square,
                pixels,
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
