"""Connecting ``--twin ros2`` to a cell: the cell heard, its controllers matched, the graph
checked (a silent topic explained, a second publisher of the same joints named, the robot
description compared with the site's joint mapping). A mixin of
:class:`~apprentice.ros2.twin.Ros2Twin`."""

from __future__ import annotations

import time
from typing import Any

from apprentice.ros2 import SensingError
from apprentice.ros2.config import JOINT_STATES


class Connecting:
    """The connection checks of the ROS 2 twin (its state lives in the twin)."""

    _ros: Any
    _qos: Any
    _sources: Any
    _joint_state: dict[str, tuple[float, float]]
    _poses: dict[str, Any]
    _trajectory_pubs: dict[str, Any]
    joint_messages: int
    _joints: Any
    _description_sub: Any = None
    #: the cell's robot description (URDF) when it publishes one
    description: str | None = None
    connect_timeout: float
    wire: Any
    world: Any

    def _wait_fresh(self, *args: Any, **kwargs: Any) -> None:
        raise NotImplementedError

    def _diagnosed(self, missing: str) -> str:
        """A silent topic with the reason the graph gives (no publisher, type, QoS)."""
        from apprentice.ros2.graph import JOINT_STATE_TYPE, POSE_TYPE, diagnose

        topic, _, rest = missing.partition(" ")
        if topic == JOINT_STATES and not self._joint_state:
            reason = diagnose(self._ros.node, topic, JOINT_STATE_TYPE, self._qos)
            return f"{missing} [{reason}]" if rest else reason
        if topic in self.wire.pose_topics.values() and not rest:
            known = {n for n, t in self.wire.pose_topics.items() if t == topic}
            if not known & set(self._poses):  # never heard: ask the graph why
                return diagnose(self._ros.node, topic, POSE_TYPE, self._qos)
        return missing

    def _check_joint_sources(self) -> None:
        """A second publisher of this cell's joints on /joint_states is named, not blamed on
        the arm."""
        from apprentice.ros2.graph import publisher_names

        doubled = self._sources.doubled(self.wire.arm_joints)
        if doubled:
            nodes = publisher_names(self._ros.node, JOINT_STATES, 2)
            raise SensingError(
                f"{self.world.site.source}: joints {', '.join(doubled[:6])} are published on "
                f"{JOINT_STATES} by more than one node ({', '.join(nodes)}): a second robot "
                "or driver uses the same joint names (namespace them in ros2.joint_names)"
            )

    def _wait_for_cell(self) -> None:
        try:
            self._wait_fresh(
                -0.5,
                self.connect_timeout,
                f"no cell answered within {self.connect_timeout:g} s",
                patient=False,
            )
        except SensingError as exc:
            raise SensingError(
                f"{exc} (is a cell running? e.g. `apprentice ros2 cell {self.world.site.source}`; "
                "same ROS_DOMAIN_ID?)"
            ) from None

    def _wait_for_controllers(self) -> None:
        """Until every arm's trajectory topic has a subscriber. Hearing the cell's joint
        states does not mean its controllers have matched this twin's publishers (DDS
        discovers each endpoint on its own), and a trajectory sent before they match is
        dropped: the arm would stand still and the step fail as ``not_reached``."""
        from apprentice.ros2.graph import diagnose_subscribers

        deadline = time.monotonic() + self.connect_timeout
        while True:
            unheard = [
                self.wire.devices[device].trajectory_topic
                for device, pub in self._trajectory_pubs.items()
                if pub.get_subscription_count() == 0
            ]
            if not unheard:
                # a few more joint states show whether two nodes publish the same joints
                heard = self.joint_messages
                until = time.monotonic() + 0.3
                while self.joint_messages - heard < 10 and time.monotonic() < until:
                    time.sleep(0.02)
                self._check_joint_sources()
                return
            unheard = [diagnose_subscribers(self._ros.node, t, self._qos) for t in unheard]
            if time.monotonic() >= deadline:
                raise SensingError(
                    f"{self.world.site.source}: no controller subscribed to "
                    f"{', '.join(unheard)} within {self.connect_timeout:g} s (is the "
                    "joint_trajectory_controller running, on that topic?)"
                )
            time.sleep(0.02)

    def _check_description(self, timeout: float = 3.0) -> None:
        """When the cell publishes ``/robot_description``, its joints must be the site's
        mapping (names, kinds, home within limits); no description is no check."""
        import threading

        from std_msgs.msg import String

        from apprentice.ros2.cell_node import ROBOT_DESCRIPTION
        from apprentice.ros2.node import latched_qos
        from apprentice.ros2.urdf import check_description

        node = self._ros.node
        if node.count_publishers(ROBOT_DESCRIPTION) == 0:
            self.description = None
            return
        got: list[str] = []
        heard = threading.Event()

        def on_description(msg: Any) -> None:
            got.append(msg.data)
            heard.set()

        # kept until the node closes: destroying it while the executor spins races rclpy
        self._description_sub = node.create_subscription(
            String, ROBOT_DESCRIPTION, on_description, latched_qos()
        )
        if not heard.wait(timeout):
            raise SensingError(
                f"{self.world.site.source}: {ROBOT_DESCRIPTION} is published but nothing "
                f"came within {timeout:g} s"
            )
        joints = self._joints
        homes = {d: joints.home(d) for d in joints.cell.devices}
        problems = check_description(got[-1], self.wire, joints.cell, homes)
        if problems:
            raise SensingError(
                f"{self.world.site.source}: the cell's {ROBOT_DESCRIPTION} disagrees with "
                f"the site's ros2 joint mapping: {'; '.join(problems[:4])}"
            )
        self.description = got[-1]
