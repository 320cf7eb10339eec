"""The twin interface the sequencing session drives.

The session never reads the list of executed primitives to build its arrays:
it asks the twin what it senses (:class:`SceneView`) after every step.
"""

from __future__ import annotations

import random
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Protocol

from apprentice.scene.fastinit import fast_init
from apprentice.scene.pose import Pose
from apprentice.site.model import Site


def _frozen(data: Mapping[str, Any] | None = None) -> Mapping[str, Any]:
    return MappingProxyType(dict(data or {}))


#: The empty parameters / data of most values: immutable, so one serves them all.
_EMPTY: Mapping[str, Any] = MappingProxyType({})


def _empty() -> Mapping[str, Any]:
    return _EMPTY


@fast_init
@dataclass(frozen=True, slots=True)
class MotionRequest:
    """A motion primitive with its resolved parameters, ready to plan.

    ``poses`` is the pose sequence to follow (a Reach) or the pose the tool acts
    at (Nail, Drill, ...). ``component`` is the BIM component the parameters
    come from; ``instance`` the operation instance a tool motion works on.
    """

    primitive: str
    device: str
    workpiece: str
    poses: tuple[Pose, ...] = ()
    component: str | None = None
    instance: str | None = None
    role: str | None = None
    method: str | None = None


@fast_init
@dataclass(frozen=True, slots=True)
class Plan:
    """A previewable plan: the tool path and, where the backend has joints, a trajectory."""

    request: MotionRequest
    tool_path: tuple[Pose, ...]
    times: tuple[float, ...] = ()
    joint_names: tuple[str, ...] = ()
    joint_trajectory: tuple[tuple[float, ...], ...] = ()
    planner: str = "kinematic"
    alternative: int = 0
    data: Mapping[str, Any] = field(default_factory=_empty)

    def summary(self) -> dict[str, Any]:
        return {
            "primitive": self.request.primitive,
            "device": self.request.device,
            "planner": self.planner,
            "alternative": self.alternative,
            "waypoints": len(self.tool_path),
            "duration": self.times[-1] if self.times else 0.0,
            "joints": len(self.joint_names),
            # a carried board's largest tilt and height along the plan (MuJoCo plans)
            "carry": dict(self.data["carry"]) if "carry" in self.data else None,
        }


@fast_init
@dataclass(frozen=True, slots=True)
class Outcome:
    """What happened when a plan was executed. ``kind`` is ``ok`` or the fault's kind."""

    success: bool
    kind: str = "ok"
    message: str = ""
    data: Mapping[str, Any] = field(default_factory=_empty)


class SceneView(Protocol):
    """The sensed state at one instant (possibly with detection noise)."""

    def pose(self, component: str) -> Pose:
        """Current pose of a component (instances move with the material they are on)."""
        ...

    def tcp(self, device: str) -> Pose:
        """Current tool centre point of a device."""
        ...

    def held_by(self, device: str) -> str | None:
        """The material a device's gripper holds, if any."""
        ...

    def withdrawn_from(self, device: str) -> str | None:
        """The workpiece the device last withdrew from; cleared by its next Reach."""
        ...

    def completed(self, instance: str) -> frozenset[str]:
        """Motion primitives that have completed on an operation instance."""
        ...


class Twin(ABC):
    """A digital-twin backend. ``setup`` connects it to a site (py_trees style)."""

    name: str = "abstract"

    @abstractmethod
    def setup(self, site: Site, *, rng: random.Random | None = None) -> None:
        """Build the world of ``site``; ``rng`` drives noise (never global randomness)."""

    @abstractmethod
    def sense(self) -> SceneView:
        """Re-detect the scene."""

    @abstractmethod
    def plan(self, request: MotionRequest, *, rejected: Sequence[Plan] = ()) -> Plan:
        """A plan for ``request`` that differs from every plan in ``rejected``.

        Raises :class:`apprentice.errors.PlanningError` when there is none.
        """

    @abstractmethod
    def execute(self, plan: Plan) -> Outcome:
        """Execute an approved plan; faults are reported in the outcome, not raised."""

    def stop(self) -> bool:
        """Halt motion now (an operator's Stop), from any thread, and refuse to execute
        until :meth:`resume`. False when this backend has no motion to halt (simulated
        steps complete within ``execute``); True when it told the cell to stop."""
        return False

    def resume(self) -> None:  # noqa: B027 - optional hook
        """Accept motions again after :meth:`stop` (a supervisor's resume)."""

    @property
    def stopped(self) -> bool:
        """Whether :meth:`stop` holds (no approval policy may execute meanwhile)."""
        return False

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release backend resources."""
