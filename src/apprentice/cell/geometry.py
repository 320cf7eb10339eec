"""Dimensions of the cell: boards, densities, the arm, tools, machine travel, supports.

What the MJCF is built from and the twin reasons with, without writing any XML:

* board sizes (:func:`box_size`: attributes, else a workpiece of the same type,
  else :data:`DEFAULT_SIZES`) and masses (:data:`DENSITIES`, or a component's
  ``attributes.density`` / ``attributes.mass``);
* the KR 120 R2700-like arm (:class:`ArmGeometry`), its joint torque and
  acceleration limits, and the CNC portal's (:data:`MACHINE_FORCE`);
* the end-effector a device carries and its length (:data:`TOOL_LENGTHS`,
  :func:`tcp_offset`);
* the box a machine's axes must span (:func:`machine_travel`);
* the static table and stands under the boards (:func:`supports`) and the
  pedestal an arm near them stands on (:func:`riser_height`, :func:`mount_pose`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from apprentice.cell.frames import pose_matrix
from apprentice.scene.pose import Pose
from apprentice.site.model import LENGTH_UNITS, Component, Device, Site

#: Densities (kg/m^3) by words of a material's type or name, first match wins:
#: OSB ~ 620 (APA, 11 mm sheathing ~ 6.8 kg/m^2), gypsum board ~ 680 (12.5 mm at
#: ~ 8.5 kg/m^2), SPF lumber ~ 420 (kiln dried, 12 % moisture).
DENSITIES: tuple[tuple[str, float], ...] = (
    ("osb", 620.0),
    ("sheath", 620.0),
    ("plywood", 560.0),
    ("gypsum", 680.0),
    ("drywall", 680.0),
    ("board", 680.0),
    ("stud", 420.0),
    ("plate", 420.0),
    ("timber", 420.0),
    ("lumber", 420.0),
    ("spf", 420.0),
    ("beam", 420.0),
    ("post", 420.0),
    ("panel", 620.0),
)
FALLBACK_DENSITY = 600.0

#: Default board sizes (length along the pose's x, width along y, thickness along z).
DEFAULT_SIZES: tuple[tuple[str, tuple[float, float, float]], ...] = (
    ("stud", (2.4, 0.089, 0.038)),
    ("plate", (2.4, 0.089, 0.038)),
    ("timber", (2.4, 0.089, 0.038)),
    ("beam", (2.4, 0.14, 0.089)),
    ("post", (2.4, 0.089, 0.089)),
    ("sheath", (2.4, 1.2, 0.012)),
    ("osb", (2.4, 1.2, 0.012)),
    ("plywood", (2.4, 1.2, 0.012)),
    ("panel", (2.4, 1.2, 0.012)),
    ("drywall", (2.4, 1.2, 0.0125)),
    ("gypsum", (2.4, 1.2, 0.0125)),
    ("board", (2.4, 1.2, 0.0125)),
)
FALLBACK_SIZE = (0.6, 0.4, 0.05)


# -- geometry of the arm ------------------------------------------------------
@dataclass(frozen=True, slots=True)
class ArmGeometry:
    """Link lengths (m), joint limits (rad) and speeds (rad/s) of a KR 120 R2700-like arm.

    Joint zero: upper arm vertical, forearm horizontal forward, tool along +x of
    the base. Positive J2 tilts the upper arm forward, positive J5 bends the tool
    down.
    """

    base_height: float = 0.675
    shoulder_offset: float = 0.35
    upper_arm: float = 1.15
    elbow_offset: float = 0.041
    forearm: float = 1.2
    wrist: float = 0.215
    lower: tuple[float, ...] = (-3.22, -0.87, -2.09, -6.1, -2.18, -6.1)
    upper: tuple[float, ...] = (3.22, 1.48, 2.93, 6.1, 2.18, 6.1)
    speed: tuple[float, ...] = (1.6, 1.5, 1.4, 3.0, 3.0, 3.5)
    #: the transport / home configuration: upper arm leaning back, forearm level, tool down
    home: tuple[float, ...] = (0.0, -0.35, 0.35, 0.0, 1.5707963267948966, 0.0)

    @property
    def reach(self) -> float:
        return self.shoulder_offset + self.upper_arm + self.forearm


KR120_R2700 = ArmGeometry()

#: Joint torque limits (N m) of the KR 120 R2700-like arm, A1..A6: what its motors
#: and gears deliver at the joint; enough to hold the rated 120 kg at full reach.
KR120_TORQUE: tuple[float, ...] = (9000.0, 12000.0, 7000.0, 1500.0, 1500.0, 900.0)
#: Joint acceleration limits (rad/s^2) of the arm (A1..A6) and of the portal's slides
#: (m/s^2) and head (rad/s^2): what the motors above deliver with the rated payload.
KR120_ACCEL: tuple[float, ...] = (1.5, 1.5, 2.0, 5.0, 5.0, 6.0)
MACHINE_ACCEL: tuple[float, ...] = (2.0, 2.0, 2.0, 5.0, 5.0, 6.0)
#: Force (N) / torque (N m) limits of the CNC portal's x, y, z slides and c, b, a head.
MACHINE_FORCE: tuple[float, ...] = (6000.0, 6000.0, 6000.0, 400.0, 400.0, 400.0)


# -- sizes and placements ------------------------------------------------------
_NUMBER = re.compile(r"[-+]?\d*\.?\d+(?:[eE][-+]?\d+)?")
_UNIT = re.compile(r"\b(mm|cm|m|in|ft)\b")


def _lengths(text: str, scale: float) -> list[float]:
    """Numbers in ``text`` in metres: a trailing unit (mm, cm, m, in, ft) wins over ``scale``."""
    unit = _UNIT.findall(text)
    factor = LENGTH_UNITS[unit[-1]] if unit else scale
    return [float(v) * factor for v in _NUMBER.findall(text)]


def _explicit_size(component: Component, scale: float) -> tuple[float, float, float] | None:
    attrs = {k.lower(): v for k, v in component.attributes.items()}
    for key in ("size", "dimensions", "dims"):
        if key in attrs:
            values = _lengths(str(attrs[key]), scale)
            if len(values) == 3 and all(v > 0 for v in values):
                # boards lie flat: the longest side along the pose's x, the thinnest along z
                ordered = sorted(values, reverse=True)
                return (ordered[0], ordered[1], ordered[2])
    named = [_lengths(str(attrs.get(k, "")), scale) for k in ("length", "width", "thickness")]
    if all(named):
        return (named[0][0], named[1][0], named[2][0])
    return None


def box_size(
    component: Component, scale: float = 1.0, site: Site | None = None
) -> tuple[float, float, float]:
    """Board size (length along the pose's x, width along y, thickness along z), metres.

    From the component's attributes (``size: 2400 x 1200 x 11 mm``, or ``length``,
    ``width``, ``thickness``; numbers without a unit are in the site's unit), else
    from a workpiece of the same type that has one, else a default for its type
    (a 38 x 89 mm stud, a 1.2 x 2.4 m panel, ...).
    """
    explicit = _explicit_size(component, scale)
    if explicit is not None:
        return explicit
    if site is not None and component.type:
        for other in site.components:
            if other.family == "workpiece" and other.type == component.type:
                found = _explicit_size(other, scale)
                if found is not None:
                    return found
    text = f"{component.type or ''} {component.name}".lower()
    for word, size in DEFAULT_SIZES:
        if word in text:
            return size
    return FALLBACK_SIZE


def material_density(component: Component) -> float:
    """kg/m^3 of a material: ``attributes.density``, else by its type (:data:`DENSITIES`)."""
    attrs = {k.lower(): v for k, v in component.attributes.items()}
    if "density" in attrs:
        values = _NUMBER.findall(str(attrs["density"]))
        if values and float(values[0]) > 0:
            return float(values[0])
    text = f"{component.type or ''} {component.name}".lower()
    for word, density in DENSITIES:
        if word in text:
            return density
    return FALLBACK_DENSITY


def material_mass(component: Component, size: tuple[float, float, float]) -> float:
    """kg of a material: ``attributes.mass``, else its volume times its density."""
    attrs = {k.lower(): v for k, v in component.attributes.items()}
    if "mass" in attrs:
        values = _NUMBER.findall(str(attrs["mass"]))
        if values and float(values[0]) > 0:
            return float(values[0])
    return size[0] * size[1] * size[2] * material_density(component)


def box_centre(size: tuple[float, float, float]) -> Pose:
    """The box centre in its pose frame: half a thickness along +z (into the work)."""
    return Pose(0.0, 0.0, size[2] / 2.0)


def _corners(pose: Pose, size: tuple[float, float, float]) -> np.ndarray:
    centre = pose.compose(box_centre(size))
    rot = pose_matrix(centre)
    half = np.array(size) / 2.0
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    corners: np.ndarray = np.array(centre.position) + (signs * half) @ rot.T
    return corners


#: Tool lengths (flange to TCP, m) used when a site leaves ``tcp_offset`` at the identity.
TOOL_LENGTHS = {
    "gripper": 0.25,
    "gripper+nailer": 0.3,
    "gripper+screwdriver": 0.3,
    "nailer": 0.32,
    "screwdriver": 0.3,
    "spindle": 0.25,
    "flange": 0.0,
}


def tcp_offset(device: Device) -> Pose:
    """Flange-to-TCP transform: the device's ``tcp_offset``, or its end-effector's length.

    A site that does not give ``tcp_offset`` (the identity) still has a tool on the
    flange; its poses are TCP poses either way, so only the arm's posture depends
    on this choice, never what the sequencing senses.
    """
    if device.tcp_offset != Pose():
        return device.tcp_offset
    return Pose(0.0, 0.0, TOOL_LENGTHS.get(_tool_of(device), 0.25))


def _tool_of(device: Device) -> str:
    """Which end-effector a device carries."""
    names = " ".join(device.end_effectors).lower()
    prims = set(device.primitives)
    gripper = "grip" in names or "vacuum" in names or "Grasp" in prims
    nailer = "nail" in names or "Nail" in prims
    screw = any(w in names for w in ("screw", "drill")) or bool({"Screw", "Drill"} & prims)
    spindle = any(w in names for w in ("spindle", "saw", "router", "mill")) or "Cut" in prims
    if device.kind == "machine":
        return "spindle"
    if gripper and (nailer or screw):
        return "gripper+nailer" if nailer else "gripper+screwdriver"
    if gripper:
        return "gripper"
    if nailer:
        return "nailer"
    if screw:
        return "screwdriver"
    if spindle:
        return "spindle"
    return "flange"


def machine_travel(
    site: Site, device: Device
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """The base-frame box the machine's x, y, z axes must span.

    The machine works on operation instances of the methods whose motion it owns;
    material-preparation instances travel with their material, so every place a
    material of the right type can be (its stack, the target) counts.
    """
    points: list[tuple[float, float, float]] = []
    inv = device.base.inverse()
    owned = set(device.primitives)
    for component in site.components:
        if component.family == "workpiece" or component.parent is None:
            continue
        if component.method is None:
            continue
        motion = _method_motion(component.method)
        if motion is not None and motion not in owned:
            continue
        parent = site.by_name.get(component.parent)
        on_material = component.family == "processing" and _prepares_material(component.method)
        places = [] if on_material else [p.position for p in component.poses]
        if parent is not None and on_material:
            for material in site.materials:
                if material.type == parent.type:
                    rel = [p.relative_to(parent.pose) for p in component.poses]
                    places.extend(material.pose.compose(r).position for r in rel)
        points.extend(places)
    if device.home is not None:
        points.append(device.home.position)
    if not points:
        points.append((device.base.x + 0.5, device.base.y + 0.5, device.base.z + 1.0))
    local = np.array([inv.compose(Pose(*p)).position for p in points])
    lo = local.min(axis=0) - np.array([0.3, 0.3, 0.3])
    hi = local.max(axis=0) + np.array([0.3, 0.3, 0.6])
    return (float(lo[0]), float(lo[1]), float(lo[2])), (float(hi[0]), float(hi[1]), float(hi[2]))


_METHOD_MOTIONS = {
    "nailing": "Nail",
    "screwing": "Screw",
    "cutting": "Cut",
    "drilling": "Drill",
    "caulking": "Caulk",
    "painting": "Paint",
}


def _prepares_material(method: str) -> bool:
    """Material preparation (cutting, drilling): done on the material, wherever it is."""
    try:
        from apprentice.primitives.base import HIGH_LEVEL_OPERATIONS
        from apprentice.primitives.registry import default_registry

        registry = default_registry()
        if registry.has_method(method):
            operation = registry.method(method).operation
            return HIGH_LEVEL_OPERATIONS[operation]["field"] == "processing_m"
    except Exception:  # pragma: no cover
        pass
    return method in ("cutting", "drilling")


def _method_motion(method: str) -> str | None:
    try:
        from apprentice.primitives.registry import default_registry

        registry = default_registry()
        if registry.has_method(method):
            motions = registry.method(method).motions
            return motions[0] if motions else None
    except Exception:  # pragma: no cover - registry problems only narrow the travel
        pass
    return _METHOD_MOTIONS.get(method)


def _clusters(boxes: list[tuple[Component, tuple[float, float, float]]]) -> list[np.ndarray]:
    """World-frame corner sets of boxes grouped by overlapping footprints."""
    items = [_corners(c.pose, s) for c, s in boxes]
    groups: list[list[np.ndarray]] = []
    for corners in items:
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        for group in groups:
            g = np.vstack(group)
            glo, ghi = g.min(axis=0), g.max(axis=0)
            if lo[0] < ghi[0] and hi[0] > glo[0] and lo[1] < ghi[1] and hi[1] > glo[1]:
                group.append(corners)
                break
        else:
            groups.append([corners])
    return [np.vstack(g) for g in groups]


@dataclass(frozen=True, slots=True)
class Support:
    """A static box (the assembly table, a material stand) as a world-frame AABB."""

    name: str
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    rgba: str


def _support_box(
    name: str, corners: np.ndarray, rgba: str, margin: float, gap: float = 0.0
) -> Support | None:
    """A stand or table under a group of boxes, from the floor to ``gap`` below them."""
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    top = float(lo[2]) - gap
    if top < 0.05:
        return None
    return Support(
        name,
        (float(lo[0]) - margin, float(lo[1]) - margin, 0.0),
        (float(hi[0]) + margin, float(hi[1]) + margin, top),
        rgba,
    )


def supports(site: Site) -> list[Support]:
    """The assembly table under the targets and a stand under every material stack."""
    scale = site.units.length_scale
    out: list[Support] = []
    targets = [(c, box_size(c, scale, site)) for c in site.targets]
    if targets:
        table = _support_box(
            "table",
            np.vstack([_corners(c.pose, s) for c, s in targets]),
            "0.55 0.42 0.3 1",
            0.1,
            TABLE_GAP,
        )
        if table is not None:
            out.append(table)
    materials = [(c, box_size(c, scale, site)) for c in site.materials]
    for i, corners in enumerate(_clusters(materials)):
        stand = _support_box(f"stand{i}", corners, "0.35 0.38 0.42 1", 0.05, TABLE_GAP)
        if stand is not None:
            out.append(stand)
    return out


#: Tables and stands are this far (m) below the boards they carry (as the paper's
#: cells are laid out): a board settles onto them (well within Eq. 3's 10 mm).
TABLE_GAP = 0.003

#: An arm gets a riser when a table, stand or board comes this close (m, horizontally)
#: to its base axis: its shoulder and upper arm would pass through it.
RISER_RADIUS = 0.6
RISER_CLEARANCE = 0.06


def riser_height(site: Site, device: Device) -> float:
    """Height of the pedestal an arm stands on (0 when nothing is near its base).

    A KR 120's shoulder is 0.35 m out and 0.675 m up; with a table edge 0.2 m
    from the base (as in the paper's cells) the upper arm would cut through the
    table and the boards on it whichever way it leans, so the arm is mounted on
    a pedestal whose top clears everything (boards at every pose of their
    sequences, tables, stands) within ``RISER_RADIUS`` of its axis.
    """
    if device.kind != "arm":
        return 0.0
    scale = site.units.length_scale
    boxes: list[tuple[np.ndarray, np.ndarray]] = [
        (np.array(sp.lo), np.array(sp.hi)) for sp in supports(site)
    ]
    for c in site.components:
        if c.family == "workpiece":  # every pose of the sequence: approaches count too
            size = box_size(c, scale, site)
            for pose in c.poses:
                corners = _corners(pose, size)
                boxes.append((corners.min(axis=0), corners.max(axis=0)))
    bx, by = device.base.x, device.base.y
    top = 0.0
    for lo, hi in boxes:
        dx = max(lo[0] - bx, 0.0, bx - hi[0])
        dy = max(lo[1] - by, 0.0, by - hi[1])
        if math.hypot(dx, dy) < RISER_RADIUS:
            top = max(top, float(hi[2]) - device.base.z)
    return top + RISER_CLEARANCE if top > 0.3 else 0.0


def mount_pose(site: Site, device: Device) -> Pose:
    """Where the device's kinematic base is: its ``base`` raised by its riser."""
    return device.base.compose(Pose(0.0, 0.0, riser_height(site, device)))
