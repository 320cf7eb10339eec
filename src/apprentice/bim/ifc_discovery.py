"""Discovery in a robot-ready IFC: the property sets (``RBT_Table9`` and the others),
the reading context errors go through, the elements that are components and their
properties, the methods of operation instances (fasteners, voiding and surface
features), the relationships tying them to workpieces, and the construction order
from the task schedule.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, NoReturn

import numpy as np

from apprentice.bim.ifc_file import entity_label
from apprentice.bim.ifc_geometry import element_item_matrices, matrix_to_pose, placement_matrix
from apprentice.errors import InputError
from apprentice.primitives import Registry
from apprentice.scene.pose import Pose

PSET_TABLE9 = "RBT_Table9"
PSET_SITE = "RBT_Site"
PSET_OBSTACLE = "RBT_Obstacle"

#: IfcMechanicalFastener PredefinedType -> connection method
FASTENER_METHODS: dict[str, str] = {"NAIL": "nailing", "SCREW": "screwing", "STAPLE": "nailing"}
#: IfcVoidingFeature PredefinedType -> material-processing method
VOIDING_METHODS: dict[str, str] = {
    "HOLE": "drilling",
    "CUTOUT": "cutting",
    "NOTCH": "cutting",
    "MITER": "cutting",
    "CHAMFER": "cutting",
    "EDGE": "cutting",
}
SURFACE_METHOD = "painting"


# --------------------------------------------------------------------------- psets
def read_psets(model: Any, names: Iterable[str]) -> dict[int, dict[str, dict[str, Any]]]:
    """{entity id: {pset name: {property: value}}} for the named property sets, in one pass.

    Attributes are read by position (IfcRelDefinesByProperties: 4 RelatedObjects,
    5 RelatingPropertyDefinition; IfcPropertySet: 2 Name, 4 HasProperties;
    IfcPropertySingleValue: 0 Name, 2 NominalValue), faster than by name.
    """
    wanted = set(names)
    out: dict[int, dict[str, dict[str, Any]]] = {}
    for rel in model.by_type("IfcRelDefinesByProperties"):
        pset = rel.get_argument(5)
        if pset is None or not pset.is_a("IfcPropertySet"):
            continue
        pset_name = pset.get_argument(2)
        if pset_name not in wanted:
            continue
        props: dict[str, Any] = {}
        for prop in pset.get_argument(4) or ():
            if prop.is_a("IfcPropertySingleValue"):
                value = prop.get_argument(2)
                props[prop.get_argument(0)] = None if value is None else value.get_argument(0)
        for obj in rel.get_argument(4):
            out.setdefault(obj.id(), {}).setdefault(pset_name, {}).update(props)
    return out


# --------------------------------------------------------------------------- context
@dataclass
class _Context:
    source: str
    registry: Registry
    scale: float
    model: Any
    psets: dict[int, dict[str, dict[str, Any]]] = field(default_factory=dict)

    def fail(
        self, message: str, entity: Any, prop: str, valid: Iterable[str] | None = None
    ) -> NoReturn:
        raise InputError(
            message,
            file=self.source,
            component=entity_label(entity) if entity is not None else None,
            field=prop,
            valid=valid,
        )


def _json_value(ctx: _Context, entity: Any, pset: str, key: str, text: Any) -> Any:
    if not isinstance(text, str):
        ctx.fail(f"expected JSON text, got {text!r}", entity, f"{pset}.{key}")
    try:
        return json.loads(text)
    except (ValueError, RecursionError) as exc:  # JSONDecodeError, 5,000-digit integers
        reason = getattr(exc, "msg", None) or str(exc).split(":")[0] or "nested too deeply"
        ctx.fail(f"not valid JSON ({reason})", entity, f"{pset}.{key}")


def _pose_from_json(ctx: _Context, entity: Any, where: str, value: Any) -> Pose:
    if not isinstance(value, list) or len(value) != 6:
        ctx.fail("expected a pose [x, y, z, roll, pitch, yaw]", entity, where)
    try:
        pose = Pose(*value)  # checks: numbers (not booleans), finite
    except (TypeError, ValueError) as exc:
        ctx.fail(f"pose values must be finite numbers ({exc})", entity, where)
    if all(type(v) is float for v in value):
        return pose
    return Pose(*(float(v) for v in value))


# --------------------------------------------------------------------------- components
@dataclass
class _Element:
    entity: Any
    props: dict[str, Any]
    family: str
    name: str
    label: str


def _text(ctx: _Context, el: _Element, key: str) -> str | None:
    value = el.props.get(key)
    if value is None:
        return None
    if not isinstance(value, str):
        value = str(value)
    value = value.strip()
    return value or None


def _method_list(ctx: _Context, el: _Element, key: str) -> tuple[str, ...]:
    value = el.props.get(key)
    if value is None:
        return ()
    if not isinstance(value, str):
        ctx.fail(f"expected text, got {value!r}", el.entity, f"{PSET_TABLE9}.{key}")
    text = value.strip()
    if not text:
        return ()
    if text.startswith("["):
        data = _json_value(ctx, el.entity, PSET_TABLE9, key, text)
        if not isinstance(data, list) or not all(isinstance(v, str) for v in data):
            ctx.fail("expected a JSON list of method names", el.entity, f"{PSET_TABLE9}.{key}")
        items = [v.strip() for v in data]
    else:
        items = [v.strip() for v in text.split(",")]
    return tuple(v for v in items if v)


def _check_methods(
    ctx: _Context, el: _Element, key: str, methods: Sequence[str], operations: Sequence[str]
) -> None:
    valid = [m.name for m in ctx.registry.methods() if m.operation in operations]
    for method in methods:
        if (
            not ctx.registry.has_method(method)
            or ctx.registry.method(method).operation not in operations
        ):
            ctx.fail(
                f"unknown {'/'.join(operations)} method {method!r}",
                el.entity,
                f"{PSET_TABLE9}.{key}",
                valid,
            )


def _poses_for(ctx: _Context, el: _Element, items: int) -> list[tuple[Pose, ...]] | None:
    raw = el.props.get("Pose")
    if raw is None:
        return None
    where = f"{PSET_TABLE9}.Pose"
    data = _json_value(ctx, el.entity, PSET_TABLE9, "Pose", raw)
    if not isinstance(data, list) or not data:
        ctx.fail(
            "expected a JSON list of poses [[x, y, z, roll, pitch, yaw], ...]", el.entity, where
        )
    depth = 0
    probe: Any = data
    while isinstance(probe, list) and probe:
        depth += 1
        probe = probe[0]
    if depth == 1:  # a single flat pose
        data, depth = [data], 2
    if depth == 2:
        sequences = [data]
    elif depth == 3:
        sequences = data
    else:
        ctx.fail("expected [[x, y, z, roll, pitch, yaw], ...]", el.entity, where)
    if len(sequences) != items:
        ctx.fail(
            f"the element has {items} mapped items but Pose gives {len(sequences)} pose "
            "sequence(s); give one sequence per item",
            el.entity,
            where,
        )
    out: list[tuple[Pose, ...]] = []
    for k, sequence in enumerate(sequences):
        if not isinstance(sequence, list) or not sequence:
            ctx.fail(f"pose sequence {k} is empty", el.entity, where)
        out.append(tuple(_pose_from_json(ctx, el.entity, f"{where}[{k}]", p) for p in sequence))
    return out


def _check_placement(ctx: _Context, entity: Any) -> None:
    placement = entity[5]  # IfcProduct.ObjectPlacement
    if placement is None:
        ctx.fail("missing: every component needs an IfcLocalPlacement", entity, "ObjectPlacement")
    if not placement.is_a("IfcLocalPlacement"):
        ctx.fail(
            f"{placement.is_a()} is not supported",
            entity,
            "ObjectPlacement",
            ("IfcLocalPlacement",),
        )


def _placement_poses(ctx: _Context, el: _Element, split_items: bool) -> list[tuple[Pose, ...]]:
    base = placement_matrix(el.entity, source=ctx.source)
    matrices = element_item_matrices(el.entity) if split_items else [np.eye(4)]
    out: list[tuple[Pose, ...]] = []
    for m in matrices:
        try:
            out.append((matrix_to_pose(base @ m, ctx.scale),))
        except ValueError as exc:
            ctx.fail(f"cannot make a pose of the placement ({exc})", el.entity, "ObjectPlacement")
    return out


def _inferred_method(entity: Any) -> str | None:
    predefined = getattr(entity, "PredefinedType", None)
    object_type = (getattr(entity, "ObjectType", None) or "").strip() or None
    if predefined == "USERDEFINED":
        return object_type
    if entity.is_a("IfcMechanicalFastener"):
        return FASTENER_METHODS.get(predefined or "")
    if entity.is_a("IfcVoidingFeature"):
        return VOIDING_METHODS.get(predefined or "")
    if entity.is_a("IfcSurfaceFeature"):
        return SURFACE_METHOD
    return None


def _class_family(entity: Any) -> str | None:
    if entity.is_a("IfcMechanicalFastener"):
        return "connection"
    if entity.is_a("IfcVoidingFeature") or entity.is_a("IfcSurfaceFeature"):
        return "processing"
    return None


def _related_elements(model: Any) -> dict[int, list[Any]]:
    """{fastener / feature id: [elements it joins or belongs to]} from the relationships."""
    related: dict[int, list[Any]] = {}
    for rel in model.by_type("IfcRelConnectsWithRealizingElements"):
        pair = [e for e in (rel.RelatingElement, rel.RelatedElement) if e is not None]
        for fastener in rel.RealizingElements or ():
            bucket = related.setdefault(fastener.id(), [])
            bucket.extend(e for e in pair if e not in bucket)
    for rel in model.by_type("IfcRelVoidsElement"):
        opening = rel.RelatedOpeningElement
        if opening is not None and opening.is_a("IfcVoidingFeature"):
            related.setdefault(opening.id(), []).append(rel.RelatingBuildingElement)
    adheres = "IfcRelAdheresToElement"
    try:
        adhering = model.by_type(adheres)
    except RuntimeError:
        adhering = []
    for rel in adhering:
        for feature in rel.RelatedSurfaceFeatures or ():
            related.setdefault(feature.id(), []).append(rel.RelatingElement)
    for rel in model.by_type("IfcRelAggregates"):
        for part in rel.RelatedObjects or ():
            if part.is_a("IfcSurfaceFeature"):
                related.setdefault(part.id(), []).append(rel.RelatingObject)
    return related


def _task_orders(ctx: _Context) -> dict[int, int]:
    """{element id: 1 + longest chain of predecessor tasks} from IfcTask / IfcRelSequence."""
    model = ctx.model
    tasks = list(model.by_type("IfcTask"))
    if not tasks:
        return {}
    products: dict[int, list[Any]] = {}
    for rel in model.by_type("IfcRelAssignsToProduct"):
        product = rel.RelatingProduct
        for obj in rel.RelatedObjects or ():
            if obj.is_a("IfcTask"):
                products.setdefault(obj.id(), []).append(product)
    for rel in model.by_type("IfcRelAssignsToProcess"):
        process = rel.RelatingProcess
        if process is not None and process.is_a("IfcTask"):
            for obj in rel.RelatedObjects or ():
                if obj.is_a("IfcProduct"):
                    products.setdefault(process.id(), []).append(obj)
    preds: dict[int, list[int]] = {t.id(): [] for t in tasks}
    succs: dict[int, list[int]] = {t.id(): [] for t in tasks}
    for rel in model.by_type("IfcRelSequence"):
        a, b = rel.RelatingProcess, rel.RelatedProcess
        if a is None or b is None or a.id() not in preds or b.id() not in preds:
            continue
        preds[b.id()].append(a.id())
        succs[a.id()].append(b.id())
    # Kahn's algorithm with longest-path levels
    level = {t: 0 for t in preds}
    remaining = {t: len(p) for t, p in preds.items()}
    ready = [t for t, n in remaining.items() if n == 0]
    seen = 0
    while ready:
        t = ready.pop()
        seen += 1
        for s in succs[t]:
            level[s] = max(level[s], level[t] + 1)
            remaining[s] -= 1
            if remaining[s] == 0:
                ready.append(s)
    if seen != len(preds):
        cyclic = next(t for t, n in remaining.items() if n > 0)
        ctx.fail("the task sequence has a cycle", model.by_id(cyclic), "IfcRelSequence")
    out: dict[int, int] = {}
    for task_id, elements in products.items():
        for element in elements:
            out[element.id()] = level[task_id] + 1
    return out


def _resolve_orders(
    ctx: _Context, elements: list[_Element], pset_orders: dict[int, int | None]
) -> dict[int, int | None]:
    """Orders from the task sequence, keeping the pset's values when they agree with it."""
    task_orders = _task_orders(ctx)
    if not task_orders:
        return pset_orders
    scheduled = [el.entity.id() for el in elements if el.entity.id() in task_orders]
    consistent = all(pset_orders.get(i) is not None for i in scheduled)
    if consistent:
        by_level: dict[int, list[int]] = {}
        for i in scheduled:
            order = pset_orders[i]
            assert order is not None
            by_level.setdefault(task_orders[i], []).append(order)
        levels = sorted(by_level)
        consistent = all(max(by_level[a]) < min(by_level[b]) for a, b in itertools.pairwise(levels))
    out = dict(pset_orders)
    if not consistent:
        for i in scheduled:
            out[i] = task_orders[i]
    return out
