"""One rclpy node on its own context, spun by a background thread.

Each :class:`RosNode` has a private ``rclpy.Context``, so a twin and a simulated
cell can live in one process (tests) without sharing rclpy's global state. The
domain comes from ``ROS_DOMAIN_ID`` and discovery from
``ROS_AUTOMATIC_DISCOVERY_RANGE`` as for every ROS 2 program.
"""

from __future__ import annotations

import threading
from typing import Any

from apprentice.ros2 import require_rclpy


def latched_qos() -> Any:
    """Reliable, transient-local, depth 1: a late subscriber gets the last message."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(  # type: ignore[no-untyped-call,unused-ignore]
        depth=1,
        history=HistoryPolicy.KEEP_LAST,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def sensor_qos() -> Any:
    """Best effort, volatile, depth 5 (rclpy's sensor-data profile): what cameras and pose
    trackers publish with; a best-effort subscription also hears reliable publishers."""
    from rclpy.qos import qos_profile_sensor_data

    return qos_profile_sensor_data


def reliable_qos(depth: int = 10) -> Any:
    """Reliable, volatile: commands (trajectories) that must not be lost."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(  # type: ignore[no-untyped-call,unused-ignore]
        depth=depth,
        history=HistoryPolicy.KEEP_LAST,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


class RosNode:
    """A node and the executor thread that serves its callbacks."""

    def __init__(self, name: str, *, threads: int = 2, node_class: Any = None) -> None:
        """``node_class``: a Node subclass to build (e.g. a lifecycle node), else a Node."""
        rclpy = require_rclpy()
        from rclpy.executors import MultiThreadedExecutor

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        if node_class is not None:
            self.node = node_class(name, context=self.context)
        else:
            self.node = rclpy.create_node(name, context=self.context)
        self.executor = MultiThreadedExecutor(num_threads=threads, context=self.context)
        self.executor.add_node(self.node)
        self._closing = False
        self._thread = threading.Thread(target=self._spin, name=f"ros2-{name}", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass
        except Exception:  # a shutdown race while spinning: nothing left to serve
            if self.context.ok() and not self._closing:
                raise

    def now_msg(self) -> Any:
        return self.node.get_clock().now().to_msg()

    def close(self) -> None:
        if not self.context.ok() or self._closing:
            return
        self._closing = True
        # Stop spinning first and wait for the thread: destroying a node the executor is still
        # waiting on crashes rcl.
        self.executor.shutdown(timeout_sec=2.0)
        self._thread.join(timeout=3.0)
        if self._thread.is_alive():
            self.context.try_shutdown()
            self._thread.join(timeout=3.0)
        self._settle_tasks()
        self.node.destroy_node()
        self.context.try_shutdown()

    def _settle_tasks(self) -> None:
        """Let callbacks in flight at shutdown finish, and take their outcome.

        rclpy's Executor.shutdown does not wait for the callbacks it already handed to its
        thread pool (Jazzy: it tests ``_is_shutdown`` just after setting it); one that then
        touches the destroyed guard condition fails with "cannot use Destroyable because
        destruction was requested", and the task printed "The following exception was never
        retrieved" at exit. Callbacks running at shutdown have nothing left to do.
        """
        pool = getattr(self.executor, "_executor", None)
        if pool is not None:
            pool.shutdown(wait=True)
        lock = getattr(self.executor, "_tasks_lock", None)
        tasks = list(getattr(self.executor, "_tasks", ()))
        if lock is not None:
            with lock:
                tasks = list(getattr(self.executor, "_tasks", ()))
        for entry in tasks:
            task = entry[0] if isinstance(entry, tuple) else entry
            if task.done():
                task.exception()  # retrieved: nothing is printed when it is collected
