"""Small sites built in code, so core tests do not depend on the example files."""

from __future__ import annotations

import contextlib
import math
import socket
import threading
import time
from collections.abc import Iterator
from typing import Any

from apprentice.scene.pose import Pose
from apprentice.sequencing.jobs import CELL as RANDOM_JOB_CELL
from apprentice.sequencing.teacher import Teacher, teacher_from_mapping
from apprentice.site.model import Component, Device, Fault, Noise, Simulation, Site

#: Debian's Chromium, launched as the project's browser tests and benchmarks do (never a
#: downloaded browser; no network, no first-run work)
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]

PI = math.pi


def approach(x: float, y: float, z: float) -> tuple[Pose, ...]:
    return (Pose(x, y, z + 0.15, 0, PI, 0), Pose(x, y, z + 0.02, 0, PI, 0), Pose(x, y, z, 0, PI, 0))


#: The random multi-phase jobs' cell (apprentice.sequencing.jobs), shared by the tests.
TWO_ARMS_AND_CNC = RANDOM_JOB_CELL
ONE_ROBOT = (Device("kr120", "arm", ("Reach", "Grasp", "Release", "Withdraw", "Nail"), reach=2.7),)


def panel_site(
    method: str = "nailing",
    fasteners: int = 4,
    panels: int = 1,
    *,
    faults: tuple[Fault, ...] = (),
    noise: Noise | None = None,
    name: str = "panels",
    reach: float | None = 2.7,
) -> Site:
    kind = {"nailing": "osb", "screwing": "gypsum", "caulking": "osb"}[method]
    components: list[Component] = []
    for p in range(panels):
        x = 1.0 + 0.3 * p
        panel = f"panel-{p + 1}"
        components.append(
            Component(
                panel,
                "workpiece",
                approach(x, 0.0, 0.85),
                layer="target",
                type=kind,
                order=p + 1,
                connection=(method,),
            )
        )
        components.append(
            Component(
                f"{kind}-{p + 1}",
                "workpiece",
                approach(0.0, 1.2, 0.3 + 0.02 * p),
                layer="material",
                type=kind,
            )
        )
        for i in range(fasteners):
            components.append(
                Component(
                    f"{panel}-f{i + 1}",
                    "connection",
                    (Pose(x - 0.5 + 0.25 * i, 0.6, 0.86, 0, PI, 0),),
                    parent=panel,
                    method=method,
                )
            )
    cell = TWO_ARMS_AND_CNC
    if reach is None:  # a gantry or mobile base: reach is not modelled
        from dataclasses import replace

        cell = tuple(replace(d, reach=None) for d in cell)
    return Site(
        name,
        tuple(components),
        cell,
        simulation=Simulation(faults=faults, noise=noise or Noise(), seed=7),
    )


def timber_site(drills: int = 4, screws: int = 4) -> Site:
    components = [
        Component(
            "stud-1",
            "workpiece",
            approach(1.2, 0.0, 0.85),
            layer="target",
            type="stud",
            order=1,
            connection=("screwing",),
            processing_m=("cutting", "drilling"),
        ),
        Component(
            "stud-stock-1", "workpiece", approach(0.0, 1.2, 0.3), layer="material", type="stud"
        ),
        Component(
            "cut-1",
            "processing",
            (Pose(1.2, 1.1, 0.85, 0, PI, 0),),
            parent="stud-1",
            method="cutting",
        ),
    ]
    for i in range(drills):
        components.append(
            Component(
                f"hole-{i + 1}",
                "processing",
                (Pose(1.2, -0.9 + 0.6 * i, 0.87, 0, PI, 0),),
                parent="stud-1",
                method="drilling",
            )
        )
    for i in range(screws):
        components.append(
            Component(
                f"screw-{i + 1}",
                "connection",
                (Pose(1.2, -0.9 + 0.6 * i, 0.87, 0, PI, 0),),
                parent="stud-1",
                method="screwing",
            )
        )
    return Site("timber", tuple(components), TWO_ARMS_AND_CNC)


def frame_site() -> Site:
    components: list[Component] = []
    for i in range(2):
        components.append(
            Component(
                f"base-{i + 1}",
                "workpiece",
                approach(1.2, -0.6 + 1.2 * i, 0.85),
                layer="target",
                type="stud",
                order=i + 1,
            )
        )
    for j in range(3):
        name = f"top-{j + 1}"
        y = -0.4 + 0.4 * j
        components.append(
            Component(
                name,
                "workpiece",
                approach(1.0 + 0.2 * j, y, 0.94),
                layer="target",
                type="stud",
                order=3 + j,
                connection=("nailing",),
            )
        )
        for k in range(8):
            components.append(
                Component(
                    f"{name}-n{k + 1}",
                    "connection",
                    (Pose(0.8 + 0.05 * k, y, 0.95, 0, PI, 0),),
                    parent=name,
                    method="nailing",
                )
            )
    for m in range(5):
        components.append(
            Component(
                f"stock-{m + 1}",
                "workpiece",
                approach(-0.5, 1.0, 0.2 + 0.04 * m),
                layer="material",
                type="stud",
            )
        )
    return Site("frame", tuple(components), ONE_ROBOT)


CASE_TEACHER = {
    "upper": [
        "Reach(material)",
        "Grasp",
        "start_material_processing",
        "Reach(target)",
        "start_connection",
        "Release",
        "Withdraw",
    ],
    "first": {
        "material_processing": ["cutting", "drilling"],
        "connection": ["nailing", "caulking", "screwing"],
    },
    "operations": {
        "nailing": ["Reach(indicator)", "Nail", "Withdraw"],
        "screwing": ["Reach(indicator)", "Screw", "Withdraw"],
        "cutting": ["Reach(indicator)", "Cut", "Withdraw"],
        "drilling": ["Reach(indicator)", "Drill", "Withdraw"],
        "caulking": ["Reach(indicator)", "Caulk", "Withdraw"],
    },
}
FRAME_TEACHER = {
    "upper": [
        "Reach(material)",
        "Grasp",
        "Reach(target)",
        "Release",
        "start_connection",
        "Withdraw",
    ],
    "operations": {"nailing": ["Reach(indicator)", "Nail", "Withdraw"]},
}


def case_teacher() -> Teacher:
    return teacher_from_mapping(CASE_TEACHER, file="case-teacher")


def frame_teacher() -> Teacher:
    return teacher_from_mapping(FRAME_TEACHER, file="frame-teacher")


# -- the operator app tests' job --------------------------------------------------
def _sheathing_approach(x: float, y: float, z: float) -> tuple[Pose, ...]:
    return (
        Pose(x, y, z + 0.15, 0, math.pi, 0),
        Pose(x, y, z + 0.02, 0, math.pi, 0),
        Pose(x, y, z, 0, math.pi, 0),
    )


def start_uvicorn(
    app: Any, port: int = 0, grace: float = 2.0
) -> tuple[Any, threading.Thread, socket.socket]:
    """Start ``app`` under a real uvicorn on loopback ``port`` (0: a free one) in a thread;
    returns the server, its thread and its socket once it answers."""
    import uvicorn

    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", port))
    server = uvicorn.Server(
        uvicorn.Config(app, log_level="warning", timeout_graceful_shutdown=grace)
    )
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 10
    while not server.started:
        if time.monotonic() > deadline or not thread.is_alive():
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.02)
    return server, thread, sock


@contextlib.contextmanager
def serve_in_thread(app: Any) -> Iterator[int]:
    """Run ``app`` under a real uvicorn on a free loopback port; yields the port."""
    server, thread, sock = start_uvicorn(app)
    try:
        yield int(sock.getsockname()[1])
    finally:
        server.should_exit = True
        thread.join(timeout=10)
        sock.close()


def two_panel_sheathing() -> Site:
    """Two OSB sheathing panels, three nails each; a handling arm and a nailing arm.

    Shared by the server API and browser tests.
    """
    size = {"length": "1.2", "width": "0.6", "thickness": "0.018"}
    cell = (
        # On a 3.2 m linear track: panel-2 is 2.8 m out, past the bare arm's 2.696 m.
        Device("handling-arm", "arm", ("Reach", "Grasp", "Release", "Withdraw"), reach=3.2),
        Device(
            "tool-arm",
            "arm",
            ("Reach", "Withdraw", "Nail", "Screw", "Drill"),
            base=Pose(1.9, 1.4, 0.0),
        ),
    )
    components: list[Component] = []
    for k, x in ((1, 1.2), (2, 2.6)):
        components.append(
            Component(
                f"panel-{k}",
                "workpiece",
                _sheathing_approach(x, 0.0, 0.85),
                layer="target",
                type="osb",
                order=k,
                connection=("nailing",),
                attributes=size,
            )
        )
        components.append(
            Component(
                f"osb-{k}",
                "workpiece",
                _sheathing_approach(0.0, 1.0, 0.5 + 0.03 * k),
                layer="material",
                type="osb",
                attributes=size,
            )
        )
        components += [
            Component(
                f"nail-{k}-{i}",
                "connection",
                (Pose(x - 0.4 + 0.4 * i, 0.2, 0.86, 0, math.pi, 0),),
                parent=f"panel-{k}",
                method="nailing",
            )
            for i in range(3)
        ]
    return Site("sheathing-2", tuple(components), cell)


def sheathing_teacher() -> Teacher:
    return teacher_from_mapping(
        {
            "name": "sim",
            "upper": [
                "Reach(material)",
                "Grasp",
                "Reach(target)",
                "start_connection",
                "Release",
                "Withdraw",
            ],
            "operations": {"nailing": ["Reach(indicator)", "Nail", "Withdraw"]},
        },
        file="<test>",
    )


def answer_query(decision: dict[str, Any] | None, verb: str = "approve") -> str:
    """The query an answer to ``decision`` (a ``state.decision``) names: its version and,
    for an approval of a plan, the plan's content hash (the server requires both)."""
    if decision is None:
        return "?version=0"
    query = f"?version={decision['version']}"
    verb = verb.replace("_", "-")
    plan = None
    if verb == "approve" and decision.get("kind") == "plan":
        plan = decision.get("plan")
    elif verb == "approve-with-plan":
        plan = (decision.get("proposal") or {}).get("plan")
    if plan and plan.get("hash"):
        query += f"&plan={plan['hash']}"
    return query
