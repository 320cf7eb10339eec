"""What the MuJoCo twin's parts share: the world, the compiled cell, the simulation, the planner.

:class:`MujocoState` declares the state ``MujocoTwin.setup`` builds and the
accessors that refuse until it has run. The twin's concerns are mixins on top of
it: sensing (:mod:`apprentice.twin.mujoco.sensing`), grasp and weld handling
(:mod:`apprentice.twin.mujoco.grasp`) and motion execution under the servo loop
(:mod:`apprentice.twin.mujoco.servo`); :class:`~apprentice.twin.mujoco.backend.MujocoTwin`
combines them with setup, planning and the primitives' semantics.
"""

from __future__ import annotations

import random
from typing import Any

import mujoco
import numpy as np

from apprentice.cell.model import CellModel
from apprentice.planning.ompl_planner import HeldPart, MotionPlanner
from apprentice.twin.world import WorldState


class MujocoState:
    """The simulation state of a MuJoCo twin and its accessors (set by ``setup``)."""

    _world: WorldState | None
    _rng: random.Random | None
    _cell: CellModel | None
    _data: mujoco.MjData | None
    _planner: MotionPlanner | None
    #: what each gripper holds (the planner carries it along)
    _held: dict[str, HeldPart]
    #: the configuration each device's servo holds when it is not moving
    _hold: dict[str, np.ndarray]
    #: the marker camera (``sensing="markers"``), else None
    _markers: Any
    marker_report: dict[str, Any]
    #: marker sensing: when (simulation time, s) each board was last seen or known
    _last_seen: dict[str, float]

    # -- accessors -----------------------------------------------------------------
    @property
    def world(self) -> WorldState:
        if self._world is None:
            raise RuntimeError("MujocoTwin.setup(site) has not been called")
        return self._world

    @property
    def cell(self) -> CellModel:
        if self._cell is None:
            raise RuntimeError("MujocoTwin.setup(site) has not been called")
        return self._cell

    @property
    def model(self) -> mujoco.MjModel:
        return self.cell.model

    @property
    def data(self) -> mujoco.MjData:
        if self._data is None:
            raise RuntimeError("MujocoTwin.setup(site) has not been called")
        return self._data

    @property
    def planner(self) -> MotionPlanner:
        if self._planner is None:
            raise RuntimeError("MujocoTwin.setup(site) has not been called")
        return self._planner

    def configuration(self, device: str) -> np.ndarray:
        """The current joint positions of a device."""
        q: np.ndarray = self.data.qpos[self.cell.devices[device].qpos_adr].copy()
        return q
