"""ROS 2: the ``--twin ros2`` adapter against ``apprentice ros2 cell``, over real Fast DDS traffic.

Every test run uses its own ROS_DOMAIN_ID and localhost-only discovery, so parallel
runs on one machine do not hear each other. The tests that need rclpy skip where it
is missing locally and fail in CI (CI=true), which installs the ``[ros]`` extra.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from apprentice.errors import InputError
from apprentice.jobs.run import run_site
from apprentice.knowledge import open_kb
from apprentice.ros2 import SensingError, rclpy_available
from apprentice.ros2.config import cell_wire, ros_token
from apprentice.sequencing.events import StepRecorded
from apprentice.sequencing.teacher import load_teacher
from apprentice.site.file import load_site, site_from_mapping, site_to_mapping

ROOT = Path(__file__).resolve().parents[1]
SHEATHING = ROOT / "examples" / "sheathing.yaml"
TEACHER = ROOT / "examples" / "teacher-case-studies.yaml"
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
# One private domain per test run (pid-derived), discovery on this machine only.
DOMAIN = str(1 + os.getpid() % 100)
os.environ["ROS_DOMAIN_ID"] = DOMAIN
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


def _needs_rclpy() -> None:
    reason = rclpy_available()
    if reason is None:
        return
    if IN_CI:
        pytest.fail(f"{reason}; CI must run the ROS 2 tests: install '.[ros]'", pytrace=False)
    pytest.skip(reason)


# -- no rclpy needed --------------------------------------------------------------------
def test_ros_names_of_site_names() -> None:
    assert ros_token("handling-arm") == "handling_arm"
    assert ros_token("3rd  arm--x") == "n3rd_arm_x"
    wire = cell_wire(load_site(SHEATHING))
    arm = wire.devices["handling-arm"]
    assert arm.trajectory_topic == "/handling_arm/joint_trajectory_controller/joint_trajectory"
    assert arm.services["vacuum"] == "/handling_arm/vacuum"
    assert wire.devices["tool-arm"].service_for("Nail") == ("/tool_arm/nail", None)
    assert arm.service_for("Grasp") == ("/handling_arm/vacuum", True)
    assert len(wire.arm_joints) == 12
    assert wire.pose_topics["osb-stack-1"] == "/apprentice/poses/osb_stack_1"


def _sheathing_with(**ros2: Any) -> dict[str, Any]:
    data = site_to_mapping(load_site(SHEATHING))
    data["cell"][0]["ros2"] = ros2
    return data


def test_site_file_ros2_entries_round_trip_and_bad_ones_are_named() -> None:
    data = _sheathing_with(
        trajectory_topic="/kr120/scaled_joint_trajectory_controller/joint_trajectory",
        joint_names=[f"joint_a{i}" for i in range(1, 7)],
        services={"vacuum": "/gripper/suction"},
        goal_time=0.5,
    )
    site = site_from_mapping(data, source="cell.yaml")
    wire = cell_wire(site).devices["handling-arm"]
    assert wire.trajectory_topic.startswith("/kr120/")
    assert wire.joint_names[0] == "joint_a1" and wire.goal_time == 0.5
    assert wire.services["vacuum"] == "/gripper/suction"
    assert wire.services["nail"] == "/handling_arm/nail"  # defaults stay for the rest
    again = site_from_mapping(site_to_mapping(site), source="again.yaml")
    assert again.device("handling-arm").ros2 == site.device("handling-arm").ros2
    with pytest.raises(InputError, match=r"cell\[0\]\.ros2\.services\.vacum: unknown key"):
        site_from_mapping(_sheathing_with(services={"vacum": "/x"}), source="bad.yaml")
    with pytest.raises(InputError, match=r"handling-arm: cell\[0\]\.ros2\.trajectory_topic"):
        site_from_mapping(_sheathing_with(trajectory_topic="/has-dash"), source="bad.yaml")
    with pytest.raises(InputError, match="needs 6 names"):
        site_from_mapping(_sheathing_with(joint_names=["a", "b"]), source="bad.yaml")


def test_missing_rclpy_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    from apprentice.ros2 import Ros2Unavailable
    from apprentice.twin import make_twin

    monkeypatch.setitem(sys.modules, "rclpy", None)  # import rclpy -> ImportError
    twin = make_twin("ros2")
    with pytest.raises(Ros2Unavailable, match=r"apprentice\[ros\]"):
        twin.setup(load_site(SHEATHING))


# -- over ROS 2 --------------------------------------------------------------------------------
class Watcher:
    """An outside rclpy node: counts joint states per joint and scene updates."""

    def __init__(self) -> None:
        from rclpy.qos import DurabilityPolicy, QoSProfile
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from visualization_msgs.msg import MarkerArray

        from apprentice.ros2.node import RosNode

        self.ros = RosNode("outside_watcher")
        self.joints: dict[str, int] = {}
        self.scenes = 0
        self.markers: set[str] = set()
        self._lock = threading.Lock()
        self.ros.node.create_subscription(JointState, "/joint_states", self._on_joints, 10)
        qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.ros.node.create_subscription(MarkerArray, "/apprentice/scene", self._on_scene, qos)
        self.decisions: list[dict[str, Any]] = []
        self.ros.node.create_subscription(
            String, "/apprentice/decision", lambda m: self.decisions.append(json.loads(m.data)), qos
        )

    def _on_joints(self, msg: Any) -> None:
        with self._lock:
            for name in msg.name:
                self.joints[name] = self.joints.get(name, 0) + 1

    def _on_scene(self, msg: Any) -> None:
        with self._lock:
            self.scenes += 1
            self.markers.update(m.ns for m in msg.markers if m.ns)

    def close(self) -> None:
        self.ros.close()


def _counts(report: dict[str, Any]) -> tuple[int, int, int, int]:
    t = report["total"]
    return t["steps"], t["demonstrated"], t["learned"], t["default"]


@pytest.mark.ros2
def test_sheathing_end_to_end_over_ros2_with_an_outside_subscriber(tmp_path: Path) -> None:
    _needs_rclpy()
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    apprentice = [sys.executable, "-m", "apprentice.cli"]
    cell = subprocess.Popen(
        [*apprentice, "ros2", "cell", str(SHEATHING), "--speed", "5"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    watcher = Watcher()
    try:
        deadline = time.monotonic() + 30.0
        while not watcher.joints and time.monotonic() < deadline:  # the cell is up, discovered
            time.sleep(0.05)
        run = subprocess.run(
            [
                *apprentice,
                *("simulate", str(SHEATHING), "--teacher", str(TEACHER), "--twin", "ros2"),
                *("--json", "--log", str(tmp_path / "steps.jsonl")),
            ],
            env=env,
            capture_output=True,
            text=True,
            timeout=240,
        )
        assert run.returncode == 0, run.stderr
        report = json.loads(run.stdout)
        time.sleep(0.3)  # the last scene update in flight
    finally:
        cell.terminate()
        cell_output = cell.communicate(timeout=20)[0]
        watcher.close()
    assert _counts(report) == (29, 9, 9, 11), cell_output
    # the same study on the in-process kinematic twin gives the same figures
    kinematic = run_site(load_site(SHEATHING), load_teacher(TEACHER), open_kb(None))
    assert _counts(kinematic.report()) == _counts(report)
    arm_joints = {j for j in watcher.joints if j.startswith(("handling-arm/", "tool-arm/"))}
    assert len(arm_joints) == 12
    assert min(watcher.joints[j] for j in arm_joints) >= 10
    assert watcher.scenes >= 10
    assert {"targets", "materials", "instances", "tcp", "plan"} <= watcher.markers
    kinds = [d["kind"] for d in watcher.decisions]
    assert "plan" in kinds and kinds[-1] == "finished"
    lines = [json.loads(line) for line in (tmp_path / "steps.jsonl").read_text().splitlines()]
    reaches = [line for line in lines if line["primitive"].startswith("Reach")]
    assert reaches and all(line["success"] for line in lines)


@pytest.fixture
def cell_factory():  # type: ignore[no-untyped-def]
    from apprentice.ros2.cell import SimulatedCell

    made: list[SimulatedCell] = []

    def start(site: Any, **kwargs: Any) -> SimulatedCell:
        cell = SimulatedCell(site, speed=kwargs.pop("speed", 20.0), **kwargs).start()
        made.append(cell)
        return cell

    yield start
    for cell in made:
        cell.close()


@pytest.mark.ros2
def test_a_controller_that_never_reaches_its_goal_is_a_recovered_failed_step(
    cell_factory: Any,
) -> None:
    _needs_rclpy()
    from apprentice.ros2.twin import Ros2Twin

    data = _sheathing_with(goal_time=0.3)
    # the first Reach of the handling arm: its controller holds position (the cell honours
    # the fault as an ignored trajectory); the in-process twin fails the same Reach
    data["simulation"] = {"faults": [{"primitive": "Reach", "workpiece": "panel-1", "times": 1}]}
    site = site_from_mapping(data, source="stalled.yaml")
    cell = cell_factory(site)
    steps: list[Any] = []
    ros2 = run_site(
        site,
        load_teacher(TEACHER),
        open_kb(None),
        twin=Ros2Twin(),
        observers=[lambda e: steps.append(e.record) if isinstance(e, StepRecorded) else None],
    )
    kinematic = run_site(site, load_teacher(TEACHER), open_kb(None))
    assert _counts(ros2.report()) == _counts(kinematic.report())
    failed = [r for r in steps if not r.success]
    assert len(failed) == 1
    assert failed[0].outcome == "not_reached" and failed[0].primitive == "Reach(material)"
    assert "did not reach" in failed[0].message
    assert any("fault" in line for line in cell.log)
    assert steps[-1].primitive == "Finish"


@pytest.mark.ros2
def test_a_pose_topic_that_goes_silent_is_a_clear_error_and_nothing_is_recorded(
    cell_factory: Any,
) -> None:
    _needs_rclpy()
    from apprentice.ros2.twin import Ros2Twin

    site = load_site(SHEATHING)
    cell = cell_factory(site)
    kb = open_kb(None)
    recorded: list[Any] = []

    def mute_after_grasp(event: object) -> None:
        if isinstance(event, StepRecorded):
            recorded.append(event.record)
            if event.record.primitive == "Grasp":
                cell.muted.add("panel-1")  # the camera loses the target

    with pytest.raises(SensingError, match=r"/apprentice/poses/panel_1") as error:
        run_site(site, load_teacher(TEACHER), kb, twin=Ros2Twin(), observers=[mute_after_grasp])
    assert "re-detection after Reach" in str(error.value)
    # the Reach(target) whose result could not be sensed is not recorded anywhere
    failed = [(r.primitive, r.outcome, r.message) for r in recorded if not r.success]
    assert [r.primitive for r in recorded] == ["Start", "Reach(material)", "Grasp"], (
        failed,
        cell.log,
    )
    assert kb.size() == 2  # the two demonstrations before it, nothing more

    # a cell whose pose topics never start: setup fails loudly, the KB stays empty
    cell.muted.update(c.name for c in site.components if c.family == "workpiece")
    empty = open_kb(None)
    with pytest.raises(SensingError, match="nothing heard on /apprentice/poses/"):
        run_site(site, load_teacher(TEACHER), empty, twin=Ros2Twin(connect_timeout=4.0))
    assert empty.size() == 0


@pytest.mark.ros2
def test_a_trajectory_topic_nobody_subscribes_to_fails_setup_and_names_it(
    cell_factory: Any,
) -> None:
    """The cell is heard (joint states, poses) but its controller listens elsewhere: a
    trajectory sent now would be dropped, so setup refuses before any step."""
    _needs_rclpy()
    from apprentice.ros2.twin import Ros2Twin

    cell_factory(load_site(SHEATHING))
    elsewhere = site_from_mapping(
        _sheathing_with(
            trajectory_topic="/kr120/scaled_joint_trajectory_controller/joint_trajectory"
        ),
        source="elsewhere.yaml",
    )
    kb = open_kb(None)
    with pytest.raises(SensingError, match=r"no controller subscribed to /kr120/scaled_joint") as e:
        run_site(elsewhere, load_teacher(TEACHER), kb, twin=Ros2Twin(connect_timeout=3.0))
    assert "/tool_arm/" not in str(e.value)  # the tool arm's controller is heard
    assert kb.size() == 0


@pytest.mark.ros2
def test_stop_holds_the_arm_mid_motion_and_nothing_moves_until_resume(
    cell_factory: Any,
) -> None:
    """An operator's Stop during an approved motion: the cell is told to hold, the arm
    stays short of its goal, the step fails as ``stopped``; motions are refused (nothing
    sent) until a supervisor resumes, then the same step goes through."""
    _needs_rclpy()
    import random

    from apprentice.ros2.twin import Ros2Twin
    from apprentice.sequencing.session import Session

    site = load_site(SHEATHING)
    cell = cell_factory(site, speed=0.25)  # a 2.4 s reach lasts about 10 s
    twin = Ros2Twin()
    steps: list[Any] = []
    session = Session(site, open_kb(None), twin, rng=random.Random(0))
    session.subscribe(lambda e: steps.append(e.record) if isinstance(e, StepRecorded) else None)
    session.setup()
    try:

        def reach() -> Any:
            """Answer until a Reach(material) has been executed (or refused); its record."""
            while True:
                pending = session.pending
                assert pending is not None
                if pending.kind == "plan":
                    session.approve(by="test")
                    return steps[-1]
                if "Reach(material)" in pending.options:
                    session.demonstrate("Reach(material)", by="test")
                else:
                    session.approve(by="test")

        result: list[Any] = []
        moving = threading.Thread(target=lambda: result.append(reach()))
        moving.start()
        deadline = time.monotonic() + 20.0
        while cell._motions["handling-arm"] is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert cell._motions["handling-arm"] is not None, cell.log
        time.sleep(0.5)  # under way
        assert twin.stop() is True
        moving.join(timeout=20.0)
        assert not moving.is_alive()
        stopped = result[0]
        assert (stopped.primitive, stopped.success, stopped.outcome) == (
            "Reach(material)",
            False,
            "stopped",
        ), stopped.message
        assert "stopped by an operator mid-motion" in stopped.message
        assert cell.holds >= 1 and cell._motions["handling-arm"] is None
        goal = np.array(twin._last_plan.joint_trajectory[-1])  # type: ignore[union-attr]
        assert float(np.max(np.abs(cell.q["handling-arm"] - goal))) > 0.05  # short of it

        sent = cell.trajectories
        refused = reach()
        assert (refused.success, refused.outcome) == (False, "stopped")
        assert "a supervisor must resume" in refused.message
        assert cell.trajectories == sent  # nothing went out to the arm

        twin.resume()
        cell.speed = 20.0
        done = reach()
        assert (done.primitive, done.success) == ("Reach(material)", True), done.message
    finally:
        twin.close()


@pytest.mark.ros2
def test_a_frozen_cell_is_noticed_by_the_watchdog_and_a_silent_camera_is_named(
    cell_factory: Any,
) -> None:
    """A cell that stops publishing altogether (a frozen controller) is noticed by the
    joint-state watchdog long before it thaws, and the wait says so; once it publishes
    again it counts as alive. A pose topic silent while the joint states keep coming is an
    error naming it."""
    _needs_rclpy()
    from apprentice.ros2.twin import HEARD_WHILE_SILENT, Ros2Twin

    site = load_site(SHEATHING)
    cell = cell_factory(site)
    twin = Ros2Twin()
    twin.setup(site)
    try:
        cell.frozen.set()
        drained = -1
        while twin.joint_messages != drained:  # what was in flight when the cell froze
            drained = twin.joint_messages
            time.sleep(0.2)
        thaw = threading.Timer(6.0, cell.frozen.clear)
        thaw.start()
        with pytest.raises(SensingError, match=r"after a freeze: the cell went silent") as e:
            twin._wait_fresh(time.monotonic(), 30.0, "after a freeze")
        assert cell.frozen.is_set(), "noticed only after the cell thawed"  # 6 s >> watchdog
        assert "/joint_states" in str(e.value)
        thaw.join()
        heard = twin.joint_messages
        deadline = time.monotonic() + 10.0
        while twin.joint_messages == heard and time.monotonic() < deadline:
            time.sleep(0.02)
        twin._wait_fresh(time.monotonic(), 5.0, "after the thaw")  # alive again

        cell.muted.add("panel-1")
        heard = twin.joint_messages
        with pytest.raises(
            SensingError, match=r"after a mute: nothing heard on /apprentice/poses/panel_1$"
        ):
            twin._wait_fresh(time.monotonic(), 1.0, "after a mute")
        assert twin.joint_messages - heard >= HEARD_WHILE_SILENT  # the arm was heard meanwhile
    finally:
        twin.close()


@pytest.mark.ros2
def test_decisions_are_published_and_answered_over_ros2() -> None:
    _needs_rclpy()
    import random

    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    from apprentice.ros2.node import RosNode, latched_qos
    from apprentice.ros2.operator import RosOperator
    from apprentice.sequencing.session import Session
    from apprentice.twin import make_twin

    site = load_site(SHEATHING)
    kb = open_kb(None)
    session = Session(site, kb, make_twin("kinematic"), rng=random.Random(0))
    operator = RosOperator(session, by="console")
    session.setup()
    stop = threading.Event()
    serving = threading.Thread(target=operator.serve, args=(stop,), daemon=True)
    serving.start()
    tool = RosNode("operator_tool")
    seen: list[dict[str, Any]] = []
    results: list[dict[str, Any]] = []
    try:
        node = tool.node
        node.create_subscription(
            String, "/apprentice/decision", lambda m: seen.append(json.loads(m.data)), latched_qos()
        )
        node.create_subscription(
            String, "/apprentice/command_result", lambda m: results.append(json.loads(m.data)), 10
        )
        commands = node.create_publisher(String, "/apprentice/command", 10)
        approve = node.create_client(Trigger, "/apprentice/approve")
        assert approve.wait_for_service(timeout_sec=10.0)
        deadline = time.monotonic() + 10.0
        while (not seen or commands.get_subscription_count() == 0) and time.monotonic() < deadline:
            time.sleep(0.05)
        first = seen[-1]
        assert first["kind"] == "choose" and first["proposal"] is None

        def send(**command: Any) -> dict[str, Any]:
            count = len(results)
            commands.publish(String(data=json.dumps(command)))
            end = time.monotonic() + 10.0
            while len(results) == count and time.monotonic() < end:
                time.sleep(0.02)
            return results[-1]

        done = send(verb="demonstrate", decision=first["id"], primitive="Reach(material)", by="ana")
        assert done["ok"], done
        assert session.pending is not None and session.pending.kind == "plan"
        future = approve.call_async(Trigger.Request())
        end = time.monotonic() + 10.0
        while not future.done() and time.monotonic() < end:
            time.sleep(0.02)
        answer = future.result()
        assert answer is not None and answer.success, answer
        assert session.steps == 2  # Start, then the demonstrated and approved Reach(material)
        stale = send(verb="approve", decision=first["id"], by="ben")
        assert not stale["ok"] and "already taken" in stale["message"]
        assert kb.count("M", first["sda_key"], "Reach(material)") == 1
    finally:
        stop.set()
        serving.join(timeout=5)
        tool.close()
        operator.close()


@pytest.mark.ros2
@pytest.mark.mujoco
def test_physics_cell_and_collision_checked_plans_over_ros2() -> None:
    """The MuJoCo cell runs as its own process, as it does beside a real arm: in one process
    with the twin, its physics shares one GIL with two executors and a carried sheet's 14 s
    of simulation took 8 s of wall time (CI saw a carry miss its goal time)."""
    _needs_rclpy()
    from apprentice.ros2.twin import Ros2Twin

    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    cell = subprocess.Popen(
        [
            *(sys.executable, "-m", "apprentice.cli", "ros2", "cell", str(SHEATHING)),
            *("--twin", "mujoco", "--speed", "20"),
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    steps: list[Any] = []
    try:
        site = load_site(SHEATHING)
        result = run_site(
            site,
            load_teacher(TEACHER),
            open_kb(None),
            twin=Ros2Twin(planner="mujoco", connect_timeout=60.0),
            observers=[lambda e: steps.append(e.record) if isinstance(e, StepRecorded) else None],
        )
    finally:
        cell.terminate()
        output = cell.communicate(timeout=30)[0]
    failed = [(r.primitive, r.outcome, r.message) for r in steps if not r.success]
    assert _counts(result.report()) == (29, 9, 9, 11), (failed, output)
    # every motion went through the MuJoCo simulation, none touched anything
    assert "stopped after 11 trajectories (0 holds)" in output, output
    assert "collision" not in output and "tracking" not in output, output


@pytest.mark.ros2
def test_a_controller_leaving_its_path_is_stopped_and_the_step_fails(cell_factory: Any) -> None:
    _needs_rclpy()
    from apprentice.ros2.twin import Ros2Twin

    site = load_site(SHEATHING)
    cell = cell_factory(site, speed=5.0)
    cell.detour["handling-arm"] = 0.6
    steps: list[Any] = []

    def watch(event: object) -> None:
        if isinstance(event, StepRecorded):
            steps.append(event.record)
            if not event.record.success:
                cell.detour.clear()  # the controller behaves again

    result = run_site(
        site, load_teacher(TEACHER), open_kb(None), twin=Ros2Twin(), observers=[watch]
    )
    failed = [r for r in steps if not r.success]
    assert [(r.primitive, r.outcome) for r in failed] == [("Reach(material)", "diverged")]
    assert "left its trajectory" in failed[0].message
    assert cell.holds == 1  # the twin told the controller to hold
    assert result.report()["total"]["steps"] == 30  # the sheathing study plus the failed try
    assert steps[-1].primitive == "Finish"
