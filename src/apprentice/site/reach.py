"""Static reach check of a site: every pose a device must go to lies within its reach.

Reach comes from the arm model (:attr:`Device.reach_limit`: an explicit ``reach``,
else the catalogue reach plus the TCP offset), never from the poses themselves. Who
must reach what follows the session's own assignment:

* materials and targets: the handling robot (the first device that owns Grasp),
  every pose of their sequences;
* operation instances: the device that executes their method (the first device
  owning all of the method's motions). Material-preparation instances move with
  the material (:meth:`WorldState.pose_of`): their pose relative to the target is
  composed with each material of the target's type, and the instance is refused
  only when no such material puts it within reach;
* a device's own ``home`` pose.

A device without a reach limit (a machine with no ``reach``) is not checked.
Distances use :func:`math.hypot`, so a pose of ``1e308`` is refused, not overflowed.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

from apprentice.errors import InputError
from apprentice.primitives import HIGH_LEVEL_OPERATIONS, Registry, default_registry
from apprentice.scene.pose import Pose
from apprentice.site.model import Component, Device, Site

__all__ = ["check_reach", "distance"]


def distance(a: Pose, b: Pose) -> float:
    """Euclidean distance of two positions; inf (never OverflowError) for huge values."""
    return math.hypot(a.x - b.x, a.y - b.y, a.z - b.z)


def _limit_text(device: Device) -> str:
    limit = device.reach_limit
    assert limit is not None
    if device.reach is not None:
        return f"its reach of {limit:.3f} m"
    spec = device.spec
    assert spec is not None
    return f"its reach of {limit:.3f} m ({spec.name}: {spec.reach} m + TCP offset)"


def _first_out_of_reach(device: Device, poses: Sequence[Pose]) -> tuple[int, float] | None:
    limit = device.reach_limit
    if limit is None:
        return None
    for index, pose in enumerate(poses):
        d = distance(pose, device.base)
        if not d <= limit:  # also catches nan
            return index, d
    return None


def _format_distance(d: float) -> str:
    return f"{d:.3f} m" if math.isfinite(d) and d < 1e9 else "more than 1e9 m"


def check_reach(site: Site, registry: Registry | None = None) -> None:
    """Raise :class:`InputError` for the first pose a device must reach but cannot."""
    registry = registry if registry is not None else default_registry()
    source = site.source

    for index, device in enumerate(site.cell):
        if device.home is None:
            continue
        found = _first_out_of_reach(device, (device.home,))
        if found is not None:
            raise InputError(
                f"home is {_format_distance(found[1])} from the base, beyond "
                + _limit_text(device),
                file=source,
                component=device.name,
                field=f"cell[{index}].home",
            )

    handlers = site.devices_with("Grasp")
    if handlers:
        handler = handlers[0]
        for component in site.components:
            if component.family != "workpiece":
                continue
            _check_component(source, handler, component, component.poses, "pose")

    tool_device: dict[str, Device | None] = {}
    for component in site.components:
        if component.family == "workpiece" or component.method is None:
            continue
        if not registry.has_method(component.method):
            continue
        method = registry.method(component.method)
        if method.name not in tool_device:
            tool_device[method.name] = next(
                (d for d in site.cell if all(m in d.primitives for m in method.motions)), None
            )
        tool = tool_device[method.name]
        if tool is None or tool.reach_limit is None:
            continue
        moves = (
            component.family == "processing"
            and HIGH_LEVEL_OPERATIONS[method.operation]["field"] == "processing_m"
        )
        if not moves:
            _check_component(source, tool, component, component.poses, "pose")
            continue
        _check_on_material(site, source, tool, component)


def _check_component(
    source: str, device: Device, component: Component, poses: Sequence[Pose], field: str
) -> None:
    found = _first_out_of_reach(device, poses)
    if found is None:
        return
    index, d = found
    where = field if len(component.poses) == 1 else f"{field}[{index}]"
    raise InputError(
        f"{_format_distance(d)} from the base of {device.name}, beyond " + _limit_text(device),
        file=source,
        component=component.name,
        field=where,
    )


def _check_on_material(site: Site, source: str, device: Device, component: Component) -> None:
    """A material-preparation instance: reachable on at least one candidate material."""
    parent = site.by_name.get(component.parent or "")
    if parent is None:
        return
    candidates = [m for m in site.materials if m.type == parent.type]
    if not candidates:
        return
    best: tuple[int, float] | None = None
    for material in candidates:
        try:
            moved = [material.pose.compose(p.relative_to(parent.pose)) for p in component.poses]
        except (ValueError, OverflowError):  # non-finite after composing huge poses
            found: tuple[int, float] | None = (0, math.inf)
        else:
            found = _first_out_of_reach(device, moved)
        if found is None:
            return
        if best is None or found[1] < best[1]:
            best = found
    assert best is not None
    index, d = best
    where = "pose" if len(component.poses) == 1 else f"pose[{index}]"
    raise InputError(
        f"{component.method} moves with the material: on the nearest material of type "
        f"{parent.type!r} it is {_format_distance(d)} from the base of {device.name}, beyond "
        + _limit_text(device),
        file=source,
        component=component.name,
        field=where,
    )


def check_sites_runnable(sites: Iterable[Site]) -> None:
    """Every pose of every site within the reach of the device that must go there.

    Reach is a property of running a job on its cell, not of a well-formed file (an
    IFC round trip of any pose is fine), so the commands that run jobs (simulate,
    replay, serve, resume) and ``bim validate`` check it, before any KB is opened.
    """
    for site in sites:
        check_reach(site)
