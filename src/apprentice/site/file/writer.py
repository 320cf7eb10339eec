"""Writing a site file: Site -> a site-file mapping -> YAML or JSON text.

:func:`site_to_mapping` converts lengths and angles back into the chosen units (leaving
out what is at its default); :func:`write_site` writes the mapping as YAML through
PyYAML's dumper or, for sites over :data:`LARGE_SITE` components, the direct emitter
(:func:`_yaml_text`), or as JSON with poses on one line.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import yaml

from apprentice.errors import InputError
from apprentice.scene.at import DEFAULT_TOLERANCE, Tolerance
from apprentice.scene.pose import Pose
from apprentice.site.file.schema import (
    _DEFAULT_FAULT_OFFSET,
    _DEFAULT_WITHDRAW,
    _IDENTITY,
    _OPERATION_FIELDS,
)
from apprentice.site.model import (
    OBSTACLE_FAMILY,
    Component,
    Device,
    Noise,
    Obstacle,
    Simulation,
    Site,
    Units,
)


def _tidy(value: float, scale: float = 1.0) -> float:
    """The shortest decimal that reads back (times ``scale``, as the loader does) as exactly
    ``value``: drops unit-conversion noise (900.0000000000001 mm -> 900) without drift."""
    scaled = value / scale
    for digits in (15, 16, 17):
        candidate = float(f"{scaled:.{digits}g}")
        if candidate * scale == value:
            return candidate + 0.0  # + 0.0 turns -0.0 into 0.0
    return scaled + 0.0


class _Writer:
    def __init__(self, units: Units) -> None:
        self.ls = units.length_scale
        self.ang = units.angle_scale

    def length(self, value: float) -> float:
        return _tidy(value, self.ls)

    def angle(self, value: float) -> float:
        return _tidy(value, self.ang)

    def pose(self, pose: Pose) -> list[float]:
        return [
            self.length(pose.x),
            self.length(pose.y),
            self.length(pose.z),
            self.angle(pose.roll),
            self.angle(pose.pitch),
            self.angle(pose.yaw),
        ]

    def tolerance(self, tolerance: Tolerance) -> dict[str, Any]:
        return {
            "position": self.length(tolerance.position),
            "orientation": self.angle(tolerance.orientation),
        }

    def device(self, device: Device) -> dict[str, Any]:
        out: dict[str, Any] = {"name": device.name, "kind": device.kind}
        if device.model is not None:
            out["model"] = device.model
        out["primitives"] = list(device.primitives)
        if device.base != _IDENTITY:
            out["base"] = self.pose(device.base)
        if device.home is not None:
            out["home"] = self.pose(device.home)
        if device.tcp_offset != _IDENTITY:
            out["tcp_offset"] = self.pose(device.tcp_offset)
        if device.reach is not None:
            out["reach"] = self.length(device.reach)
        if device.withdraw_distance != _DEFAULT_WITHDRAW:
            out["withdraw_distance"] = self.length(device.withdraw_distance)
        if device.end_effectors:
            out["end_effectors"] = list(device.end_effectors)
        if device.ros2 is not None:
            ros2 = device.ros2
            entry: dict[str, Any] = {}
            if ros2.trajectory_topic is not None:
                entry["trajectory_topic"] = ros2.trajectory_topic
            if ros2.joint_names:
                entry["joint_names"] = list(ros2.joint_names)
            if ros2.services:
                entry["services"] = dict(ros2.services)
            for key in ("goal_tolerance", "goal_time"):
                if getattr(ros2, key) is not None:
                    entry[key] = getattr(ros2, key)
            if ros2.tools:
                entry["tools"] = {
                    action: {
                        tool.kind: tool.name,
                        **({"index": tool.index, "size": tool.size} if tool.kind == "gpio" else {}),
                    }
                    for action, tool in ros2.tools.items()
                }
            for key in ("joint_offsets", "joint_signs"):
                if getattr(ros2, key):
                    entry[key] = list(getattr(ros2, key))
            out["ros2"] = entry
        return out

    def component(self, component: Component) -> dict[str, Any]:
        out: dict[str, Any] = {"name": component.name, "family": component.family}
        if component.layer is not None:
            out["layer"] = component.layer
        if component.type is not None:
            out["type"] = component.type
        if component.order is not None:
            out["order"] = component.order
        if component.parent is not None:
            out["parent"] = component.parent
        if component.method is not None:
            out["method"] = component.method
        for key in _OPERATION_FIELDS:
            if component.methods_of(key):
                out[key] = list(component.methods_of(key))
        out["pose"] = [self.pose(p) for p in component.poses]
        if component.attributes:
            out["attributes"] = dict(component.attributes)
        return out

    def obstacle(self, obstacle: Obstacle) -> dict[str, Any]:
        out: dict[str, Any] = {"name": obstacle.name, "family": OBSTACLE_FAMILY}
        if obstacle.kind != "obstacle":
            out["kind"] = obstacle.kind
        if obstacle.type is not None:
            out["type"] = obstacle.type
        if obstacle.shape == "mesh":
            shape: dict[str, Any] = {"mesh": obstacle.mesh}
            if obstacle.size[0] != 1.0:
                shape["scale"] = obstacle.size[0]
        else:
            shape = {obstacle.shape: [self.length(v) for v in obstacle.size]}
        out["shape"] = shape
        out["pose"] = self.pose(obstacle.pose)
        if obstacle.attributes:
            out["attributes"] = dict(obstacle.attributes)
        return out

    def simulation(self, simulation: Simulation) -> dict[str, Any]:
        out: dict[str, Any] = {}
        if simulation.faults:
            faults: list[dict[str, Any]] = []
            for fault in simulation.faults:
                entry: dict[str, Any] = {"primitive": fault.primitive}
                if fault.workpiece is not None:
                    entry["workpiece"] = fault.workpiece
                if fault.times != 1:
                    entry["times"] = fault.times
                if fault.kind is not None:
                    entry["kind"] = fault.kind
                if fault.offset != _DEFAULT_FAULT_OFFSET:
                    entry["offset"] = self.length(fault.offset)
                faults.append(entry)
            out["faults"] = faults
        if simulation.noise != Noise():
            noise: dict[str, Any] = {}
            if simulation.noise.position:
                noise["position"] = self.length(simulation.noise.position)
            if simulation.noise.orientation:
                noise["orientation"] = self.angle(simulation.noise.orientation)
            out["noise"] = noise
        if simulation.seed:
            out["seed"] = simulation.seed
        return out


def site_to_mapping(site: Site, *, units: Units | None = None) -> dict[str, Any]:
    """The site as a site-file mapping, lengths and angles in ``units`` (default: the file's).

    Optional fields that are empty or at their default are left out.
    """
    units = units if units is not None else site.units
    writer = _Writer(units)
    out: dict[str, Any] = {
        "name": site.name,
        "units": {"length": units.length, "angle": units.angle},
    }
    if site.tolerance != DEFAULT_TOLERANCE or site.method_tolerances:
        tolerance = writer.tolerance(site.tolerance)
        if site.method_tolerances:
            tolerance["methods"] = {
                name: writer.tolerance(tol) for name, tol in site.method_tolerances.items()
            }
        out["tolerance"] = tolerance
    out["cell"] = [writer.device(d) for d in site.cell]
    out["components"] = [writer.component(c) for c in site.components]
    out["components"] += [writer.obstacle(o) for o in site.obstacles]
    simulation = writer.simulation(site.simulation)
    if simulation:
        out["simulation"] = simulation
    return out


class _FlowMap(dict[str, Any]):
    """A mapping written on one line."""


class _Dumper(yaml.SafeDumper):
    def increase_indent(self, flow: bool = False, indentless: bool = False) -> None:
        super().increase_indent(flow, False)  # indent block sequences under their key


def _represent_list(dumper: yaml.SafeDumper, data: list[Any]) -> yaml.Node:
    flow = all(not isinstance(item, dict | list) for item in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)


def _represent_flow_map(dumper: yaml.SafeDumper, data: _FlowMap) -> yaml.Node:
    return dumper.represent_mapping("tag:yaml.org,2002:map", dict(data), flow_style=True)


_Dumper.add_representer(list, _represent_list)
_Dumper.add_representer(_FlowMap, _represent_flow_map)

#: Sites with more components than this are written by :func:`_yaml_text` (the same
#: data, block sequences not indented under their key, no line folding). PyYAML's
#: representer walks every value in Python even in front of libyaml's C emitter: 7.5 s
#: of a framed house's 8.2 s write (23,000 components, 830,000 values).
LARGE_SITE = 2000

#: Plain scalars that need no quotes anywhere, block or flow: a letter, ``_`` or ``/``
#: first, then only characters YAML gives no meaning to there (no ``:``, ``#``, ``,``,
#: brackets or quotes), no trailing space. What does not match is double-quoted.
_PLAIN = re.compile(r"[A-Za-z_/](?:[A-Za-z0-9_./()+\-]| (?=[^ ]))*\Z")
#: Words YAML 1.1 (PyYAML's resolver) reads as booleans or null, not strings.
_YAML11_WORDS = frozenset(
    f(w)
    for w in ("y", "yes", "n", "no", "true", "false", "on", "off", "null")
    for f in (str.lower, str.capitalize, str.upper)
)
#: Characters a YAML reader refuses or reads as line breaks inside quotes (JSON
#: leaves them raw): written as escapes.
_UNSAFE_IN_QUOTES = re.compile("[\x7f-\x9f\u2028\u2029\ufeff\ufffe\uffff]")


def _yaml_float(value: float) -> str:
    if not math.isfinite(value):
        raise ValueError(f"cannot write {value!r} in a site file")
    text = repr(value)
    if "e" not in text:
        return text  # repr of a finite float: digits, a dot, digits
    text = text.lower()
    # PyYAML reads a float only with a dot (1e-05 would come back a string)
    return text if "." in text else text.replace("e", ".0e", 1)


def _yaml_str(value: str) -> str:
    if _PLAIN.match(value) and value not in _YAML11_WORDS:
        return value
    quoted = json.dumps(value, ensure_ascii=False)  # JSON strings are YAML double-quoted
    if quoted.isascii() and "\x7f" not in quoted:  # JSON escapes the other controls
        return quoted
    return _UNSAFE_IN_QUOTES.sub(lambda m: f"\\u{ord(m.group()):04x}", quoted)


def _yaml_scalar(value: object) -> str:
    kind = type(value)
    if kind is float:
        return _yaml_float(value)  # type: ignore[arg-type]
    if kind is str:
        return _yaml_str(value)  # type: ignore[arg-type]
    if value is None:
        return "null"
    if value is True:
        return "true"
    if value is False:
        return "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return _yaml_float(value)
    if isinstance(value, str):
        return _yaml_str(value)
    raise TypeError(f"cannot write a {type(value).__name__} in a site file")


def _yaml_flow(value: object) -> str:
    if isinstance(value, dict):
        return (
            "{" + ", ".join(f"{_yaml_scalar(k)}: {_yaml_flow(v)}" for k, v in value.items()) + "}"
        )
    if isinstance(value, list):
        if all(type(v) is float for v in value):  # a pose row: most of a site's values
            return "[" + ", ".join(map(_yaml_float, value)) + "]"
        return "[" + ", ".join(_yaml_flow(v) for v in value) + "]"
    return _yaml_scalar(value)


def _yaml_block(value: object) -> bool:
    """Whether ``value`` goes on lines of its own (as the dumpers above lay it out)."""
    if isinstance(value, _FlowMap) or not value:
        return False
    if isinstance(value, dict):
        return True
    return isinstance(value, list) and any(isinstance(v, dict | list) for v in value)


def _yaml_lines(value: object, pad: str, out: list[str]) -> None:
    """``value`` (a block mapping or sequence) as lines indented by ``pad``."""
    if isinstance(value, dict):
        for key, item in value.items():
            if _yaml_block(item):
                out.append(f"{pad}{_yaml_scalar(key)}:")
                _yaml_lines(item, pad + "  " if isinstance(item, dict) else pad, out)
            else:
                out.append(f"{pad}{_yaml_scalar(key)}: {_yaml_flow(item)}")
        return
    assert isinstance(value, list)
    for item in value:
        if _yaml_block(item):
            start = len(out)
            _yaml_lines(item, pad + "  ", out)
            out[start] = f"{pad}- {out[start][len(pad) + 2 :]}"
        else:
            out.append(f"{pad}- {_yaml_flow(item)}")


def _yaml_text(mapping: dict[str, Any]) -> str:
    """A site mapping as YAML that ``yaml.safe_load`` reads back equal (tested)."""
    out: list[str] = []
    _yaml_lines(mapping, "", out)
    return "\n".join(out) + "\n"


def _flow_small_maps(mapping: dict[str, Any]) -> dict[str, Any]:
    out = dict(mapping)
    out["units"] = _FlowMap(mapping["units"])
    tolerance = mapping.get("tolerance")
    if tolerance is not None:
        tolerance = dict(tolerance)
        if "methods" in tolerance:
            tolerance["methods"] = {k: _FlowMap(v) for k, v in tolerance["methods"].items()}
            out["tolerance"] = tolerance
        else:
            out["tolerance"] = _FlowMap(tolerance)
    components = []
    for component in mapping["components"]:
        if "attributes" in component:
            component = dict(component, attributes=_FlowMap(component["attributes"]))
        components.append(component)
    out["components"] = components
    simulation = mapping.get("simulation")
    if simulation is not None:
        simulation = dict(simulation)
        if "faults" in simulation:
            simulation["faults"] = [_FlowMap(f) for f in simulation["faults"]]
        if "noise" in simulation:
            simulation["noise"] = _FlowMap(simulation["noise"])
        out["simulation"] = simulation
    return out


def _json_text(value: object, indent: int = 0) -> str:
    """JSON, indented, with lists of plain values (poses) on one line."""
    pad = "  " * indent
    if isinstance(value, dict):
        if not value:
            return "{}"
        items = [
            f"{pad}  {json.dumps(key)}: {_json_text(item, indent + 1)}"
            for key, item in value.items()
        ]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(value, list) and any(isinstance(item, dict | list) for item in value):
        items = [f"{pad}  {_json_text(item, indent + 1)}" for item in value]
        return "[\n" + ",\n".join(items) + "\n" + pad + "]"
    return json.dumps(value, allow_nan=False)


def write_site(site: Site, path: str | Path, *, units: Units | None = None) -> None:
    """Write ``site`` as YAML (``.yaml``/``.yml``) or JSON (``.json``), by suffix."""
    path = Path(path)
    suffix = path.suffix.lower()
    mapping = site_to_mapping(site, units=units)
    if suffix == ".json":
        text = _json_text(mapping) + "\n"
    elif suffix in (".yaml", ".yml"):
        if len(site.components) + len(site.obstacles) > LARGE_SITE:
            text = _yaml_text(_flow_small_maps(mapping))
        else:
            text = yaml.dump(
                _flow_small_maps(mapping),
                Dumper=_Dumper,
                sort_keys=False,
                allow_unicode=True,
                width=100,
                default_flow_style=False,
            )
    else:
        raise InputError(
            f"cannot write a site as {path.suffix!r}",
            file=str(path),
            valid=(".yaml", ".yml", ".json"),
        )
    path.write_text(text, encoding="utf-8")
