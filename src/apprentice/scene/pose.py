"""6-DOF poses in metres and radians (roll, pitch, yaw; right-handed, R = Rz Ry Rx).

Pure Python on purpose: the sequencing loop evaluates a handful of poses per
step and tuples of floats beat small NumPy arrays by an order of magnitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from apprentice.scene.fastinit import fast_init

Matrix3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]


def wrap_angle(angle: float) -> float:
    """The angle in (-pi, pi]."""
    wrapped = math.fmod(angle + math.pi, 2.0 * math.pi)
    if wrapped <= 0.0:
        wrapped += 2.0 * math.pi
    return wrapped - math.pi


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> Matrix3:
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )


def matrix_to_rpy(m: Matrix3) -> tuple[float, float, float]:
    sp = -m[2][0]
    sp = max(-1.0, min(1.0, sp))
    pitch = math.asin(sp)
    if abs(sp) < 1.0 - 1e-12:
        roll = math.atan2(m[2][1], m[2][2])
        yaw = math.atan2(m[1][0], m[0][0])
    else:  # gimbal lock: put all of the rotation about z into yaw
        roll = 0.0
        yaw = math.atan2(-m[0][1], m[1][1])
    return roll, pitch, yaw


def _matmul(a: Matrix3, b: Matrix3) -> Matrix3:
    return (
        (
            a[0][0] * b[0][0] + a[0][1] * b[1][0] + a[0][2] * b[2][0],
            a[0][0] * b[0][1] + a[0][1] * b[1][1] + a[0][2] * b[2][1],
            a[0][0] * b[0][2] + a[0][1] * b[1][2] + a[0][2] * b[2][2],
        ),
        (
            a[1][0] * b[0][0] + a[1][1] * b[1][0] + a[1][2] * b[2][0],
            a[1][0] * b[0][1] + a[1][1] * b[1][1] + a[1][2] * b[2][1],
            a[1][0] * b[0][2] + a[1][1] * b[1][2] + a[1][2] * b[2][2],
        ),
        (
            a[2][0] * b[0][0] + a[2][1] * b[1][0] + a[2][2] * b[2][0],
            a[2][0] * b[0][1] + a[2][1] * b[1][1] + a[2][2] * b[2][1],
            a[2][0] * b[0][2] + a[2][1] * b[1][2] + a[2][2] * b[2][2],
        ),
    )


def _transpose(m: Matrix3) -> Matrix3:
    return (
        (m[0][0], m[1][0], m[2][0]),
        (m[0][1], m[1][1], m[2][1]),
        (m[0][2], m[1][2], m[2][2]),
    )


@fast_init
@dataclass(frozen=True, slots=True)
class Pose:
    """A 6-DOF pose: position in metres, orientation as roll/pitch/yaw in radians."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0

    def __post_init__(self) -> None:
        x, y, z, roll, pitch, yaw = self.x, self.y, self.z, self.roll, self.pitch, self.yaw
        if (
            type(x) is float
            and type(y) is float
            and type(z) is float
            and type(roll) is float
            and type(pitch) is float
            and type(yaw) is float
            and math.isfinite(x + y + z + roll + pitch + yaw)
        ):
            # The common case in one test: six floats whose sum is finite are six finite
            # floats (an inf or nan makes the sum one). Anything else (ints, an overflowing
            # sum of finite values, bad input) gets the field-by-field checks below.
            return
        for name in ("x", "y", "z", "roll", "pitch", "yaw"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise TypeError(f"Pose.{name} must be a number, got {value!r}")
            try:
                finite = math.isfinite(value)
            except OverflowError:  # an integer beyond any float (10**400)
                finite = False
            if not finite:
                shown = repr(value) if isinstance(value, float) else "an integer beyond floats"
                raise ValueError(f"Pose.{name} must be finite, got {shown}")

    @classmethod
    def from_sequence(cls, values: tuple[float, ...] | list[float]) -> Pose:
        if len(values) != 6:
            raise ValueError(f"a pose has 6 values (x, y, z, roll, pitch, yaw), got {len(values)}")
        return cls(*(float(v) for v in values))

    def as_tuple(self) -> tuple[float, float, float, float, float, float]:
        return (self.x, self.y, self.z, self.roll, self.pitch, self.yaw)

    def as_list(self) -> list[float]:
        return list(self.as_tuple())

    @property
    def position(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.z)

    def rotation(self) -> Matrix3:
        return rpy_to_matrix(self.roll, self.pitch, self.yaw)

    @classmethod
    def from_rotation(cls, position: tuple[float, float, float], rotation: Matrix3) -> Pose:
        roll, pitch, yaw = matrix_to_rpy(rotation)
        return cls(position[0], position[1], position[2], roll, pitch, yaw)

    def compose(self, other: Pose) -> Pose:
        """``self * other``: ``other`` expressed in this pose's frame, mapped to the world."""
        r = self.rotation()
        px, py, pz = other.position
        position = (
            self.x + r[0][0] * px + r[0][1] * py + r[0][2] * pz,
            self.y + r[1][0] * px + r[1][1] * py + r[1][2] * pz,
            self.z + r[2][0] * px + r[2][1] * py + r[2][2] * pz,
        )
        if other.roll == 0.0 and other.pitch == 0.0 and other.yaw == 0.0:
            return Pose(position[0], position[1], position[2], self.roll, self.pitch, self.yaw)
        return Pose.from_rotation(position, _matmul(r, other.rotation()))

    def inverse(self) -> Pose:
        rt = _transpose(self.rotation())
        position = (
            -(rt[0][0] * self.x + rt[0][1] * self.y + rt[0][2] * self.z),
            -(rt[1][0] * self.x + rt[1][1] * self.y + rt[1][2] * self.z),
            -(rt[2][0] * self.x + rt[2][1] * self.y + rt[2][2] * self.z),
        )
        return Pose.from_rotation(position, rt)

    def relative_to(self, frame: Pose) -> Pose:
        """This pose expressed in ``frame``: ``frame^-1 * self``."""
        return frame.inverse().compose(self)

    def translated_local(self, dx: float, dy: float, dz: float) -> Pose:
        """Moved by (dx, dy, dz) along the pose's own axes."""
        return self.compose(Pose(dx, dy, dz))

    def distance_to(self, other: Pose) -> float:
        return math.sqrt(
            (self.x - other.x) ** 2 + (self.y - other.y) ** 2 + (self.z - other.z) ** 2
        )

    def interpolate(self, other: Pose, t: float) -> Pose:
        """Linear in position, shortest-way per Euler angle (good enough for previews)."""
        return Pose(
            self.x + (other.x - self.x) * t,
            self.y + (other.y - self.y) * t,
            self.z + (other.z - self.z) * t,
            self.roll + wrap_angle(other.roll - self.roll) * t,
            self.pitch + wrap_angle(other.pitch - self.pitch) * t,
            self.yaw + wrap_angle(other.yaw - self.yaw) * t,
        )


IDENTITY = Pose()
