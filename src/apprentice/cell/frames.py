"""Poses and MuJoCo rotations: matrices, quaternions, rotation errors, sensed poses.

The bridge between :class:`~apprentice.scene.pose.Pose` (roll / pitch / yaw, as
Eq. 3 compares them) and the rotation matrices and quaternions MuJoCo, the IK and
the planner work in. :func:`matrix_pose` keeps a sensed pose's angles near a
reference's, so a tool-down TCP does not flip charts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np

from apprentice.scene.pose import Matrix3, Pose, matrix_to_rpy, wrap_angle


def pose_matrix(pose: Pose) -> np.ndarray:
    """The 3x3 rotation of a pose as a NumPy array."""
    return np.array(pose.rotation(), dtype=float)


def pose_quat(pose: Pose) -> np.ndarray:
    """The orientation of ``pose`` as a MuJoCo quaternion (w, x, y, z)."""
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, pose_matrix(pose).reshape(9))
    return quat


def _rpy_rates(rpy: np.ndarray) -> np.ndarray:
    """The 3x3 map from (d roll, d pitch, d yaw) to the world angular velocity."""
    _, pitch, yaw = rpy
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    # R = Rz(yaw) Ry(pitch) Rx(roll): omega = Rz Ry ex * droll + Rz ey * dpitch + ez * dyaw
    return np.array([[cy * cp, -sy, 0.0], [sy * cp, cy, 0.0], [-sp, 0.0, 1.0]])


def rotation_error(current: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The world-frame rotation vector that turns ``current`` into ``target``."""
    delta = target @ current.T
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, delta.reshape(9))
    if quat[0] < 0:
        quat = -quat
    vec = np.zeros(3)
    mujoco.mju_quat2Vel(vec, quat, 1.0)
    return vec


def matrix_pose(
    position: Sequence[float] | np.ndarray, rotation: np.ndarray, reference: Pose | None = None
) -> Pose:
    """A :class:`Pose` of a position and rotation matrix.

    Roll/pitch/yaw are not unique (and degenerate at pitch = +-pi/2), while Eq. 3
    compares them angle by angle. With a ``reference`` the angles are chosen near
    the reference's: a sensed tool-down TCP keeps pitch ~ pi instead of flipping to
    the equivalent (pi, 0, yaw + pi).
    """
    rot = np.asarray(rotation, dtype=float).reshape(3, 3)
    rows: Matrix3 = tuple(tuple(row) for row in rot.tolist())  # type: ignore[assignment]
    base = Pose(float(position[0]), float(position[1]), float(position[2]), *matrix_to_rpy(rows))
    if reference is None:
        return base
    ref = reference.rotation()
    # the angle between the two rotations, from the trace of ref^T rot
    trace = (
        sum(a * b for a, b in zip(ref[0], rows[0], strict=True))
        + sum(a * b for a, b in zip(ref[1], rows[1], strict=True))
        + sum(a * b for a, b in zip(ref[2], rows[2], strict=True))
    )
    far = math.acos(max(-1.0, min(1.0, (trace - 1.0) / 2.0))) > 0.5
    if not far and abs(math.cos(base.pitch)) > 0.1:
        # away from gimbal lock the answer is one of the two charts, each angle shifted
        # by whole turns towards the reference's: what the Gauss-Newton below converges
        # to from the reference (in up to eight rounds), in closed form
        r0, p0, y0 = reference.roll, reference.pitch, reference.yaw
        r, p, y = base.roll, base.pitch, base.yaw
        a = (r0 + wrap_angle(r - r0), p0 + wrap_angle(p - p0), y0 + wrap_angle(y - y0))
        r, p, y = r + math.pi, math.pi - p, y + math.pi
        b = (r0 + wrap_angle(r - r0), p0 + wrap_angle(p - p0), y0 + wrap_angle(y - y0))
        da = abs(a[0] - r0) + abs(a[1] - p0) + abs(a[2] - y0)
        db = abs(b[0] - r0) + abs(b[1] - p0) + abs(b[2] - y0)
        roll, pitch, yaw = b if db < da else a
        return Pose(base.x, base.y, base.z, roll, pitch, yaw)
    rpy = np.array([reference.roll, reference.pitch, reference.yaw], dtype=float)
    if far:
        # far from the reference: pick the closer of the two standard charts
        r, p, y = base.roll, base.pitch, base.yaw
        flipped = (r + math.pi, math.pi - p, y + math.pi)
        charts = ((r, p, y), flipped)
        best = min(
            charts,
            key=lambda c: sum(abs(wrap_angle(a - b)) for a, b in zip(c, rpy, strict=True)),
        )
        rpy = np.array(best, dtype=float)
    # Gauss-Newton on the rotation, damped: stays in the reference's chart.
    for _ in range(8):
        current = np.array(
            Pose(0.0, 0.0, 0.0, float(rpy[0]), float(rpy[1]), float(rpy[2])).rotation()
        )
        err = rotation_error(current, rot)
        if float(np.linalg.norm(err)) < 1e-12:
            break
        rates = _rpy_rates(rpy)
        step = np.linalg.solve(rates.T @ rates + 1e-10 * np.eye(3), rates.T @ err)
        rpy = rpy + step
    return Pose(
        base.x,
        base.y,
        base.z,
        _near(float(rpy[0]), reference.roll),
        _near(float(rpy[1]), reference.pitch),
        _near(float(rpy[2]), reference.yaw),
    )


def _near(angle: float, reference: float) -> float:
    """``angle`` shifted by whole turns to lie within pi of ``reference``."""
    return reference + wrap_angle(angle - reference)
