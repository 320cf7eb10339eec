"""Writing MJCF: the XML writer, attribute formatting and the collision classes.

Every geom of the cell is written through :class:`_Xml` and one of
:func:`_link` (robot links), :func:`_tool_geom` (end-effectors, tips) or
:func:`_scene_geom` (static scene), which set its ``contype`` / ``conaffinity``
bits and its planning margin.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from apprentice.cell.frames import pose_quat
from apprentice.scene.pose import Pose

# -- collision classes --------------------------------------------------------
ROBOT_BIT = 1
SCENE_BIT = 2
MATERIAL_BIT = 4
ROBOT_AFFINITY = ROBOT_BIT | SCENE_BIT | MATERIAL_BIT
HELD_AFFINITY = ROBOT_BIT | SCENE_BIT | MATERIAL_BIT
#: materials are bodies: they rest on the scene and on each other
MATERIAL_AFFINITY = ROBOT_BIT | SCENE_BIT | MATERIAL_BIT

#: Per-geom collision margins (m): contacts are reported this far before touching.
LINK_MARGIN = 0.012
TOOL_MARGIN = 0.006
TIP_MARGIN = 0.004
#: Materials' collision boxes are their boards' thickness (they rest on their supports)
#: and this much smaller than the boards on each edge, so boards laid edge to edge
#: (or a stack against the table's side) do not count as touching.
MATERIAL_SHRINK = 0.0015


def _fmt(values: Iterable[float]) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def _quat_attr(pose: Pose) -> str:
    return _fmt(pose_quat(pose))


# -- MJCF generation -----------------------------------------------------------
class _Xml:
    def __init__(self) -> None:
        self.lines: list[str] = []
        self.depth = 0

    def open(self, tag: str, **attrs: object) -> None:
        self.lines.append("  " * self.depth + f"<{tag}{_attrs(attrs)}>")
        self.depth += 1

    def close(self, tag: str) -> None:
        self.depth -= 1
        self.lines.append("  " * self.depth + f"</{tag}>")

    def leaf(self, tag: str, **attrs: object) -> None:
        self.lines.append("  " * self.depth + f"<{tag}{_attrs(attrs)}/>")

    def text(self) -> str:
        return "\n".join(self.lines) + "\n"


def _attrs(attrs: dict[str, object]) -> str:
    parts = []
    for key, value in attrs.items():
        if value is None:
            continue
        name = key.rstrip("_").replace("__", ":")
        if isinstance(value, (tuple, list, np.ndarray)):
            value = _fmt(float(v) for v in value)
        elif isinstance(value, float):
            value = f"{value:.6g}"
        parts.append(f' {name}="{value}"')
    return "".join(parts)


def _link(x: _Xml, name: str, **attrs: object) -> None:
    """A robot link geom."""
    x.leaf(
        "geom",
        name=name,
        contype=ROBOT_BIT,
        conaffinity=ROBOT_AFFINITY,
        margin=LINK_MARGIN,
        **attrs,
    )


def _tool_geom(x: _Xml, name: str, tip: bool = False, **attrs: object) -> None:
    margin = TIP_MARGIN if tip else TOOL_MARGIN
    x.leaf(
        "geom",
        name=name,
        contype=ROBOT_BIT,
        conaffinity=ROBOT_AFFINITY,
        margin=margin,
        **attrs,
    )


def _scene_geom(x: _Xml, name: str, **attrs: object) -> None:
    x.leaf("geom", name=name, contype=SCENE_BIT, conaffinity=0, **attrs)
