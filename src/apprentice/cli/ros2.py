"""``apprentice ros2 cell | operate``: the simulated cell as a ROS 2 node, and sites answered
over ROS 2 (rclpy and the cell load when a command runs, not when the parser is built)."""

from __future__ import annotations

import argparse
import signal
import time
from typing import Any


def cmd_cell(args: argparse.Namespace) -> int:
    from apprentice.ros2 import require_rclpy
    from apprentice.site.file import load_site

    require_rclpy()
    site = load_site(args.site)
    from apprentice.ros2.cell import SimulatedCell

    if args.rate < 50.0:
        raise SystemExit("apprentice: error: --rate: joint states are published at >= 50 Hz")
    if args.speed <= 0:
        raise SystemExit("apprentice: error: --speed: must be > 0")
    cell = SimulatedCell(site, twin=args.twin, rate=args.rate, speed=args.speed).start(
        autostart=not args.managed
    )
    wire = cell.wire
    print(
        f"apprentice ros2 cell: {site.name} ({args.twin} twin, {len(wire.devices)} devices, "
        f"/joint_states at {args.rate:g} Hz, trajectories x{args.speed:g} real time); "
        "Ctrl-C stops",
        flush=True,
    )
    if args.managed:
        print(
            "  lifecycle: unconfigured; configure and activate it through "
            "/apprentice_cell/change_state (lifecycle_msgs/ChangeState)",
            flush=True,
        )
    for w in wire.devices.values():
        print(f"  {w.device}: {w.trajectory_topic}", flush=True)

    def stop(_signum: int, _frame: object) -> None:
        raise KeyboardInterrupt  # `kill` (SIGTERM) closes the node as Ctrl-C does

    signal.signal(signal.SIGTERM, stop)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        cell.close()
        # what a test or a log reader checks the run against
        print(
            f"apprentice ros2 cell: stopped after {cell.trajectories} trajectories "
            f"({cell.holds} holds)",
            flush=True,
        )
    return 0


def cmd_operate(args: argparse.Namespace) -> int:
    from apprentice.ros2.operator import operate

    return operate(args.sites, kb=args.kb, twin=args.twin, by=args.by)


def register(subparsers: Any) -> None:
    """``apprentice ros2 cell SITE [--twin kinematic|mujoco] [--rate HZ] [--speed X]``."""
    ros2 = subparsers.add_parser("ros2", help="ROS 2: run the simulated cell as a ROS 2 node")
    sub = ros2.add_subparsers(dest="ros2_command", required=True, metavar="ACTION")
    p = sub.add_parser(
        "cell", help="the site's cell as a ROS 2 node: trajectories in, joint states and poses out"
    )
    p.add_argument("site", help="site file (YAML/JSON/IFC)")
    p.add_argument("--twin", choices=("kinematic", "mujoco"), default="kinematic")
    p.add_argument("--rate", type=float, default=50.0, help="/joint_states rate (Hz, >= 50)")
    p.add_argument(
        "--speed", type=float, default=1.0, help="trajectories run this many times real time"
    )
    p.add_argument(
        "--managed",
        action="store_true",
        help="stay unconfigured until a lifecycle manager configures and activates the node",
    )
    p.set_defaults(func=cmd_cell)
    p = sub.add_parser(
        "operate", help="run sites whose decisions are published and answered over ROS 2"
    )
    p.add_argument("sites", nargs="+", metavar="SITE")
    p.add_argument("--kb", help="knowledge base (SQLite, created if missing; memory if omitted)")
    p.add_argument("--twin", choices=("kinematic", "mujoco", "ros2"), help="twin backend")
    p.add_argument("--by", default="ros2-operator", help="who answers through the services")
    p.set_defaults(func=cmd_operate)
