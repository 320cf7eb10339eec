"""Cross-field checks of a site: what one entry can only be judged by against the others.

:func:`validate_site` checks a :class:`~apprentice.site.model.Site` (read from a file or
built in code, e.g. by the IFC importer) against a primitive registry: unique names,
parents and methods, a method instance for every listed method, materials per target
type, the handling robot and the devices each method needs, per-method tolerances and
injected faults. It reads no file and knows no units.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import NoReturn

from apprentice.errors import InputError
from apprentice.primitives import HIGH_LEVEL_OPERATIONS, Registry, default_registry
from apprentice.site.file.schema import _OPERATION_FIELDS
from apprentice.site.model import Component, Site

#: workpiece field -> high-level operation whose methods it lists
_FIELD_OPERATION = {info["field"]: op for op, info in HIGH_LEVEL_OPERATIONS.items()}
#: instance family -> high-level operations its method may belong to
_FAMILY_OPERATIONS = {
    family: tuple(op for op, info in HIGH_LEVEL_OPERATIONS.items() if info["family"] == family)
    for family in ("connection", "processing")
}
_HANDLING_PRIMITIVES = ("Reach", "Grasp", "Release", "Withdraw")
_MAX_LISTED = 20  # longer lists of alternatives (component names) are not spelled out


def _listable(names: Iterable[str]) -> list[str] | None:
    items = list(dict.fromkeys(names))
    return items if len(items) <= _MAX_LISTED else None


# --------------------------------------------------------------------------- semantics
def validate_site(site: Site, registry: Registry | None = None) -> None:
    """Check a site's cross-references against ``registry``; raise InputError at the first.

    Checks device primitives, duplicate names, parents, methods (registered, of
    the right operation, listed by the parent, with at least one instance),
    material counts per type, the handling robot, the devices every method
    needs, per-method tolerances and injected faults. Errors name
    ``site.source`` as the file.
    """
    registry = registry if registry is not None else default_registry()
    source = site.source

    def fail(
        message: str,
        *,
        component: str | None = None,
        field: str | None = None,
        valid: Iterable[str] | None = None,
    ) -> NoReturn:
        raise InputError(message, file=source, component=component, field=field, valid=valid)

    # -- the cell -------------------------------------------------------------------
    executable = [p.name for p in registry.primitives() if p.kind != "reasoning"]
    device_names: set[str] = set()
    for index, device in enumerate(site.cell):
        if device.name in device_names:
            fail(
                f"device name {device.name!r} is used twice",
                component=device.name,
                field=f"cell[{index}].name",
            )
        device_names.add(device.name)
        for primitive in device.primitives:
            if not registry.has_primitive(primitive):
                fail(
                    f"{primitive!r} is not a registered primitive",
                    component=device.name,
                    field=f"cell[{index}].primitives",
                    valid=executable,
                )
            if registry.primitive(primitive).kind == "reasoning":
                fail(
                    f"{primitive!r} is a reasoning primitive; devices execute motion and "
                    "sensing primitives",
                    component=device.name,
                    field=f"cell[{index}].primitives",
                    valid=executable,
                )

    # -- components -----------------------------------------------------------------
    by_name: dict[str, Component] = {}
    for component in site.components:
        if component.name in by_name:
            fail(
                f"name {component.name!r} is used by more than one component",
                component=component.name,
                field="name",
            )
        by_name[component.name] = component
    obstacle_names: set[str] = set()
    for obstacle in site.obstacles:
        if obstacle.name in by_name or obstacle.name in obstacle_names:
            fail(
                f"name {obstacle.name!r} is used by more than one component",
                component=obstacle.name,
                field="name",
            )
        obstacle_names.add(obstacle.name)
    target_names = [c.name for c in site.components if c.is_target]
    registered = [m.name for m in registry.methods()]

    def methods_of(operations: Iterable[str]) -> list[str]:
        wanted = set(operations)
        return [m.name for m in registry.methods() if m.operation in wanted]

    instances: dict[tuple[str, str], int] = {}
    for component in site.components:
        if component.family != "workpiece" and component.parent and component.method:
            key = (component.parent, component.method)
            instances[key] = instances.get(key, 0) + 1

    used_methods: dict[str, str] = {}  # method -> first component that uses it
    # 1. what workpieces list: registered methods of the right operation
    for component in site.components:
        if component.family != "workpiece":
            continue
        name = component.name
        if component.parent is not None and component.parent not in by_name:
            fail(f"{component.parent!r} does not exist", component=name, field="parent")
        for field_name in _OPERATION_FIELDS:
            operation = _FIELD_OPERATION[field_name]
            for method_name in component.methods_of(field_name):
                if not registry.has_method(method_name):
                    fail(
                        f"{method_name!r} is not a registered method",
                        component=name,
                        field=field_name,
                        valid=methods_of([operation]),
                    )
                method = registry.method(method_name)
                if method.operation != operation:
                    fail(
                        f"{method_name!r} is a {method.operation} method; {field_name} lists "
                        f"{operation} methods",
                        component=name,
                        field=field_name,
                        valid=methods_of([operation]),
                    )
    # 2. operation instances: parent, method, and the parent lists the method
    for component in site.components:
        if component.family == "workpiece":
            continue
        name = component.name
        parent_name = component.parent or ""
        method_name = component.method or ""
        parent = by_name.get(parent_name)
        if parent is None:
            fail(
                f"{parent_name!r} does not exist",
                component=name,
                field="parent",
                valid=_listable(target_names),
            )
        if not parent.is_target:
            if parent.family == "workpiece":
                what = f"a {parent.layer} workpiece"
            else:
                what = f"a {parent.family} component"
            fail(
                f"{parent_name!r} is {what}, not a target workpiece",
                component=name,
                field="parent",
                valid=_listable(target_names),
            )
        if not registry.has_method(method_name):
            fail(
                f"{method_name!r} is not a registered method",
                component=name,
                field="method",
                valid=registered,
            )
        method = registry.method(method_name)
        allowed = _FAMILY_OPERATIONS[component.family]
        if method.operation not in allowed:
            fail(
                f"{method_name!r} is a {method.operation} method; a {component.family} "
                f"component needs a {' or '.join(allowed)} method",
                component=name,
                field="method",
                valid=methods_of(allowed),
            )
        listing = HIGH_LEVEL_OPERATIONS[method.operation]["field"]
        if method_name not in parent.methods_of(listing):
            fail(
                f"parent {parent_name!r} does not list {method_name!r} in its {listing}",
                component=name,
                field="method",
                valid=parent.methods_of(listing),
            )
        used_methods.setdefault(method_name, name)

    # 3. every listed method has at least one instance
    for component in site.components:
        if component.family != "workpiece":
            continue
        for field_name in _OPERATION_FIELDS:
            family = HIGH_LEVEL_OPERATIONS[_FIELD_OPERATION[field_name]]["family"]
            for method_name in component.methods_of(field_name):
                if instances.get((component.name, method_name), 0) == 0:
                    fail(
                        f"lists {method_name!r} but no {family} component has parent "
                        f"{component.name!r} and method {method_name!r}",
                        component=component.name,
                        field=field_name,
                    )
                used_methods.setdefault(method_name, component.name)

    # -- materials for every target -------------------------------------------------
    targets_of: dict[str, list[str]] = {}
    materials_of: dict[str, int] = {}
    for component in site.components:
        if component.is_target:
            targets_of.setdefault(component.type or "", []).append(component.name)
        elif component.is_material:
            materials_of[component.type or ""] = materials_of.get(component.type or "", 0) + 1
    for component_type, targets in targets_of.items():
        have = materials_of.get(component_type, 0)
        if have < len(targets):
            fail(
                f"{len(targets)} target(s) of type {component_type!r} but only {have} "
                "material(s) of that type",
                component=targets[0],
                field="type",
            )

    # -- who executes what ----------------------------------------------------------
    handling = [d for d in site.cell if "Grasp" in d.primitives]
    if not handling:
        fail(
            "no device owns Grasp: the cell needs a handling robot with "
            + ", ".join(_HANDLING_PRIMITIVES),
            field="cell",
        )
    robot = handling[0]
    missing = [p for p in _HANDLING_PRIMITIVES if p not in robot.primitives]
    if missing:
        fail(
            f"the handling robot (it owns Grasp) also needs {', '.join(missing)}",
            component=robot.name,
            field=f"cell[{site.cell.index(robot)}].primitives",
        )
    for method_name, user in used_methods.items():
        method = registry.method(method_name)
        needed = tuple(dict.fromkeys(("Reach", *method.motions, "Withdraw")))
        if not any(all(p in d.primitives for p in needed) for d in site.cell):
            fail(
                f"no device owns all of {', '.join(needed)}, which method {method_name!r} "
                f"needs (used by component {user})",
                field="cell",
            )

    # -- tolerances and faults ------------------------------------------------------
    for method_name in site.method_tolerances:
        if not registry.has_method(method_name):
            fail(
                f"{method_name!r} is not a registered method",
                field=f"tolerance.methods.{method_name}",
                valid=registered,
            )
    for index, fault in enumerate(site.simulation.faults):
        where = f"simulation.faults[{index}]"
        if not registry.has_primitive(fault.primitive):
            fail(
                f"{fault.primitive!r} is not a registered primitive",
                field=f"{where}.primitive",
                valid=executable,
            )
        if fault.workpiece is not None and not (
            fault.workpiece in by_name and by_name[fault.workpiece].is_target
        ):
            fail(
                f"{fault.workpiece!r} is not a target workpiece",
                field=f"{where}.workpiece",
                valid=_listable(target_names),
            )
