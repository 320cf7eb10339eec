"""Launch the simulated cell (``apprentice ros2 cell``) as a cell bring-up would.

With a system ROS 2 (``source /opt/ros/jazzy/setup.bash``):
``ros2 launch examples/ros2/cell.launch.py site:=examples/sheathing.yaml``. Without
ROS 2's launch tools (the PyPI wheels have none) the same file is a plain script:
``python examples/ros2/cell.launch.py examples/sheathing.yaml [--speed X]`` starts the cell
and stops it on SIGINT / SIGTERM. The cell comes up managed (unconfigured) and this file
configures and activates it through its lifecycle services, as KUKA's launch files do
with their ``robot_manager``.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time


def _command(site: str, speed: str) -> list[str]:
    return [
        sys.executable,
        *("-m", "apprentice.cli", "ros2", "cell", site, "--managed", "--speed", speed),
    ]


def bring_up(node: str = "/apprentice_cell", timeout: float = 60.0) -> None:
    """Configure, then activate, the cell's lifecycle node.

    Each call is retried while the node's state says it has not happened: a service found
    at once may be a stale endpoint of a cell that died (DDS forgets it only after its
    lease), which never answers.
    """
    import rclpy
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    from rclpy.executors import SingleThreadedExecutor

    context = rclpy.Context()
    rclpy.init(context=context)
    client_node = rclpy.create_node("cell_launch", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(client_node)
    deadline = time.monotonic() + timeout

    def call(client: object, request: object) -> object:
        if not client.wait_for_service(timeout_sec=2.0):  # type: ignore[attr-defined]
            return None
        future = client.call_async(request)  # type: ignore[attr-defined]
        executor.spin_until_future_complete(future, timeout_sec=3.0)
        return future.result() if future.done() else None

    try:
        change = client_node.create_client(ChangeState, f"{node}/change_state")
        get = client_node.create_client(GetState, f"{node}/get_state")
        steps = (
            (Transition.TRANSITION_CONFIGURE, "unconfigured", "inactive"),
            (Transition.TRANSITION_ACTIVATE, "inactive", "active"),
        )
        state = "unknown"
        for transition, before, after in steps:
            while state != after:
                if time.monotonic() >= deadline:
                    raise SystemExit(f"cell.launch.py: {node} is {state}, not {after}")
                answer = call(get, GetState.Request())
                state = answer.current_state.label if answer is not None else "unknown"  # type: ignore[attr-defined]
                if state == before:
                    request = ChangeState.Request()
                    request.transition.id = transition
                    call(change, request)
        print(f"cell.launch.py: {node} is {state}", flush=True)
    finally:
        executor.shutdown()
        client_node.destroy_node()
        context.try_shutdown()


def generate_launch_description():  # type: ignore[no-untyped-def]
    """``ros2 launch`` entry point (needs ROS 2's launch package)."""
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, ExecuteProcess
    from launch.substitutions import LaunchConfiguration

    site, speed = LaunchConfiguration("site"), LaunchConfiguration("speed")
    return LaunchDescription(
        [
            DeclareLaunchArgument("site", default_value="examples/sheathing.yaml"),
            DeclareLaunchArgument("speed", default_value="1.0"),
            ExecuteProcess(cmd=_command(site, speed), output="screen"),  # type: ignore[arg-type]
            ExecuteProcess(cmd=[sys.executable, __file__, "--bring-up"], output="screen"),
        ]
    )


def main(argv: list[str]) -> int:
    if argv[:1] == ["--bring-up"]:
        bring_up()
        return 0
    if not argv:
        print("usage: cell.launch.py SITE [--speed X]", file=sys.stderr)
        return 2
    speed = argv[argv.index("--speed") + 1] if "--speed" in argv else "1.0"
    cell = subprocess.Popen(_command(argv[0], speed))

    def stop(_signum: int, _frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)
    try:
        bring_up()
        while cell.poll() is None:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        if cell.poll() is None:
            cell.send_signal(signal.SIGTERM)
            cell.wait(timeout=20)
    return cell.returncode or 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
