"""Offscreen snapshots of a site's cell (EGL, else OSMesa; no display needed).

``render_snapshot(site, "cell.png")`` builds the MuJoCo twin of the site, puts
every device in its start configuration and renders the ``overview`` camera to a
PNG. MuJoCo picks its OpenGL backend when it is first imported, from
``MUJOCO_GL``: this module sets it to ``egl`` when it is unset. If the process
imported MuJoCo earlier with another backend (GLFW needs a display), or the
in-process context fails, the picture is rendered in a child process with
``MUJOCO_GL=egl``, then ``osmesa``.

Debian packages: ``libegl1`` (EGL, with ``libegl-mesa0``/``libgl1-mesa-dri`` for
software rendering) or ``libosmesa6`` (OSMesa).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ["MUJOCO_GL"].lower() in ("egl", "osmesa"):
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"].lower())

import math
import struct
import subprocess
import sys
import tempfile
import zlib
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from apprentice.site.model import Site

#: The backends tried, in order, when this process cannot render.
BACKENDS: tuple[str, ...] = ("egl", "osmesa")


class SnapshotError(RuntimeError):
    """No OpenGL backend could render offscreen."""


def write_png(path: str | Path, pixels: np.ndarray) -> Path:
    """Write an RGB uint8 image (H x W x 3) as PNG (zlib only, no imaging library)."""
    image = np.ascontiguousarray(pixels, dtype=np.uint8)
    height, width = image.shape[:2]
    raw = b"".join(b"\x00" + image[row].tobytes() for row in range(height))

    def chunk(tag: bytes, payload: bytes) -> bytes:
        body = tag + payload
        return struct.pack(">I", len(payload)) + body + struct.pack(">I", zlib.crc32(body))

    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(raw, 6))
        + chunk(b"IEND", b"")
    )
    return out


def read_png(path: str | Path) -> np.ndarray:
    """Read back a PNG written by :func:`write_png` (8-bit RGB, filter 0)."""
    data = Path(path).read_bytes()
    pos, width, height, idat = 8, 0, 0, b""
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        tag = data[pos + 4 : pos + 8]
        payload = data[pos + 8 : pos + 8 + length]
        if tag == b"IHDR":
            width, height = struct.unpack(">II", payload[:8])
        elif tag == b"IDAT":
            idat += payload
        pos += 12 + length
    raw = zlib.decompress(idat)
    rows = np.frombuffer(raw, dtype=np.uint8).reshape(height, 1 + 3 * width)
    if np.any(rows[:, 0] != 0):
        raise ValueError("only unfiltered PNGs are supported")
    return rows[:, 1:].reshape(height, width, 3).copy()


def in_process_backend() -> str | None:
    """The offscreen backend MuJoCo loaded in this process, if it can render headless."""
    try:
        from mujoco import gl_context
    except ImportError:  # pragma: no cover - MuJoCo built without rendering
        return None
    module = getattr(gl_context, "GLContext", type(None)).__module__
    backend = module.rsplit(".", 1)[-1]
    if backend in ("egl", "osmesa"):
        return backend
    if backend == "glfw" and os.environ.get("DISPLAY"):
        return backend
    return None  # GLFW without a display would abort the process


def render_pixels(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    width: int = 800,
    height: int = 600,
    *,
    camera: str = "overview",
    hidden: Iterable[int] = (),
) -> np.ndarray:
    """Render in this process (raises if this process has no offscreen OpenGL)."""
    hide = list(hidden)
    saved = model.geom_rgba[hide].copy() if hide else None
    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
    try:
        if hide:
            model.geom_rgba[hide, 3] = 0.0
        renderer = mujoco.Renderer(model, height, width)
        try:
            renderer.update_scene(data, camera=camera)
            return np.array(renderer.render(), dtype=np.uint8)
        finally:
            renderer.close()
    finally:
        if saved is not None:
            model.geom_rgba[hide] = saved


_CHILD = r"""
import os, sys
import numpy as np
import mujoco
folder = sys.argv[1]
width, height = int(sys.argv[2]), int(sys.argv[3])
camera = sys.argv[4]
model = mujoco.MjModel.from_xml_path(os.path.join(folder, "cell.xml"))
data = mujoco.MjData(model)
state = np.load(os.path.join(folder, "state.npz"))
data.qpos[:] = state["qpos"]
data.mocap_pos[:] = state["mocap_pos"]
data.mocap_quat[:] = state["mocap_quat"]
hide = [int(g) for g in state["hidden"]]
if hide:
    model.geom_rgba[hide, 3] = 0.0
mujoco.mj_forward(model, data)
model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
renderer = mujoco.Renderer(model, height, width)
renderer.update_scene(data, camera=camera)
np.save(os.path.join(folder, "pixels.npy"), renderer.render())
renderer.close()
"""


def render_in_child(
    xml: str,
    data: mujoco.MjData,
    width: int = 800,
    height: int = 600,
    *,
    camera: str = "overview",
    hidden: Iterable[int] = (),
    backends: Sequence[str] = BACKENDS,
    timeout: float = 120.0,
) -> np.ndarray:
    """Render in a child process with ``MUJOCO_GL`` set to each backend in turn."""
    errors: list[str] = []
    with tempfile.TemporaryDirectory(prefix="apprentice-snapshot-") as folder:
        Path(folder, "cell.xml").write_text(xml)
        np.savez(
            Path(folder, "state.npz"),
            qpos=data.qpos,
            mocap_pos=data.mocap_pos,
            mocap_quat=data.mocap_quat,
            hidden=np.array(list(hidden), dtype=int),
        )
        for backend in backends:
            env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
            result = subprocess.run(
                [sys.executable, "-c", _CHILD, folder, str(width), str(height), camera],
                env=env,
                capture_output=True,
                text=True,
                timeout=timeout,
                check=False,
            )
            out = Path(folder, "pixels.npy")
            if result.returncode == 0 and out.exists():
                return np.array(np.load(out), dtype=np.uint8)
            errors.append(f"{backend}: {(result.stderr or '').strip().splitlines()[-1:]}")
    raise SnapshotError(
        "no offscreen OpenGL backend works (" + "; ".join(errors) + "); "
        "install libegl1 (EGL) or libosmesa6 (OSMesa)"
    )


def render(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    xml: str,
    width: int = 800,
    height: int = 600,
    *,
    camera: str = "overview",
    hidden: Iterable[int] = (),
) -> np.ndarray:
    """Render here if possible, else in a child process."""
    hide = list(hidden)
    if in_process_backend() is not None:
        try:
            return render_pixels(model, data, width, height, camera=camera, hidden=hide)
        except Exception:  # no usable GL context in this process after all
            pass
    return render_in_child(xml, data, width, height, camera=camera, hidden=hide)


def project(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    points: np.ndarray,
    width: int,
    height: int,
    camera: str = "overview",
) -> np.ndarray:
    """Pixel coordinates (column, row) of world points seen by a fixed camera."""
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    pos = data.cam_xpos[cam]
    rot = data.cam_xmat[cam].reshape(3, 3)
    local = (np.asarray(points, dtype=float) - pos) @ rot  # camera frame: x right, y up, -z ahead
    focal = (height / 2.0) / math.tan(math.radians(float(model.cam_fovy[cam])) / 2.0)
    depth = -local[:, 2]
    col = width / 2.0 + focal * local[:, 0] / depth
    row = height / 2.0 - focal * local[:, 1] / depth
    return np.stack((col, row), axis=1)


def render_snapshot(
    site: Site,
    out_png: str | Path,
    width: int = 800,
    height: int = 600,
    *,
    camera: str = "overview",
    twin: Any | None = None,
) -> Path:
    """Render ``site``'s cell (devices at their start configuration, or ``twin``'s state)."""
    from apprentice.twin.mujoco.backend import MujocoTwin

    if twin is None:
        twin = MujocoTwin()
        twin.setup(site)
    model, data = twin.model, twin.data
    mujoco.mj_forward(model, data)
    pixels = render(model, data, twin.cell.xml, width, height, camera=camera)
    return write_png(out_png, pixels)
