"""Conversions between apprentice's values and ROS 2 messages (rclpy message packages)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import mujoco
import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point, PoseStamped
from geometry_msgs.msg import Pose as PoseMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from apprentice.cell.model import matrix_pose, pose_quat
from apprentice.ros2.config import WORLD_FRAME
from apprentice.scene.pose import Pose


def pose_msg(pose: Pose) -> PoseMsg:
    w, x, y, z = (float(v) for v in pose_quat(pose))
    msg = PoseMsg()
    msg.position.x, msg.position.y, msg.position.z = pose.position
    msg.orientation.w, msg.orientation.x = w, x
    msg.orientation.y, msg.orientation.z = y, z
    return msg


def pose_stamped(pose: Pose, stamp: Any) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = WORLD_FRAME
    msg.header.stamp = stamp
    msg.pose = pose_msg(pose)
    return msg


def pose_from_msg(msg: PoseMsg, reference: Pose) -> Pose:
    """A :class:`Pose` of a message, roll/pitch/yaw chosen near ``reference``'s."""
    q = msg.orientation
    quat = np.array([q.w, q.x, q.y, q.z], dtype=float)
    norm = float(np.linalg.norm(quat))
    if not math.isfinite(norm) or norm < 1e-9:
        raise ValueError("the pose's quaternion is not a rotation")
    rotation = np.zeros(9)
    mujoco.mju_quat2Mat(rotation, quat / norm)
    p = msg.position
    return matrix_pose((p.x, p.y, p.z), rotation.reshape(3, 3), reference)


def duration(seconds: float) -> Duration:
    whole = math.floor(seconds)
    return Duration(sec=int(whole), nanosec=round((seconds - whole) * 1e9) % 1_000_000_000)


def seconds_of(d: Duration) -> float:
    return float(d.sec) + float(d.nanosec) * 1e-9


def trajectory_msg(
    joint_names: Sequence[str], points: Sequence[Sequence[float]], times: Sequence[float]
) -> JointTrajectory:
    """A JointTrajectory that starts now (header stamp zero, as joint_trajectory_controller
    reads it)."""
    msg = JointTrajectory()
    msg.joint_names = list(joint_names)
    for q, t in zip(points, times, strict=True):
        point = JointTrajectoryPoint()
        point.positions = [float(v) for v in q]
        point.time_from_start = duration(t)
        msg.points.append(point)
    return msg


def joint_state_msg(stamp: Any, positions: Mapping[str, float]) -> JointState:
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(positions)
    msg.position = [float(v) for v in positions.values()]
    return msg


def _color(r: float, g: float, b: float, a: float = 1.0) -> ColorRGBA:
    return ColorRGBA(r=r, g=g, b=b, a=a)


TARGET = _color(0.55, 0.6, 0.7, 0.25)
CURRENT_TARGET = _color(1.0, 0.85, 0.1, 0.45)
MATERIAL = _color(0.8, 0.62, 0.38, 1.0)
AS_BUILT = _color(0.3, 0.75, 0.35, 1.0)
INSTANCE_PENDING = _color(0.9, 0.2, 0.2, 1.0)
INSTANCE_DONE = _color(0.2, 0.8, 0.3, 1.0)
INSTANCE_CURRENT = _color(1.0, 0.85, 0.1, 1.0)
TOOL_PATH = _color(0.1, 0.8, 0.9, 1.0)
TCP = _color(0.2, 0.3, 0.9, 1.0)


class MarkerBuilder:
    """Collects markers with stable ids per namespace (RViz 2 replaces them in place)."""

    def __init__(self, stamp: Any) -> None:
        self.stamp = stamp
        self.array = MarkerArray()
        self._ids: dict[str, int] = {}

    def add(
        self,
        ns: str,
        kind: int,
        pose: Pose | None,
        scale: Sequence[float],
        color: ColorRGBA,
        *,
        text: str = "",
        points: Iterable[Sequence[float]] = (),
    ) -> Marker:
        marker = Marker()
        marker.header.frame_id = WORLD_FRAME
        marker.header.stamp = self.stamp
        marker.ns = ns
        marker.id = self._ids.get(ns, 0)
        self._ids[ns] = marker.id + 1
        marker.type = kind
        marker.action = Marker.ADD
        if pose is not None:
            marker.pose = pose_msg(pose)
        else:
            marker.pose.orientation.w = 1.0
        marker.scale.x, marker.scale.y, marker.scale.z = (float(v) for v in scale)
        marker.color = color
        marker.text = text
        marker.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in points]
        self.array.markers.append(marker)
        return marker


def clear_all(stamp: Any) -> Marker:
    marker = Marker()
    marker.header.frame_id = WORLD_FRAME
    marker.header.stamp = stamp
    marker.action = Marker.DELETEALL
    return marker


def scene_markers(
    stamp: Any,
    cell: Any,
    world: Any,
    *,
    current_workpiece: str | None = None,
    current_instance: str | None = None,
    tool_path: Sequence[Pose] = (),
) -> MarkerArray:
    """The digital twin for RViz 2 / Foxglove: targets (ghosts; the current one highlighted),
    materials (placed ones green: as built), operation instances (red pending, green done,
    yellow current), each device's TCP and the planned tool path.

    ``cell`` is the :class:`~apprentice.cell.model.CellModel` (box sizes), ``world`` a
    :class:`~apprentice.twin.world.WorldState` holding the sensed poses.
    """
    from apprentice.scene.at import at

    site = world.site
    out = MarkerBuilder(stamp)
    out.array.markers.append(clear_all(stamp))
    placed: set[str] = set()
    for target in site.targets:
        box = cell.targets.get(target.name)
        size = box.size if box is not None else (0.1, 0.1, 0.1)
        centre = box.centre if box is not None else Pose()
        color = CURRENT_TARGET if target.name == current_workpiece else TARGET
        out.add("targets", Marker.CUBE, target.pose.compose(centre), size, color)
        material = world.assigned.get(target.name)
        if material is not None and material in world.poses:
            held = material in world.holding.values()
            if not held and at(world.poses[material], target.pose, site.tolerance):
                placed.add(material)
    for material in site.materials:
        box = cell.materials.get(material.name)
        size = box.size if box is not None else (0.1, 0.1, 0.1)
        centre = box.centre if box is not None else Pose()
        pose = world.poses.get(material.name, material.pose)
        color = AS_BUILT if material.name in placed else MATERIAL
        out.add("materials", Marker.CUBE, pose.compose(centre), size, color)
    for instances in site.instances.values():
        for instance in instances:
            if instance.name == current_instance:
                color, radius = INSTANCE_CURRENT, 0.04
            elif world.completed.get(instance.name):
                color, radius = INSTANCE_DONE, 0.025
            else:
                color, radius = INSTANCE_PENDING, 0.025
            out.add(
                "instances",
                Marker.SPHERE,
                world.pose_of(instance.name),
                (radius, radius, radius),
                color,
            )
    for device in site.cell:
        tcp = world.tcp[device.name]
        out.add("tcp", Marker.SPHERE, tcp, (0.06, 0.06, 0.06), TCP)
        out.add(
            "labels",
            Marker.TEXT_VIEW_FACING,
            tcp.translated_local(0.0, 0.0, -0.15),
            (0.0, 0.0, 0.08),
            TCP,
            text=device.name,
        )
    if len(tool_path) >= 2:
        out.add(
            "plan",
            Marker.LINE_STRIP,
            None,
            (0.01, 0.0, 0.0),
            TOOL_PATH,
            points=[p.position for p in tool_path],
        )
    return out.array
