"""The simulated cell's node as a ROS 2 cell presents itself: a lifecycle node
(configure / activate / deactivate through ``/<node>/change_state``, as KUKA's
``robot_manager`` is brought up), parameters for its rates, the cell's URDF on
``/robot_description`` (latched ``std_msgs/String``) and ``/diagnostics``
(``diagnostic_msgs/DiagnosticArray``, once a second).
"""

from __future__ import annotations

from typing import Any

from apprentice.ros2.node import latched_qos

#: a :class:`~apprentice.ros2.cell.SimulatedCell` (not imported: cell.py imports this module)
SimulatedCell = Any

ROBOT_DESCRIPTION = "/robot_description"
DIAGNOSTICS = "/diagnostics"


def lifecycle_node_class(cell: SimulatedCell) -> Any:
    """A LifecycleNode subclass whose transitions drive ``cell``."""
    from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn

    class CellNode(LifecycleNode):  # type: ignore[misc,unused-ignore]
        def on_configure(self, state: Any) -> Any:
            cell.configure()
            return TransitionCallbackReturn.SUCCESS

        def on_activate(self, state: Any) -> Any:
            cell.activate()
            return TransitionCallbackReturn.SUCCESS

        def on_deactivate(self, state: Any) -> Any:
            cell.deactivate()
            return TransitionCallbackReturn.SUCCESS

        def on_cleanup(self, state: Any) -> Any:
            return TransitionCallbackReturn.SUCCESS

        def on_shutdown(self, state: Any) -> Any:
            cell.deactivate()
            return TransitionCallbackReturn.SUCCESS

    return CellNode


def declare_parameters(cell: SimulatedCell) -> None:
    """``rate`` (joint states, Hz), ``pose_rate`` (poses at rest, Hz), ``speed`` (x real
    time): read at every activation (``ros2 param set``, then deactivate / activate)."""
    assert cell._ros is not None
    node = cell._ros.node
    for name, value in (("rate", cell.rate), ("pose_rate", cell.pose_rate), ("speed", cell.speed)):
        if not node.has_parameter(name):
            node.declare_parameter(name, float(value))


def read_parameters(cell: SimulatedCell) -> None:
    assert cell._ros is not None
    node = cell._ros.node
    rate = float(node.get_parameter("rate").value)
    cell.rate = max(rate, 50.0)
    cell.pose_rate = max(float(node.get_parameter("pose_rate").value), 1.0)
    speed = float(node.get_parameter("speed").value)
    cell.speed = speed if speed > 0 else cell.speed


def describe(cell: SimulatedCell) -> None:
    """Publish the cell's URDF on /robot_description (latched)."""
    from std_msgs.msg import String

    from apprentice.ros2.urdf import cell_urdf

    assert cell._ros is not None
    cell.urdf = cell_urdf(cell.joints.cell, cell.wire)
    publisher = cell._ros.node.create_publisher(String, ROBOT_DESCRIPTION, latched_qos())
    publisher.publish(String(data=cell.urdf))
    cell._description_pub = publisher


def publish_diagnostics(cell: SimulatedCell, now: float) -> None:
    """One DiagnosticArray: the cell (joint-state rate) and each device (moving / holding)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    assert cell._ros is not None
    if getattr(cell, "_diagnostics_pub", None) is None:
        cell._diagnostics_pub = cell._ros.node.create_publisher(DiagnosticArray, DIAGNOSTICS, 10)
    recent = [t for t in cell.published if t >= now - 1.0]
    array = DiagnosticArray()
    array.header.stamp = cell._ros.now_msg()
    rate = float(len(recent))
    ok = rate >= 0.9 * cell.rate
    array.status.append(
        DiagnosticStatus(
            level=DiagnosticStatus.OK if ok else DiagnosticStatus.WARN,
            name=f"{cell._node_name}: joint_state_broadcaster",
            hardware_id=cell.site.name,
            message=f"/joint_states at {rate:.0f} Hz" + ("" if ok else f" (< {cell.rate:g})"),
            values=[
                KeyValue(key="rate_hz", value=f"{rate:.1f}"),
                KeyValue(key="trajectories", value=str(cell.trajectories)),
                KeyValue(key="holds", value=str(cell.holds)),
            ],
        )
    )
    for device in cell.site.cell:
        moving = cell._motions.get(device.name) is not None
        held = cell.world.holding.get(device.name)
        array.status.append(
            DiagnosticStatus(
                level=DiagnosticStatus.OK,
                name=f"{cell._node_name}: {device.name}",
                hardware_id=device.model or device.kind,
                message="moving" if moving else "idle",
                values=[KeyValue(key="holding", value=held or "")],
            )
        )
    cell._diagnostics_pub.publish(array)
