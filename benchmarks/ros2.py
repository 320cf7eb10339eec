"""ROS 2 latency: approval -> trajectory on the wire, last joint state -> next decision.

Run:  .venv/bin/python benchmarks/ros2.py [--runs N]

Drives the sheathing study (29 steps, 13 motions and end-effector actions) with the
simulated co-worker over ROS 2 (``--twin ros2`` against ``apprentice ros2 cell`` in
a separate process, trajectories run 20x real time, Fast DDS on localhost), and the
same study on the in-process kinematic twin, in one run. For every approved plan it
measures

* approval -> on the wire: from the co-worker's approval to the moment an outside
  subscriber receives the trajectory (motions) or the cell's service starts (end-effector
  actions: the twin's request leaves); in process: approval -> the twin's execute starts;
* last joint state -> next decision: from receipt of the joint state that shows the goal
  reached (motions) or of the service answer (actions) to the next pending decision, split
  into the wait for fresh poses (re-detection from the cell) and the session's own work;
  in process: execute returns -> next decision.

Then it kills (SIGKILL) a freshly started cell under a connected twin, ``--kills`` times,
and measures kill -> the twin's watchdog verdict (dead_cell_detect_ms; goal <= 1,000 ms).

Median and p95 in milliseconds; the machine is shared, so expect noise. ``--json`` prints
``approval_to_wire_ms``, ``motion_overhead_ms`` (last joint state -> next decision, motions),
``dead_cell_detect_ms`` (each {median, p95, n}) and the in-process baselines.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SHEATHING = ROOT / "examples" / "sheathing.yaml"
TEACHER = ROOT / "examples" / "teacher-case-studies.yaml"
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + (os.getpid() + 37) % 100))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

from apprentice.knowledge import open_kb
from apprentice.ros2 import require_rclpy
from apprentice.sequencing.events import StepRecorded
from apprentice.sequencing.session import Session
from apprentice.sequencing.teacher import SimulatedCoworker, load_teacher
from apprentice.site.file import load_site
from apprentice.twin.base import Twin
from apprentice.twin.kinematic import KinematicTwin


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, math.ceil(q * len(ordered)) - 1))]


class WireWatcher:
    """An outside node that time-stamps every trajectory it receives."""

    def __init__(self, topics: list[str]) -> None:
        from trajectory_msgs.msg import JointTrajectory

        from apprentice.ros2.node import RosNode

        self.ros = RosNode("bench_wire_watcher")
        self.received: list[float] = []
        self._lock = threading.Lock()
        for topic in topics:
            self.ros.node.create_subscription(JointTrajectory, topic, self._on, 10)

    def _on(self, _msg: Any) -> None:
        with self._lock:
            self.received.append(time.monotonic())

    def first_after(self, t: float, timeout: float = 2.0) -> float | None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                later = [r for r in self.received if r >= t]
            if later:
                return min(later)
            time.sleep(0.001)
        return None


class TimedTwin:
    """Wraps a twin's execute with time stamps (the in-process baseline)."""

    def __init__(self, twin: Twin) -> None:
        self.twin = twin
        self.started = 0.0
        self.returned = 0.0

    def __getattr__(self, name: str) -> Any:
        return getattr(self.twin, name)

    def execute(self, plan: Any) -> Any:
        self.started = time.monotonic()
        outcome = self.twin.execute(plan)
        self.returned = time.monotonic()
        return outcome


def drive(twin: Any, watcher: WireWatcher | None) -> dict[str, list[float]]:
    """One sheathing study; returns per-step latencies (ms) by kind."""
    site = load_site(SHEATHING)
    session = Session(site, open_kb(None), twin, rng=random.Random(site.simulation.seed))
    coworker = SimulatedCoworker(load_teacher(TEACHER)).attach(session)
    out: dict[str, list[float]] = {
        k: [] for k in ("wire_motion", "wire_action", "next_motion", "next_action", "fresh", "own")
    }
    failed: list[str] = []
    session.subscribe(
        lambda e: (
            failed.append(e.record.primitive)
            if isinstance(e, StepRecorded) and not e.record.success
            else None
        )
    )
    session.setup()
    while (decision := session.pending) is not None:
        if decision.kind != "plan":
            coworker.respond(decision)
            continue
        assert decision.plan is not None
        motion = decision.plan.request.primitive in ("Reach", "Withdraw")
        approved = time.monotonic()
        coworker.respond(decision)
        decided = time.monotonic()
        kind = "motion" if motion else "action"
        if watcher is None:  # in process
            out[f"wire_{kind}"].append((twin.started - approved) * 1e3)
            out[f"next_{kind}"].append((decided - twin.returned) * 1e3)
            continue
        timings = twin.timings
        if motion:
            seen = watcher.first_after(approved)
            on_wire = seen if seen is not None else timings["on_wire"]
            last = timings.get("last_joint_state", timings["arrived"])
        else:
            on_wire = timings["on_wire"]
            last = timings["arrived"]
        out[f"wire_{kind}"].append((on_wire - approved) * 1e3)
        out[f"next_{kind}"].append((decided - last) * 1e3)
        out["fresh"].append((timings["sensed"] - last) * 1e3)
        out["own"].append((decided - timings["sensed"]) * 1e3)
    twin.close()
    out["steps"] = [float(session.steps)]
    out["failed"] = [float(len(failed))]
    return out


def dead_cell_detection(kills: int) -> list[float]:
    """kill -9 of a cell process -> the connected twin's watchdog verdict (ms), per kill."""
    from apprentice.ros2.twin import Ros2Twin

    site = load_site(SHEATHING)
    out: list[float] = []
    for _ in range(kills):
        cell = subprocess.Popen(
            [sys.executable, "-m", "apprentice.cli", "ros2", "cell", str(SHEATHING)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        twin = Ros2Twin(connect_timeout=60.0)
        try:
            twin.setup(site)
            time.sleep(0.5)
            killed = time.monotonic()
            cell.kill()
            deadline = killed + 10.0
            while twin._dead is None and time.monotonic() < deadline:
                time.sleep(0.001)
            if twin._dead is not None:
                out.append((time.monotonic() - killed) * 1e3)
        finally:
            cell.kill()
            cell.wait(timeout=20)
            twin.close()
    return out


def stats(values: list[float]) -> dict[str, float]:
    if not values:
        return {"median": math.nan, "p95": math.nan, "n": 0}
    return {
        "median": round(statistics.median(values), 3),
        "p95": round(percentile(values, 0.95), 3),
        "n": len(values),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="sheathing studies per twin")
    parser.add_argument("--kills", type=int, default=3, help="cells killed under a twin")
    parser.add_argument("--json", action="store_true", help="figures as one JSON object")
    args = parser.parse_args()
    require_rclpy()
    from apprentice.ros2.config import cell_wire
    from apprentice.ros2.twin import Ros2Twin

    site = load_site(SHEATHING)
    cell = subprocess.Popen(
        [sys.executable, "-m", "apprentice.cli", "ros2", "cell", str(SHEATHING), "--speed", "20"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    watcher = WireWatcher([w.trajectory_topic for w in cell_wire(site).devices.values()])
    ros: dict[str, list[float]] = {}
    local: dict[str, list[float]] = {}
    try:
        for _ in range(args.runs):
            for key, values in drive(Ros2Twin(), watcher).items():
                ros.setdefault(key, []).extend(values)
            for key, values in drive(TimedTwin(KinematicTwin()), None).items():
                local.setdefault(key, []).extend(values)
    finally:
        cell.terminate()
        cell.wait(timeout=20)
        watcher.ros.close()

    dead = dead_cell_detection(args.kills)
    if args.json:
        print(
            json.dumps(
                {
                    "runs": args.runs,
                    "approval_to_wire_ms": stats(ros.get("wire_motion", [])),
                    "approval_to_service_ms": stats(ros.get("wire_action", [])),
                    "motion_overhead_ms": stats(ros.get("next_motion", [])),
                    "dead_cell_detect_ms": stats(dead),
                    "in_process": {
                        "approval_to_execute_ms": stats(local.get("wire_motion", [])),
                        "motion_overhead_ms": stats(local.get("next_motion", [])),
                    },
                    "steps": sorted(set(ros["steps"])),
                    "failed_steps": sum(ros["failed"]),
                    "goals": {"approval_to_wire_ms_median": 5.0, "dead_cell_detect_ms": 1000.0},
                }
            )
        )
        return 0

    def fmt(values: list[float]) -> str:
        if not values:
            return "          -"
        return f"{statistics.median(values):8.3f} / {percentile(values, 0.95):8.3f}"

    print(f"ROS 2 latency, sheathing study x{args.runs} (median / p95, ms; n per row)")
    print(f"{'':44}{'ROS 2 (cell process)':>22}{'in-process kinematic':>24}   ratio")
    rows = (
        ("approval -> trajectory on the wire", "wire_motion"),
        ("approval -> service request (actions)", "wire_action"),
        ("last joint state -> next decision", "next_motion"),
        ("service answer -> next decision (actions)", "next_action"),
    )
    for label, key in rows:
        r, k = ros.get(key, []), local.get(key, [])
        ratio = statistics.median(r) / max(statistics.median(k), 1e-6) if r and k else math.nan
        print(f"{label:44}{fmt(r):>22}{fmt(k):>24}   {ratio:7.0f}x   (n={len(r)})")
    print(f"{'  of which: wait for fresh poses':44}{fmt(ros['fresh']):>22}")
    print(f"{'  of which: session (SDA, KB, proposal)':44}{fmt(ros['own']):>22}")
    print(
        f"steps per study: ROS 2 {sorted(set(ros['steps']))}, in-process "
        f"{sorted(set(local['steps']))}; failed steps: ROS 2 {sum(ros['failed']):.0f}, "
        f"in-process {sum(local['failed']):.0f}"
    )
    print(f"{'kill -9 of the cell -> watchdog verdict':44}{fmt(dead):>22}   (n={len(dead)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
