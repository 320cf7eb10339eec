"""Grippers and tool triggers as the site file configures them (``cell[].ros2.tools``).

* ``service``: ``std_srvs/SetBool`` for the vacuum (true = on), ``std_srvs/Trigger`` for a
  tool; the driver's ``success`` is its answer (its ``message`` is only shown).
* ``gpio``: a ros2_control GPIO / forward command controller's command topic,
  ``std_msgs/Float64MultiArray`` with ``size`` values, ``index`` set to 1.0 (on) or 0.0
  (off); a tool trigger is a pulse (1.0, then 0.0 after :data:`PULSE` s).
* ``digital_output``: ``std_msgs/Bool`` (a digital output of the robot controller), the
  same way.

A topic has no answer: the command counts as sent once a subscriber has matched; whether
it worked is for the sensed scene to show (a grasped board follows the tool).
"""

from __future__ import annotations

import threading
import time
from typing import Any

from apprentice.site.model import Ros2Tool
from apprentice.twin.base import Outcome

#: how long a topic tool trigger stays on (s)
PULSE = 0.1


class ToolDrivers:
    """Service clients and command publishers of one twin's node, made on first use."""

    def __init__(self, node: Any, timeout: float) -> None:
        self.node = node
        self.timeout = timeout
        self._clients: dict[str, Any] = {}
        self._publishers: dict[str, Any] = {}
        self.timings: dict[str, float] = {}

    def send(self, tool: Ros2Tool, value: bool | None) -> tuple[bool, str] | Outcome:
        """Switch (``value``) or trigger (None) ``tool``: (driver's success, its message), or
        the Outcome of a driver that is not there or did not answer."""
        if tool.kind == "service":
            return self._call(tool.name, value)
        return self._publish(tool, value)

    def _call(self, service: str, value: bool | None) -> tuple[bool, str] | Outcome:
        from std_srvs.srv import SetBool, Trigger

        kind = SetBool if value is not None else Trigger
        client = self._clients.get(service)
        if client is None:
            client = self.node.create_client(kind, service)
            self._clients[service] = client
        if not client.wait_for_service(timeout_sec=self.timeout):
            return Outcome(False, "no_service", f"service {service} is not available")
        req = kind.Request()
        if value is not None:
            req.data = value
        self.timings["on_wire"] = time.monotonic()
        future = client.call_async(req)
        done = threading.Event()
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(self.timeout) or future.result() is None:
            return Outcome(False, "no_answer", f"service {service} did not answer")
        resp = future.result()
        return bool(resp.success), str(resp.message)

    def _publisher(self, tool: Ros2Tool) -> Any:
        from std_msgs.msg import Bool, Float64MultiArray

        from apprentice.ros2.node import reliable_qos

        publisher = self._publishers.get(tool.name)
        if publisher is None:
            kind = Float64MultiArray if tool.kind == "gpio" else Bool
            publisher = self.node.create_publisher(kind, tool.name, reliable_qos())
            self._publishers[tool.name] = publisher
        return publisher

    def _message(self, tool: Ros2Tool, on: bool) -> Any:
        from std_msgs.msg import Bool, Float64MultiArray

        if tool.kind == "gpio":
            data = [0.0] * tool.size
            data[tool.index] = 1.0 if on else 0.0
            return Float64MultiArray(data=data)
        return Bool(data=on)

    def _publish(self, tool: Ros2Tool, value: bool | None) -> tuple[bool, str] | Outcome:
        publisher = self._publisher(tool)
        deadline = time.monotonic() + self.timeout
        while publisher.get_subscription_count() == 0:
            if time.monotonic() >= deadline:
                return Outcome(False, "no_driver", f"nobody subscribes to {tool.name}")
            time.sleep(0.01)
        self.timings["on_wire"] = time.monotonic()
        publisher.publish(self._message(tool, value is not False))
        if value is None:  # a trigger: a pulse
            time.sleep(PULSE)
            publisher.publish(self._message(tool, False))
        return True, f"{tool.kind} {tool.name} set"
