"""The in-memory BIM of one job (a *site*): components of Table 9 and the cell.

Everything is in metres and radians; loaders convert from the file's units.
Values validate themselves in ``__post_init__``; cross-references (parents,
methods, devices) are checked by :func:`apprentice.site.file.validate_site`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from types import MappingProxyType
from typing import Literal

from apprentice.scene.at import DEFAULT_TOLERANCE, Tolerance
from apprentice.scene.pose import Pose

Family = Literal["workpiece", "connection", "processing"]
#: Components that are no part of the job: what the cell must not touch.
OBSTACLE_FAMILY = "obstacle"
OBSTACLE_SHAPES: tuple[str, ...] = ("box", "cylinder", "mesh")
#: obstacle = anything in the way; fixture = jigs and tables; structure = what is built already
OBSTACLE_KINDS: tuple[str, ...] = ("obstacle", "fixture", "structure")
Layer = Literal["target", "material"]
FAMILIES: tuple[str, ...] = ("workpiece", "connection", "processing")
LAYERS: tuple[str, ...] = ("target", "material")
DEVICE_KINDS: tuple[str, ...] = ("arm", "machine")

LENGTH_UNITS: dict[str, float] = {"m": 1.0, "mm": 0.001, "cm": 0.01, "in": 0.0254, "ft": 0.3048}
ANGLE_UNITS: dict[str, float] = {"rad": 1.0, "deg": 0.017453292519943295}


@dataclass(frozen=True, slots=True)
class Units:
    """The units a site file was written in (the model itself is always m / rad)."""

    length: str = "m"
    angle: str = "rad"

    def __post_init__(self) -> None:
        if self.length not in LENGTH_UNITS:
            raise ValueError(f"unknown length unit {self.length!r}")
        if self.angle not in ANGLE_UNITS:
            raise ValueError(f"unknown angle unit {self.angle!r}")

    @property
    def length_scale(self) -> float:
        return LENGTH_UNITS[self.length]

    @property
    def angle_scale(self) -> float:
        return ANGLE_UNITS[self.angle]


def _empty_attrs() -> Mapping[str, str]:
    return MappingProxyType({})


def _no_tools() -> Mapping[str, Ros2Tool]:
    return MappingProxyType({})


@dataclass(frozen=True, slots=True)
class Component:
    """One BIM component (Table 9).

    ``poses`` is the pose sequence that reaches the component; its last pose is
    where the component is (a material's grip pose, a target's installed pose,
    an indicator's start point).
    """

    name: str
    family: Family
    poses: tuple[Pose, ...]
    layer: Layer | None = None
    type: str | None = None
    order: int | None = None
    parent: str | None = None
    method: str | None = None
    connection: tuple[str, ...] = ()
    processing_m: tuple[str, ...] = ()
    processing_t: tuple[str, ...] = ()
    attributes: Mapping[str, str] = field(default_factory=_empty_attrs)

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("component name must not be empty")
        if self.family not in FAMILIES:
            raise ValueError(f"component {self.name}: family {self.family!r} not in {FAMILIES}")
        if not self.poses:
            raise ValueError(f"component {self.name}: pose sequence must not be empty")
        if self.family == "workpiece":
            if self.layer not in LAYERS:
                raise ValueError(f"component {self.name}: layer {self.layer!r} not in {LAYERS}")
        elif not self.parent or not self.method:
            raise ValueError(f"component {self.name}: {self.family} needs parent and method")

    @property
    def pose(self) -> Pose:
        """Where the component is: the last pose of its sequence."""
        return self.poses[-1]

    @property
    def is_target(self) -> bool:
        return self.family == "workpiece" and self.layer == "target"

    @property
    def is_material(self) -> bool:
        return self.family == "workpiece" and self.layer == "material"

    def methods_of(self, field_name: str) -> tuple[str, ...]:
        value: tuple[str, ...] = getattr(self, field_name)
        return value


@dataclass(frozen=True, slots=True)
class ArmSpec:
    """Catalogue figures of an industrial arm: what reach and payload checks rely on.

    ``reach`` is the catalogue's maximum reach (wrist centre from the axis-1 centre
    line); ``payload`` the rated payload in kg.
    """

    name: str
    reach: float
    payload: float

    def __post_init__(self) -> None:
        if not (self.reach > 0 and self.payload > 0):
            raise ValueError(f"arm {self.name}: reach and payload must be > 0")


#: The arms apprentice models. Every ``arm`` device is built as a KR 120 R2700 (the
#: paper's robot) unless its ``model`` names another entry.
KR120_R2700_SPEC = ArmSpec("KUKA KR 120 R2700-2", reach=2.696, payload=120.0)
ARM_CATALOGUE: Mapping[str, ArmSpec] = MappingProxyType({"KR 120 R2700": KR120_R2700_SPEC})


def arm_spec(model: str | None) -> ArmSpec:
    """The catalogue entry an arm's ``model`` text names (default: the KR 120 R2700)."""
    if model:
        squeezed = model.replace(" ", "").upper()
        for key, spec in ARM_CATALOGUE.items():
            if key.replace(" ", "").upper() in squeezed:
                return spec
    return KR120_R2700_SPEC


#: End-effector actions reachable as ROS 2 services (site-file ``cell[].ros2.services``).
ROS2_SERVICES: tuple[str, ...] = ("vacuum", "nail", "screw", "cut", "drill")
#: How a gripper or tool is driven (site-file ``cell[].ros2.tools.<action>``): a std_srvs
#: service (SetBool for the vacuum, Trigger for a tool), a ros2_control GPIO command topic
#: (std_msgs/Float64MultiArray, one value per interface) or a digital output (std_msgs/Bool).
ROS2_TOOL_KINDS: tuple[str, ...] = ("service", "gpio", "digital_output")


@dataclass(frozen=True, slots=True)
class Ros2Tool:
    """One gripper or tool trigger: ``kind`` at ``name``; a GPIO command sets interface
    ``index`` of ``size`` (the others held at 0)."""

    kind: str
    name: str
    index: int = 0
    size: int = 1

    def __post_init__(self) -> None:
        if self.kind not in ROS2_TOOL_KINDS:
            raise ValueError(f"ros2 tool kind {self.kind!r} not in {ROS2_TOOL_KINDS}")
        if self.size < 1 or not 0 <= self.index < self.size:
            raise ValueError("ros2 tool gpio index must be in [0, size)")


@dataclass(frozen=True, slots=True)
class Ros2Interface:
    """How a device is reached over ROS 2 (site-file ``cell[].ros2``; unset = defaults).

    ``trajectory_topic`` defaults to ``/<device>/joint_trajectory_controller/joint_trajectory``,
    ``joint_names`` to the twin's model names, ``services`` (action -> service name) to
    ``/<device>/<action>``; ``goal_tolerance`` (rad or m per joint, default 0.001) and
    ``goal_time``
    (s past the trajectory's end) decide when a motion has arrived or failed.
    """

    trajectory_topic: str | None = None
    joint_names: tuple[str, ...] = ()
    services: Mapping[str, str] = field(default_factory=_empty_attrs)
    goal_tolerance: float | None = None
    goal_time: float | None = None
    #: action -> how it is driven (overrides ``services``)
    tools: Mapping[str, Ros2Tool] = field(default_factory=_no_tools)
    #: wire value = sign * model value + offset, per joint (a real arm's zero and direction)
    joint_offsets: tuple[float, ...] = ()
    joint_signs: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if self.joint_names and len(self.joint_names) != 6:
            raise ValueError("ros2.joint_names needs 6 names (one per joint)")
        if self.joint_offsets and len(self.joint_offsets) != 6:
            raise ValueError("ros2.joint_offsets needs 6 values (one per joint)")
        if self.joint_signs and (
            len(self.joint_signs) != 6 or any(v not in (1.0, -1.0) for v in self.joint_signs)
        ):
            raise ValueError("ros2.joint_signs needs 6 values, each 1 or -1")
        if self.goal_tolerance is not None and self.goal_tolerance <= 0:
            raise ValueError("ros2.goal_tolerance must be > 0")
        if self.goal_time is not None and self.goal_time <= 0:
            raise ValueError("ros2.goal_time must be > 0 s")


@dataclass(frozen=True, slots=True)
class Device:
    """A robot or machine of the cell and the primitives it executes.

    ``tcp_offset`` maps the flange to the tool centre point (the gripper's or
    tool's working point): At relations use the TCP, as the paper offsets the
    end-effector "based on the gripper shape".
    """

    name: str
    kind: Literal["arm", "machine"]
    primitives: tuple[str, ...]
    base: Pose = Pose()
    home: Pose | None = None
    tcp_offset: Pose = Pose()
    reach: float | None = None
    withdraw_distance: float = 0.1
    end_effectors: tuple[str, ...] = ()
    model: str | None = None
    ros2: Ros2Interface | None = None

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("device name must not be empty")
        if self.kind not in DEVICE_KINDS:
            raise ValueError(f"device {self.name}: kind {self.kind!r} not in {DEVICE_KINDS}")
        if not self.primitives:
            raise ValueError(f"device {self.name}: primitives must not be empty")
        if self.reach is not None and self.reach <= 0:
            raise ValueError(f"device {self.name}: reach must be > 0 m")
        if self.withdraw_distance <= 0:
            raise ValueError(f"device {self.name}: withdraw_distance must be > 0 m")

    @property
    def spec(self) -> ArmSpec | None:
        """The arm's catalogue figures (None for machines)."""
        return arm_spec(self.model) if self.kind == "arm" else None

    @property
    def reach_limit(self) -> float | None:
        """How far from its base this device can work, from the arm model, not from poses.

        An explicit ``reach`` (a gantry or a linear track extends an arm) wins; an arm
        otherwise has its catalogue reach plus the TCP offset's length; a machine
        without ``reach`` has no limit known here.
        """
        if self.reach is not None:
            return self.reach
        spec = self.spec
        if spec is None:
            return None
        t = self.tcp_offset
        return spec.reach + math.sqrt(t.x * t.x + t.y * t.y + t.z * t.z)

    @property
    def home_pose(self) -> Pose:
        """The TCP pose at start: ``home``, else 1 m above the base, tool down."""
        if self.home is not None:
            return self.home
        return Pose(self.base.x, self.base.y, self.base.z + 1.0, 0.0, 3.141592653589793, 0.0)


@dataclass(frozen=True, slots=True)
class Obstacle:
    """Something in the cell that is not part of the job: an obstacle, fixture or structure.

    ``size`` is ``(x, y, z)`` full extents for a box, ``(radius, height)`` for a cylinder
    (axis along the local z) and ``(scale,)`` for a mesh; ``pose`` places the shape's
    centre. ``mesh`` is the mesh file (STL or OBJ), relative paths resolved against
    the site file's folder by the loader.
    """

    name: str
    shape: Literal["box", "cylinder", "mesh"]
    size: tuple[float, ...]
    pose: Pose = Pose()
    kind: str = "obstacle"
    mesh: str | None = None
    type: str | None = None
    attributes: Mapping[str, str] = field(default_factory=_empty_attrs)

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("obstacle name must not be empty")
        if self.shape not in OBSTACLE_SHAPES:
            raise ValueError(f"obstacle {self.name}: shape {self.shape!r} not in {OBSTACLE_SHAPES}")
        if self.kind not in OBSTACLE_KINDS:
            raise ValueError(f"obstacle {self.name}: kind {self.kind!r} not in {OBSTACLE_KINDS}")
        wanted = {"box": 3, "cylinder": 2, "mesh": 1}[self.shape]
        if len(self.size) != wanted:
            raise ValueError(f"obstacle {self.name}: a {self.shape} has {wanted} size values")
        if not all(v > 0 and v < float("inf") for v in self.size):
            raise ValueError(f"obstacle {self.name}: sizes must be finite and > 0")
        if (self.shape == "mesh") != (self.mesh is not None):
            raise ValueError(f"obstacle {self.name}: a mesh file goes with shape mesh only")

    @property
    def half_extents(self) -> tuple[float, float, float]:
        """Half sizes of the shape's local bounding box (a mesh: unknown here, zeros)."""
        if self.shape == "box":
            return (self.size[0] / 2, self.size[1] / 2, self.size[2] / 2)
        if self.shape == "cylinder":
            return (self.size[0], self.size[0], self.size[1] / 2)
        return (0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class Fault:
    """An injected fault: the first ``times`` executions of ``primitive`` fail.

    ``kind`` is ``slip`` (grasp does not hold; on a Reach or Withdraw of the MuJoCo
    twin that carries a board, the vacuum is lost half-way and the board falls),
    ``unreachable`` (no plan),
    ``misfire`` (tool does nothing) or ``drift`` (the held or placed material
    ends ``offset`` metres off along x); by default it follows the primitive.
    """

    primitive: str
    workpiece: str | None = None
    times: int = 1
    kind: str | None = None
    offset: float = 0.02

    def __post_init__(self) -> None:
        if self.times < 1:
            raise ValueError("fault times must be >= 1")
        if self.kind is not None and self.kind not in ("slip", "unreachable", "misfire", "drift"):
            raise ValueError(f"fault kind {self.kind!r} not in slip|unreachable|misfire|drift")

    @property
    def effective_kind(self) -> str:
        if self.kind is not None:
            return self.kind
        if self.primitive == "Grasp":
            return "slip"
        if self.primitive in ("Reach", "Withdraw"):
            return "unreachable"
        return "misfire"


#: Largest detection noise (standard deviations) a site may ask for.
MAX_NOISE_POSITION = 1.0
MAX_NOISE_ORIENTATION = math.pi


@dataclass(frozen=True, slots=True)
class Noise:
    """Gaussian detection noise (standard deviations) on sensed component poses."""

    position: float = 0.0
    orientation: float = 0.0

    def __post_init__(self) -> None:
        if self.position < 0 or self.orientation < 0:
            raise ValueError("noise standard deviations must be >= 0")
        # A detector off by metres or by more than half a turn detects nothing; such a
        # figure is a typo (and 1e308 would overflow the sensed poses).
        if not self.position <= MAX_NOISE_POSITION:
            raise ValueError(f"noise position must be <= {MAX_NOISE_POSITION} m")
        if not self.orientation <= MAX_NOISE_ORIENTATION:
            raise ValueError(f"noise orientation must be <= {MAX_NOISE_ORIENTATION:.4f} rad (pi)")


@dataclass(frozen=True, slots=True)
class Simulation:
    faults: tuple[Fault, ...] = ()
    noise: Noise = Noise()
    seed: int = 0


@dataclass(frozen=True)
class Site:
    """One BIM-driven job: components, the cell that executes it, tolerances."""

    name: str
    components: tuple[Component, ...]
    cell: tuple[Device, ...]
    tolerance: Tolerance = DEFAULT_TOLERANCE
    method_tolerances: Mapping[str, Tolerance] = field(default_factory=lambda: MappingProxyType({}))
    units: Units = Units()
    simulation: Simulation = Simulation()
    source: str = "<memory>"
    #: What the cell must not touch (site-file components of ``family: obstacle``).
    obstacles: tuple[Obstacle, ...] = ()

    # -- lookups (cached: a 10,000-workpiece job asks them every step) ----
    @cached_property
    def by_name(self) -> Mapping[str, Component]:
        return MappingProxyType({c.name: c for c in self.components})

    def component(self, name: str) -> Component:
        return self.by_name[name]

    @cached_property
    def targets(self) -> tuple[Component, ...]:
        """Target workpieces in BIM order (ties keep file order)."""
        indexed = [(i, c) for i, c in enumerate(self.components) if c.is_target]
        indexed.sort(key=lambda ic: (ic[1].order if ic[1].order is not None else 1 << 60, ic[0]))
        return tuple(c for _, c in indexed)

    @cached_property
    def materials(self) -> tuple[Component, ...]:
        return tuple(c for c in self.components if c.is_material)

    @cached_property
    def instances(self) -> Mapping[str, tuple[Component, ...]]:
        """Operation instances (connection / processing components) by parent, in file order."""
        grouped: dict[str, list[Component]] = {}
        for c in self.components:
            if c.family != "workpiece" and c.parent is not None:
                grouped.setdefault(c.parent, []).append(c)
        return MappingProxyType({k: tuple(v) for k, v in grouped.items()})

    def instances_of(self, workpiece: str, method: str | None = None) -> tuple[Component, ...]:
        found = self.instances.get(workpiece, ())
        if method is None:
            return found
        return tuple(c for c in found if c.method == method)

    def device(self, name: str) -> Device:
        for device in self.cell:
            if device.name == name:
                return device
        raise KeyError(name)

    def devices_with(self, primitive: str) -> tuple[Device, ...]:
        return tuple(d for d in self.cell if primitive in d.primitives)

    def tolerance_for(self, method: str | None) -> Tolerance:
        if method is not None and method in self.method_tolerances:
            return self.method_tolerances[method]
        return self.tolerance
