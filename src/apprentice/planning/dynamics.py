"""Joint torques along a trajectory: MuJoCo inverse dynamics with the held payload.

:class:`Dynamics` keeps a private copy of the cell's MuJoCo model in which a held
board is merged into its gripper's end-effector body (mass, centre of mass and
inertia tensor, the parallel-axis theorem), so ``mj_inverse`` gives the torques the
motors need to move the arm *and* its load along ``(q, q', q'')``. Contacts and
equality constraints are switched off in that copy: the torques are those of free
motion, what a time parameterisation must keep within the motors' limits.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from apprentice.cell.model import CellModel, DeviceModel
from apprentice.planning.checking import HeldPart


def _inertia(model: mujoco.MjModel, body: int) -> tuple[np.ndarray, np.ndarray]:
    """A body's centre of mass and inertia tensor about it, in the body frame."""
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.body_iquat[body])
    r = rot.reshape(3, 3)
    return model.body_ipos[body].copy(), r @ np.diag(model.body_inertia[body]) @ r.T


class Dynamics:
    """Inverse dynamics of the cell's devices, with the payload one of them holds."""

    def __init__(self, cell: CellModel) -> None:
        import toppra  # noqa: F401  (loaded with the planner, not in its first plan's time)

        self.cell = cell
        self.model = copy.deepcopy(cell.model)
        self.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
        self.data = mujoco.MjData(self.model)
        self._saved: tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self.payload = 0.0

    def set_payload(self, device: DeviceModel, held: HeldPart | None) -> None:
        """Merge ``held`` (or nothing) into ``device``'s end-effector body."""
        model, data = self.model, self.data
        if self._saved is not None:
            body, mass, ipos, iquat, inertia = self._saved
            model.body_mass[body] = mass
            model.body_ipos[body], model.body_iquat[body] = ipos, iquat
            model.body_inertia[body] = inertia
            self._saved = None
        self.payload = 0.0
        if held is None:
            return
        ee = device.ee_body
        box = self.cell.materials[held.material]
        self._saved = (
            ee,
            np.array(model.body_mass[ee]),
            model.body_ipos[ee].copy(),
            model.body_iquat[ee].copy(),
            model.body_inertia[ee].copy(),
        )
        # the board's pose in the end-effector frame, from the TCP site's (fixed) one
        data.qpos[:] = model.qpos0
        mujoco.mj_kinematics(model, data)
        ee_rot = data.xmat[ee].reshape(3, 3)
        site_rot = data.site_xmat[device.tcp_site].reshape(3, 3)
        site_pos = ee_rot.T @ (data.site_xpos[device.tcp_site] - data.xpos[ee])
        site_in_ee = ee_rot.T @ site_rot
        board_pos = site_pos + site_in_ee @ held.position
        board_rot = site_in_ee @ held.rotation
        m1, m2 = float(model.body_mass[ee]), float(model.body_mass[box.body])
        c1, i1 = _inertia(model, ee)
        c_box, i_box = _inertia(model, box.body)
        c2 = board_pos + board_rot @ c_box
        i2 = board_rot @ i_box @ board_rot.T
        total_mass = m1 + m2
        com = (m1 * c1 + m2 * c2) / total_mass
        total = np.zeros((3, 3))
        for part, c, i in ((m1, c1, i1), (m2, c2, i2)):
            d = c - com
            total += i + part * (float(d @ d) * np.eye(3) - np.outer(d, d))
        values, vectors = np.linalg.eigh(total)
        if np.linalg.det(vectors) < 0:
            vectors[:, 0] *= -1.0
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, vectors.reshape(9))
        model.body_mass[ee] = total_mass
        model.body_ipos[ee] = com
        model.body_iquat[ee] = quat
        model.body_inertia[ee] = np.maximum(values, 1e-9)
        self.payload = m2

    def torques(
        self, device: DeviceModel, q: np.ndarray, v: np.ndarray, a: np.ndarray
    ) -> np.ndarray:
        """Motor torques (N m / N) at the samples ``q``, ``v``, ``a`` (each N x dof)."""
        model, data = self.model, self.data
        q, v, a = np.atleast_2d(q), np.atleast_2d(v), np.atleast_2d(a)
        out = np.zeros((len(q), device.ndof))
        data.qvel[:] = 0.0
        data.qacc[:] = 0.0
        qa, da = device.qpos_adr, device.dof_adr
        for k in range(len(q)):
            data.qpos[qa] = q[k]
            data.qvel[da] = v[k]
            data.qacc[da] = a[k]
            mujoco.mj_inverse(model, data)
            out[k] = data.qfrc_inverse[da]
        return out

    def one(self, device: DeviceModel, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """:meth:`torques` of a single sample (TOPP-RA's callback)."""
        out: np.ndarray = self.torques(device, q, v, a)[0]
        return out
