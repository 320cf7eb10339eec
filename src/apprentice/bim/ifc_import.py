"""Read a robot-ready site from IFC (IFC4 or IFC4X3) with IfcOpenShell.

What is read
------------
* **Components** are the elements that carry the property set ``RBT_Table9``
  (the paper's Table 9), plus IfcMechanicalFastener / IfcVoidingFeature /
  IfcSurfaceFeature elements without it that are tied to such an element.

  ==============  =========  =====================================================
  property        IFC type   meaning
  ==============  =========  =====================================================
  Family          IfcLabel   ``workpiece`` | ``connection`` | ``processing``
  Layer           IfcLabel   ``target`` | ``material`` (workpieces)
  Type            IfcText    material type (workpieces)
  Pose            IfcText    JSON ``[[x, y, z, roll, pitch, yaw], ...]``: the pose
                             sequence in **metres and radians in WORLD coordinates**
                             (the IFC project's coordinate system, whatever the file's
                             length unit; R = Rz(yaw) Ry(pitch) Rx(roll)). An element
                             with several mapped items may give one sequence per item
                             (``[[[...], ...], [[...], ...]]``).
  Order           IfcInteger construction order (targets)
  Parents         IfcText    the parent workpiece (name or GlobalId)
  Methods         IfcText    the method of a connection / processing instance
  Connection      IfcText    JSON list (or comma-separated) of connection methods
  Processing_M    IfcText    ... of material-processing methods
  Processing_T    IfcText    ... of finishing methods
  Attributes      IfcText    JSON object of free text attributes
  ==============  =========  =====================================================

* **Fasteners** (IfcMechanicalFastener) find their parent through
  IfcRelConnectsWithRealizingElements where present (of the two joined elements:
  the one ``Parents`` names, else the one installed later, else the relating
  element), else through ``Parents``. **Processing** is IfcVoidingFeature (holes,
  cuts; via IfcRelVoidsElement) and IfcSurfaceFeature (finishing; via
  IfcRelAdheresToElement in IFC4X3, IfcRelAggregates in IFC4). Without
  ``Methods`` the method follows the PredefinedType (NAIL -> nailing, SCREW ->
  screwing, HOLE -> drilling, CUTOUT/NOTCH/... -> cutting, surface -> painting).
* **Order** comes from an IfcWorkSchedule's tasks (IfcTask assigned to the
  element by IfcRelAssignsToProduct or IfcRelAssignsToProcess, sequenced by
  IfcRelSequence): an element's order is 1 + the length of the longest chain of
  predecessors of its task. When the elements' ``Order`` values agree with every
  sequence edge they are kept as they are (ties and gaps survive a round trip).
  Without tasks, ``Order`` is used.
* **Poses without ``Pose``** come from the ObjectPlacement (times the mapped
  item's transformation, one workpiece per IfcMappedItem, named ``NAME-k``),
  converted with the file's length unit. Non-uniform or mirrored mapping
  transformations are orthonormalised first: x = Axis1, z = Axis3 made
  orthogonal to x (Gram-Schmidt), y = z x x (right-handed; scale and mirroring
  are dropped).
* **The site** (name, units, tolerances, cell, simulation) comes from the
  property set ``RBT_Site`` on the IfcProject (or on an IfcBuildingElementProxy
  named "robot cell"): JSON text in ``Name``, ``Units``, ``Tolerance``,
  ``MethodTolerances``, ``Cell`` and ``Simulation``. Without it the default
  two-arm + CNC cell of the case studies is used.

Every component element must have an ObjectPlacement. Bad input raises
:class:`~apprentice.errors.InputError` whose ``component`` is the entity as
``#id (GlobalId)`` and whose ``field`` names the attribute or property.

Split by concern
----------------
* :mod:`apprentice.bim.ifc_file` -- opening the file (schema, migration) and naming entities;
* :mod:`apprentice.bim.ifc_geometry` -- units, placements, mapped items, local frames, poses;
* :mod:`apprentice.bim.ifc_discovery` -- property sets, the component elements, operation
  instances, relationships and the construction order;
* :mod:`apprentice.bim.ifc_site_info` -- ``RBT_Site`` (name, units, tolerances, cell, simulation);
* this module -- the site assembly (:func:`site_from_ifc`, :func:`load_ifc_site`) and obstacles.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from apprentice.bim.ifc_discovery import (
    PSET_OBSTACLE,
    PSET_SITE,
    PSET_TABLE9,
    _check_methods,
    _check_placement,
    _class_family,
    _Context,
    _Element,
    _inferred_method,
    _json_value,
    _method_list,
    _placement_poses,
    _poses_for,
    _related_elements,
    _resolve_orders,
    _text,
    read_psets,
)
from apprentice.bim.ifc_file import SUPPORTED_SCHEMAS, entity_label, open_ifc
from apprentice.bim.ifc_geometry import body_items, orthonormal, unit_scale
from apprentice.bim.ifc_site_info import _site_info, default_cell, site_properties
from apprentice.errors import InputError
from apprentice.primitives import HIGH_LEVEL_OPERATIONS, Registry, default_registry
from apprentice.scene.pose import Pose
from apprentice.site.model import FAMILIES, LAYERS, Component, Obstacle, Site

# The names importers use (some are re-exported from the modules they now live in).
__all__ = [
    "PSET_OBSTACLE",
    "PSET_SITE",
    "PSET_TABLE9",
    "SUPPORTED_SCHEMAS",
    "default_cell",
    "entity_label",
    "load_ifc_site",
    "open_ifc",
    "orthonormal",
    "read_psets",
    "site_from_ifc",
    "site_of",
    "site_properties",
    "unit_scale",
]

#: Element classes a robot-ready file's non-component geometry is read from (obstacles).
STRUCTURE_CLASSES: tuple[str, ...] = (
    "IfcBuildingElement",
    "IfcBuiltElement",
    "IfcFurnishingElement",
)


def _check_every_fastener(ctx: _Context, model: Any, components: Mapping[int, Any]) -> None:
    """Every fastener of a robot-ready IFC is an operation instance of the job: one that
    neither carries ``RBT_Table9`` nor joins a component (its property-set relation was
    lost) would silently drop a nail from the job, so it is refused, named."""
    for cls in ("IfcMechanicalFastener", "IfcFastener"):
        for fastener in model.by_type(cls, include_subtypes=False):
            if fastener.id() in components or PSET_OBSTACLE in ctx.psets.get(fastener.id(), {}):
                continue
            ctx.fail(
                f"this fastener carries no {PSET_TABLE9} property set and joins no component, "
                "so the job would go on without it (an IfcRelDefinesByProperties lost?); "
                f"give it {PSET_TABLE9} (Family, Parents, Methods) or an "
                "IfcRelConnectsWithRealizingElements",
                fastener,
                PSET_TABLE9,
            )


def site_from_ifc(model: Any, *, source: str, registry: Registry | None = None) -> Site:
    """Build a :class:`Site` from an opened IFC model (see the module docstring)."""
    registry = registry if registry is not None else default_registry()
    ctx = _Context(source=source, registry=registry, scale=unit_scale(model), model=model)
    ctx.psets = read_psets(model, (PSET_TABLE9, PSET_SITE, PSET_OBSTACLE))
    related = _related_elements(model)

    # 1. which elements are components, and of which family
    elements: list[_Element] = []
    by_entity: dict[int, _Element] = {}
    names: dict[str, _Element] = {}

    def add(entity: Any, props: dict[str, Any]) -> None:
        family_raw = props.get("Family")
        if family_raw is None:
            family = _class_family(entity)
            if family is None:
                ctx.fail("missing", entity, f"{PSET_TABLE9}.Family", FAMILIES)
        else:
            family = str(family_raw).strip().lower()
            if family not in FAMILIES:
                ctx.fail(
                    f"unknown Family {family_raw!r}", entity, f"{PSET_TABLE9}.Family", FAMILIES
                )
        name = (entity[2] or "").strip()  # IfcRoot.Name
        if not name:
            name = f"{entity.is_a()}-{entity.id()}"
        el = _Element(entity, props, family, name, entity_label(entity))
        elements.append(el)
        by_entity[entity.id()] = el

    for entity_id, psets in ctx.psets.items():
        props = psets.get(PSET_TABLE9)
        if props is None or PSET_OBSTACLE in psets:
            continue
        entity = model.by_id(entity_id)
        if not entity.is_a("IfcProduct"):
            ctx.fail("RBT_Table9 belongs on an IfcProduct (an element)", entity, PSET_TABLE9)
        add(entity, props)
    # fasteners / features without the pset that belong to a component
    for entity_id, joined in related.items():
        if entity_id in by_entity:
            continue
        if any(e is not None and e.id() in by_entity for e in joined):
            add(model.by_id(entity_id), {})
    if elements:
        _check_every_fastener(ctx, model, by_entity)
    if not elements:
        raise InputError(
            f"no element carries the property set {PSET_TABLE9}: this IFC is not robot-ready "
            "(derive a robot job from plain framing with `apprentice bim frame`)",
            file=source,
            field=PSET_TABLE9,
        )
    elements.sort(key=lambda el: el.entity.id())

    # 2. poses and names (a multi-item workpiece becomes one component per item)
    expanded: list[tuple[_Element, str, tuple[Pose, ...], int]] = []
    for el in elements:
        _check_placement(ctx, el.entity)
        split = el.family == "workpiece"
        items = len([i for i in body_items(el.entity) if i.is_a("IfcMappedItem")]) if split else 0
        explicit = _poses_for(ctx, el, max(items, 1))
        sequences = explicit if explicit is not None else _placement_poses(ctx, el, split)
        for k, poses in enumerate(sequences):
            name = el.name if len(sequences) == 1 else f"{el.name}-{k + 1}"
            if name in names:
                ctx.fail(f"name {name!r} is also used by {names[name].label}", el.entity, "Name")
            names[name] = el
            expanded.append((el, name, poses, k))

    component_of_entity: dict[int, list[str]] = {}
    for el, name, _poses, _k in expanded:
        component_of_entity.setdefault(el.entity.id(), []).append(name)
    guid_names: dict[str, str] = {}
    for el in elements:
        guid = getattr(el.entity, "GlobalId", None)
        if guid and el.family == "workpiece":
            guid_names[guid] = component_of_entity[el.entity.id()][0]

    # 3. orders
    pset_orders: dict[int, int | None] = {}
    for el in elements:
        raw = el.props.get("Order")
        if raw is None:
            pset_orders[el.entity.id()] = None
            continue
        try:
            if isinstance(raw, bool):
                raise ValueError
            value = int(raw) if not isinstance(raw, str) else int(raw.strip())
            if isinstance(raw, float) and raw != value:
                raise ValueError
        except ValueError:
            ctx.fail(f"expected an integer, got {raw!r}", el.entity, f"{PSET_TABLE9}.Order")
        pset_orders[el.entity.id()] = value
    orders = _resolve_orders(ctx, [el for el in elements if el.family == "workpiece"], pset_orders)

    # 4. parents of instances
    workpiece_names = {n for el, n, _p, _k in expanded if el.family == "workpiece"}

    def parent_of(el: _Element) -> str:
        named = _text(ctx, el, "Parents")
        named_resolved: str | None = None
        if named is not None:
            if named in workpiece_names:
                named_resolved = named
            elif named in guid_names:
                named_resolved = guid_names[named]
        joined = [
            e for e in related.get(el.entity.id(), []) if e is not None and e.id() in by_entity
        ]
        joined_names = [
            component_of_entity[e.id()][0]
            for e in joined
            if by_entity[e.id()].family == "workpiece"
        ]
        if joined_names:
            if named_resolved in joined_names:
                return named_resolved
            if len(joined_names) == 1:
                return joined_names[0]

            # the one installed later; ties: the relating element (listed first)
            def rank(name: str) -> int:
                order = orders.get(names[name].entity.id())
                return order if order is not None else -1

            best = joined_names[0]
            for candidate in joined_names[1:]:
                if rank(candidate) > rank(best):
                    best = candidate
            return best
        if named is None:
            ctx.fail(
                "missing: no IfcRelConnectsWithRealizingElements / IfcRelVoidsElement ties "
                "this instance to a workpiece and RBT_Table9.Parents is empty",
                el.entity,
                f"{PSET_TABLE9}.Parents",
            )
        if named_resolved is None:
            targets = sorted(
                n
                for el2, n, _p, _k in expanded
                if el2.family == "workpiece" and (_text(ctx, el2, "Layer") or "target") == "target"
            )
            valid = targets if len(targets) <= 20 else None
            ctx.fail(f"parent {named!r} does not exist", el.entity, f"{PSET_TABLE9}.Parents", valid)
        return named_resolved

    # 5. components
    components: list[Component] = []
    op_of_family = {
        "connection": ("connection",),
        "processing": ("material_processing", "finishing"),
    }
    for el, name, poses, _k in expanded:
        attributes: dict[str, str] = {}
        raw_attrs = el.props.get("Attributes")
        if raw_attrs is not None:
            data = _json_value(ctx, el.entity, PSET_TABLE9, "Attributes", raw_attrs)
            if not isinstance(data, Mapping) or not all(
                isinstance(k, str) and isinstance(v, str) for k, v in data.items()
            ):
                ctx.fail(
                    "expected a JSON object of text to text", el.entity, f"{PSET_TABLE9}.Attributes"
                )
            attributes = dict(data)
        try:
            if el.family == "workpiece":
                layer = (_text(ctx, el, "Layer") or "target").lower()
                if layer not in LAYERS:
                    ctx.fail(f"unknown Layer {layer!r}", el.entity, f"{PSET_TABLE9}.Layer", LAYERS)
                wp_type = _text(ctx, el, "Type")
                if wp_type is None:
                    ctx.fail(
                        "missing: a workpiece needs a Type (materials are matched by type)",
                        el.entity,
                        f"{PSET_TABLE9}.Type",
                    )
                lists: dict[str, tuple[str, ...]] = {}
                for key, operation in (
                    ("Connection", "connection"),
                    ("Processing_M", "material_processing"),
                    ("Processing_T", "finishing"),
                ):
                    lists[key] = _method_list(ctx, el, key)
                    _check_methods(ctx, el, key, lists[key], (operation,))
                components.append(
                    Component(
                        name=name,
                        family="workpiece",
                        poses=poses,
                        layer=layer,  # type: ignore[arg-type]
                        type=wp_type,
                        order=orders.get(el.entity.id()),
                        connection=lists["Connection"],
                        processing_m=lists["Processing_M"],
                        processing_t=lists["Processing_T"],
                        attributes=MappingProxyType(attributes),
                    )
                )
            else:
                method = _text(ctx, el, "Methods") or _inferred_method(el.entity)
                if method is None:
                    ctx.fail(
                        "missing: name the method (e.g. nailing, drilling)",
                        el.entity,
                        f"{PSET_TABLE9}.Methods",
                        [m.name for m in registry.methods()],
                    )
                _check_methods(ctx, el, "Methods", (method,), op_of_family[el.family])
                components.append(
                    Component(
                        name=name,
                        family=el.family,  # type: ignore[arg-type]
                        poses=poses,
                        order=orders.get(el.entity.id()),
                        parent=parent_of(el),
                        method=method,
                        type=_text(ctx, el, "Type"),
                        attributes=MappingProxyType(attributes),
                    )
                )
        except ValueError as exc:
            ctx.fail(str(exc), el.entity, PSET_TABLE9)

    # workpieces' method lists: infer from their instances when the pset gives none
    instance_methods: dict[str, list[str]] = {}
    for c in components:
        if c.family != "workpiece" and c.parent is not None and c.method is not None:
            bucket = instance_methods.setdefault(c.parent, [])
            if c.method not in bucket:
                bucket.append(c.method)
    fields = {info["field"]: op for op, info in HIGH_LEVEL_OPERATIONS.items()}
    fixed: list[Component] = []
    for c in components:
        if c.family == "workpiece" and c.name in instance_methods:
            el = names[c.name]
            updates: dict[str, tuple[str, ...]] = {}
            for field_name, operation in fields.items():
                if c.methods_of(field_name):
                    continue
                pset_key = {
                    "connection": "Connection",
                    "processing_m": "Processing_M",
                    "processing_t": "Processing_T",
                }[field_name]
                if el.props.get(pset_key) is not None:
                    continue  # given (possibly empty) on purpose
                inferred = tuple(
                    m
                    for m in instance_methods[c.name]
                    if registry.has_method(m) and registry.method(m).operation == operation
                )
                if inferred:
                    updates[field_name] = inferred
            if updates:
                c = Component(
                    name=c.name,
                    family=c.family,
                    poses=c.poses,
                    layer=c.layer,
                    type=c.type,
                    order=c.order,
                    parent=c.parent,
                    method=c.method,
                    connection=updates.get("connection", c.connection),
                    processing_m=updates.get("processing_m", c.processing_m),
                    processing_t=updates.get("processing_t", c.processing_t),
                    attributes=c.attributes,
                )
        fixed.append(c)

    info = _site_info(ctx, Path(source).stem)
    obstacles = _obstacles(ctx, model, set(by_entity))
    site = Site(
        name=info.name,
        obstacles=tuple(obstacles),
        components=tuple(fixed),
        cell=info.cell,
        tolerance=info.tolerance,
        method_tolerances=info.method_tolerances,
        units=info.units,
        simulation=info.simulation,
        source=source,
    )
    _validate(site, registry, names, source)
    return site


def _obstacles(ctx: _Context, model: Any, components: set[int]) -> list[Obstacle]:
    """The file's obstacles: elements with RBT_Obstacle exactly as written, and the other
    elements with geometry that are not components (the frame under the sheathing, the
    plates under the studs, existing structure) as oriented boxes of kind ``structure``."""
    out: list[Obstacle] = []
    seen: set[int] = set(components)
    names: set[str] = set()
    for entity_id, psets in sorted(ctx.psets.items()):
        props = psets.get(PSET_OBSTACLE)
        if props is None:
            continue
        entity = model.by_id(entity_id)
        seen.add(entity_id)
        where = PSET_OBSTACLE
        try:
            pose = Pose.from_sequence(json.loads(str(props.get("Pose", "[0,0,0,0,0,0]"))))
            size = tuple(float(v) for v in json.loads(str(props.get("Size", "[]"))))
            attributes = json.loads(str(props.get("Attributes", "{}")))
            obstacle = Obstacle(
                name=str(entity.Name or f"obstacle-{entity_id}"),
                shape=str(props.get("Shape", "box")),  # type: ignore[arg-type]
                size=size,
                pose=pose,
                kind=str(props.get("Kind", "obstacle")),
                mesh=None if props.get("Mesh") is None else str(props["Mesh"]),
                type=None if props.get("Type") is None else str(props["Type"]),
                attributes=MappingProxyType({str(k): str(v) for k, v in attributes.items()}),
            )
        except (ValueError, TypeError, AttributeError) as exc:
            ctx.fail(f"not a valid obstacle: {exc}", entity, where)
        names.add(obstacle.name)
        out.append(obstacle)
    from apprentice.bim.framing.geometry import element_shapes

    cache: dict[int, np.ndarray] = {}
    for cls in STRUCTURE_CLASSES:
        try:
            candidates = model.by_type(cls)
        except RuntimeError:  # the class is not in this schema
            continue
        for entity in candidates:
            if entity.id() in seen or entity.Representation is None:
                continue
            seen.add(entity.id())
            if any(rel.RelatedObjects for rel in getattr(entity, "IsDecomposedBy", None) or ()):
                continue  # its parts stand for it
            try:
                shapes = element_shapes(entity, ctx.scale, cache)
            except InputError:
                continue  # a neighbour the reader cannot evaluate is no obstacle it can place
            for shape in shapes:
                centre = shape.centre
                rot = tuple(tuple(float(v) for v in row) for row in shape.axes)
                name = f"{entity.is_a()[3:].lower()}-{entity.id()}-{shape.index + 1}"
                if name in names:
                    continue
                names.add(name)
                out.append(
                    Obstacle(
                        name=name,
                        shape="box",
                        size=tuple(float(max(v, 1e-3)) for v in shape.extents),
                        pose=Pose.from_rotation(
                            (float(centre[0]), float(centre[1]), float(centre[2])),
                            rot,  # type: ignore[arg-type]
                        ),
                        kind="structure",
                        type=entity.is_a(),
                        attributes=MappingProxyType({"ifc_source": entity_label(entity)}),
                    )
                )
    return out


def _validate(site: Site, registry: Registry, names: Mapping[str, _Element], source: str) -> None:
    """Run the site-file checks, naming the IFC entity of the offending component."""
    try:
        from apprentice.site.file import validate_site
    except ImportError:  # pragma: no cover - site_file is part of the package
        return
    try:
        validate_site(site, registry)
    except InputError as error:
        component = error.component
        if component is not None and component in names:
            el = names[component]
            raise InputError(
                f"{component!r}: {error.detail}",
                file=source,
                component=el.label,
                field=_ifc_field(error.field),
                valid=error.valid,
            ) from None
        raise error.with_file(source) from None


def _ifc_field(name: str | None) -> str | None:
    mapping = {
        "parent": f"{PSET_TABLE9}.Parents",
        "method": f"{PSET_TABLE9}.Methods",
        "type": f"{PSET_TABLE9}.Type",
        "layer": f"{PSET_TABLE9}.Layer",
        "connection": f"{PSET_TABLE9}.Connection",
        "processing_m": f"{PSET_TABLE9}.Processing_M",
        "processing_t": f"{PSET_TABLE9}.Processing_T",
        "name": "Name",
    }
    if name is None:
        return None
    return mapping.get(name, name)


def load_ifc_site(
    path: str | Path, registry: Registry | None = None, *, notes: list[str] | None = None
) -> Site:
    """Read a robot-ready site from an IFC4 / IFC4X3 (or migrated IFC2X3) file."""
    path = Path(path)
    return site_of(open_ifc(path, notes), path, registry)


def site_of(model: Any, path: str | Path, registry: Registry | None = None) -> Site:
    """:func:`site_from_ifc` of an opened model, a failure explained against its file."""
    path = Path(path)
    try:
        return site_from_ifc(model, source=str(path), registry=registry)
    except (AttributeError, TypeError, ValueError, KeyError, IndexError, RuntimeError) as exc:
        from apprentice.bim.ifc_integrity import explain_ifc_failure

        problem = explain_ifc_failure(path, exc)  # an entity of the wrong type, say
        if problem is None:
            raise
        raise problem from None
