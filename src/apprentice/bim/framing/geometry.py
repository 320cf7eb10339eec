"""Member geometry: boxes from IFC shapes, and tool poses from axes."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from apprentice.bim.ifc_file import entity_label
from apprentice.bim.ifc_geometry import (
    body_items,
    mapped_item_matrix,
    orthonormal,
    placement_matrix,
)
from apprentice.errors import InputError
from apprentice.scene.pose import Matrix3, Pose, wrap_angle

PI = math.pi


# --------------------------------------------------------------------------- geometry
@dataclass
class Box:
    lo: np.ndarray
    hi: np.ndarray

    @property
    def centre(self) -> np.ndarray:
        return np.asarray((self.lo + self.hi) / 2.0)

    @property
    def size(self) -> np.ndarray:
        return np.asarray(self.hi - self.lo)

    def overlap(self, other: Box, axis: int) -> float:
        return float(min(self.hi[axis], other.hi[axis]) - max(self.lo[axis], other.lo[axis]))

    def span(self, other: Box, axis: int) -> tuple[Any, Any]:
        """Where the two boxes overlap along ``axis``: (start, end); empty when start > end."""
        return max(self.lo[axis], other.lo[axis]), min(self.hi[axis], other.hi[axis])

    def contains(self, p: Sequence[float] | np.ndarray, eps: float = 1e-6) -> bool:
        lo, hi = self.lo, self.hi
        return bool(
            lo[0] - eps <= p[0] <= hi[0] + eps
            and lo[1] - eps <= p[1] <= hi[1] + eps
            and lo[2] - eps <= p[2] <= hi[2] + eps
        )

    def intersects(self, other: Box, eps: float = 1e-6) -> bool:
        return all(self.overlap(other, a) > eps for a in range(3))

    def union(self, other: Box) -> Box:
        return Box(np.minimum(self.lo, other.lo), np.maximum(self.hi, other.hi))

    def moved(self, d: np.ndarray) -> Box:
        return Box(self.lo + d, self.hi + d)


def _finite(matrix: np.ndarray, entity: Any, where: str) -> np.ndarray:
    """``matrix`` if it is finite (a zero-length IfcDirection makes NaN), else an InputError."""
    if not np.all(np.isfinite(matrix)):
        raise InputError(
            "degenerate geometry: a zero-length IfcDirection or a NaN coordinate",
            component=entity_label(entity),
            field=where,
        )
    return matrix


def _ratios(direction: Any, n: int) -> np.ndarray | None:
    """An IfcDirection's ratios as ``n`` floats, or None where it is degenerate (empty,
    zero-length, NaN): IfcOpenShell's geometry reads those as the default axis."""
    if direction is None:
        return None
    try:
        values = [float(v) for v in (direction.DirectionRatios or ())][:n]
    except (TypeError, ValueError):
        return None
    if not values:
        return None
    out = np.zeros(n)
    out[: len(values)] = values
    norm = float(np.linalg.norm(out))
    if not (norm > 1e-12 and math.isfinite(norm)):
        return None
    return out


#: Degenerate directions read as the default axes, noted per element (step id -> field).
DEGENERATE: dict[int, str] = {}


def axis2_matrix(placement: Any, entity: Any, where: str) -> np.ndarray:
    """The 4 x 4 matrix of an IfcAxis2Placement3D / 2D (z from Axis, x from RefDirection
    made orthogonal to it). A degenerate direction (``IFCDIRECTION(())``, zero length, or
    a RefDirection parallel to Axis) is read as the default axis, as IfcOpenShell's
    geometry reads it; the element is noted in :data:`DEGENERATE`."""
    m = np.eye(4)
    loc = placement.Location.Coordinates
    m[: len(loc), 3] = loc
    default_x = np.array([1.0, 0.0, 0.0])
    if placement.is_a("IfcAxis2Placement2D"):
        ref = _ratios(placement.RefDirection, 2)
        if ref is None and placement.RefDirection is not None:
            DEGENERATE[entity.id()] = where
        x = np.array([ref[0], ref[1], 0.0]) if ref is not None else default_x
        z = np.array([0.0, 0.0, 1.0])
    else:
        axis = _ratios(placement.Axis, 3)
        ref = _ratios(placement.RefDirection, 3)
        if (axis is None and placement.Axis is not None) or (
            ref is None and placement.RefDirection is not None
        ):
            DEGENERATE[entity.id()] = where
        z = axis if axis is not None else np.array([0.0, 0.0, 1.0])
        if ref is not None:
            x = ref
        elif abs(z[0]) < 0.9 * np.linalg.norm(z):  # the IFC default: world x
            x = default_x
        else:
            x = np.array([0.0, 0.0, -1.0])
    zx, zy, zz = (float(v) for v in z)
    xx, xy, xz = (float(v) for v in x)
    nz = math.sqrt(zx * zx + zy * zy + zz * zz)
    if not (nz > 1e-12 and math.isfinite(nz)):  # pragma: no cover - _ratios guards it
        raise InputError("zero-length IfcDirection in Axis", component=entity_label(entity))
    zx, zy, zz = zx / nz, zy / nz, zz / nz
    d = xx * zx + xy * zy + xz * zz
    xx, xy, xz = xx - d * zx, xy - d * zy, xz - d * zz
    nx = math.sqrt(xx * xx + xy * xy + xz * xz)
    if nx < 1e-12:  # RefDirection parallel to Axis: the default x for this Axis
        DEGENERATE[entity.id()] = where
        x = default_x if abs(zx) < 0.9 else np.array([0.0, 0.0, -1.0])
        d = float(x[0]) * zx + float(x[1]) * zy + float(x[2]) * zz
        xx, xy, xz = float(x[0]) - d * zx, float(x[1]) - d * zy, float(x[2]) - d * zz
        nx = math.sqrt(xx * xx + xy * xy + xz * xz)
    xx, xy, xz = xx / nx, xy / nx, xz / nx
    yx, yy, yz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx
    m[:3, :3] = ((xx, yx, zx), (xy, yy, zy), (xz, yz, zz))
    return m


def _axis2(placement: Any, entity: Any, where: str) -> np.ndarray:
    return axis2_matrix(placement, entity, where)


def world_placement(entity: Any, cache: dict[int, np.ndarray] | None = None) -> np.ndarray:
    """The world matrix (file units) of an element's IfcLocalPlacement chain, each
    placement evaluated once per ``cache`` (a wall's members share their host's)."""
    placement = getattr(entity, "ObjectPlacement", None)
    if placement is None or not placement.is_a("IfcLocalPlacement"):
        return placement_matrix(entity)  # its errors name the element and the field
    chain = []
    current = placement
    while current is not None and current.is_a("IfcLocalPlacement"):
        if cache is not None and current.id() in cache:
            break
        chain.append(current)
        current = current.PlacementRelTo
        if len(chain) > 64:
            break
    base = np.eye(4)
    if current is not None:
        if cache is not None and current.id() in cache:
            base = cache[current.id()]
        else:
            return placement_matrix(entity)  # not a plain local placement chain
    for p in reversed(chain):
        base = base @ axis2_matrix(p.RelativePlacement, entity, "ObjectPlacement")
        if cache is not None:
            cache[p.id()] = base
    return base


def _profile_corners(profile: Any, entity: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """2D corners (homogeneous, z=0) of a rectangle profile and its frame, or None."""
    if not profile.is_a("IfcRectangleProfileDef"):
        return None
    hx, hy = float(profile.XDim) / 2.0, float(profile.YDim) / 2.0
    pts = np.array([[sx, sy, 0.0, 1.0] for sx in (-hx, hx) for sy in (-hy, hy)])
    frame = np.eye(4)
    if profile.Position is not None:
        m2 = _axis2(profile.Position, entity, "Representation")
        frame = m2
        pts = (m2 @ pts.T).T
    return pts, frame


def item_corners(item: Any, entity: Any = None) -> tuple[np.ndarray, np.ndarray] | None:
    """Corners (N x 4 homogeneous, item coordinates) of a box-like representation item and
    the item's own frame (4 x 4): the member's axes (profile x, y and the extrusion).

    A boolean result (a cut end, a notch) is bounded by its first operand: the cut only
    removes material, so the box stays a bound and the axes stay the member's.
    """
    entity = entity if entity is not None else item
    if item.is_a("IfcMappedItem"):
        matrix = _finite(mapped_item_matrix(item), entity, "Representation")
        parts = [item_corners(i, entity) for i in item.MappingSource.MappedRepresentation.Items]
        if not parts or any(p is None for p in parts):
            return None
        pts = np.vstack([p[0] for p in parts if p is not None])
        first = next(p for p in parts if p is not None)
        return np.asarray((matrix @ pts.T).T), matrix @ first[1]
    if item.is_a("IfcExtrudedAreaSolid"):
        base = _profile_corners(item.SweptArea, entity)
        if base is None:
            return None
        corners, frame = base
        ratios = _ratios(item.ExtrudedDirection, 3)
        if ratios is None:  # degenerate: the default, along the position's z
            DEGENERATE[entity.id()] = "Representation"
            ratios = np.array([0.0, 0.0, 1.0])
        d = ratios
        norm = float(np.linalg.norm(d))
        d = d / norm * float(item.Depth)
        top = corners.copy()
        top[:, :3] += d
        pts = np.vstack([corners, top])
        if item.Position is not None:
            position = _axis2(item.Position, entity, "Representation")
            pts = (position @ pts.T).T
            frame = position @ frame
        return pts, frame
    if item.is_a("IfcBoundingBox"):
        c = np.array(item.Corner.Coordinates, dtype=float)
        s = np.array([item.XDim, item.YDim, item.ZDim], dtype=float)
        pts = np.array(
            [[*(c + s * np.array([i, j, k])), 1.0] for i in (0, 1) for j in (0, 1) for k in (0, 1)]
        )
        return pts, np.eye(4)
    if item.is_a("IfcBooleanResult"):
        return item_corners(item.FirstOperand, entity)
    return None


def _geom_points(entity: Any, scale: float) -> np.ndarray | None:
    """World vertices (metres, N x 3) of an element's tessellated shape (the fallback)."""
    try:
        import ifcopenshell.geom

        geom: Any = ifcopenshell.geom
        settings = geom.settings()
        settings.set("use-world-coords", True)
        shape = geom.create_shape(settings, entity)
        verts = np.array(shape.geometry.verts, dtype=float).reshape(-1, 3)
        return verts if len(verts) and np.all(np.isfinite(verts)) else None
    except Exception:
        return None


@dataclass(frozen=True)
class Shape:
    """One solid of an element in world metres: its corner points and its own axes.

    ``axes`` (3 x 3, columns) is the member's frame (for an extrusion: profile x, y and
    the extrusion direction), so ``lo`` / ``hi`` (the points in that frame) make an
    oriented box that fits a sloped or rotated member as tightly as an upright one.
    """

    index: int
    points: np.ndarray
    axes: np.ndarray

    @property
    def local(self) -> np.ndarray:
        return np.asarray(self.points @ self.axes)

    @property
    def extents(self) -> np.ndarray:
        local = self.local
        return np.asarray(local.max(axis=0) - local.min(axis=0))

    @property
    def centre(self) -> np.ndarray:
        local = self.local
        return np.asarray(self.axes @ ((local.max(axis=0) + local.min(axis=0)) / 2.0))

    @property
    def long_axis(self) -> np.ndarray:
        return np.asarray(self.axes[:, int(np.argmax(self.extents))])

    def box_in(self, inverse: np.ndarray) -> Box:
        """The axis-aligned box of the points in a frame (``inverse``: frame <- world)."""
        framed = self.points @ inverse[:3, :3].T + inverse[:3, 3]
        return Box(framed.min(axis=0), framed.max(axis=0))

    def aligned_with(self, rotation: np.ndarray, tol: float = 1e-3) -> bool:
        """Whether the shape's axes are the frame's axes up to order and sign."""
        rel = np.abs(rotation.T @ self.axes)
        return bool(np.all(np.minimum(rel, np.abs(rel - 1.0)) < tol))


def element_shapes(
    entity: Any, scale: float, cache: dict[int, np.ndarray] | None = None
) -> list[Shape]:
    """One shape per mapped item (several mapped items: several pieces), else one."""
    world = world_placement(entity, cache)
    if not np.all(np.isfinite(world)):
        raise InputError(
            "degenerate placement: a zero-length IfcDirection",
            component=entity_label(entity),
            field="ObjectPlacement",
        )
    items = body_items(entity)
    mapped = [i for i in items if i.is_a("IfcMappedItem")]
    groups: list[tuple[int, list[Any]]] = (
        [(k, [m]) for k, m in enumerate(mapped)] if len(mapped) > 1 else [(0, items)]
    )
    out: list[Shape] = []
    for index, group in groups:
        parts = [item_corners(i, entity) for i in group]
        if parts and all(p is not None for p in parts):
            local = np.vstack([p[0] for p in parts if p is not None])
            first = next(p for p in parts if p is not None)
            pts = (world @ local.T).T[:, :3] * scale
            try:
                axes = orthonormal((world @ first[1])[:3, :3])
            except ValueError:
                axes = orthonormal(world[:3, :3])
        else:
            fallback = _geom_points(entity, scale)
            if fallback is None:
                continue
            pts = fallback
            axes = orthonormal(world[:3, :3])
        out.append(Shape(index, np.asarray(pts, float), axes))
    return out


def element_boxes(entity: Any, scale: float, to_frame: np.ndarray) -> list[tuple[int, Box]]:
    """One (item index, box in the frame, metres) per mapped item; one for the element else."""
    return [(s.index, s.box_in(to_frame)) for s in element_shapes(entity, scale)]


def rot_from_axes(x: np.ndarray, z: np.ndarray) -> Matrix3:
    xx, xy, xz = (float(v) for v in x)
    n = math.sqrt(xx * xx + xy * xy + xz * xz)
    xx, xy, xz = xx / n, xy / n, xz / n
    zx, zy, zz = (float(v) for v in z)
    d = zx * xx + zy * xy + zz * xz
    zx, zy, zz = zx - d * xx, zy - d * xy, zz - d * xz
    n = math.sqrt(zx * zx + zy * zy + zz * zz)
    zx, zy, zz = zx / n, zy / n, zz / n
    yx, yy, yz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx
    return (
        (xx + 0.0, yx + 0.0, zx + 0.0),
        (xy + 0.0, yy + 0.0, zy + 0.0),
        (xz + 0.0, yz + 0.0, zz + 0.0),
    )


_ANGLES: dict[tuple[float, ...], tuple[float, float, float]] = {}


def _tool_angles(
    x_axis: tuple[float, ...], z_axis: tuple[float, ...]
) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a tool frame with axes z and x (cached: a wall's fasteners
    share a handful of directions)."""
    key = (*x_axis, *z_axis)
    cached = _ANGLES.get(key)
    if cached is not None:
        return cached
    z = np.asarray(z_axis, dtype=float)
    z = z / np.linalg.norm(z)
    if abs(z[2] + 1.0) < 1e-12:  # straight down: the canonical tool-down angles
        angles = (0.0, PI, wrap_angle(math.atan2(-x_axis[1], -x_axis[0])))
    else:
        rot = rot_from_axes(np.asarray(x_axis, dtype=float), z)
        pose = Pose.from_rotation((0.0, 0.0, 0.0), rot)
        angles = (clean_angle(pose.roll), clean_angle(pose.pitch), clean_angle(pose.yaw))
    if len(_ANGLES) < 100_000:
        _ANGLES[key] = angles
    return angles


def tool_pose(position: np.ndarray, x_axis: np.ndarray, z_axis: np.ndarray) -> Pose:
    """A TCP pose whose z axis is ``z_axis`` (into the work) and x axis ``x_axis``."""
    roll, pitch, yaw = _tool_angles(
        tuple(float(v) for v in x_axis), tuple(float(v) for v in z_axis)
    )
    return Pose(float(position[0]), float(position[1]), float(position[2]), roll, pitch, yaw)


def clean_angle(a: float) -> float:
    for nice in (0.0, PI / 2, -PI / 2, PI, -PI):
        if abs(a - nice) < 1e-12:
            return nice + 0.0
    return a + 0.0


def to_world(frame: np.ndarray, p: np.ndarray) -> np.ndarray:
    return np.asarray(frame[:3, :3] @ p + frame[:3, 3])


def tuple3(v: np.ndarray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def box_corners(box: Box) -> list[np.ndarray]:
    return [
        np.array([x, y, z])
        for x in (box.lo[0], box.hi[0])
        for y in (box.lo[1], box.hi[1])
        for z in (box.lo[2], box.hi[2])
    ]


def overlap_x(a: Box, b: Box) -> float:
    return float(min(a.hi[0], b.hi[0]) - max(a.lo[0], b.lo[0]))
