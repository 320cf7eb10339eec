"""``--twin ros2`` against a cell as real ones are (tests/ros2_control_fake.py: namespaced
ros2_control controllers with their own joint zeros, a vacuum driver that only says
"vacuum on", a nail gun on a digital output, a best-effort camera), the ROS 2 graph
checked at start, and a cell killed mid-motion then resumed.

A private ROS_DOMAIN_ID per run (pid-derived, apart from test_ros2.py's) and
localhost-only discovery.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from apprentice.jobs.run import run_site
from apprentice.knowledge import open_kb
from apprentice.ros2 import SensingError, rclpy_available
from apprentice.scene.at import at
from apprentice.sequencing.events import StepRecorded
from apprentice.sequencing.teacher import load_teacher
from apprentice.site.file import load_site, site_from_mapping, site_to_mapping
from ros2_control_fake import NAMESPACES, ControlFake, joint_names, site_ros2

ROOT = Path(__file__).resolve().parents[1]
SHEATHING = ROOT / "examples" / "sheathing.yaml"
TEACHER = ROOT / "examples" / "teacher-case-studies.yaml"
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
os.environ["ROS_DOMAIN_ID"] = str(101 + os.getpid() % 100)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

pytestmark = pytest.mark.ros2


def _needs_rclpy() -> None:
    reason = rclpy_available()
    if reason is None:
        return
    if IN_CI:
        pytest.fail(f"{reason}; CI must run the ROS 2 tests: install '.[ros]'", pytrace=False)
    pytest.skip(reason)


def _real_site(**changes: Any) -> Any:
    data = site_to_mapping(load_site(SHEATHING))
    for entry in data["cell"]:
        entry["ros2"] = site_ros2(entry["name"])
    data.update(changes)
    return site_from_mapping(data, source="kr120-cell.yaml")


def _counts(report: dict[str, Any]) -> tuple[int, int, int, int]:
    t = report["total"]
    return t["steps"], t["demonstrated"], t["learned"], t["default"]


@pytest.fixture
def fake_factory():  # type: ignore[no-untyped-def]
    made: list[ControlFake] = []

    def start(site: Any, **kwargs: Any) -> ControlFake:
        fake = ControlFake(site, speed=kwargs.pop("speed", 5.0), **kwargs).start()
        made.append(fake)
        return fake

    yield start
    for fake in made:
        fake.close()


def test_site_file_tools_offsets_and_signs_round_trip_and_bad_ones_are_named() -> None:
    from apprentice.errors import InputError
    from apprentice.ros2.config import cell_wire

    site = _real_site()
    again = site_from_mapping(site_to_mapping(site), source="again.yaml")
    assert again.device("tool-arm").ros2 == site.device("tool-arm").ros2
    wire = cell_wire(site).devices["handling-arm"]
    assert wire.tools["vacuum"].kind == "service" and wire.tools["nail"].kind == "service"
    q = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    assert wire.from_wire(wire.to_wire(q)) == pytest.approx(q)
    assert wire.to_wire(q)[0] == pytest.approx(-0.1)
    data = site_to_mapping(site)
    data["cell"][1]["ros2"]["tools"] = {"nail": {"gpio": "/gpio/commands", "index": 3, "size": 2}}
    with pytest.raises(InputError, match=r"tool-arm: cell\[1\]\.ros2\.tools\.nail: .*index"):
        site_from_mapping(data, source="bad.yaml")
    data["cell"][1]["ros2"]["tools"] = {"nail": {"gpio": "/a", "digital_output": "/b"}}
    with pytest.raises(InputError, match="exactly one of"):
        site_from_mapping(data, source="bad.yaml")
    data["cell"][1]["ros2"]["tools"] = {}
    data["cell"][1]["ros2"]["joint_signs"] = [1, 1, 1, 1, 1, 2]
    with pytest.raises(InputError, match="joint_signs needs 6 values, each 1 or -1"):
        site_from_mapping(data, source="bad.yaml")


def test_sheathing_finishes_against_a_ros2_control_cell(fake_factory: Any) -> None:
    """29 steps, 9 demonstrated / 9 learned / 11 default, as in process; the board ends on
    its target in the fake's world, four nails fired on the digital output."""
    _needs_rclpy()
    from apprentice.ros2.twin import Ros2Twin

    site = _real_site()
    fake = fake_factory(site)
    steps: list[Any] = []
    result = run_site(
        site,
        load_teacher(TEACHER),
        open_kb(None),
        twin=Ros2Twin(),
        observers=[lambda e: steps.append(e.record) if isinstance(e, StepRecorded) else None],
    )
    failed = [(r.primitive, r.outcome, r.message) for r in steps if not r.success]
    assert _counts(result.report()) == (29, 9, 9, 11), failed
    assert not failed
    assert fake.vacuum_calls == 2 and fake.nail_pulses == 4
    target = site.component("panel-1").pose
    assert at(fake.poses["osb-stack-1"], target, site.tolerance)  # the physical world agrees


def test_a_second_publisher_of_the_same_joints_is_named(fake_factory: Any) -> None:
    _needs_rclpy()
    from sensor_msgs.msg import JointState

    from apprentice.ros2.node import RosNode
    from apprentice.ros2.twin import Ros2Twin

    site = _real_site()
    fake_factory(site)
    other = RosNode("second_robot_driver")
    stop = threading.Event()

    def publish() -> None:
        pub = other.node.create_publisher(JointState, "/joint_states", 10)
        names = joint_names("handling-arm")
        while not stop.wait(0.01):
            msg = JointState(name=names, position=[0.0] * 6)
            msg.header.stamp = other.now_msg()
            pub.publish(msg)

    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    try:
        with pytest.raises(SensingError, match=r"more than one node") as error:
            run_site(site, load_teacher(TEACHER), open_kb(None), twin=Ros2Twin())
        assert "second_robot_driver" in str(error.value) and "controller_manager" in str(
            error.value
        )
        assert f"{NAMESPACES['handling-arm']}/joint_a1" in str(error.value)
    finally:
        stop.set()
        thread.join()
        other.close()


def test_a_wrong_type_and_an_incompatible_qos_are_named_by_topic(fake_factory: Any) -> None:
    _needs_rclpy()
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from apprentice.ros2.node import RosNode
    from apprentice.ros2.twin import Ros2Twin

    site = _real_site()
    # the camera does not see panel-1; another node publishes text on its topic
    fake = fake_factory(site, camera_skips=("panel-1",))
    other = RosNode("text_publisher")
    pub = other.node.create_publisher(String, "/apprentice/poses/panel_1", 10)
    timer = other.node.create_timer(0.05, lambda: pub.publish(String(data="panel-1 here")))
    try:
        with pytest.raises(SensingError, match=r"carries std_msgs/msg/String") as error:
            Ros2Twin(connect_timeout=4.0).setup(site)
        assert "/apprentice/poses/panel_1" in str(error.value)
    finally:
        other.node.destroy_timer(timer)
        other.close()
        fake.close()

    # controllers that want a latched (transient-local) trajectory: never matched
    fake_factory(
        site,
        trajectory_qos=QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        ),
    )
    with pytest.raises(SensingError, match=r"incompatible QoS .*DURABILITY") as error:
        Ros2Twin(connect_timeout=4.0).setup(site)
    assert "/kr120_a/joint_trajectory_controller/joint_trajectory" in str(error.value)


def test_a_cell_killed_mid_motion_stops_the_job_and_resume_finishes_it(tmp_path: Path) -> None:
    """kill -9 of the cell during a motion: the job stops with the watchdog's verdict (the
    motion is not recorded), exit status 1; with a new cell, ``apprentice resume`` finishes
    the study (29/9/9/11). No rclpy exception text at exit."""
    _needs_rclpy()
    from apprentice.ros2.node import RosNode

    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    apprentice = [sys.executable, "-m", "apprentice.cli"]

    def cell(speed: float) -> subprocess.Popen[str]:
        return subprocess.Popen(
            [*apprentice, "ros2", "cell", str(SHEATHING), "--speed", str(speed)],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )

    from trajectory_msgs.msg import JointTrajectory

    watcher = RosNode("trajectory_watcher")
    seen: list[float] = []
    watcher.node.create_subscription(
        JointTrajectory,
        "/handling_arm/joint_trajectory_controller/joint_trajectory",
        lambda msg: seen.append(time.monotonic()) if msg.points else None,
        10,
    )
    journal = tmp_path / "job.journal"
    first = cell(1.0)  # real time: a motion lasts seconds, any one seen is under way
    try:
        job = subprocess.Popen(
            [
                *apprentice,
                *("simulate", str(SHEATHING), "--teacher", str(TEACHER), "--twin", "ros2"),
                *("--json", "--journal", str(journal), "--log", str(tmp_path / "steps.jsonl")),
            ],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        deadline = time.monotonic() + 120.0
        while not seen and time.monotonic() < deadline and job.poll() is None:
            time.sleep(0.02)
        assert seen, job.communicate(timeout=30)
        time.sleep(0.3)  # under way
        first.send_signal(signal.SIGKILL)
        _, err = job.communicate(timeout=60)
        assert job.returncode == 1, err
        assert "the cell went silent: no joint state on /joint_states" in err, err
        assert "step is not recorded" in err
        assert "never retrieved" not in err and "Destroyable" not in err, err
    finally:
        first.kill()
        first.communicate(timeout=20)
    second = cell(5.0)
    try:
        run = subprocess.run(
            [*apprentice, "resume", str(journal), "--json"],
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
    finally:
        second.terminate()
        second.communicate(timeout=20)
        watcher.close()
    assert run.returncode == 0, run.stderr
    lines = [json.loads(line) for line in (tmp_path / "steps.jsonl").read_text().splitlines()]
    failed = [
        (x["primitive"], x.get("outcome"), x.get("message")) for x in lines if not x["success"]
    ]
    assert _counts(json.loads(run.stdout)) == (29, 9, 9, 11), failed
    assert "never retrieved" not in run.stderr and "Destroyable" not in run.stderr, run.stderr


def _call(node: Any, client: Any, request: Any, timeout: float = 20.0) -> Any:
    assert client.wait_for_service(timeout_sec=timeout), client.srv_name
    future = client.call_async(request)
    deadline = time.monotonic() + timeout
    while not future.done() and time.monotonic() < deadline:
        time.sleep(0.01)
    return future.result()


def test_the_launch_file_brings_the_cell_through_its_lifecycle_and_probes_see_it(
    tmp_path: Path,
) -> None:
    """examples/ros2/cell.launch.py (as a plain script) starts the cell managed, configures
    and activates it; an outside node sees /robot_description (the URDF), /diagnostics,
    the rate parameters; deactivate silences the joint states, activate brings them back;
    no exception text when the cell stops."""
    _needs_rclpy()
    from diagnostic_msgs.msg import DiagnosticArray
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    from rcl_interfaces.srv import GetParameters
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from apprentice.ros2.node import RosNode, latched_qos

    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    out_file, err_file = tmp_path / "launch.out", tmp_path / "launch.err"
    with out_file.open("w") as out_handle, err_file.open("w") as err_handle:
        launch = subprocess.Popen(
            [sys.executable, str(ROOT / "examples" / "ros2" / "cell.launch.py"), str(SHEATHING)],
            env=env,
            stdout=out_handle,
            stderr=err_handle,
            text=True,
        )

    def output() -> str:
        return out_file.read_text() + err_file.read_text()

    probe = RosNode("probe")
    node = probe.node
    urdf: list[str] = []
    diagnostics: list[Any] = []
    joints: list[float] = []
    node.create_subscription(
        String, "/robot_description", lambda m: urdf.append(m.data), latched_qos()
    )
    node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
    node.create_subscription(JointState, "/joint_states", lambda m: joints.append(1.0), 10)
    try:
        get = node.create_client(GetState, "/apprentice_cell/get_state")
        deadline = time.monotonic() + 90.0
        state = ""
        while state != "active" and time.monotonic() < deadline:
            answer = _call(node, get, GetState.Request())
            state = answer.current_state.label if answer is not None else ""
            time.sleep(0.1)
        assert state == "active", (launch.poll(), output())
        while not (urdf and diagnostics) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert urdf and "<robot" in urdf[-1] and 'name="handling-arm/j1"' in urdf[-1]
        names = {s.name for s in diagnostics[-1].status}
        assert "apprentice_cell: handling-arm" in names
        topics = dict(node.get_topic_names_and_types())
        assert topics["/robot_description"] == ["std_msgs/msg/String"]
        assert topics["/diagnostics"] == ["diagnostic_msgs/msg/DiagnosticArray"]
        params = _call(
            node,
            node.create_client(GetParameters, "/apprentice_cell/get_parameters"),
            GetParameters.Request(names=["rate", "pose_rate"]),
        )
        assert [v.double_value for v in params.values] == [50.0, 25.0]

        change = node.create_client(ChangeState, "/apprentice_cell/change_state")
        request = ChangeState.Request()
        request.transition.id = Transition.TRANSITION_DEACTIVATE
        assert _call(node, change, request).success
        time.sleep(0.5)  # what was in flight
        silent_from = len(joints)
        time.sleep(1.0)
        assert len(joints) == silent_from  # inactive: nothing published
        request.transition.id = Transition.TRANSITION_ACTIVATE
        assert _call(node, change, request).success
        deadline = time.monotonic() + 10.0
        while len(joints) < silent_from + 10 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(joints) >= silent_from + 10
    finally:
        launch.send_signal(signal.SIGTERM)
        launch.wait(timeout=30)
        probe.close()
    out, err = out_file.read_text(), err_file.read_text()
    assert "stopped after" in out, (out, err)
    assert "never retrieved" not in err and "Traceback" not in err, err


def test_a_robot_description_that_disagrees_with_the_joint_mapping_is_named() -> None:
    _needs_rclpy()
    from apprentice.ros2.cell import SimulatedCell
    from apprentice.ros2.twin import Ros2Twin

    cell = SimulatedCell(load_site(SHEATHING), speed=20.0).start()
    data = site_to_mapping(load_site(SHEATHING))
    data["cell"][0]["ros2"] = {"joint_offsets": [0.0, 2.0, 0.0, 0.0, 0.0, 0.0]}
    site = site_from_mapping(data, source="offset.yaml")
    try:
        with pytest.raises(SensingError, match=r"disagrees with the site's ros2 joint mapping"):
            Ros2Twin().setup(site)
        twin = Ros2Twin()
        twin.setup(load_site(SHEATHING))  # the cell's own mapping: the description agrees
        assert twin.description is not None and "handling-arm/j6" in twin.description
        twin.close()
    finally:
        cell.close()
