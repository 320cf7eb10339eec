"""What the twin knows about the ROS 2 graph around it: QoS conflicts, topic types, who
publishes which joints, and whether the cell is still alive.

* :class:`QosConflicts` collects the middleware's incompatible-QoS events per topic (a
  reliable subscriber and a best-effort camera never match: the topic looks silent).
* :func:`diagnose` turns a silent topic into a reason: nobody publishes it, it carries
  another type, or its publishers' QoS does not match ours.
* :class:`JointSources` notices a second publisher of the same joints on ``/joint_states``
  (its sequence numbers interleave with the first's) and names the publishing nodes.
* :class:`Watchdog` notices a dead or frozen cell: no joint state for ``timeout`` s while
  this process itself ran on time (a stall of this process is no dead cell).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

#: the types expected on the twin's topics
JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
TRAJECTORY_TYPE = "trajectory_msgs/msg/JointTrajectory"
#: no joint state for this long (s) is a dead cell (joint_state_broadcaster: 50-100 Hz)
WATCHDOG_TIMEOUT = 0.5
#: how often the watchdog looks (s)
WATCHDOG_PERIOD = 0.02
#: a watchdog tick later than this (s) means this process stalled: the gap is not judged
WATCHDOG_LATE = 0.2
#: interleaved sequence numbers on one joint before it counts as published twice
INTERLEAVED = 3


class QosConflicts:
    """Incompatible-QoS events, by topic (filled from the executor's threads)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.by_topic: dict[str, str] = {}

    def subscription_events(self, topic: str) -> Any:
        from rclpy.event_handler import SubscriptionEventCallbacks

        return SubscriptionEventCallbacks(
            incompatible_qos=lambda info: self._note(topic, "publisher offers", info)
        )

    def publisher_events(self, topic: str) -> Any:
        from rclpy.event_handler import PublisherEventCallbacks

        return PublisherEventCallbacks(
            incompatible_qos=lambda info: self._note(topic, "subscriber requests", info)
        )

    def _note(self, topic: str, who: str, info: Any) -> None:
        from rclpy.qos import qos_policy_name_from_kind

        policy = qos_policy_name_from_kind(info.last_policy_kind)
        with self._lock:
            self.by_topic[topic] = (
                f"{topic}: incompatible QoS ({who} an incompatible {policy} policy, "
                f"{info.total_count} endpoint(s))"
            )

    def get(self, topic: str) -> str | None:
        with self._lock:
            return self.by_topic.get(topic)


def _endpoints(node: Any, topic: str, publishers: bool) -> list[Any]:
    try:
        if publishers:
            return list(node.get_publishers_info_by_topic(topic))
        return list(node.get_subscriptions_info_by_topic(topic))
    except Exception:  # the node is going down
        return []


#: what the graph says of an endpoint whose node it has not learned (yet)
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


def node_names(endpoints: list[Any]) -> list[str]:
    names = {
        f"{e.node_namespace.rstrip('/')}/{e.node_name}"
        for e in endpoints
        if e.node_name != UNKNOWN_NODE
    }
    return sorted(names)


def publisher_names(node: Any, topic: str, at_least: int, timeout: float = 1.0) -> list[str]:
    """The nodes publishing ``topic``, waiting up to ``timeout`` s for ``at_least`` of them
    to be known by name (discovery learns an endpoint before its node's name)."""
    deadline = time.monotonic() + timeout
    while True:
        names = node_names(_endpoints(node, topic, True))
        if len(names) >= at_least or time.monotonic() >= deadline:
            return names or ["unknown nodes"]
        time.sleep(0.05)


def diagnose(node: Any, topic: str, expected: str, conflicts: QosConflicts) -> str:
    """Why ``topic`` is silent: the reason in a few words (for a SensingError)."""
    qos = conflicts.get(topic)
    if qos is not None:
        return qos
    publishers = _endpoints(node, topic, True)
    if not publishers:
        return f"{topic} (no publisher)"
    wrong = sorted({e.topic_type for e in publishers if e.topic_type != expected})
    if wrong:
        sources = ", ".join(node_names(publishers))
        return f"{topic} (carries {', '.join(wrong)}, expected {expected}; from {sources})"
    return f"{topic} (published by {', '.join(node_names(publishers))}, nothing received)"


def diagnose_subscribers(node: Any, topic: str, conflicts: QosConflicts) -> str:
    """Why nobody matched the twin's trajectory publisher on ``topic``."""
    qos = conflicts.get(topic)
    if qos is not None:
        return qos
    subscribers = _endpoints(node, topic, False)
    wrong = sorted({e.topic_type for e in subscribers if e.topic_type != TRAJECTORY_TYPE})
    if wrong:
        return (
            f"{topic} (subscribed as {', '.join(wrong)} by {', '.join(node_names(subscribers))}, "
            f"expected {TRAJECTORY_TYPE})"
        )
    return topic


class JointSources:
    """Per joint, the publication sequence numbers heard: a joint whose numbers go back
    and forth has two publishers (two robots, or a second driver, on one topic)."""

    def __init__(self) -> None:
        self._last: dict[str, int] = {}
        self._back: dict[str, int] = {}

    def heard(self, names: list[str], sequence: int) -> None:
        if sequence <= 0:  # the middleware does not number messages
            return
        for name in names:
            last = self._last.get(name)
            if last is not None and sequence <= last:
                self._back[name] = self._back.get(name, 0) + 1
            self._last[name] = sequence

    def doubled(self, joints: tuple[str, ...]) -> list[str]:
        return [j for j in joints if self._back.get(j, 0) >= INTERLEAVED]


class Watchdog:
    """Calls ``on_dead(gap)`` once when no joint state came for ``timeout`` s, and
    ``on_alive()`` when they come again; ``beat()`` is called per joint state."""

    def __init__(
        self,
        on_dead: Callable[[float], None],
        *,
        timeout: float = WATCHDOG_TIMEOUT,
    ) -> None:
        self.timeout = timeout
        self._on_dead = on_dead
        self._last = time.monotonic()
        self._armed = False
        self.dead = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="ros2-watchdog", daemon=True)

    def start(self) -> Watchdog:
        self._thread.start()
        return self

    def beat(self) -> None:
        self._last = time.monotonic()
        self._armed = True
        self.dead = False

    def _run(self) -> None:
        previous = time.monotonic()
        while not self._stop.wait(WATCHDOG_PERIOD):
            now = time.monotonic()
            late = now - previous - WATCHDOG_PERIOD
            previous = now
            if late > WATCHDOG_LATE:
                # This process stalled: joint states may be queued, not missing. Only the
                # stall is excused (the silence before and after it still counts): had it
                # reset the gap, a busy process (late ticks one after another) would never
                # notice a dead cell (CI: a frozen cell went unnoticed for 6 s).
                self._last = min(now, self._last + late)
                continue
            gap = now - self._last
            if self._armed and not self.dead and gap > self.timeout:
                self.dead = True
                self._on_dead(gap)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)
