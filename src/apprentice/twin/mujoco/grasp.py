"""Grasp and weld handling in the MuJoCo twin: suction cups, payload, the vacuum's weld.

A Grasp holds only when enough suction cups touch the board (:data:`GRASP_GAP`,
:data:`MIN_CUPS`) and the board is within the arm's rated payload; the vacuum
then switches on the weld from the gripper to the board at their current poses,
and a Release switches it off.
"""

from __future__ import annotations

import mujoco
import numpy as np

from apprentice.planning.ompl_planner import HeldPart
from apprentice.twin.base import Outcome
from apprentice.twin.mujoco.state import MujocoState

#: A suction cup holds when its face is within this distance (m) of the board.
GRASP_GAP = 0.005
#: A grasp needs at least this many cups on the board (all of them when fewer).
MIN_CUPS = 2


class MujocoGrasp(MujocoState):
    """Suction cups, payload and the vacuum's weld of the MuJoCo twin."""

    def material_mass(self, name: str) -> float:
        """kg of a material body (from its size and density)."""
        return self.cell.materials[name].mass

    def cup_gaps(self, device: str, material: str) -> list[float]:
        """Distance (m) from each suction cup face of ``device`` to ``material`` (<0: pressed)."""
        dm = self.cell.devices[device]
        box = self.cell.materials[material]
        return [
            float(mujoco.mj_geomDistance(self.model, self.data, cup, box.geom, 0.05, None))
            for cup in dm.cups
        ]

    def _grasp_refusal(self, device: str, material: str) -> Outcome | None:
        """Why the vacuum does not hold ``material``: cups off the board, or too heavy."""
        dm = self.cell.devices[device]
        if dm.cups:
            gaps = self.cup_gaps(device, material)
            touching = sum(1 for g in gaps if g <= GRASP_GAP)
            if touching < min(MIN_CUPS, len(gaps)):
                return Outcome(
                    False,
                    "no_contact",
                    f"{touching} of {len(gaps)} suction cups of {device} touch {material} "
                    f"(gaps {', '.join(f'{g * 1000:.1f}' for g in gaps)} mm; a cup holds "
                    f"within {GRASP_GAP * 1000:g} mm)",
                    {"gaps": [round(g, 5) for g in gaps]},
                )
        mass = self.material_mass(material)
        if dm.payload is not None and mass > dm.payload:
            spec = dm.device.spec
            return Outcome(
                False,
                "payload",
                f"{material} weighs {mass:.1f} kg, over the {dm.payload:g} kg payload of "
                f"{device} ({spec.name if spec else dm.device.model})",
                {"mass": round(mass, 2), "payload": dm.payload},
            )
        return None

    def _attach(self, device: str, material: str) -> None:
        """The vacuum holds: a weld from the gripper to the board at their current poses."""
        cell, data = self.cell, self.data
        dm = cell.devices[device]
        box = cell.materials[material]
        site = dm.tcp_site
        tcp_rot = data.site_xmat[site].reshape(3, 3)
        board_rot = data.xmat[box.body].reshape(3, 3)
        position = tcp_rot.T @ (data.xpos[box.body] - data.site_xpos[site])
        self._held[device] = HeldPart(material, box.geom, position, tcp_rot.T @ board_rot)
        weld = box.welds.get(device)
        if weld is not None:
            ee_rot = data.xmat[dm.ee_body].reshape(3, 3)
            rel_pos = ee_rot.T @ (data.xpos[box.body] - data.xpos[dm.ee_body])
            rel_quat = np.zeros(4)
            mujoco.mju_mat2Quat(rel_quat, (ee_rot.T @ board_rot).reshape(9))
            eq = cell.model.eq_data[weld]
            eq[0:3] = 0.0  # anchor on the board's origin
            eq[3:6] = rel_pos
            eq[6:10] = rel_quat
            eq[10] = 1.0
            data.eq_active[weld] = 1

    def _detach(self, device: str) -> None:
        held = self._held.pop(device, None)
        if held is not None:
            weld = self.cell.materials[held.material].welds.get(device)
            if weld is not None:
                self.data.eq_active[weld] = 0
