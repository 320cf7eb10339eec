"""The merge-friendly part of the robot-ready export: walls, storeys, types and quantities.

What :mod:`apprentice.bim.ifc_export` writes so a coordinator can merge the job back
into the design model:

* **The source wall keeps its identity**: its class (``attributes['wall_class']`` of
  the targets, e.g. IfcWall or IfcElementAssembly), GlobalId and Name, contained in its
  own storey (``attributes['storey']``: the source storey's Name and GlobalId).
* **The robot-ready frame is a new element**: an IfcElementAssembly (ObjectType
  :data:`ROBOT_FRAME`, its own GlobalId) that the source wall aggregates
  (IfcRelAggregates). IFC4 lets any IfcElement be decomposed into parts by
  IfcRelAggregates, and the assembly *is* a physical part of the wall (its studs,
  plates, boards and nails), so quantities roll up and viewers show it under the wall.
  IfcRelNests is for ordered nesting of like objects (ports, type components), and
  IfcRelAssignsToProduct says only that an object is assigned to a product (a task, a
  resource), not that it is built of it; neither says what the frame is.
* **Fasteners belong to the assembly they join**: aggregated by the robot-ready frame
  of the wall their parent piece builds, each typed by an IfcMechanicalFastenerType
  carrying NominalLength and NominalDiameter.
* **Quantity sets** on every framed piece (``Qto_MemberBaseQuantities`` /
  ``Qto_PlateBaseQuantities``: length, width, cross-section or area, volume), computed
  from the piece's box (IfcOpenShell's ``ifc5d.qto`` is not installed here).

Pieces of loose framing (no source wall: ``wN``) get only the robot-ready frame, in the
storey their members stood in.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any

__all__ = ["ROBOT_FRAME", "fastener_type", "parse_label", "quantities"]

#: ObjectType of the robot-ready frame assembly (framing skips it as a wall host).
ROBOT_FRAME = "robot-ready frame"
_LABEL = re.compile(r"(.*) \(([0-9A-Za-z_$]{22})\)")
_QTO = {
    "IfcMember": "Qto_MemberBaseQuantities",
    "IfcBeam": "Qto_BeamBaseQuantities",
    "IfcColumn": "Qto_ColumnBaseQuantities",
    "IfcPlate": "Qto_PlateBaseQuantities",
}


def parse_label(label: str) -> tuple[str, str | None]:
    """``Name (GlobalId)`` -> (name, GlobalId); anything else -> (label, None)."""
    match = _LABEL.fullmatch(label.strip())
    return (match.group(1), match.group(2)) if match else (label, None)


def quantities(writer: Any, entity: Any, cls: str, size: Sequence[float], key: str) -> None:
    """An IfcElementQuantity of the piece's base quantities, from its box (metres)."""
    qto = _QTO.get(cls)
    if qto is None:
        return
    f = writer.f
    a, b, c = sorted(float(v) for v in size)  # thickness, width / depth, length
    if cls == "IfcPlate":
        values = [
            ("Width", "IfcQuantityLength", b),
            ("Length", "IfcQuantityLength", c),
            ("NetArea", "IfcQuantityArea", b * c),
            ("NetVolume", "IfcQuantityVolume", a * b * c),
        ]
    else:
        values = [
            ("Length", "IfcQuantityLength", c),
            ("CrossSectionArea", "IfcQuantityArea", a * b),
            ("NetVolume", "IfcQuantityVolume", a * b * c),
        ]
    value_attr = {
        "IfcQuantityLength": "LengthValue",
        "IfcQuantityArea": "AreaValue",
        "IfcQuantityVolume": "VolumeValue",
    }
    items = [f.create_entity(kind, Name=name, **{value_attr[kind]: v}) for name, kind, v in values]
    quantity = f.create_entity(
        "IfcElementQuantity",
        GlobalId=writer.guid("qto", key),
        Name=qto,
        MethodOfMeasurement="BaseQuantities (from the piece's box)",
        Quantities=items,
    )
    f.createIfcRelDefinesByProperties(
        writer.guid("qto-rel", key), None, None, None, [entity], quantity
    )


def fastener_type(
    writer: Any, predefined: str, spec: str, length: float | None, diameter: float | None
) -> Any:
    """The IfcMechanicalFastenerType of a fastener spec (one per spec and size)."""
    cache: dict[tuple[Any, ...], Any] = writer.__dict__.setdefault("_fastener_types", {})
    key = (predefined, spec, length, diameter)
    if key not in cache:
        extra: dict[str, Any] = {}
        if predefined == "USERDEFINED":
            extra["ElementType"] = spec[:255] or "fastener"
        if length is not None:
            extra["NominalLength"] = length
        if diameter is not None:
            extra["NominalDiameter"] = diameter
        cache[key] = writer.f.create_entity(
            "IfcMechanicalFastenerType",
            GlobalId=writer.guid("fastener-type", *(str(k) for k in key)),
            Name=spec[:255] or predefined.lower(),
            PredefinedType=predefined,
            **extra,
        )
    return cache[key]


def type_relations(writer: Any, typed: dict[Any, list[Any]]) -> None:
    """IfcRelDefinesByType per fastener type, and the types declared in the project."""
    f = writer.f
    for index, (kind, objects) in enumerate(typed.items()):
        f.createIfcRelDefinesByType(
            writer.guid("fastener-typed", str(index), kind.GlobalId),
            None,
            None,
            None,
            objects,
            kind,
        )
    if typed:
        f.createIfcRelDeclares(
            writer.guid("declares-types"), None, None, None, writer.project_entity, list(typed)
        )


def write_walls(
    writer: Any,
    walls: dict[str, list[Any]],
    meta: dict[str, dict[str, str]],
    fasteners: dict[str, list[Any]],
) -> tuple[dict[str, Any], dict[int, list[Any]]]:
    """The source walls and their robot-ready frames (see the module docstring).

    Returns (wall label -> the element its openings void, storey id -> elements to
    contain in that storey)."""
    f = writer.f
    voided: dict[str, Any] = {}
    contain: dict[int, list[Any]] = {}
    for wall, parts in walls.items():
        name, guid = parse_label(wall)
        info = meta.get(wall, {})
        if guid is not None and guid in writer._used_guids:
            guid = None
        if guid is not None:
            writer._used_guids.add(guid)
        storey = writer.storey_of(info.get("storey"))
        frame = f.create_entity(
            "IfcElementAssembly",
            GlobalId=writer.guid("robot-frame", wall),
            Name=f"{name}: {ROBOT_FRAME}",
            ObjectType=ROBOT_FRAME,
            ObjectPlacement=writer.placement(writer.storey_placement),
            PredefinedType="USERDEFINED",
        )
        members = parts + fasteners.get(wall, [])
        f.createIfcRelAggregates(writer.guid("wall-parts", wall), None, None, None, frame, members)
        wall_class = info.get("wall_class")
        if wall_class and guid is not None:
            source = f.create_entity(
                wall_class,
                GlobalId=guid,
                Name=name,
                ObjectPlacement=writer.placement(writer.storey_placement),
            )
            if wall_class == "IfcElementAssembly":
                source.ObjectType = "framed wall"
                source.PredefinedType = "USERDEFINED"
            f.createIfcRelAggregates(
                writer.guid("wall-frame", wall), None, None, None, source, [frame]
            )
            contain.setdefault(storey.id(), []).append(source)
            voided[wall] = source
        else:  # loose framing: no source wall to keep
            if guid is not None:
                frame.GlobalId = guid
            contain.setdefault(storey.id(), []).append(frame)
            voided[wall] = frame
    return voided, contain
