"""Digital twin backends: the world the session senses and acts in.

``make_twin(name)`` picks a backend by argument or the ``APPRENTICE_TWIN``
environment variable (dm_control style); backends import lazily.
"""

from __future__ import annotations

import os
from collections.abc import Callable

from apprentice.errors import UnknownNameError
from apprentice.twin.base import MotionRequest, Outcome, Plan, SceneView, Twin


def _kinematic() -> Twin:
    from apprentice.twin.kinematic import KinematicTwin

    return KinematicTwin()


def _mujoco() -> Twin:
    from apprentice.twin.mujoco.backend import MujocoTwin  # type: ignore[import-not-found,unused-ignore]

    twin: Twin = MujocoTwin()
    return twin


def _ros2() -> Twin:
    from apprentice.ros2.twin import Ros2Twin  # type: ignore[import-not-found,unused-ignore]

    twin: Twin = Ros2Twin()
    return twin


BACKENDS: dict[str, Callable[[], Twin]] = {
    "kinematic": _kinematic,
    "mujoco": _mujoco,
    "ros2": _ros2,
}


def make_twin(name: str | None = None) -> Twin:
    """A new, not yet set-up twin of backend ``name`` (default: $APPRENTICE_TWIN or kinematic)."""
    chosen = name or os.environ.get("APPRENTICE_TWIN") or "kinematic"
    try:
        factory = BACKENDS[chosen]
    except KeyError:
        raise UnknownNameError("twin backend", chosen, BACKENDS) from None
    return factory()


__all__ = ["BACKENDS", "MotionRequest", "Outcome", "Plan", "SceneView", "Twin", "make_twin"]
