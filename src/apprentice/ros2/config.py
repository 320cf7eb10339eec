"""Names on the wire: topics, services and joints of a site's cell (no rclpy needed).

Defaults follow ros2_control's ``joint_trajectory_controller`` topic interface; a
device's site-file entry ``ros2:`` overrides them. Site names may hold characters
ROS 2 names do not allow (``handling-arm``): they are mapped to ``handling_arm``.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

from apprentice.errors import InputError
from apprentice.site.model import ROS2_SERVICES, Device, Ros2Tool, Site

JOINT_STATES = "/joint_states"
SCENE = "/apprentice/scene"
DECISION = "/apprentice/decision"
STEP = "/apprentice/step"
POSES = "/apprentice/poses"
PLAN_PATH = "/apprentice/plan"
#: the frame every pose is published in
WORLD_FRAME = "world"

#: primitive -> (service action, SetBool value or None for a Trigger)
PRIMITIVE_SERVICES: Mapping[str, tuple[str, bool | None]] = MappingProxyType(
    {
        "Grasp": ("vacuum", True),
        "Release": ("vacuum", False),
        "Nail": ("nail", None),
        "Screw": ("screw", None),
        "Cut": ("cut", None),
        "Drill": ("drill", None),
    }
)

#: rad (or m) per joint: 0.001 rad at a 2.7 m reach is 2.7 mm, well inside Eq. 3's 0.01 m
DEFAULT_GOAL_TOLERANCE = 0.001
DEFAULT_GOAL_TIME = 2.0


def ros_token(name: str) -> str:
    """``name`` as one valid ROS 2 name token: [A-Za-z0-9_], no leading digit, no ``__``."""
    token = re.sub(r"[^A-Za-z0-9_]+", "_", name)
    token = re.sub(r"_+", "_", token).strip("_") or "unnamed"
    if token[0].isdigit():
        token = f"n{token}"
    return token


def model_joint_names(device: Device) -> tuple[str, ...]:
    """The twin model's joint names of a device (as the MuJoCo cell names them)."""
    n = device.name
    if device.kind == "arm":
        return tuple(f"{n}/j{i}" for i in range(1, 7))
    return (f"{n}/x", f"{n}/y", f"{n}/z", f"{n}/c", f"{n}/b", f"{n}/a")


@dataclass(frozen=True, slots=True)
class DeviceWire:
    """One device's ROS 2 interface after defaults."""

    device: str
    kind: str
    trajectory_topic: str
    joint_names: tuple[str, ...]
    model_joints: tuple[str, ...]
    services: Mapping[str, str]
    goal_tolerance: float
    goal_time: float
    #: action -> how it is driven (a service by default, as ``services`` names it)
    tools: Mapping[str, Ros2Tool] = field(default_factory=dict)
    #: wire = sign * model + offset, per joint
    joint_offsets: tuple[float, ...] = (0.0,) * 6
    joint_signs: tuple[float, ...] = (1.0,) * 6

    def to_wire(self, q: Iterable[float]) -> list[float]:
        """Model joint values as the device's controller takes them."""
        return [
            s * float(v) + o
            for v, s, o in zip(q, self.joint_signs, self.joint_offsets, strict=True)
        ]

    def from_wire(self, q: Iterable[float]) -> list[float]:
        """Joint values on the wire as the twin's model reads them."""
        return [
            (float(v) - o) * s
            for v, s, o in zip(q, self.joint_signs, self.joint_offsets, strict=True)
        ]

    def tool_for(self, primitive: str) -> tuple[str, Ros2Tool, bool | None] | None:
        """(action, its driver, SetBool value or None for a trigger) of a primitive."""
        entry = PRIMITIVE_SERVICES.get(primitive)
        if entry is not None:
            return entry[0], self.tools[entry[0]], entry[1]
        found = self.service_for(primitive)
        if found is None:
            return None
        return primitive.lower(), Ros2Tool("service", found[0]), None

    def service_for(self, primitive: str) -> tuple[str, bool | None] | None:
        """(service name, SetBool value or None for Trigger) of a primitive, if it has one."""
        entry = PRIMITIVE_SERVICES.get(primitive)
        if entry is not None:
            return self.services[entry[0]], entry[1]
        if primitive in ("Reach", "Withdraw"):
            return None
        return f"/{ros_token(self.device)}/{ros_token(primitive.lower())}", None


@dataclass(frozen=True, slots=True)
class CellWire:
    """The whole cell's interface: devices and one pose topic per workpiece."""

    devices: Mapping[str, DeviceWire]
    pose_topics: Mapping[str, str] = field(default_factory=dict)

    @property
    def arm_joints(self) -> tuple[str, ...]:
        return tuple(j for w in self.devices.values() if w.kind == "arm" for j in w.joint_names)


def device_wire(device: Device) -> DeviceWire:
    token = ros_token(device.name)
    cfg = device.ros2
    services = {a: f"/{token}/{a}" for a in ROS2_SERVICES}
    if cfg is not None:
        services.update(cfg.services)
    model = model_joint_names(device)
    tools = {a: Ros2Tool("service", name) for a, name in services.items()}
    if cfg is not None:
        tools.update(cfg.tools)
    return DeviceWire(
        device=device.name,
        kind=device.kind,
        trajectory_topic=(cfg.trajectory_topic if cfg and cfg.trajectory_topic else None)
        or f"/{token}/joint_trajectory_controller/joint_trajectory",
        joint_names=(cfg.joint_names if cfg and cfg.joint_names else model),
        model_joints=model,
        services=MappingProxyType(services),
        goal_tolerance=(cfg.goal_tolerance if cfg and cfg.goal_tolerance else None)
        or DEFAULT_GOAL_TOLERANCE,
        goal_time=(cfg.goal_time if cfg and cfg.goal_time else None) or DEFAULT_GOAL_TIME,
        tools=MappingProxyType(tools),
        joint_offsets=(cfg.joint_offsets if cfg and cfg.joint_offsets else (0.0,) * 6),
        joint_signs=(cfg.joint_signs if cfg and cfg.joint_signs else (1.0,) * 6),
    )


def cell_wire(site: Site) -> CellWire:
    """The interface of ``site``'s cell; two components mapping to one topic is an error."""
    devices = {d.name: device_wire(d) for d in site.cell}
    poses: dict[str, str] = {}
    seen: dict[str, str] = {}
    for component in site.components:
        if component.family != "workpiece":
            continue
        topic = f"{POSES}/{ros_token(component.name)}"
        if topic in seen:
            raise InputError(
                f"its pose topic {topic} is also that of {seen[topic]!r}: rename one",
                file=site.source,
                component=component.name,
                field="name",
            )
        seen[topic] = component.name
        poses[component.name] = topic
    joints: dict[str, str] = {}
    for wire in devices.values():
        for joint in wire.joint_names:
            if joint in joints:
                raise InputError(
                    f"joint {joint!r} is also one of {joints[joint]!r}",
                    file=site.source,
                    component=wire.device,
                    field="ros2.joint_names",
                )
            joints[joint] = wire.device
    return CellWire(MappingProxyType(devices), MappingProxyType(poses))
