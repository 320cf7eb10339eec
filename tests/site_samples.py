"""Site-file samples shared by the site-file tests: the shipped examples and a small site."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from apprentice.site.file import load_site
from apprentice.site.model import Site

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SITES = ("sheathing", "drywall", "timber", "wooden_frame")
PI = math.pi
DOWN = [0.0, PI, 0.0]  # roll, pitch, yaw of a tool pointing down


def example(name: str) -> Site:
    return load_site(EXAMPLES / f"{name}.yaml")


def pose(x: float, y: float, z: float) -> list[float]:
    return [x, y, z, *DOWN]


def small_site() -> dict[str, Any]:
    return {
        "name": "small",
        "units": {"length": "m", "angle": "rad"},
        "cell": [
            {
                "name": "handling-arm",
                "kind": "arm",
                "primitives": ["Reach", "Grasp", "Release", "Withdraw"],
            },
            {"name": "tool-arm", "kind": "arm", "primitives": ["Reach", "Withdraw", "Nail"]},
        ],
        "components": [
            {
                "name": "panel-1",
                "family": "workpiece",
                "layer": "target",
                "type": "osb",
                "order": 1,
                "connection": ["nailing"],
                "pose": [pose(1.5, 0, 1.05), pose(1.5, 0, 0.9)],
            },
            {
                "name": "stack-1",
                "family": "workpiece",
                "layer": "material",
                "type": "osb",
                "pose": [pose(0, 1.5, 0.4)],
            },
            {
                "name": "nail-1",
                "family": "connection",
                "parent": "panel-1",
                "method": "nailing",
                "pose": [pose(1.0, 0.5, 0.9)],
            },
        ],
    }
