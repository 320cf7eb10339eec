"""The site-file schema: the keys each section accepts, the fault kinds, and the defaults.

:mod:`~apprentice.site.file.parser` refuses any other key (naming the closest one), and
:mod:`~apprentice.site.file.writer` leaves out what is at these defaults.
"""

from __future__ import annotations

import re

from apprentice.scene.pose import Pose

#: File suffixes :func:`load_site` understands (``.ifc`` needs the ``ifc`` extra).
SITE_SUFFIXES: tuple[str, ...] = (".yaml", ".yml", ".json", ".ifc")

_SITE_KEYS = ("name", "units", "tolerance", "cell", "components", "simulation")
_UNITS_KEYS = ("length", "angle")
_TOLERANCE_KEYS = ("position", "orientation", "methods")
_METHOD_TOLERANCE_KEYS = ("position", "orientation")
_DEVICE_KEYS = (
    "name",
    "kind",
    "primitives",
    "base",
    "home",
    "tcp_offset",
    "reach",
    "withdraw_distance",
    "end_effectors",
    "model",
    "ros2",
)
_ROS2_KEYS = (
    "trajectory_topic",
    "joint_names",
    "services",
    "goal_tolerance",
    "goal_time",
    "tools",
    "joint_offsets",
    "joint_signs",
)
_ROS2_TOOL_KEYS = ("service", "gpio", "digital_output", "index", "size")
#: a ROS 2 topic or service name: slash-separated tokens of letters, digits and "_"
_ROS_NAME = re.compile(r"^/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$")
_COMPONENT_KEYS = (
    "name",
    "family",
    "layer",
    "type",
    "pose",
    "order",
    "parent",
    "method",
    "connection",
    "processing_m",
    "processing_t",
    "attributes",
)
_OBSTACLE_KEYS = ("name", "family", "shape", "pose", "kind", "type", "attributes")
_SHAPE_KEYS = ("box", "cylinder", "mesh", "scale")
_SIMULATION_KEYS = ("faults", "noise", "seed")
_FAULT_KEYS = ("primitive", "workpiece", "times", "kind", "offset")
_NOISE_KEYS = ("position", "orientation")
_FAULT_KINDS = ("slip", "unreachable", "misfire", "drift")
_OPERATION_FIELDS = ("connection", "processing_m", "processing_t")
_DEFAULT_WITHDRAW = 0.1
_DEFAULT_FAULT_OFFSET = 0.02
_IDENTITY = Pose()
