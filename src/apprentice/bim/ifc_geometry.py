"""Geometry of IFC elements: the file's length unit, ObjectPlacements, body items and
mapped-item transformations, orthonormal local frames and the poses made of them.

What :mod:`apprentice.bim.framing.geometry` reads shapes with; it imports neither
:mod:`apprentice.bim.ifc_import` nor anything in :mod:`apprentice.bim.framing`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from apprentice.bim.ifc_file import entity_label
from apprentice.errors import InputError
from apprentice.scene.pose import Pose
from apprentice.site.model import LENGTH_UNITS


# --------------------------------------------------------------------------- units
def unit_scale(model: Any) -> float:
    """Metres per file length unit."""
    import ifcopenshell.util.unit

    return float(ifcopenshell.util.unit.calculate_unit_scale(model))


def length_unit_name(scale: float) -> str:
    for name, value in LENGTH_UNITS.items():
        if math.isclose(scale, value, rel_tol=1e-9):
            return name
    return "m"


# --------------------------------------------------------------------------- geometry
def placement_matrix(entity: Any, *, source: str | None = None) -> np.ndarray:
    """The 4x4 world matrix of an element's ObjectPlacement (file length units)."""
    import ifcopenshell.util.placement

    placement = getattr(entity, "ObjectPlacement", None)
    if placement is None:
        raise InputError(
            "missing: every component needs an IfcLocalPlacement",
            file=source,
            component=entity_label(entity),
            field="ObjectPlacement",
        )
    try:
        if not placement.is_a("IfcLocalPlacement"):
            raise ValueError(f"{placement.is_a()} is not supported")
        matrix = ifcopenshell.util.placement.get_local_placement(placement)
    except Exception as exc:
        raise InputError(
            f"cannot evaluate the placement ({exc})",
            file=source,
            component=entity_label(entity),
            field="ObjectPlacement",
            valid=("IfcLocalPlacement",),
        ) from None
    matrix = np.asarray(matrix, dtype=float)
    if (
        not np.all(np.isfinite(matrix))
        or min(float(np.linalg.norm(matrix[:3, 0])), float(np.linalg.norm(matrix[:3, 2]))) < 1e-12
    ):
        raise InputError(
            "degenerate placement: a zero-length IfcDirection (Axis or RefDirection)",
            file=source,
            component=entity_label(entity),
            field="ObjectPlacement",
        )
    return matrix


def orthonormal(matrix: np.ndarray) -> np.ndarray:
    """The rotation nearest in spirit to a (scaled, sheared, mirrored) 3x3 basis.

    x = first column, z = third column made orthogonal to x, y = z x x.
    """
    x = np.asarray(matrix[:3, 0], dtype=float)
    z = np.asarray(matrix[:3, 2], dtype=float)
    nx = float(np.linalg.norm(x))
    if nx < 1e-12:
        raise ValueError("degenerate x axis")
    x = x / nx
    z = z - float(np.dot(z, x)) * x
    nz = float(np.linalg.norm(z))
    if nz < 1e-12:  # z parallel to x: fall back on the second column
        y0 = np.asarray(matrix[:3, 1], dtype=float)
        z = np.cross(x, y0)
        nz = float(np.linalg.norm(z))
        if nz < 1e-12:
            raise ValueError("degenerate basis")
    z = z / nz
    y = np.cross(z, x)
    out = np.eye(3)
    out[:, 0], out[:, 1], out[:, 2] = x, y, z
    return out


def matrix_to_pose(matrix: np.ndarray, scale: float = 1.0) -> Pose:
    """A 4x4 matrix (file units) as a Pose in metres, orthonormalising the rotation."""
    rotation = orthonormal(matrix[:3, :3])
    rot = tuple(tuple(float(v) for v in row) for row in rotation)
    position = (
        float(matrix[0, 3]) * scale,
        float(matrix[1, 3]) * scale,
        float(matrix[2, 3]) * scale,
    )
    return Pose.from_rotation(position, rot)  # type: ignore[arg-type]


def body_items(entity: Any) -> list[Any]:
    """The items of an element's Body (else first) shape representation."""
    shape = getattr(entity, "Representation", None)
    if shape is None:
        return []
    reps = list(shape.Representations or ())
    if not reps:
        return []
    body = next((r for r in reps if r.RepresentationIdentifier == "Body"), reps[0])
    return list(body.Items or ())


def mapped_item_matrix(item: Any) -> np.ndarray:
    """The 4x4 transformation of an IfcMappedItem (target x origin), scale included."""
    import ifcopenshell.util.placement

    origin = ifcopenshell.util.placement.get_axis2placement(item.MappingSource.MappingOrigin)
    target = item.MappingTarget
    if target.is_a("IfcCartesianTransformationOperator3D"):
        return np.asarray(
            ifcopenshell.util.placement.get_cartesiantransformationoperator3d(target) @ origin,
            dtype=float,
        )
    # 2D operator: lift to 3D
    m = np.eye(4)
    a1 = np.array(target.Axis1.DirectionRatios if target.Axis1 else (1.0, 0.0), dtype=float)
    a1 = a1 / np.linalg.norm(a1)
    a2 = np.array((-a1[1], a1[0]))
    s = float(target.Scale) if target.Scale is not None else 1.0
    m[:2, 0], m[:2, 1] = a1 * s, a2 * s
    m[:2, 3] = target.LocalOrigin.Coordinates[:2]
    return np.asarray(m @ origin, dtype=float)


def element_item_matrices(entity: Any) -> list[np.ndarray]:
    """One transformation per IfcMappedItem of the body (identity if there are none)."""
    items = body_items(entity)
    mapped = [i for i in items if i.is_a("IfcMappedItem")]
    if len(mapped) < 1:
        return [np.eye(4)]
    return [mapped_item_matrix(i) for i in mapped]
