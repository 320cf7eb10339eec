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
    """Configure, then activate, the cell's lifecycle node."""
    import rclpy
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    from rclpy.executors import SingleThreadedExecutor

    context = rclpy.Context()
    rclpy.init(context=context)
    client_node = rclpy.create_node("cell_launch", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(client_node)
    try:
        change = client_node.create_client(ChangeState, f"{node}/change_state")
        get = client_node.create_client(GetState, f"{node}/get_state")
        if not change.wait_for_service(timeout_sec=timeout):
            raise SystemExit(f"cell.launch.py: {node}/change_state did not appear")
        for transition in (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE):
            request = ChangeState.Request()
            request.transition.id = transition
            future = change.call_async(request)
            executor.spin_until_future_complete(future, timeout_sec=timeout)
            if future.result() is None or not future.result().success:
                raise SystemExit(f"cell.launch.py: transition {transition} of {node} failed")
        future = get.call_async(GetState.Request())
        executor.spin_until_future_complete(future, timeout_sec=timeout)
        state = future.result().current_state.label if future.result() else "unknown"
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
