"""``--twin ros2``: the session's world is whatever answers on ROS 2.

* Motions: an approved plan goes out as ``trajectory_msgs/JointTrajectory`` on each
  device's controller topic (default
  ``/<device>/joint_trajectory_controller/joint_trajectory``, the topic interface of
  ros2_control's joint_trajectory_controller). The motion has succeeded when
  ``/joint_states`` reaches the last point within ``goal_tolerance`` per joint, and
  failed (``not_reached``) when it has not ``goal_time`` seconds after the
  trajectory's end.
* End-effector actions are ``std_srvs`` services per device: ``SetBool`` vacuum
  (true = grasp), ``Trigger`` nail / screw / cut / drill.
* Sensing: one ``geometry_msgs/PoseStamped`` per workpiece (frame ``world``) on
  ``/apprentice/poses/<name>``; the TCPs come from the joint states by forward
  kinematics. After every step the twin waits for poses newer than the step's end,
  so re-detection comes from the cell; a pose topic that stays silent is a
  :class:`~apprentice.ros2.SensingError` (the step is not recorded).
* The twin is published for RViz 2 / Foxglove (``visualization_msgs/MarkerArray`` on
  ``/apprentice/scene``), and each command is announced as JSON on
  ``/apprentice/step`` (latched ``std_msgs/String``) for cells and tools that want
  to know what a trajectory is for.

Plans are the kinematic twin's tool paths turned into joint trajectories by IK on
the twin's kinematic model of the cell (no collision checking over ROS 2 yet).
"""

from __future__ import annotations

import json
import os
import random
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from apprentice.errors import PlanningError, UnknownNameError
from apprentice.primitives.registry import Registry, default_registry
from apprentice.ros2 import SensingError, require_rclpy
from apprentice.ros2.acting import Acting
from apprentice.ros2.config import (
    DECISION,
    JOINT_STATES,
    SCENE,
    STEP,
    CellWire,
    DeviceWire,
    cell_wire,
)
from apprentice.ros2.connect import Connecting
from apprentice.site.model import Site
from apprentice.twin.base import MotionRequest, Outcome, Plan, SceneView, Twin
from apprentice.twin.kinematic import TOOL_SPEED, KinematicTwin
from apprentice.twin.world import WorldScene, WorldState

#: How long setup waits for the cell to appear (s).
CONNECT_TIMEOUT = 15.0
#: A pose or joint state older than this is stale (s); a step waits this long for fresh ones.
STALE_AFTER = 2.0
#: Joint states heard after a wait's timeout before a silent topic counts as silent.
HEARD_WHILE_SILENT = 10
#: A wait in which the joint states stop too ends at this many times its timeout.
STALL_FACTOR = 4.0
#: How long past a motion's deadline a joint state to judge it by is awaited (s).
STALL_GRACE = 2.0
#: How long a service may take to appear and to answer (s).
SERVICE_TIMEOUT = 5.0
#: Shortest time between two trajectory points (s).
MIN_SEGMENT = 0.05
#: A joint state farther than this from the trajectory's path (rad or m, any joint) is a
#: divergence: the motion fails at once and the arm is told to hold.
PATH_TOLERANCE = 0.2
#: How plans are made ($APPRENTICE_ROS2_PLANNER).
PLANNERS = ("kinematic", "mujoco")


def _off_path(q: np.ndarray, path: np.ndarray) -> tuple[float, int]:
    """How far (largest joint difference) ``q`` is from the polyline ``path``, and the joint."""
    if len(path) == 1:
        d = np.abs(q - path[0])
        return float(np.max(d)), int(np.argmax(d))
    a, b = path[:-1], path[1:]
    ab = b - a
    length = np.einsum("ij,ij->i", ab, ab)
    t = np.clip(np.einsum("ij,ij->i", q - a, ab) / np.maximum(length, 1e-12), 0.0, 1.0)
    residual = np.abs(q - (a + ab * t[:, None]))
    worst = residual.max(axis=1)
    best = int(np.argmin(worst))
    return float(worst[best]), int(np.argmax(residual[best]))


class Ros2Twin(Connecting, Acting, Twin):
    """The ROS 2 backend (``make_twin("ros2")``)."""

    name = "ros2"

    def __init__(
        self,
        registry: Registry | None = None,
        *,
        connect_timeout: float = CONNECT_TIMEOUT,
        stale_after: float = STALE_AFTER,
        service_timeout: float = SERVICE_TIMEOUT,
        node_name: str = "apprentice_twin",
        planner: str | None = None,
    ) -> None:
        self._registry = registry or default_registry()
        chosen = planner or os.environ.get("APPRENTICE_ROS2_PLANNER") or "kinematic"
        if chosen not in PLANNERS:
            raise UnknownNameError("ROS 2 planner", chosen, PLANNERS)
        #: kinematic: tool paths + IK (fast); mujoco: IK branches + OMPL, collision-checked
        self.planner = chosen
        self._physics: Any = None
        self.connect_timeout = connect_timeout
        self.stale_after = stale_after
        self.service_timeout = service_timeout
        self._node_name = node_name
        self._kinematic: KinematicTwin | None = None
        self._ros: Any = None
        self._joints: Any = None
        self._wire: CellWire | None = None
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        #: joint name -> (position, monotonic receive time)
        self._joint_state: dict[str, tuple[float, float]] = {}
        #: joint name -> header stamp (ns) of its latest joint state
        self._joint_stamps: dict[str, int] = {}
        #: workpiece -> (pose message, monotonic receive time, header stamp in ns)
        self._poses: dict[str, tuple[Any, float, int]] = {}
        #: header stamp (ns) of the joint state that showed the last motion arrived
        self._arrival_stamp: int | None = None
        self._step_id = 0
        self._joint_stamp = 0
        self._clients: dict[str, Any] = {}
        self._last_plan: Plan | None = None
        self._current: MotionRequest | None = None
        #: timings of the last execution (monotonic s): approval -> on the wire, arrival
        self.timings: dict[str, float] = {}
        self.joint_messages = 0
        #: set by stop() (any thread): motions in flight are held, new ones refused
        self._stopped = threading.Event()
        #: why the cell counts as dead (the watchdog's verdict), or None
        self._dead: str | None = None
        self._watchdog: Any = None
        self._tools: Any = None
        from apprentice.ros2.graph import JointSources, QosConflicts

        self._qos = QosConflicts()
        self._sources = JointSources()

    # -- accessors --------------------------------------------------------------------
    @property
    def world(self) -> WorldState:
        """The twin's picture of the world: sensed poses and TCPs, plus what it did."""
        if self._kinematic is None:
            raise RuntimeError("Ros2Twin.setup(site) has not been called")
        return self._kinematic.world

    @property
    def wire(self) -> CellWire:
        if self._wire is None:
            raise RuntimeError("Ros2Twin.setup(site) has not been called")
        return self._wire

    # -- setup ----------------------------------------------------------------------------
    def setup(self, site: Site, *, rng: random.Random | None = None) -> None:
        require_rclpy()
        from geometry_msgs.msg import PoseStamped
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from trajectory_msgs.msg import JointTrajectory
        from visualization_msgs.msg import MarkerArray

        from apprentice.ros2.graph import JointSources, QosConflicts, Watchdog
        from apprentice.ros2.kinematics import JointModel
        from apprentice.ros2.node import RosNode, latched_qos, reliable_qos, sensor_qos
        from apprentice.ros2.tools import ToolDrivers

        self.close()
        self._wire = cell_wire(site)
        self._joints = JointModel(site)
        if self.planner == "mujoco":
            from apprentice.twin.mujoco.backend import MujocoTwin

            self._physics = MujocoTwin(self._registry)
            self._physics.setup(site, rng=random.Random(site.simulation.seed))
        # The kinematic twin plans tool paths; its world is this twin's picture of the cell.
        self._kinematic = KinematicTwin(self._registry)
        self._kinematic.setup(site, rng=rng)
        self._ros = RosNode(self._node_name)
        node = self._ros.node
        self._qos, self._sources, self._dead = QosConflicts(), JointSources(), None
        # Sensor-data QoS (best effort) for what the cell senses: it hears best-effort cameras
        # and reliable publishers alike; trajectories go out reliable.
        joint_qos = sensor_qos()
        joint_qos.depth = 20
        node.create_subscription(
            JointState,
            JOINT_STATES,
            self._on_joint_state,
            joint_qos,
            event_callbacks=self._qos.subscription_events(JOINT_STATES),
        )
        for name, topic in self.wire.pose_topics.items():
            node.create_subscription(
                PoseStamped,
                topic,
                lambda msg, n=name: self._on_pose(n, msg),
                sensor_qos(),
                event_callbacks=self._qos.subscription_events(topic),
            )
        self._trajectory_pubs = {
            w.device: node.create_publisher(
                JointTrajectory,
                w.trajectory_topic,
                reliable_qos(),
                event_callbacks=self._qos.publisher_events(w.trajectory_topic),
            )
            for w in self.wire.devices.values()
        }
        self._tools = ToolDrivers(node, self.service_timeout)
        self._watchdog = Watchdog(self._on_dead).start()
        self._step_pub = node.create_publisher(String, STEP, latched_qos())
        self._scene_pub = node.create_publisher(MarkerArray, SCENE, latched_qos())
        self._decision_pub = node.create_publisher(String, DECISION, latched_qos())
        self._wait_for_cell()
        self._wait_for_controllers()
        self._check_description()
        self._refresh()
        self.publish_scene()

    def _on_dead(self, gap: float) -> None:
        with self._changed:
            self._dead = (
                f"the cell went silent: no joint state on {JOINT_STATES} for {gap:.2f} s "
                "(dead or frozen controller)"
            )
            self._changed.notify_all()

    def _on_joint_state(self, msg: Any, info: Any) -> None:
        now = time.monotonic()
        if self._watchdog is not None:
            self._watchdog.beat()
        if info is not None:
            self._sources.heard(list(msg.name), int(info.get("publication_sequence_number", 0)))
        with self._changed:
            self._dead = None
            for name, position in zip(msg.name, msg.position, strict=False):
                self._joint_state[name] = (float(position), now)
            self.joint_messages += 1
            self._joint_stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            for name in msg.name:
                self._joint_stamps[name] = self._joint_stamp
            self._changed.notify_all()

    def _on_pose(self, name: str, msg: Any) -> None:
        now = time.monotonic()
        with self._changed:
            stamp = msg.header.stamp
            self._poses[name] = (msg.pose, now, stamp.sec * 1_000_000_000 + stamp.nanosec)
            self._changed.notify_all()

    def _missing(self, since: float, stamp: int | None = None) -> list[str]:
        """Topics with no message received after ``since`` (monotonic s) or, given
        ``stamp`` (the cell's clock, ns), none stamped at or after it."""
        missing: list[str] = []
        # With a stamp, only the cell's clock counts: a pose published mid-motion and
        # delivered after the arrival was noticed is received late but shows the board
        # where it was (CI: a held sheet sensed 0.100 m short of its target).
        for wire in self.wire.devices.values():
            stale = [
                j
                for j in wire.joint_names
                if (
                    self._joint_stamps.get(j, -1) < stamp
                    if stamp is not None
                    else self._joint_state.get(j, (0, -1.0))[1] < since
                )
            ]
            if stale:
                missing.append(f"{JOINT_STATES} ({wire.device}: {', '.join(stale)})")
        for name, topic in self.wire.pose_topics.items():
            _, received, stamped = self._poses.get(name, (None, -1.0, -1))
            if stamped < stamp if stamp is not None else received < since:
                missing.append(topic)
        return missing

    def _wait_fresh(
        self,
        since: float,
        timeout: float,
        what: str,
        stamp: int | None = None,
        *,
        patient: bool = True,
    ) -> None:
        """Until every topic has a message after ``since`` (or stamped from ``stamp``).

        A topic is silent when nothing came on it for ``timeout`` s and then still
        nothing while the cell went on being heard (HEARD_WHILE_SILENT joint states
        after the timeout): a stall of this whole process (a long GC pass, a loaded
        machine) delays every topic alike, with their messages queued, and is no silent
        camera. Should the joint states stop too, the wait ends at ``STALL_FACTOR *
        timeout``. ``patient=False``: at ``timeout``, whatever was heard (connecting,
        where nothing may have been heard yet).
        """
        start = time.monotonic()
        deadline = start + timeout
        hard = start + (STALL_FACTOR * timeout if patient else timeout)
        with self._changed:
            heard_from: int | None = None  # joint states counted when the timeout passed
            while True:
                missing = self._missing(since, stamp)
                if not missing:
                    return
                if self._dead is not None:
                    raise SensingError(f"{self.world.site.source}: {what}: {self._dead}")
                now = time.monotonic()
                if now >= hard:
                    break
                if now < deadline:
                    self._changed.wait(deadline - now)
                    continue
                if heard_from is None:
                    heard_from = self.joint_messages
                elif self.joint_messages - heard_from >= HEARD_WHILE_SILENT:
                    break
                self._changed.wait(0.05)
        if self._ros is not None:
            missing = [self._diagnosed(topic) for topic in missing]
        shown = ", ".join(missing[:6]) + (
            f" and {len(missing) - 6} more" if len(missing) > 6 else ""
        )
        raise SensingError(f"{self.world.site.source}: {what}: nothing heard on {shown}")

    # -- sensing ---------------------------------------------------------------------------
    def _q(self, wire: DeviceWire) -> np.ndarray:
        with self._lock:
            raw = [self._joint_state[j][0] for j in wire.joint_names]
        return np.array(wire.from_wire(raw), dtype=float)

    def _refresh(self) -> None:
        """The twin's world from the latest messages; stale topics are an error."""
        from apprentice.ros2.messages import pose_from_msg

        world = self.world
        self._wait_fresh(time.monotonic() - self.stale_after, self.stale_after, "stale sensing")
        with self._lock:
            poses = {name: entry[0] for name, entry in self._poses.items()}
        site = world.site
        for name, msg in poses.items():
            reference = world.poses.get(name) or site.component(name).pose
            try:
                world.poses[name] = pose_from_msg(msg, reference)
            except ValueError as exc:
                raise SensingError(f"{site.source}: pose of {name}: {exc}") from None
        for wire in self.wire.devices.values():
            world.tcp[wire.device] = self._joints.fk(
                wire.device, self._q(wire), world.tcp[wire.device]
            )

    def sense(self) -> SceneView:
        self._refresh()
        return WorldScene(self.world, None)  # detection noise is the cell's, not added here

    # -- planning ----------------------------------------------------------------------------
    def plan(self, request: MotionRequest, *, rejected: Sequence[Plan] = ()) -> Plan:
        assert self._kinematic is not None
        base = self._kinematic.plan(request, rejected=rejected)
        if request.primitive not in ("Reach", "Withdraw"):
            self._last_plan = base
            return base
        wire = self.wire.devices[request.device]
        if self._physics is not None:
            plan = self._physics_plan(request, rejected, wire)
            self._last_plan = plan
            self._current = request
            self.publish_scene()
            return plan
        q0 = self._q(wire)
        points, tool = self._joints.path(request.device, base.tool_path, q0)
        speed = self._joints.cell.devices[request.device].speed
        times = [0.0]
        for a, b, qa, qb in zip(tool, tool[1:], points, points[1:], strict=False):
            joint_time = float(np.max(np.abs(qb - qa) / speed))
            times.append(times[-1] + max(a.distance_to(b) / TOOL_SPEED, joint_time, MIN_SEGMENT))
        plan = Plan(
            request,
            tuple(tool),
            tuple(times),
            wire.joint_names,
            tuple(tuple(float(v) for v in q) for q in points),
            planner="kinematic+ik",
            alternative=base.alternative,
            data={"trajectory_topic": wire.trajectory_topic},
        )
        self._last_plan = plan
        self._current = request
        self.publish_scene()
        return plan

    def _physics_plan(
        self, request: MotionRequest, rejected: Sequence[Plan], wire: DeviceWire
    ) -> Plan:
        """The MuJoCo twin's plan (IK branches, OMPL, collision checks) from the sensed state."""
        import mujoco

        physics = self._physics
        world, mine = physics.world, self.world
        cell, data = physics.cell, physics.data
        for w in self.wire.devices.values():
            dm = cell.devices[w.device]
            q = self._q(w)
            data.qpos[dm.qpos_adr] = q
            data.ctrl[dm.actuator_ids] = q
        mujoco.mj_kinematics(cell.model, data)
        world.poses.update(mine.poses)
        world.tcp.update(mine.tcp)
        for device, held in mine.holding.items():
            if world.holding.get(device) == held:
                continue
            if world.holding.get(device) is not None:
                physics._detach(device)
                world.detach(device)
            if held is not None:
                world.holding[device] = held
                world.grip[device] = mine.grip[device]
                physics._attach(device, held)
        physics._sync_materials()
        model_names = cell.devices[request.device].joint_names
        earlier = [
            Plan(p.request, p.tool_path, p.times, model_names, p.joint_trajectory) for p in rejected
        ]
        plan = physics.plan(request, rejected=earlier)
        return Plan(
            request,
            plan.tool_path,
            plan.times,
            wire.joint_names,
            plan.joint_trajectory,
            planner=f"mujoco:{plan.planner}",
            alternative=plan.alternative,
            data={**plan.data, "trajectory_topic": wire.trajectory_topic},
        )

    # -- execution -----------------------------------------------------------------------------
    def _announce(self, request: MotionRequest) -> None:
        from std_msgs.msg import String

        self._step_id += 1
        self._step_pub.publish(
            String(
                data=json.dumps(
                    {
                        "id": self._step_id,
                        "primitive": request.primitive,
                        "device": request.device,
                        "workpiece": request.workpiece,
                        "component": request.component,
                        "role": request.role,
                        "instance": request.instance,
                        "method": request.method,
                    }
                )
            )
        )

    # -- stop ------------------------------------------------------------------------------
    def stop(self) -> bool:
        """Hold every arm now (an empty trajectory: joint_trajectory_controller stops) and
        fail the motion in flight as ``stopped``; execute nothing until resume()."""
        from apprentice.ros2.messages import trajectory_msg

        self._stopped.set()
        if self._ros is not None and self._wire is not None:
            for device, publisher in self._trajectory_pubs.items():
                publisher.publish(trajectory_msg(self.wire.devices[device].joint_names, (), ()))
        with self._changed:
            self._changed.notify_all()  # wake a motion waiting for its arrival
        return True

    def resume(self) -> None:
        self._stopped.clear()

    @property
    def stopped(self) -> bool:
        return self._stopped.is_set()

    def execute(self, plan: Plan) -> Outcome:
        approved = time.monotonic()
        request = plan.request
        self._current = request
        self.timings = {"approved": approved}
        if self._stopped.is_set():
            return Outcome(
                False,
                "stopped",
                f"{request.device}: the cell is stopped; a supervisor must resume first",
            )
        try:
            if request.primitive in ("Reach", "Withdraw"):
                outcome = self._move(plan)
            else:
                outcome = self._act(plan)
        finally:
            self.publish_scene()
        return outcome

    def _move(self, plan: Plan) -> Outcome:
        from apprentice.ros2.messages import trajectory_msg

        request = plan.request
        wire = self.wire.devices[request.device]
        world = self.world
        q_now = self._q(wire)
        start = np.array(plan.joint_trajectory[0]) if plan.joint_trajectory else q_now
        if not plan.joint_trajectory or float(np.max(np.abs(start - q_now))) > wire.goal_tolerance:
            try:  # the arm is not where the plan starts: plan again from where it is
                plan = self.plan(request)
            except PlanningError as failure:
                return Outcome(False, failure.kind, str(failure), failure.data)
        # on the wire: the controller's joint names, zeros and directions
        points = [wire.to_wire(q) for q in plan.joint_trajectory]
        goal = np.array(points[-1])
        if self._dead is not None:
            raise SensingError(f"{world.site.source}: {request.primitive}: {self._dead}")
        self._check_joint_sources()
        self._announce(request)
        sent = time.monotonic()
        self._trajectory_pubs[request.device].publish(
            trajectory_msg(plan.joint_names, points, plan.times)
        )
        self.timings["on_wire"] = time.monotonic()
        deadline = sent + plan.times[-1] + wire.goal_time
        # the controller goes from where the arm is to the first point, then along the path
        path = np.vstack([wire.to_wire(self._q(wire)), np.array(points, dtype=float)])
        error = self._wait_arrival(wire, goal, sent, deadline, path)
        if error is not None:  # hold where it is (an empty trajectory stops the controller)
            self._trajectory_pubs[request.device].publish(trajectory_msg(plan.joint_names, (), ()))
            if error[0] == "cell_silent":  # the job stops here; `resume` goes on
                raise SensingError(
                    f"{world.site.source}: {request.primitive} of {request.device} "
                    f"({request.workpiece}): {self._dead or 'the cell went silent'}; the "
                    "step is not recorded (resume the job once the cell is back)"
                )
            self._wait_still(wire, time.monotonic())
        arrived = time.monotonic()
        self.timings["arrived"] = arrived
        # poses the cell stamped with (or after) the joint state that showed the arrival
        stamp = self._arrival_stamp if error is None else None
        self._wait_fresh(
            arrived, self.stale_after, f"re-detection after {request.primitive}", stamp
        )
        self._refresh()
        self.timings["sensed"] = time.monotonic()
        slipped = self._slipped(request.device)
        if error is None and slipped is not None:
            return slipped
        if error is not None:
            kind, worst, joint = error
            if kind == "diverged":
                text = (
                    f"{request.device} left its trajectory ({joint} {worst:.3f} off the path, "
                    f"tolerance {PATH_TOLERANCE}); told to hold"
                )
            elif kind == "stopped":
                text = (
                    f"{request.device} was stopped by an operator mid-motion ({joint} "
                    f"{worst:.3f} short of the goal); held where it is"
                )
            else:
                text = (
                    f"{request.device} did not reach the end of its trajectory within "
                    f"{plan.times[-1] + wire.goal_time:.1f} s ({joint} is {worst:.3f} off)"
                )
            return Outcome(False, kind, text, {"error": round(worst, 6), "joint": joint})
        device = request.device
        if request.primitive == "Reach":
            world.withdrawn_from[device] = None
            if request.role == "material" and request.component is not None:
                world.assigned[request.workpiece] = request.component
        else:
            world.withdrawn_from[device] = request.workpiece
        return Outcome(True, data={"duration": round(arrived - sent, 3)})

    def _wait_arrival(
        self, wire: DeviceWire, goal: np.ndarray, sent: float, deadline: float, path: np.ndarray
    ) -> tuple[str, float, str] | None:
        """None once the joint states (received after ``sent``) are at ``goal``; else
        ``("diverged" | "not_reached" | "stopped", error, joint)``."""
        names = wire.joint_names
        worst: tuple[float, str] = (float("inf"), names[0])
        judged_from: int | None = None  # joint states counted when the deadline passed
        with self._changed:
            while True:
                states = [self._joint_state.get(j, (float("nan"), -1.0)) for j in names]
                if all(t > sent for _, t in states):
                    q = np.array([p for p, _ in states])
                    errors = np.abs(q - goal)
                    k = int(np.argmax(errors))
                    worst = (float(errors[k]), names[k])
                    if worst[0] <= wire.goal_tolerance:
                        self.timings["last_joint_state"] = max(t for _, t in states)
                        self._arrival_stamp = self._joint_stamp
                        return None
                    off, joint = _off_path(q, path)
                    if off > PATH_TOLERANCE:
                        return "diverged", off, names[joint]
                if self._stopped.is_set():
                    return "stopped", worst[0], worst[1]
                if self._dead is not None:
                    return "cell_silent", worst[0], worst[1]
                now = time.monotonic()
                if now >= deadline:
                    # The verdict rests on a joint state received after the deadline: a
                    # stall of this process may have kept the arrival in the queue.
                    if judged_from is None:
                        judged_from = self.joint_messages
                    elif self.joint_messages > judged_from or now >= deadline + STALL_GRACE:
                        return "not_reached", worst[0], worst[1]
                    self._changed.wait(0.05)
                    continue
                self._changed.wait(min(deadline - now, 0.1))

    def _wait_still(self, wire: DeviceWire, since: float, timeout: float = 2.0) -> None:
        """Until two joint states received after ``since`` agree (the arm has stopped)."""
        deadline = time.monotonic() + timeout
        previous: np.ndarray | None = None
        seen = -1.0
        with self._changed:
            while time.monotonic() < deadline:
                states = [self._joint_state.get(j, (float("nan"), -1.0)) for j in wire.joint_names]
                newest = min(t for _, t in states)
                if newest > since and newest != seen:
                    seen = newest
                    q = np.array([p for p, _ in states])
                    if previous is not None and float(np.max(np.abs(q - previous))) < 1e-6:
                        return
                    previous = q
                self._changed.wait(0.05)

    # -- the pending decision ------------------------------------------------------------------
    def session_observer(self, event: object) -> None:
        """Publishes each pending decision as JSON on ``/apprentice/decision`` (latched), and
        ``{"kind": "finished"}`` at the end: subscribe it to the session (run_site does)."""
        from apprentice.sequencing.events import DecisionRequested, PlanProposed, SessionFinished

        if self._ros is None or not self._ros.context.ok():
            return
        from std_msgs.msg import String

        if isinstance(event, DecisionRequested | PlanProposed):
            data = event.decision.to_json()
        elif isinstance(event, SessionFinished):
            data = {"kind": "finished"}
        else:
            return
        self._decision_pub.publish(String(data=json.dumps(data, default=str)))

    # -- visualisation ---------------------------------------------------------------------------
    def publish_scene(self) -> None:
        """The twin as markers on ``/apprentice/scene`` (latched)."""
        if self._ros is None or self._kinematic is None:
            return
        from apprentice.ros2.messages import scene_markers

        current = self._current
        plan = self._last_plan
        self._scene_pub.publish(
            scene_markers(
                self._ros.now_msg(),
                self._joints.cell,
                self.world,
                current_workpiece=current.workpiece if current else None,
                current_instance=current.instance if current else None,
                tool_path=plan.tool_path if plan is not None else (),
            )
        )

    def close(self) -> None:
        if self._physics is not None:
            self._physics.close()
            self._physics = None
        if self._ros is not None:
            if self._ros.context.ok():  # let viewers get the last scene and decision
                from rclpy.duration import Duration

                for publisher in (self._scene_pub, self._decision_pub, self._step_pub):
                    publisher.wait_for_all_acked(Duration(seconds=1.0))
            self._ros.close()
            self._ros = None
        if self._watchdog is not None:
            self._watchdog.close()
            self._watchdog = None
        self._tools = None
