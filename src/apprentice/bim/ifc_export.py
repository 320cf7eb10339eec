"""Write any site as a valid IFC4 / IFC4X3 file that :mod:`ifc_import` reads back exactly.

Layout of the written file:

* IfcProject (units: metre, radian, square and cubic metre; one 3D ``Model``
  context with a ``Body`` sub-context) > IfcSite > IfcBuilding > IfcBuildingStorey,
  all at the origin. The project carries the property set ``RBT_Site`` (site
  name, units, tolerances, cell, simulation as JSON text).
* Each workpiece (targets and materials) is an IfcMember, IfcPlate or
  IfcBuildingElementPart (attribute ``ifc_class`` if given, else by its type
  name: studs, plates, tracks and timber are members; sheathing, boards and
  panels are plates; anything else is a building element part), contained in the
  storey, with an IfcLocalPlacement at its pose (the last of its sequence) and a
  box body: ``attributes['size']`` (``"L x W x T [unit]"`` along the pose's x, y
  and z, hanging from the pose along +z, the tool-into-work axis) or a 0.1 m cube.
* Each connection instance is an IfcMechanicalFastener (NAIL, SCREW or
  USERDEFINED with the method as ObjectType) at its pose. Fasteners whose
  ``attributes['joins']`` names another workpiece are the realizing elements of
  an IfcRelConnectsWithRealizingElements (relating = parent, related = joined);
  every fastener also names its parent in ``RBT_Table9.Parents``.
* Each processing instance is an IfcVoidingFeature (material processing, via
  IfcRelVoidsElement) or IfcSurfaceFeature (finishing, via IfcRelAggregates in
  IFC4 and IfcRelAdheresToElement in IFC4X3).
* The construction order is an IfcWorkSchedule with one IfcTask per ordered
  target (IfcRelAssignsToControl, IfcRelAssignsToProduct) and IfcRelSequence
  FINISH_START links from every task of one order value to every task of the
  next.
* Every component carries ``RBT_Table9`` with all Table 9 attributes; ``Pose`` is
  the full pose sequence as JSON in metres and radians, world coordinates, so
  that site -> IFC -> site is exact.

GlobalIds are derived from the site and component names (uuid5), so exporting the
same site twice gives the same file.
"""

from __future__ import annotations

import json
import math
import re
import uuid
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from apprentice.bim.ifc_import import PSET_OBSTACLE, PSET_SITE, PSET_TABLE9, site_properties
from apprentice.bim.ifc_merge import (
    fastener_type,
    parse_label,
    quantities,
    type_relations,
    write_walls,
)
from apprentice.errors import InputError
from apprentice.primitives import Registry, default_registry
from apprentice.scene.pose import Pose
from apprentice.site.model import LENGTH_UNITS, Component, Obstacle, Site

__all__ = ["SCHEMAS", "site_to_ifc", "write_ifc_site"]

#: Accepted ``schema`` arguments and the IfcOpenShell schema each one writes.
SCHEMAS: dict[str, Literal["IFC4", "IFC4X3"]] = {
    "IFC4": "IFC4",
    "IFC4X3": "IFC4X3",
    "IFC4X3_ADD2": "IFC4X3",
}
WORKPIECE_CLASSES: tuple[str, ...] = (
    "IfcMember",
    "IfcPlate",
    "IfcBuildingElementPart",
    "IfcBeam",
    "IfcColumn",
    "IfcBuildingElementProxy",
)
_MEMBER_WORDS = (
    "stud",
    "plate",
    "track",
    "timber",
    "lumber",
    "joist",
    "rafter",
    "member",
    "sill",
    "header",
    "beam",
    "post",
    "batten",
    "2x",
)
_PLATE_WORDS = ("sheath", "osb", "plywood", "board", "drywall", "gypsum", "panel", "sheet")
_FASTENER_TYPES = {"nailing": "NAIL", "screwing": "SCREW"}
_VOIDING_TYPES = {"drilling": "HOLE", "cutting": "CUTOUT"}
DEFAULT_BOX = (0.1, 0.1, 0.1)
FASTENER_BOX = (0.004, 0.004, 0.05)
FEATURE_BOX = (0.01, 0.01, 0.01)
_NUMBER = re.compile(r"[-+]?\d*\.?\d+(?:[eE][-+]?\d+)?")
_UNIT = re.compile(r"(mm|cm|m|in|ft)\s*$")
_NAMESPACE = uuid.UUID("6f1c1d4e-9a51-4c1e-9a0e-2a6b7b0c1d5e")
_TIMESTAMP = "2000-01-01T00:00:00"


def _box_size(
    component: Component, site: Site, default: tuple[float, float, float]
) -> tuple[float, float, float]:
    """The box of a component in metres from ``attributes['size']``, else ``default``."""
    attrs = {k.lower(): v for k, v in component.attributes.items()}
    for key in ("size", "dimensions", "dims"):
        text = attrs.get(key)
        if text is None:
            continue
        numbers = [float(v) for v in _NUMBER.findall(text)]
        if len(numbers) != 3 or not all(v > 0 for v in numbers):
            continue
        unit = _UNIT.search(text.strip())
        scale = LENGTH_UNITS[unit.group(1)] if unit else site.units.length_scale
        return (numbers[0] * scale, numbers[1] * scale, numbers[2] * scale)
    return default


class _Writer:
    def __init__(
        self,
        site: Site,
        schema: Literal["IFC4", "IFC4X3"],
        registry: Registry,
        openings: Sequence[WallOpening] = (),
    ) -> None:
        import ifcopenshell
        import ifcopenshell.guid

        self.site = site
        self.registry = registry
        self.schema = schema
        self.f = ifcopenshell.file(schema=schema)
        self._compress = ifcopenshell.guid.compress
        self._shapes: dict[tuple[str, tuple[float, float, float]], Any] = {}
        self._declared = str(self.f.schema_identifier)
        self._schema: Any = ifcopenshell.ifcopenshell_wrapper.schema_by_name(self._declared)
        self._points: dict[tuple[float, float, float], Any] = {}
        self._dirs: dict[tuple[float, float, float], Any] = {}
        self._used_guids: set[str] = set()
        self._materials: dict[str, Any] = {}
        self.openings = openings

    # -- helpers ----------------------------------------------------------------
    def guid(self, *key: str) -> str:
        text = "\x1f".join((self.site.name, *key))
        return str(self._compress(uuid.uuid5(_NAMESPACE, text).hex))

    def source_guid(self, c: Component) -> str | None:
        """The GlobalId of the element a framed piece (or a modelled fastener) came from,
        kept across a round trip, when it is one piece of that element and not yet used."""
        match = _SOURCE_GUID.fullmatch(c.attributes.get("ifc_source", "").strip())
        if match is None or (c.layer != "target" and c.family != "connection"):
            return None
        guid = match.group(1)
        if guid in self._used_guids:
            return None
        self._used_guids.add(guid)
        return guid

    def material(self, name: str) -> Any:
        cached = self._materials.get(name)
        if cached is None:
            cached = self._materials[name] = self.f.createIfcMaterial(name, None, None)
        return cached

    def enum_items(self, enum: str) -> tuple[str, ...]:
        try:
            return tuple(self._schema.declaration_by_name(enum).enumeration_items())
        except Exception:
            return ()

    def point(self, xyz: Sequence[float]) -> Any:
        key = (float(xyz[0]) + 0.0, float(xyz[1]) + 0.0, float(xyz[2]) + 0.0)
        if key == (0.0, 0.0, 0.0):
            cached = self._points.get(key)
            if cached is None:
                cached = self._points[key] = self.f.createIfcCartesianPoint(key)
            return cached
        return self.f.createIfcCartesianPoint(key)

    def direction(self, xyz: Sequence[float]) -> Any:
        key = (float(xyz[0]) + 0.0, float(xyz[1]) + 0.0, float(xyz[2]) + 0.0)
        cached = self._dirs.get(key)
        if cached is None:
            cached = self._dirs[key] = self.f.createIfcDirection(key)
        return cached

    def axis(self, pose: Pose | None = None) -> Any:
        if pose is None:
            return self.f.createIfcAxis2Placement3D(self.point((0.0, 0.0, 0.0)), None, None)
        r = pose.rotation()
        z = (r[0][2], r[1][2], r[2][2])
        x = (r[0][0], r[1][0], r[2][0])
        z_dir = None if _close(z, (0.0, 0.0, 1.0)) else self.direction(_clean(z))
        x_dir = None if _close(x, (1.0, 0.0, 0.0)) else self.direction(_clean(x))
        if z_dir is None and x_dir is not None:
            z_dir = self.direction((0.0, 0.0, 1.0))
        if x_dir is None and z_dir is not None:
            x_dir = self.direction((1.0, 0.0, 0.0))
        return self.f.createIfcAxis2Placement3D(self.point(pose.position), z_dir, x_dir)

    def placement(self, relative_to: Any, pose: Pose | None = None) -> Any:
        return self.f.createIfcLocalPlacement(relative_to, self.axis(pose))

    def shape(self, kind: str, size: tuple[float, float, float]) -> Any:
        """A shared IfcProductDefinitionShape: a box hanging from the origin along +z."""
        key = (kind, size)
        cached = self._shapes.get(key)
        if cached is not None:
            return cached
        lx, ly, lz = size
        profile = self.f.createIfcRectangleProfileDef("AREA", None, None, lx, ly)
        solid = self.f.createIfcExtrudedAreaSolid(
            profile, self.axis(), self.direction((0.0, 0.0, 1.0)), lz
        )
        rep = self.f.createIfcShapeRepresentation(self.body, "Body", "SweptSolid", [solid])
        cached = self._shapes[key] = self.f.createIfcProductDefinitionShape(None, None, [rep])
        return cached

    def prop(self, name: str, value: Any, kind: str) -> Any:
        return self.f.createIfcPropertySingleValue(name, None, self.f.create_entity(kind, value))

    def pset(self, owner: Any, name: str, key: str, props: Iterable[Any]) -> None:
        pset = self.f.createIfcPropertySet(
            self.guid("pset", name, key), None, name, None, list(props)
        )
        self.f.createIfcRelDefinesByProperties(
            self.guid("rel-pset", name, key), None, None, None, [owner], pset
        )

    # -- structure --------------------------------------------------------------
    def header(self) -> None:
        header = self.f.header
        header.file_name.name = f"{self.site.name}.ifc"
        header.file_name.time_stamp = _TIMESTAMP
        header.file_name.preprocessor_version = "IfcOpenShell"
        header.file_name.originating_system = "apprentice"
        header.file_description.description = ("ViewDefinition [DesignTransferView]",)

    def project(self) -> None:
        f = self.f
        units = [
            f.createIfcSIUnit(None, "LENGTHUNIT", None, "METRE"),
            f.createIfcSIUnit(None, "AREAUNIT", None, "SQUARE_METRE"),
            f.createIfcSIUnit(None, "VOLUMEUNIT", None, "CUBIC_METRE"),
            f.createIfcSIUnit(None, "PLANEANGLEUNIT", None, "RADIAN"),
        ]
        context = f.createIfcGeometricRepresentationContext(
            None, "Model", 3, 1.0e-5, self.axis(), None
        )
        self.body = f.createIfcGeometricRepresentationSubContext(
            "Body", "Model", None, None, None, None, context, None, "MODEL_VIEW", None
        )
        self.project_entity = f.createIfcProject(
            self.guid("project"),
            None,
            self.site.name,
            "robot job written by apprentice",
            None,
            None,
            None,
            [context],
            f.createIfcUnitAssignment(units),
        )
        origin = self.placement(None)
        site = f.createIfcSite(
            self.guid("site"),
            None,
            "Site",
            None,
            None,
            origin,
            None,
            None,
            "ELEMENT",
            None,
            None,
            None,
            None,
            None,
        )
        building_placement = self.placement(origin)
        building = f.createIfcBuilding(
            self.guid("building"),
            None,
            "Building",
            None,
            None,
            building_placement,
            None,
            None,
            "ELEMENT",
            None,
            None,
            None,
        )
        self.storey_placement = self.placement(building_placement)
        self.building = building
        label = next(
            (c.attributes["storey"] for c in self.site.targets if c.attributes.get("storey")), None
        )
        name, guid = parse_label(label) if label else ("Robot cell", None)
        self.storey = self._new_storey(guid or self.guid("storey"), name)
        f.createIfcRelAggregates(
            self.guid("agg-project"), None, None, None, self.project_entity, [site]
        )
        f.createIfcRelAggregates(self.guid("agg-site"), None, None, None, site, [building])
        f.createIfcRelAggregates(
            self.guid("agg-building"), None, None, None, building, [self.storey]
        )
        self._storeys: dict[str | None, Any] = {label: self.storey, None: self.storey}
        self.pset(
            self.project_entity,
            PSET_SITE,
            "project",
            [self.prop(k, v, "IfcText") for k, v in site_properties(self.site).items()],
        )

    def _new_storey(self, guid: str, name: str) -> Any:
        return self.f.createIfcBuildingStorey(
            guid, None, name, None, None, self.storey_placement, None, None, "ELEMENT", 0.0
        )

    def storey_of(self, label: str | None) -> Any:
        """The storey a source wall stood in (``Name (GlobalId)``), made on first use."""
        if label in self._storeys:
            return self._storeys[label]
        assert label is not None
        name, guid = parse_label(label)
        if guid is not None and guid in {s.GlobalId for s in self._storeys.values()}:
            guid = None
        storey = self._new_storey(guid or self.guid("storey", label), name)
        self.f.createIfcRelAggregates(
            self.guid("agg-storey", label), None, None, None, self.building, [storey]
        )
        self._storeys[label] = storey
        return storey

    # -- components -------------------------------------------------------------
    def table9(self, component: Component) -> list[Any]:
        c = component
        props = [self.prop("Family", c.family, "IfcLabel")]
        if c.layer is not None:
            props.append(self.prop("Layer", c.layer, "IfcLabel"))
        if c.type is not None:
            props.append(self.prop("Type", c.type, "IfcText"))
        props.append(self.prop("Pose", json.dumps([p.as_list() for p in c.poses]), "IfcText"))
        if c.order is not None:
            props.append(self.prop("Order", int(c.order), "IfcInteger"))
        if c.parent is not None:
            props.append(self.prop("Parents", c.parent, "IfcText"))
        if c.method is not None:
            props.append(self.prop("Methods", c.method, "IfcText"))
        if c.family == "workpiece":
            for key, values in (
                ("Connection", c.connection),
                ("Processing_M", c.processing_m),
                ("Processing_T", c.processing_t),
            ):
                props.append(self.prop(key, json.dumps(list(values)), "IfcText"))
        if c.attributes:
            props.append(self.prop("Attributes", json.dumps(dict(c.attributes)), "IfcText"))
        return props

    def workpiece_class(self, c: Component) -> tuple[str, str | None]:
        wanted = c.attributes.get("ifc_class")
        if wanted in WORKPIECE_CLASSES:
            cls = str(wanted)
        else:
            text = f"{c.type or ''} {c.name}".lower()
            if any(w in text for w in _PLATE_WORDS):
                cls = "IfcPlate"
            elif any(w in text for w in _MEMBER_WORDS):
                cls = "IfcMember"
            else:
                cls = "IfcBuildingElementPart"
        predefined: str | None = c.attributes.get("ifc_predefined_type")
        items = self.enum_items(f"{cls}TypeEnum")
        if predefined not in items:
            text = f"{c.type or ''} {c.name}".lower()
            predefined = "NOTDEFINED" if "NOTDEFINED" in items else None
            if cls == "IfcMember" and "stud" in text:
                predefined = "STUD"
            elif cls == "IfcMember" and any(
                w in text for w in ("plate", "track", "sill", "header")
            ):
                predefined = "PLATE"
            elif cls == "IfcPlate":
                predefined = "SHEET"
            elif cls == "IfcBuildingElementPart" and "panel" in text:
                predefined = "PRECASTPANEL"
        if predefined == "USERDEFINED":
            predefined = "NOTDEFINED" if "NOTDEFINED" in items else None
        return cls, predefined

    def element(
        self, cls: str, c: Component, size: tuple[float, float, float], **extra: Any
    ) -> Any:
        return self.f.create_entity(
            cls,
            GlobalId=self.source_guid(c) or self.guid("component", c.name),
            Name=c.name,
            ObjectPlacement=self.placement(self.storey_placement, c.pose),
            Representation=self.shape(cls, size),
            **extra,
        )

    def write(self) -> Any:
        site = self.site
        f = self.f
        self.header()
        self.project()
        elements: dict[str, Any] = {}
        contained: list[Any] = []
        walls: dict[str, list[Any]] = {}
        wall_meta: dict[str, dict[str, str]] = {}
        wall_fasteners: dict[str, list[Any]] = {}
        typed: dict[Any, list[Any]] = {}
        materials: dict[str, list[Any]] = {}
        fasteners: dict[tuple[str, str | None], list[Any]] = {}
        surface: dict[str, list[Any]] = {}
        voiding: list[tuple[str, Any]] = []
        for c in site.components:
            if c.family == "workpiece":
                cls, predefined = self.workpiece_class(c)
                extra: dict[str, Any] = {}
                if predefined is not None:
                    extra["PredefinedType"] = predefined
                if c.type is not None:
                    extra["ObjectType"] = c.type[:255]
                size = _box_size(c, site, DEFAULT_BOX)
                entity = self.element(cls, c, size, **extra)
                wall = c.attributes.get("wall") if c.layer == "target" else None
                if wall:
                    walls.setdefault(wall, []).append(entity)
                    meta = wall_meta.setdefault(wall, {})
                    for key in ("wall_class", "storey"):
                        if c.attributes.get(key) and key not in meta:
                            meta[key] = c.attributes[key]
                    quantities(self, entity, cls, size, c.name)
                else:
                    contained.append(entity)
                material = c.attributes.get("material")
                if material:
                    materials.setdefault(material, []).append(entity)
            elif c.family == "connection":
                method = c.method or ""
                predefined = _FASTENER_TYPES.get(method, "USERDEFINED")
                extra = {"PredefinedType": predefined}
                if predefined == "USERDEFINED":
                    extra["ObjectType"] = method
                length = _metres(c.attributes.get("length"))
                diameter = _metres(c.attributes.get("diameter"))
                if length is not None:
                    extra["NominalLength"] = length
                if diameter is not None:
                    extra["NominalDiameter"] = diameter
                if c.attributes.get("fastener") and predefined != "USERDEFINED":
                    extra["ObjectType"] = c.attributes["fastener"][:255]
                entity = self.element(
                    "IfcMechanicalFastener", c, _box_size(c, site, FASTENER_BOX), **extra
                )
                spec = c.attributes.get("fastener") or method
                kind = fastener_type(self, predefined, spec, length, diameter)
                typed.setdefault(kind, []).append(entity)
                holder = site.by_name.get(c.parent) if c.parent else None
                wall = holder.attributes.get("wall") if holder is not None else None
                if wall and holder is not None and holder.layer == "target":
                    wall_fasteners.setdefault(wall, []).append(entity)
                else:
                    contained.append(entity)
                common = [
                    self.prop(key, value, "IfcPositiveLengthMeasure")
                    for key, value in (("NominalDiameter", diameter), ("NominalLength", length))
                    if value is not None
                ]
                if common:
                    self.pset(entity, "Pset_MechanicalFastenerCommon", c.name, common)
                joins = c.attributes.get("joins")
                other = site.by_name.get(joins) if joins else None
                partner = joins if other is not None and other.family == "workpiece" else None
                if partner == c.parent:
                    partner = None
                fasteners.setdefault((c.parent or "", partner), []).append(entity)
            else:
                method = c.method or ""
                operation = (
                    self.registry.method(method).operation
                    if self.registry.has_method(method)
                    else "material_processing"
                )
                size = _box_size(c, site, FEATURE_BOX)
                if operation == "finishing":
                    items = self.enum_items("IfcSurfaceFeatureTypeEnum")
                    predefined = "TREATMENT" if method == "painting" else "USERDEFINED"
                    if predefined not in items:
                        predefined = "USERDEFINED"
                    extra = {"PredefinedType": predefined}
                    if predefined == "USERDEFINED":
                        extra["ObjectType"] = method
                    entity = self.element("IfcSurfaceFeature", c, size, **extra)
                    surface.setdefault(c.parent or "", []).append(entity)
                else:
                    predefined = _VOIDING_TYPES.get(method, "USERDEFINED")
                    extra = {"PredefinedType": predefined}
                    if predefined == "USERDEFINED":
                        extra["ObjectType"] = method
                    entity = self.element("IfcVoidingFeature", c, size, **extra)
                    voiding.append((c.parent or "", entity))
            elements[c.name] = entity
            self.pset(entity, PSET_TABLE9, c.name, self.table9(c))

        hosts, by_storey = write_walls(self, walls, wall_meta, wall_fasteners)
        self.wall_openings(hosts)
        type_relations(self, typed)
        contained += [self.obstacle(o) for o in site.obstacles]
        for name, group in materials.items():
            f.createIfcRelAssociatesMaterial(
                self.guid("material", name), None, None, None, group, self.material(name)
            )
        by_storey.setdefault(self.storey.id(), [])[:0] = contained
        for storey_id, group in by_storey.items():
            if not group:
                continue
            storey = f.by_id(storey_id)
            key = "contained" if storey == self.storey else f"contained-{storey.GlobalId}"
            f.createIfcRelContainedInSpatialStructure(
                self.guid(key), None, None, None, group, storey
            )
        for (parent, partner), group in fasteners.items():
            if partner is None or parent not in elements:
                continue
            f.createIfcRelConnectsWithRealizingElements(
                self.guid("connects", parent, partner),
                None,
                None,
                None,
                None,
                elements[parent],
                elements[partner],
                group,
                None,
            )
        for index, (parent, feature) in enumerate(voiding):
            if parent in elements:
                f.createIfcRelVoidsElement(
                    self.guid("voids", parent, str(index)),
                    None,
                    None,
                    None,
                    elements[parent],
                    feature,
                )
        for parent, group in surface.items():
            if parent not in elements:
                continue
            if self._declared.upper().startswith("IFC4X3"):
                f.createIfcRelAdheresToElement(
                    self.guid("adheres", parent), None, None, None, elements[parent], group
                )
            else:
                f.createIfcRelAggregates(
                    self.guid("features", parent), None, None, None, elements[parent], group
                )
        self.schedule(elements)
        return f

    def obstacle(self, o: Obstacle) -> Any:
        """An obstacle as an IfcBuildingElementProxy (a box or cylinder body) carrying
        ``RBT_Obstacle`` (kind, type, shape, size, pose, attributes) to read back exactly."""
        f = self.f
        if o.shape == "box":
            lx, ly, lz = o.size
            profile = f.createIfcRectangleProfileDef("AREA", None, None, lx, ly)
            depth = lz
        elif o.shape == "cylinder":
            profile = f.createIfcCircleProfileDef("AREA", None, None, o.size[0])
            depth = o.size[1]
        else:
            profile, depth = None, 0.0
        representation = None
        if profile is not None:
            position = f.createIfcAxis2Placement3D(self.point((0.0, 0.0, -depth / 2.0)), None, None)
            solid = f.createIfcExtrudedAreaSolid(
                profile, position, self.direction((0.0, 0.0, 1.0)), depth
            )
            rep = f.createIfcShapeRepresentation(self.body, "Body", "SweptSolid", [solid])
            representation = f.createIfcProductDefinitionShape(None, None, [rep])
        entity = f.create_entity(
            "IfcBuildingElementProxy",
            GlobalId=self.guid("obstacle", o.name),
            Name=o.name,
            ObjectType=(o.type or o.kind)[:255],
            ObjectPlacement=self.placement(self.storey_placement, o.pose),
            Representation=representation,
        )
        props = [
            self.prop("Kind", o.kind, "IfcLabel"),
            self.prop("Shape", o.shape, "IfcLabel"),
            self.prop("Size", json.dumps(list(o.size)), "IfcText"),
            self.prop("Pose", json.dumps(o.pose.as_list()), "IfcText"),
        ]
        if o.type is not None:
            props.append(self.prop("Type", o.type, "IfcText"))
        if o.mesh is not None:
            props.append(self.prop("Mesh", o.mesh, "IfcText"))
        if o.attributes:
            props.append(self.prop("Attributes", json.dumps(dict(o.attributes)), "IfcText"))
        self.pset(entity, PSET_OBSTACLE, o.name, props)
        return entity

    def wall_openings(self, out: dict[str, Any]) -> None:
        """The walls' openings, each voiding its source wall (else its frame)."""
        f = self.f
        for index, opening in enumerate(self.openings):
            voided = out.get(opening.wall)
            if voided is None or min(opening.size) <= 0:
                continue
            size = opening.size
            x, y, z = opening.base
            pose = Pose(x, y, z, 0.0, 0.0, opening.yaw)
            element = f.create_entity(
                "IfcOpeningElement",
                GlobalId=self.guid("opening", opening.wall, str(index)),
                Name=f"opening {index + 1}",
                ObjectPlacement=self.placement(self.storey_placement, pose),
                Representation=self.shape("IfcOpeningElement", _tidy3(size)),
                PredefinedType="OPENING",
            )
            f.createIfcRelVoidsElement(
                self.guid("wall-voids", opening.wall, str(index)), None, None, None, voided, element
            )

    def schedule(self, elements: dict[str, Any]) -> None:
        ordered = [c for c in self.site.targets if c.order is not None]
        if not ordered:
            return
        f = self.f
        work = f.createIfcWorkSchedule(
            self.guid("schedule"),
            None,
            f"{self.site.name}: construction sequence",
            None,
            None,
            None,
            _TIMESTAMP,
            None,
            None,
            None,
            None,
            _TIMESTAMP,
            None,
            "PLANNED",
        )
        tasks: list[Any] = []
        groups: list[list[Any]] = []
        last_order: int | None = None
        for c in ordered:
            task = f.createIfcTask(
                self.guid("task", c.name),
                None,
                f"install {c.name}",
                None,
                None,
                str(c.order),
                None,
                None,
                None,
                False,
                None,
                None,
                "INSTALLATION",
            )
            tasks.append(task)
            f.createIfcRelAssignsToProduct(
                self.guid("task-product", c.name),
                None,
                None,
                None,
                [task],
                None,
                elements[c.name],
            )
            if c.order != last_order:
                groups.append([])
                last_order = c.order
            groups[-1].append(task)
        f.createIfcRelAssignsToControl(
            self.guid("schedule-tasks"), None, None, None, tasks, None, work
        )
        for before, after in zip(groups, groups[1:], strict=False):
            for a in before:
                for b in after:
                    f.createIfcRelSequence(
                        self.guid("sequence", a.GlobalId, b.GlobalId),
                        None,
                        None,
                        None,
                        a,
                        b,
                        None,
                        "FINISH_START",
                        None,
                    )
        f.createIfcRelDeclares(self.guid("declares"), None, None, None, self.project_entity, [work])


def _close(a: Sequence[float], b: Sequence[float]) -> bool:
    return all(abs(x - y) <= 1e-15 for x, y in zip(a, b, strict=True))


def _clean(v: Sequence[float]) -> tuple[float, float, float]:
    """Tiny rounding residues (1e-17) become 0 so directions read cleanly."""
    return (
        0.0 if abs(v[0]) < 1e-15 else float(v[0]),
        0.0 if abs(v[1]) < 1e-15 else float(v[1]),
        0.0 if abs(v[2]) < 1e-15 else float(v[2]),
    )


@dataclass(frozen=True)
class WallOpening:
    """An opening of a framed wall (``wall``: the targets' ``wall`` attribute): a box of
    ``size`` (along the wall, through it, up) standing on ``base`` (world, the centre of
    its bottom face), turned by ``yaw`` about z like the wall."""

    wall: str
    base: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0


_SOURCE_GUID = re.compile(r"#\d+ \(([0-9A-Za-z_$]{22})\)")


def _metres(text: str | None) -> float | None:
    try:
        value = float(text) if text else None
    except ValueError:
        return None
    return value if value is not None and value > 0 and math.isfinite(value) else None


def _tidy3(v: Sequence[float]) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def site_to_ifc(
    site: Site,
    schema: str = "IFC4",
    registry: Registry | None = None,
    openings: Sequence[WallOpening] = (),
) -> Any:
    """The site as an in-memory ``ifcopenshell.file`` (IFC4 or IFC4X3)."""
    key = schema.upper()
    if key not in SCHEMAS:
        raise InputError(
            f"cannot write IFC schema {schema!r}", field="schema", valid=("IFC4", "IFC4X3")
        )
    return _Writer(site, SCHEMAS[key], registry or default_registry(), openings).write()


def write_ifc_site(
    site: Site, path: str | Path, schema: str = "IFC4", openings: Sequence[WallOpening] = ()
) -> Path:
    """Write ``site`` to ``path`` as IFC; returns the path."""
    path = Path(path)
    model = site_to_ifc(site, schema, openings=openings)
    model.write(str(path))
    return path
