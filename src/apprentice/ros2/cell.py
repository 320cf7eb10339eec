"""The simulated cell as a ROS 2 node (``apprentice ros2 cell SITE``).

It plays the part Gazebo + ros2_control play in the paper: it takes
``trajectory_msgs/JointTrajectory`` on each device's controller topic and executes
it in a twin, publishes ``/joint_states`` (``--rate``, default 50 Hz) and one
``geometry_msgs/PoseStamped`` per workpiece (frame ``world``) on
``/apprentice/poses/<name>``, and serves the end-effector services
(``std_srvs/SetBool`` vacuum, ``std_srvs/Trigger`` nail / screw / cut / drill).

``--twin kinematic`` interpolates trajectories in joint space (``--speed`` times
faster than real time) and moves the TCP by forward kinematics; ``--twin mujoco``
also runs every received trajectory through the MuJoCo twin (servos, contacts), so a
motion that touches something fails there and the arm stays where it was.

The site's ``simulation.faults`` fire here, as in the in-process twins: an
``unreachable`` fault makes the controller ignore the trajectory (it never reaches
its goal), ``slip`` / ``misfire`` fail the service, ``drift`` moves the released
material. To know which primitive and workpiece a command belongs to, the cell
reads the JSON step announcements that ``--twin ros2`` publishes on
``/apprentice/step``; a command without one (another client) runs without faults.
Service answers are ``success`` plus ``message``: the grasped material's name, or
``kind: explanation`` on failure.
"""

from __future__ import annotations

import json
import random
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from apprentice.primitives.registry import Registry, default_registry
from apprentice.ros2.config import (
    JOINT_STATES,
    STEP,
    CellWire,
    DeviceWire,
    cell_wire,
)
from apprentice.ros2.kinematics import JointModel
from apprentice.ros2.node import RosNode, latched_qos, sensor_qos
from apprentice.scene.at import at
from apprentice.scene.pose import Pose
from apprentice.site.model import Site
from apprentice.twin.world import WorldState

#: How long a command waits for its step announcement (s; generous: a loaded machine
#: may deliver the announcement after the command).
STEP_WAIT = 2.0
#: Poses are published this often (Hz) while nothing moves; with every joint state
#: while something does, and at once after a change.
POSE_RATE = 25.0


@dataclass
class Step:
    """A step announcement of ``--twin ros2`` (what the next command is for)."""

    id: int
    primitive: str
    device: str
    workpiece: str | None = None
    component: str | None = None
    role: str | None = None
    instance: str | None = None
    method: str | None = None

    @classmethod
    def from_json(cls, text: str) -> Step:
        data = json.loads(text)
        return cls(
            int(data.get("id", 0)),
            str(data["primitive"]),
            str(data["device"]),
            data.get("workpiece"),
            data.get("component"),
            data.get("role"),
            data.get("instance"),
            data.get("method"),
        )


@dataclass
class Motion:
    """A trajectory being followed by one device."""

    points: np.ndarray
    times: np.ndarray
    started: float
    step: Step | None


class SimulatedCell:
    """The cell node. ``start()`` brings it up; ``close()`` takes it down."""

    def __init__(
        self,
        site: Site,
        *,
        twin: str = "kinematic",
        rate: float = 50.0,
        speed: float = 1.0,
        registry: Registry | None = None,
        node_name: str = "apprentice_cell",
    ) -> None:
        if twin not in ("kinematic", "mujoco"):
            raise ValueError(f"cell twin {twin!r} not in ('kinematic', 'mujoco')")
        if rate < 50.0:
            raise ValueError("joint states are published at >= 50 Hz")
        self.site = site
        self.twin_name = twin
        self.rate = rate
        self.speed = speed
        self.wire: CellWire = cell_wire(site)
        self.registry = registry or default_registry()
        self._node_name = node_name
        self._lock = threading.RLock()
        self._physics_lock = threading.Lock()
        self._steps_changed = threading.Condition(self._lock)
        self._rng = random.Random(site.simulation.seed)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._ros: RosNode | None = None
        self._physics: Any = None
        self.world = WorldState(site, self.registry)
        self.joints = JointModel(site)
        self.q: dict[str, np.ndarray] = {}
        if twin == "mujoco":
            from apprentice.twin.mujoco.backend import MujocoTwin

            self._physics = MujocoTwin(self.registry)
            self._physics.setup(site, rng=random.Random(site.simulation.seed))
            self.world = self._physics.world  # one world: the physics twin's
            for device in site.cell:
                self.q[device.name] = self._physics.configuration(device.name)
        else:
            for device in site.cell:
                q = self.joints.home(device.name)
                self.q[device.name] = q
                self.world.tcp[device.name] = self.joints.fk(device.name, q, device.home_pose)
        self._motions: dict[str, Motion | None] = {d.name: None for d in site.cell}
        self._queued: dict[str, deque[tuple[Any, float]]] = {d.name: deque() for d in site.cell}
        self._steps: dict[str, deque[Step]] = {d.name: deque() for d in site.cell}
        #: when poses are next due (monotonic s; 0: at once)
        self._pose_due = 0.0
        self._last_diagnostics = 0.0
        #: when each joint state went out (monotonic s), for the diagnostics' rate
        self.published: deque[float] = deque(maxlen=200)
        self.pose_rate = POSE_RATE
        #: workpieces whose pose topic is silent (a camera that lost sight of them)
        self.muted: set[str] = set()
        #: devices whose controller ignores every trajectory (it never reaches its goal)
        self.stalled: set[str] = set()
        #: devices whose controller leaves the path by this much on joint 1 (rad) mid-motion
        self.detour: dict[str, float] = {}
        #: while set, the cell publishes nothing at all (a stalled machine or network)
        self.frozen = threading.Event()
        self.log: list[str] = []
        self.joint_state_count = 0
        #: empty trajectories received (a client telling the controller to hold)
        self.holds = 0
        self.trajectories = 0
        #: the cell's URDF (published on /robot_description at configure)
        self.urdf = ""
        self._description_pub: Any = None
        self._diagnostics_pub: Any = None
        #: set once a client announced a step on /apprentice/step (only then are steps awaited)
        self.announcing = False

    # -- life cycle -------------------------------------------------------------------
    def start(self, *, autostart: bool = True) -> SimulatedCell:
        """Bring the node up as a lifecycle node (unconfigured); ``autostart`` configures and
        activates it at once, else a lifecycle manager does (``/<node>/change_state``)."""
        from apprentice.ros2.cell_node import lifecycle_node_class

        self._ros = RosNode(self._node_name, threads=4, node_class=lifecycle_node_class(self))
        if autostart:
            self._ros.node.trigger_configure()
            self._ros.node.trigger_activate()
        return self

    def configure(self) -> None:
        """Publishers, subscriptions and services (the lifecycle's configure)."""
        from geometry_msgs.msg import PoseStamped
        from rclpy.callback_groups import ReentrantCallbackGroup
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from std_srvs.srv import SetBool, Trigger
        from trajectory_msgs.msg import JointTrajectory

        from apprentice.ros2.cell_node import declare_parameters, describe

        assert self._ros is not None
        node = self._ros.node
        declare_parameters(self)
        describe(self)
        group = ReentrantCallbackGroup()
        self._joint_pub = node.create_publisher(JointState, JOINT_STATES, 10)
        self._pose_pubs = {
            name: node.create_publisher(PoseStamped, topic, sensor_qos())
            for name, topic in self.wire.pose_topics.items()
        }
        node.create_subscription(String, STEP, self._on_step, latched_qos(), callback_group=group)
        self._services = []
        for wire in self.wire.devices.values():
            node.create_subscription(
                JointTrajectory,
                wire.trajectory_topic,
                lambda msg, w=wire: self._on_trajectory(w, msg),
                10,
                callback_group=group,
            )
            device = self.site.device(wire.device)
            for action, name in wire.services.items():
                if action == "vacuum":
                    if "Grasp" not in device.primitives:
                        continue
                    self._services.append(
                        node.create_service(
                            SetBool,
                            name,
                            lambda req, resp, w=wire: self._on_vacuum(w, req, resp),
                            callback_group=group,
                        )
                    )
                    continue
                primitive = action.capitalize()
                if primitive not in device.primitives:
                    continue
                self._services.append(
                    node.create_service(
                        Trigger,
                        name,
                        lambda req, resp, w=wire, p=primitive: self._on_tool(w, p, resp),
                        callback_group=group,
                    )
                )

    def activate(self) -> None:
        """Start publishing and following trajectories (the lifecycle's activate)."""
        from apprentice.ros2.cell_node import read_parameters

        read_parameters(self)
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="cell-loop", daemon=True)
        self._thread.start()

    def deactivate(self) -> None:
        """Stop publishing (the lifecycle's deactivate): the cell is silent, as a stopped
        controller manager is."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._ros is not None:
            self._ros.close()
        if self._physics is not None:
            self._physics.close()
            self._physics = None

    def __enter__(self) -> SimulatedCell:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _note(self, text: str) -> None:
        self.log.append(text)
        if self._ros is not None:
            self._ros.node.get_logger().info(text)

    # -- step announcements -------------------------------------------------------------
    def _on_step(self, msg: Any) -> None:
        try:
            step = Step.from_json(msg.data)
        except (ValueError, KeyError, TypeError) as exc:
            self._note(f"ignored a step announcement that is not valid JSON: {exc}")
            return
        with self._steps_changed:
            self.announcing = True
            queue = self._steps.get(step.device)
            if queue is None:
                return
            if any(s.id == step.id for s in queue):
                return
            queue.append(step)
            self._steps_changed.notify_all()

    def _take_step(self, device: str, primitives: Sequence[str]) -> Step | None:
        """The oldest announced, unused step of ``device`` for one of ``primitives``; a client
        that never announced steps is not waited for (no private side channel needed)."""
        deadline = time.monotonic() + (STEP_WAIT if self.announcing else 0.0)
        with self._steps_changed:
            while True:
                queue = self._steps[device]
                while queue and queue[0].primitive not in primitives:
                    queue.popleft()  # announced, then never commanded
                if queue:
                    return queue.popleft()
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._steps_changed.wait(left)

    def _injected(self, step: Step | None) -> str | None:
        """The kind of an injected fault that stops this command (site simulation.faults)."""
        if step is None or step.workpiece is None:
            return None
        fault = self.world.faults.take(step.primitive, step.workpiece)
        if fault is None:
            return None
        if fault.effective_kind in ("unreachable", "misfire", "slip"):
            return fault.effective_kind
        self._pending_drift = fault
        return None

    _pending_drift: Any = None

    # -- trajectories ---------------------------------------------------------------------
    def _on_trajectory(self, wire: DeviceWire, msg: Any) -> None:
        if not msg.points:  # joint_trajectory_controller: an empty trajectory means hold
            with self._lock:
                self.holds += 1
                if self._motions[wire.device] is not None:
                    self._note(f"{wire.device}: told to hold; the trajectory is stopped")
                self._motions[wire.device] = None
            return
        self.trajectories += 1
        names = list(msg.joint_names)
        if sorted(names) != sorted(wire.joint_names):
            self._note(
                f"{wire.device}: ignored a trajectory for joints {names} "
                f"(expected {list(wire.joint_names)})"
            )
            return
        order = [names.index(j) for j in wire.joint_names]
        points = np.array(
            [wire.from_wire([p.positions[i] for i in order]) for p in msg.points], dtype=float
        )
        times = np.array(
            [float(p.time_from_start.sec) + p.time_from_start.nanosec * 1e-9 for p in msg.points]
        )
        step = self._take_step(wire.device, ("Reach", "Withdraw"))
        with self._lock:
            kind = self._injected(step)
            if kind is not None or wire.device in self.stalled:
                why = f"injected {kind} fault" if kind else "stalled controller"
                self._note(f"{wire.device}: {why}: the trajectory is not followed")
                return
            if (
                step is not None
                and step.role == "material"
                and step.component is not None
                and step.primitive == "Reach"
                and step.workpiece is not None
            ):
                self.world.assigned[step.workpiece] = step.component
            physics = self._physics is not None
            if not physics:
                current = self.q[wire.device]
                if times[0] > 0.0 or float(np.max(np.abs(points[0] - current))) > 1e-6:
                    points = np.vstack([current, points])  # start from where the arm is
                    times = np.concatenate([[0.0], times if times[0] > 0.0 else times + 1e-3])
                self._motions[wire.device] = Motion(points, times, time.monotonic(), step)
                return
        # MuJoCo: simulated outside the cell's lock, so joint states keep flowing meanwhile
        self._run_physics(wire, points, times, step)

    def _run_physics(
        self, wire: DeviceWire, points: np.ndarray, times: np.ndarray, step: Step | None
    ) -> None:
        """Execute in MuJoCo: servos follow the trajectory, contacts are checked."""
        from apprentice.twin.base import MotionRequest, Plan

        physics = self._physics
        device = wire.device
        with self._physics_lock:
            current = physics.configuration(device)
        if float(np.max(np.abs(points[0] - current))) > 1e-6:
            points = np.vstack([current, points])
            times = np.concatenate([[0.0], times + 1e-3])
        primitive = step.primitive if step is not None else "Reach"
        request = MotionRequest(
            primitive,
            device,
            step.workpiece or "" if step is not None else "",
            (),
            step.component if step is not None else None,
            role=step.role if step is not None else None,
        )
        reference = self.world.tcp[device]
        tool_path = tuple(self.joints.fk(device, q, reference) for q in (points[0], points[-1]))
        plan = Plan(
            request,
            tool_path,
            tuple(float(t) for t in times),
            self.joints.joint_names(device),
            tuple(tuple(float(v) for v in q) for q in points),
            planner="ros2",
        )
        with self._physics_lock:
            _, failed = physics._simulate(plan)
            if failed is not None:  # the simulation restored itself: the arm did not move
                self._note(f"{device}: {failed.kind}: {failed.message}")
                return
            final = physics.configuration(device)
            with self._lock:
                world = self.world
                world.move_tcp(device, physics._sensed_tcp(physics.cell.devices[device], reference))
                physics._sync_materials()
                # joint states replay the commanded motion (the servos followed it within their
                # lag) and end on the simulated final configuration
                self._motions[device] = Motion(
                    np.vstack([points, final]),
                    np.append(times, times[-1] + 1e-3),
                    time.monotonic(),
                    step,
                )

    def _advance(self, now: float) -> None:
        for device, motion in self._motions.items():
            if motion is None:
                continue
            t = (now - motion.started) * self.speed
            times, points = motion.times, motion.points
            if t >= times[-1]:
                q = points[-1].copy()
                self._motions[device] = None
                self._pose_due = 0.0  # re-detection at once, not at the next period
            else:
                k = int(np.searchsorted(times, t, side="right"))
                k = min(max(k, 1), len(times) - 1)
                span = times[k] - times[k - 1]
                f = 0.0 if span <= 0 else (t - times[k - 1]) / span
                q = points[k - 1] + (points[k] - points[k - 1]) * f
                detour = self.detour.get(device)
                if detour:  # a controller leaving its path (tests): out and back on joint 1
                    q = q.copy()
                    q[0] += detour * np.sin(np.pi * t / times[-1])
            self.q[device] = q
            if self._physics is not None:
                continue  # the simulation has moved the world already
            spec = self.site.device(device)
            self.world.move_tcp(
                device, self.joints.fk(device, q, self.world.tcp[device] or spec.home_pose)
            )

    # -- end-effector services -------------------------------------------------------------
    def _answer(self, resp: Any, success: bool, message: str) -> Any:
        self._pose_due = 0.0  # the world may have changed: publish poses at once
        resp.success = success
        resp.message = message
        return resp

    def _busy(self, device: str, timeout: float = 2.0) -> bool:
        """Whether ``device`` is still moving after waiting up to ``timeout`` s for it: a client
        that saw the goal reached within its tolerance may call a service one tick before the
        last point is published."""
        deadline = time.monotonic() + timeout
        while True:
            with self._lock:
                if self._motions.get(device) is None:
                    return False
            if time.monotonic() >= deadline:
                return True
            time.sleep(0.002)

    def _on_vacuum(self, wire: DeviceWire, req: Any, resp: Any) -> Any:
        device = wire.device
        step = self._take_step(device, ("Grasp",) if req.data else ("Release",))
        if self._busy(device):
            return self._answer(resp, False, f"busy: {device} is still moving")
        with self._physics_lock, self._lock:  # the order _run_physics takes them in
            self._pending_drift = None
            kind = self._injected(step)
            primitive = "Grasp" if req.data else "Release"
            if kind is not None:
                workpiece = step.workpiece if step else None
                return self._answer(
                    resp, False, f"{kind}: injected {kind} fault on {primitive} ({workpiece})"
                )
            world = self.world
            tolerance = self.site.tolerance_for(step.method if step else None)
            if req.data:
                if world.holding[device] is not None:
                    return self._answer(
                        resp, False, f"gripper_full: {device} already holds {world.holding[device]}"
                    )
                requested = step.component if step else None
                material = world.material_under(device, requested, tolerance)
                if material is None:
                    return self._answer(
                        resp, False, f"nothing_to_grasp: no material under the gripper of {device}"
                    )
                world.attach(device, material)
                if self._physics is not None:
                    self._physics._attach(device, material)
                return self._answer(resp, True, material)
            released = world.detach(device)
            if released is None:
                return self._answer(resp, False, f"nothing_held: {device} holds nothing")
            if self._physics is not None:
                self._physics._detach(device)
            drift = self._pending_drift
            self._pending_drift = None
            if drift is not None and drift.effective_kind == "drift":
                outcome = world.drift(released, drift)
                if self._physics is not None:
                    self._physics._sync_materials()
                return self._answer(resp, True, f"drift: {outcome.message}")
            if self._physics is not None:
                self._physics._sync_materials()
            return self._answer(resp, True, released)

    def _instance_at_tcp(self, device: str, primitive: str) -> str | None:
        tcp = self.world.tcp[device]
        for instances in self.site.instances.values():
            for instance in instances:
                if at(
                    tcp, self.world.pose_of(instance.name), self.site.tolerance_for(instance.method)
                ):
                    return instance.name
        return None

    def _on_tool(self, wire: DeviceWire, primitive: str, resp: Any) -> Any:
        device = wire.device
        step = self._take_step(device, (primitive,))
        if self._busy(device):
            return self._answer(resp, False, f"busy: {device} is still moving")
        with self._lock:
            kind = self._injected(step)
            if kind is not None:
                workpiece = step.workpiece if step else None
                return self._answer(
                    resp, False, f"{kind}: injected {kind} fault on {primitive} ({workpiece})"
                )
            instance = step.instance if step else self._instance_at_tcp(device, primitive)
            tolerance = self.site.tolerance_for(step.method if step else None)
            refusal = self.world.tool_refusal(device, instance, primitive, tolerance)
            if refusal is not None or instance is None:
                kind = refusal.kind if refusal else "no_instance"
                text = refusal.message if refusal else f"{primitive} needs an operation instance"
                return self._answer(resp, False, f"{kind}: {text}")
            self.world.complete(instance, primitive)
            return self._answer(resp, True, instance)

    # -- publishing ---------------------------------------------------------------------------
    def _noisy(self, pose: Pose) -> Pose:
        noise = self.site.simulation.noise
        if noise.position <= 0 and noise.orientation <= 0:
            return pose
        g, sp, so = self._rng.gauss, noise.position, noise.orientation
        return Pose(
            pose.x + g(0.0, sp),
            pose.y + g(0.0, sp),
            pose.z + g(0.0, sp),
            pose.roll + g(0.0, so),
            pose.pitch + g(0.0, so),
            pose.yaw + g(0.0, so),
        )

    def _publish(self, now: float) -> None:
        from apprentice.ros2.messages import joint_state_msg, pose_stamped

        assert self._ros is not None
        stamp = self._ros.now_msg()
        positions: dict[str, float] = {}
        for wire in self.wire.devices.values():
            for name, value in zip(
                wire.joint_names, wire.to_wire(self.q[wire.device]), strict=True
            ):
                positions[name] = float(value)
        self._joint_pub.publish(joint_state_msg(stamp, positions))
        self.joint_state_count += 1
        moving = any(m is not None for m in self._motions.values())
        self.published.append(now)
        # on a schedule, not "a period since the last": on a loaded machine the loop's ticks
        # come late and every other tick would give less than the rate
        if moving or now >= self._pose_due - 0.5 / self.rate:
            period = 1.0 / self.pose_rate
            base = self._pose_due if now - self._pose_due < period else now
            self._pose_due = base + period
            for name, pub in self._pose_pubs.items():
                if name in self.muted:
                    continue
                pub.publish(pose_stamped(self._noisy(self.world.pose_of(name)), stamp))

    def _loop(self) -> None:
        period = 1.0 / self.rate
        next_tick = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            with self._lock:
                self._advance(now)
                try:
                    if not self.frozen.is_set():
                        self._publish(now)
                        if now - self._last_diagnostics >= 1.0:
                            from apprentice.ros2.cell_node import publish_diagnostics

                            self._last_diagnostics = now
                            publish_diagnostics(self, now)
                except Exception:  # the context went down under us: closing
                    if self._ros is None or not self._ros.context.ok():
                        return
                    raise
            next_tick += period
            delay = next_tick - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_tick = time.monotonic()
