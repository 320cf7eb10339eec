"""Random multi-phase jobs (seeded) for the teaching benchmark and property tests.

A job is a list of phases; each phase is one site of one to three workpieces in
the case studies' cell (a handling arm, a tool arm, a CNC saw), each workpiece
needing a random set of connection methods (nailing, screwing, caulking) and of
material-preparation methods (cutting, drilling), one to four instances each.
The co-worker follows the case studies' method statement with a random order
of methods (``first``) per job. The randomness is passed in (``random.Random``).

With ``mixed_cells`` each phase runs in one of three cells (:data:`CELLS`): the
case studies' two arms, one arm that handles the board and carries every tool
but the saw, or a handling arm with a nail gun beside a tool arm. Knowledge then
moves between cells whose same SDA asks for different steps (a one-arm cell must
release the board before it nails), as on a site with more than one cell.
"""

from __future__ import annotations

import math
import random

from apprentice.scene.pose import Pose
from apprentice.sequencing.teacher import Teacher, teacher_from_mapping
from apprentice.site.model import Component, Device, Simulation, Site

CELL = (
    Device("handling-arm", "arm", ("Reach", "Grasp", "Release", "Withdraw"), reach=2.7),
    Device(
        "tool-arm",
        "arm",
        ("Reach", "Withdraw", "Nail", "Screw", "Drill", "Caulk"),
        base=Pose(1.2, 0.8, 0),
        reach=2.7,
    ),
    Device("cnc", "machine", ("Reach", "Withdraw", "Cut"), base=Pose(0.0, -1.5, 0)),
)
ONE_ARM = (
    Device(
        "one-arm",
        "arm",
        ("Reach", "Grasp", "Release", "Withdraw", "Nail", "Screw", "Drill", "Caulk"),
        reach=2.7,
    ),
    Device("cnc", "machine", ("Reach", "Withdraw", "Cut"), base=Pose(0.0, -1.5, 0)),
)
NAILING_HANDLER = (
    Device("nailing-handler", "arm", ("Reach", "Grasp", "Release", "Withdraw", "Nail"), reach=2.7),
    Device(
        "tool-arm",
        "arm",
        ("Reach", "Withdraw", "Screw", "Drill", "Caulk"),
        base=Pose(1.2, 0.8, 0),
        reach=2.7,
    ),
    Device("cnc", "machine", ("Reach", "Withdraw", "Cut"), base=Pose(0.0, -1.5, 0)),
)
#: The cells a mixed job's phases run in.
CELLS: dict[str, tuple[Device, ...]] = {
    "two-arm": CELL,
    "one-arm": ONE_ARM,
    "nailing-handler": NAILING_HANDLER,
}
CONNECTIONS = ("nailing", "screwing", "caulking")
PREPARATIONS = ("cutting", "drilling")
MOTIONS = {
    "nailing": "Nail",
    "screwing": "Screw",
    "caulking": "Caulk",
    "cutting": "Cut",
    "drilling": "Drill",
}


def _approach(x: float, y: float, z: float) -> tuple[Pose, ...]:
    down = math.pi
    return (
        Pose(x, y, z + 0.15, 0, down, 0),
        Pose(x, y, z + 0.02, 0, down, 0),
        Pose(x, y, z, 0, down, 0),
    )


def random_teacher(rng: random.Random) -> Teacher:
    """The case studies' co-worker with a random method order per operation."""
    connection = list(CONNECTIONS)
    preparation = list(PREPARATIONS)
    rng.shuffle(connection)
    rng.shuffle(preparation)
    return teacher_from_mapping(
        {
            "name": "random-co-worker",
            "upper": [
                "Reach(material)",
                "Grasp",
                "start_material_processing",
                "Reach(target)",
                "start_connection",
                "Release",
                "Withdraw",
            ],
            "first": {"material_processing": preparation, "connection": connection},
            "operations": {
                m: ["Reach(indicator)", motion, "Withdraw"] for m, motion in MOTIONS.items()
            },
        },
        file="<random teacher>",
    )


def random_phase(rng: random.Random, index: int, cell: tuple[Device, ...] = CELL) -> Site:
    """One site: one to three workpieces with random methods and instance counts."""
    components: list[Component] = []
    for k in range(rng.randint(1, 3)):
        x = 1.0 + 0.3 * k
        name = f"p{index}-w{k + 1}"
        connection = tuple(m for m in CONNECTIONS if rng.random() < 0.45)
        preparation = tuple(m for m in PREPARATIONS if rng.random() < 0.35)
        components.append(
            Component(
                name,
                "workpiece",
                _approach(x, 0.0, 0.85),
                layer="target",
                type=f"kind-{index}",
                order=k + 1,
                connection=connection,
                processing_m=preparation,
            )
        )
        components.append(
            Component(
                f"{name}-stock",
                "workpiece",
                _approach(0.0, 1.2, 0.3 + 0.02 * k),
                layer="material",
                type=f"kind-{index}",
            )
        )
        for j, method in enumerate(connection):
            for i in range(rng.randint(1, 4)):
                components.append(
                    Component(
                        f"{name}-{method}-{i + 1}",
                        "connection",
                        (Pose(x - 0.5 + 0.25 * i, 0.6 - 0.1 * j, 0.86, 0, math.pi, 0),),
                        parent=name,
                        method=method,
                    )
                )
        for j, method in enumerate(preparation):
            for i in range(rng.randint(1, 4)):
                components.append(
                    Component(
                        f"{name}-{method}-{i + 1}",
                        "processing",
                        (Pose(x, -0.9 + 0.3 * i + 0.05 * j, 0.87, 0, math.pi, 0),),
                        parent=name,
                        method=method,
                    )
                )
    return Site(
        f"phase-{index}",
        tuple(components),
        cell,
        simulation=Simulation(seed=rng.randint(0, 10_000)),
    )


def random_job(
    rng: random.Random, phases: int, *, mixed_cells: bool = False
) -> tuple[list[Site], Teacher]:
    """``phases`` sites run one after another on one KB, and their co-worker; with
    ``mixed_cells`` each phase in a cell drawn from :data:`CELLS`."""
    teacher = random_teacher(rng)
    sites = []
    for i in range(phases):
        cell = CELLS[rng.choice(sorted(CELLS))] if mixed_cells else CELL
        sites.append(random_phase(rng, i + 1, cell))
    return sites, teacher
