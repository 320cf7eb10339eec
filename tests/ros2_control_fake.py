"""A cell as a real one looks on ROS 2, written from ros2_control conventions (not the
project's ``apprentice ros2 cell``):

* per robot a ``joint_trajectory_controller`` in its namespace, taking
  ``trajectory_msgs/JointTrajectory`` on ``/<ns>/joint_trajectory_controller/joint_trajectory``
  (reliable, SystemDefaults QoS): joint names in any order, an empty trajectory holds, a
  first point later than 0 s starts from the current state, points interpolated linearly;
* a ``joint_state_broadcaster`` publishing every joint on ``/joint_states`` at 100 Hz with
  namespaced names (``kr120_a/joint_a1``) and the controller's own zeros and directions
  (KUKA's A2 and A3 zero differ from the model's by pi/2, A1, A4, A6 turn the other way);
* a vacuum driver, ``std_srvs/SetBool`` on ``/gripper/suction`` answering
  ``success=true, "vacuum on"`` / ``"vacuum off"`` (it does not know what it holds: a
  board near the cup sticks to it);
* the tool arm's nail gun on a digital output (``std_msgs/Bool`` on ``/kr120_b/io/nail``);
* a pose camera publishing each workpiece's ``geometry_msgs/PoseStamped`` best effort
  (sensor-data QoS) at 30 Hz.

The world it keeps (where boards are, where each flange is) uses the site's arm model for
forward kinematics, as a Gazebo world would use the URDF.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import numpy as np

from apprentice.ros2.config import model_joint_names, ros_token
from apprentice.ros2.kinematics import JointModel
from apprentice.ros2.node import RosNode
from apprentice.scene.pose import Pose
from apprentice.site.model import Site

#: device -> controller namespace, and the controller's zeros and directions per joint
NAMESPACES = {"handling-arm": "kr120_a", "tool-arm": "kr120_b", "cnc": "cnc_station"}
SIGNS = (-1.0, 1.0, 1.0, -1.0, 1.0, -1.0)
OFFSETS = (0.0, -math.pi / 2, math.pi / 2, 0.0, 0.0, 0.0)
VACUUM = "/gripper/suction"
NAIL = "/kr120_b/io/nail"
#: a board this close (m) to the cup sticks to it when the vacuum goes on
SUCTION_RANGE = 0.02


def joint_names(device: str) -> list[str]:
    ns = NAMESPACES[device]
    if device == "cnc":
        return [f"{ns}/axis_{a}" for a in ("x", "y", "z", "c", "b", "a")]
    return [f"{ns}/joint_a{i}" for i in range(1, 7)]


def site_ros2(device: str) -> dict[str, Any]:
    """The site-file ``ros2:`` entry that points apprentice at this cell's ``device``."""
    entry: dict[str, Any] = {
        "trajectory_topic": f"/{NAMESPACES[device]}/joint_trajectory_controller/joint_trajectory",
        "joint_names": joint_names(device),
    }
    if device != "cnc":
        entry["joint_signs"] = list(SIGNS)
        entry["joint_offsets"] = list(OFFSETS)
    if device == "handling-arm":
        entry["tools"] = {"vacuum": {"service": VACUUM}}
    if device == "tool-arm":
        entry["tools"] = {"nail": {"digital_output": NAIL}}
    return entry


class ControlFake:
    def __init__(
        self,
        site: Site,
        *,
        rate: float = 100.0,
        speed: float = 1.0,
        trajectory_qos: Any = 10,
        camera_skips: tuple[str, ...] = (),
    ) -> None:
        """``speed`` > 1 runs trajectories faster than real time (tests); ``trajectory_qos``
        is the controllers' subscription QoS; ``camera_skips`` are workpieces not seen."""
        self.site = site
        self.rate = rate
        self.speed = speed
        self.trajectory_qos = trajectory_qos
        self.camera_skips = camera_skips
        self.model = JointModel(site)
        self.devices = [d.name for d in site.cell]
        # the controller's state, in its own joint convention
        self.q = {d: self._to_controller(d, self.model.home(d)) for d in self.devices}
        self.tcp = {d: self._fk(d) for d in self.devices}
        self.poses = {c.name: c.pose for c in site.components if c.family == "workpiece"}
        self.held: tuple[str, Pose] | None = None
        self.motions: dict[str, tuple[np.ndarray, np.ndarray, float] | None] = dict.fromkeys(
            self.devices
        )
        self.trajectories = 0
        self.nail_pulses = 0
        self.vacuum_calls = 0
        self._nail_on = False
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.ros: RosNode | None = None

    # -- conventions ----------------------------------------------------------------
    def _signs(self, device: str) -> tuple[np.ndarray, np.ndarray]:
        if device == "cnc":
            return np.ones(6), np.zeros(6)
        return np.array(SIGNS), np.array(OFFSETS)

    def _to_controller(self, device: str, model_q: np.ndarray) -> np.ndarray:
        sign, offset = self._signs(device)
        return sign * np.asarray(model_q, dtype=float) + offset

    def _fk(self, device: str) -> Pose:
        sign, offset = self._signs(device)
        model_q = (self.q[device] - offset) * sign
        spec = self.site.device(device)
        return self.model.fk(device, model_q, spec.home_pose)

    # -- ROS 2 -----------------------------------------------------------------------
    def start(self) -> ControlFake:
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Bool
        from std_srvs.srv import SetBool
        from trajectory_msgs.msg import JointTrajectory

        self.ros = RosNode("controller_manager", threads=3)
        node = self.ros.node
        self._joint_pub = node.create_publisher(JointState, "/joint_states", 10)
        from geometry_msgs.msg import PoseStamped

        self._cameras = {
            name: node.create_publisher(
                PoseStamped, f"/apprentice/poses/{ros_token(name)}", qos_profile_sensor_data
            )
            for name in self.poses
            if name not in self.camera_skips
        }
        for device in self.devices:
            node.create_subscription(
                JointTrajectory,
                f"/{NAMESPACES[device]}/joint_trajectory_controller/joint_trajectory",
                lambda msg, d=device: self._on_trajectory(d, msg),
                self.trajectory_qos,
            )
        node.create_service(SetBool, VACUUM, self._on_vacuum)
        node.create_subscription(Bool, NAIL, self._on_nail, 10)
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        if self.ros is not None:
            self.ros.close()

    def _on_trajectory(self, device: str, msg: Any) -> None:
        with self._lock:
            if not msg.points:  # joint_trajectory_controller: an empty trajectory holds
                self.motions[device] = None
                return
            names = list(msg.joint_names)
            expected = joint_names(device)
            if sorted(names) != sorted(expected):
                return  # JTC rejects a trajectory for joints it does not own
            order = [names.index(j) for j in expected]
            points = np.array([[p.positions[i] for i in order] for p in msg.points])
            times = np.array(
                [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in msg.points]
            )
            if times[0] > 0.0:  # start from the current state
                points = np.vstack([self.q[device], points])
                times = np.concatenate([[0.0], times])
            self.motions[device] = (points, times, time.monotonic())
            self.trajectories += 1

    def _on_vacuum(self, req: Any, resp: Any) -> Any:
        with self._lock:
            self.vacuum_calls += 1
            if req.data:
                tcp = self.tcp["handling-arm"]
                for name, pose in self.poses.items():
                    if self.site.component(name).layer != "material":
                        continue
                    if self.held is None and tcp.distance_to(pose) <= SUCTION_RANGE:
                        self.held = (name, pose.relative_to(tcp))
                resp.success, resp.message = True, "vacuum on"
            else:
                self.held = None
                resp.success, resp.message = True, "vacuum off"
        return resp

    def _on_nail(self, msg: Any) -> None:
        with self._lock:
            if msg.data and not self._nail_on:
                self.nail_pulses += 1
            self._nail_on = bool(msg.data)

    def _advance(self, now: float) -> None:
        for device, motion in self.motions.items():
            if motion is None:
                continue
            points, times, started = motion
            t = (now - started) * self.speed
            if t >= times[-1]:
                self.q[device] = points[-1].copy()
                self.motions[device] = None
            else:
                k = min(max(int(np.searchsorted(times, t, side="right")), 1), len(times) - 1)
                f = (t - times[k - 1]) / max(times[k] - times[k - 1], 1e-9)
                self.q[device] = points[k - 1] + (points[k] - points[k - 1]) * f
            self.tcp[device] = self._fk(device)
        if self.held is not None:
            name, grip = self.held
            self.poses[name] = self.tcp["handling-arm"].compose(grip)

    def _loop(self) -> None:
        from apprentice.ros2.messages import joint_state_msg, pose_stamped

        assert self.ros is not None
        tick, ticks = 1.0 / self.rate, 0
        next_tick = time.monotonic()
        while not self._stop.is_set():
            with self._lock:
                self._advance(time.monotonic())
                stamp = self.ros.now_msg()
                positions = {
                    name: float(v)
                    for d in self.devices
                    for name, v in zip(joint_names(d), self.q[d], strict=True)
                }
                try:
                    self._joint_pub.publish(joint_state_msg(stamp, positions))
                    if ticks % 3 == 0:  # the camera at a third of the rate
                        for name, pub in self._cameras.items():
                            pub.publish(pose_stamped(self.poses[name], stamp))
                except Exception:
                    if self._stop.is_set() or not self.ros.context.ok():
                        return
                    raise
            ticks += 1
            next_tick += tick
            delay = next_tick - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_tick = time.monotonic()


__all__ = ["ControlFake", "joint_names", "model_joint_names", "site_ros2"]
