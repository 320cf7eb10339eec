"""The site's own properties in IFC: ``RBT_Site`` (name, units, tolerances, cell,
simulation) as JSON text, written by :func:`site_properties` and read back by
:func:`_site_info`, and the default cell of the case studies.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from apprentice.bim.ifc_discovery import PSET_SITE, _Context, _json_value, _pose_from_json
from apprentice.bim.ifc_geometry import length_unit_name
from apprentice.scene.at import DEFAULT_TOLERANCE, Tolerance
from apprentice.scene.pose import Pose
from apprentice.site.model import Device, Fault, Noise, Simulation, Site, Units

ROBOT_CELL_PROXY = "robot cell"


# --------------------------------------------------------------------------- JSON <-> model
def _pose_list(pose: Pose) -> list[float]:
    return [pose.x, pose.y, pose.z, pose.roll, pose.pitch, pose.yaw]


def device_to_json(device: Device) -> dict[str, Any]:
    return {
        "name": device.name,
        "kind": device.kind,
        "primitives": list(device.primitives),
        "base": _pose_list(device.base),
        "home": None if device.home is None else _pose_list(device.home),
        "tcp_offset": _pose_list(device.tcp_offset),
        "reach": device.reach,
        "withdraw_distance": device.withdraw_distance,
        "end_effectors": list(device.end_effectors),
        "model": device.model,
    }


def _tolerance_to_json(tolerance: Tolerance) -> dict[str, float]:
    return {"position": tolerance.position, "orientation": tolerance.orientation}


def site_properties(site: Site) -> dict[str, str]:
    """The ``RBT_Site`` properties of a site (JSON text, metres and radians)."""
    simulation = site.simulation
    return {
        "Name": site.name,
        "Units": json.dumps({"length": site.units.length, "angle": site.units.angle}),
        "Tolerance": json.dumps(_tolerance_to_json(site.tolerance)),
        "MethodTolerances": json.dumps(
            {k: _tolerance_to_json(v) for k, v in site.method_tolerances.items()}
        ),
        "Cell": json.dumps([device_to_json(d) for d in site.cell]),
        "Simulation": json.dumps(
            {
                "faults": [
                    {
                        "primitive": f.primitive,
                        "workpiece": f.workpiece,
                        "times": f.times,
                        "kind": f.kind,
                        "offset": f.offset,
                    }
                    for f in simulation.faults
                ],
                "noise": {
                    "position": simulation.noise.position,
                    "orientation": simulation.noise.orientation,
                },
                "seed": simulation.seed,
            }
        ),
    }


def default_cell() -> tuple[Device, ...]:
    """The case studies' cell: a handling arm, a tool arm and a CNC saw (interfaces.md)."""
    return (
        Device("handling-arm", "arm", ("Reach", "Grasp", "Release", "Withdraw")),
        Device("tool-arm", "arm", ("Reach", "Withdraw", "Nail", "Screw", "Drill")),
        Device("cnc", "machine", ("Reach", "Withdraw", "Cut")),
    )


def _tolerance_from_json(ctx: _Context, entity: Any, where: str, value: Any) -> Tolerance:
    if not isinstance(value, Mapping):
        ctx.fail("expected {position, orientation}", entity, where)
    try:
        return Tolerance(
            float(value.get("position", DEFAULT_TOLERANCE.position)),
            float(value.get("orientation", DEFAULT_TOLERANCE.orientation)),
        )
    except (TypeError, ValueError) as exc:
        ctx.fail(str(exc), entity, where)


def _device_from_json(ctx: _Context, entity: Any, where: str, value: Any) -> Device:
    if not isinstance(value, Mapping):
        ctx.fail("expected a device mapping", entity, where)
    try:
        home = value.get("home")
        return Device(
            name=str(value["name"]),
            kind=value["kind"],
            primitives=tuple(value["primitives"]),
            base=_pose_from_json(ctx, entity, f"{where}.base", value.get("base", [0.0] * 6)),
            home=None if home is None else _pose_from_json(ctx, entity, f"{where}.home", home),
            tcp_offset=_pose_from_json(
                ctx, entity, f"{where}.tcp_offset", value.get("tcp_offset", [0.0] * 6)
            ),
            reach=None if value.get("reach") is None else float(value["reach"]),
            withdraw_distance=float(value.get("withdraw_distance", 0.1)),
            end_effectors=tuple(value.get("end_effectors") or ()),
            model=value.get("model"),
        )
    except KeyError as exc:
        ctx.fail(f"missing key {exc.args[0]!r}", entity, where)
    except (TypeError, ValueError) as exc:
        ctx.fail(str(exc), entity, where)


def _simulation_from_json(ctx: _Context, entity: Any, where: str, value: Any) -> Simulation:
    if not isinstance(value, Mapping):
        ctx.fail("expected {faults, noise, seed}", entity, where)
    try:
        faults = tuple(
            Fault(
                primitive=str(f["primitive"]),
                workpiece=f.get("workpiece"),
                times=int(f.get("times", 1)),
                kind=f.get("kind"),
                offset=float(f.get("offset", 0.02)),
            )
            for f in value.get("faults") or ()
        )
        noise_raw = value.get("noise") or {}
        noise = Noise(
            float(noise_raw.get("position", 0.0)), float(noise_raw.get("orientation", 0.0))
        )
        return Simulation(faults=faults, noise=noise, seed=int(value.get("seed", 0)))
    except (KeyError, TypeError, ValueError) as exc:
        ctx.fail(f"bad simulation ({exc})", entity, where)


@dataclass
class _SiteInfo:
    name: str
    units: Units
    tolerance: Tolerance
    method_tolerances: Mapping[str, Tolerance]
    cell: tuple[Device, ...]
    simulation: Simulation


def _site_info(ctx: _Context, fallback_name: str) -> _SiteInfo:
    model = ctx.model
    holder = None
    projects = model.by_type("IfcProject")
    candidates = list(projects)
    candidates += [
        p
        for p in model.by_type("IfcBuildingElementProxy")
        if (p.Name or "").strip().lower() == ROBOT_CELL_PROXY
    ]
    props: dict[str, Any] = {}
    for candidate in candidates:
        found = ctx.psets.get(candidate.id(), {}).get(PSET_SITE)
        if found is not None:
            holder, props = candidate, found
            break
    name = fallback_name
    if projects and projects[0].Name:
        name = str(projects[0].Name)
    units = Units(length_unit_name(ctx.scale), "rad")
    tolerance = DEFAULT_TOLERANCE
    method_tolerances: dict[str, Tolerance] = {}
    cell = default_cell()
    simulation = Simulation()
    if holder is None:
        return _SiteInfo(name, units, tolerance, MappingProxyType({}), cell, simulation)

    def get(key: str) -> Any:
        raw = props.get(key)
        return None if raw is None else _json_value(ctx, holder, PSET_SITE, key, raw)

    if isinstance(props.get("Name"), str) and props["Name"].strip():
        name = props["Name"]
    raw_units = get("Units")
    if raw_units is not None:
        try:
            units = Units(str(raw_units.get("length", "m")), str(raw_units.get("angle", "rad")))
        except (AttributeError, ValueError) as exc:
            ctx.fail(str(exc), holder, f"{PSET_SITE}.Units")
    raw_tol = get("Tolerance")
    if raw_tol is not None:
        tolerance = _tolerance_from_json(ctx, holder, f"{PSET_SITE}.Tolerance", raw_tol)
    raw_mt = get("MethodTolerances")
    if raw_mt is not None:
        if not isinstance(raw_mt, Mapping):
            ctx.fail(
                "expected {method: {position, orientation}}",
                holder,
                f"{PSET_SITE}.MethodTolerances",
            )
        for method, entry in raw_mt.items():
            method_tolerances[str(method)] = _tolerance_from_json(
                ctx, holder, f"{PSET_SITE}.MethodTolerances.{method}", entry
            )
    raw_cell = get("Cell")
    if raw_cell is not None:
        if not isinstance(raw_cell, list) or not raw_cell:
            ctx.fail("expected a non-empty list of devices", holder, f"{PSET_SITE}.Cell")
        cell = tuple(
            _device_from_json(ctx, holder, f"{PSET_SITE}.Cell[{i}]", d)
            for i, d in enumerate(raw_cell)
        )
    raw_sim = get("Simulation")
    if raw_sim is not None:
        simulation = _simulation_from_json(ctx, holder, f"{PSET_SITE}.Simulation", raw_sim)
    return _SiteInfo(name, units, tolerance, MappingProxyType(method_tolerances), cell, simulation)
