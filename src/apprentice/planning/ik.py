"""Inverse kinematics: damped least squares on MuJoCo Jacobians, several branches.

Every device of the cell is a six-joint chain ending in a TCP site. The solver
iterates ``dq = J^T (J J^T + lambda^2 I)^-1 e`` with ``J`` from ``mj_jacSite`` and
``e`` the position and rotation-vector error of the TCP, clamped to the joint
limits, until the TCP is far inside the Eq. 3 tolerances (1 % of them).

Branches are the seeds it starts from: for an arm, the eight classic solutions of
a spherical-wrist robot (shoulder front / back, elbow up / down, wrist flip),
computed geometrically from the link lengths and then polished by the DLS
iteration on the real model; for a CNC machine, the two head flips. Solutions
that coincide are merged, and the list is ordered by distance from a preferred
configuration (usually the current one).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from apprentice.cell.model import DeviceModel, pose_matrix
from apprentice.scene.at import DEFAULT_TOLERANCE, Tolerance
from apprentice.scene.pose import Pose

#: Solutions closer than this (max joint difference, rad or m) are the same branch.
SAME_BRANCH = 0.05
#: A geometric seed this far (rad) beyond a joint limit is a branch the arm does not have.
SEED_SLACK = 0.25


@dataclass(frozen=True, slots=True)
class IKSolution:
    """A joint configuration reaching a pose, the branch it came from and its residuals."""

    q: np.ndarray
    branch: str
    position_error: float
    rotation_error: float
    iterations: int


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _wrap_into(value: float, lo: float, hi: float, near: float = 0.0) -> float:
    """``value`` shifted by whole turns into [lo, hi], as close to ``near`` as possible."""
    best = value
    best_d = math.inf
    for k in range(-3, 4):
        v = value + 2.0 * math.pi * k
        if lo - 1e-9 <= v <= hi + 1e-9 and abs(v - near) < best_d:
            best, best_d = v, abs(v - near)
    return best


class IKSolver:
    """DLS inverse kinematics of one device of a compiled cell (own MjData)."""

    def __init__(
        self,
        model: mujoco.MjModel,
        device: DeviceModel,
        *,
        max_iterations: int = 80,
        damping: float = 1e-3,
    ) -> None:
        self.model = model
        self.device = device
        self.data = mujoco.MjData(model)
        self.max_iterations = max_iterations
        self.damping = damping
        self._damping_eye = (damping * damping) * np.eye(6)
        self._jac = np.zeros((6, model.nv))  # rows: position, then rotation Jacobian
        self._quat = np.zeros(4)
        self._vec = np.zeros(3)
        self.evaluations = 0

    # -- forward kinematics ------------------------------------------------
    def set(self, q: np.ndarray) -> None:
        self.data.qpos[self.device.qpos_adr] = q
        mujoco.mj_kinematics(self.model, self.data)

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP position and rotation matrix at ``q``."""
        self.set(q)
        site = self.device.tcp_site
        return self.data.site_xpos[site].copy(), self.data.site_xmat[site].reshape(3, 3).copy()

    # -- the DLS iteration ----------------------------------------------------
    def solve(
        self,
        pose: Pose,
        seed: np.ndarray,
        *,
        tolerance: Tolerance = DEFAULT_TOLERANCE,
        branch: str = "seed",
    ) -> IKSolution | None:
        """Iterate from ``seed`` to ``pose``; ``None`` if it does not converge within limits."""
        target_p = np.array(pose.position, dtype=float)
        target_r = pose_matrix(pose)
        return self.solve_matrix(target_p, target_r, seed, tolerance=tolerance, branch=branch)

    def solve_matrix(
        self,
        target_p: np.ndarray,
        target_r: np.ndarray,
        seed: np.ndarray,
        *,
        tolerance: Tolerance = DEFAULT_TOLERANCE,
        branch: str = "seed",
    ) -> IKSolution | None:
        dev = self.device
        model, data = self.model, self.data
        lo, hi = dev.lower, dev.upper
        q = np.clip(np.asarray(seed, dtype=float), lo, hi)
        pos_goal = 0.01 * tolerance.position
        rot_goal = 0.01 * tolerance.orientation
        site = dev.tcp_site
        dofs = dev.dof_adr
        damping_eye = self._damping_eye
        jac_full, quat, vec = self._jac, self._quat, self._vec
        target_r = np.asarray(target_r, dtype=float)
        pos_err = rot_err = math.inf
        iterations = 0

        def errors() -> tuple[np.ndarray, np.ndarray, float, float]:
            # rotation_error, without its allocations (this runs a few times per IK)
            err_p = target_p - data.site_xpos[site]
            delta = target_r @ data.site_xmat[site].reshape(3, 3).T
            mujoco.mju_mat2Quat(quat, delta.reshape(9))
            if quat[0] < 0:
                np.negative(quat, out=quat)
            mujoco.mju_quat2Vel(vec, quat, 1.0)
            err_r = vec.copy()
            return err_p, err_r, math.sqrt(float(err_p @ err_p)), math.sqrt(float(err_r @ err_r))

        for iterations in range(1, self.max_iterations + 1):  # noqa: B007 - reported below
            data.qpos[dev.qpos_adr] = q
            mujoco.mj_kinematics(model, data)
            self.evaluations += 1
            err_p, err_r, pos_err, rot_err = errors()
            if pos_err <= pos_goal * 0.1 and rot_err <= rot_goal * 0.1:
                break
            mujoco.mj_comPos(model, data)
            mujoco.mj_jacSite(model, data, jac_full[:3], jac_full[3:], site)
            jac = jac_full[:, dofs]
            err = np.concatenate((err_p, err_r))
            # limit the Cartesian step: DLS is a local method
            norm = math.hypot(pos_err, rot_err)
            if norm > 0.4:
                err *= 0.4 / norm
            jjt = jac @ jac.T
            dq = jac.T @ np.linalg.solve(jjt + damping_eye, err)
            q = np.minimum(np.maximum(q + dq, lo), hi)
        else:
            data.qpos[dev.qpos_adr] = q
            mujoco.mj_kinematics(model, data)
            err_p, err_r, pos_err, rot_err = errors()
        if pos_err > pos_goal or rot_err > rot_goal:
            return None
        return IKSolution(q.copy(), branch, pos_err, rot_err, iterations)

    # -- branches ------------------------------------------------------------
    def seeds(self, pose: Pose, current: np.ndarray | None = None) -> list[tuple[str, np.ndarray]]:
        """Geometric starting points, one per IK branch."""
        if self.device.arm is not None:
            return arm_seeds(self.device, pose)
        return machine_seeds(self, pose, current)

    def branches(
        self,
        pose: Pose,
        *,
        prefer: np.ndarray | None = None,
        tolerance: Tolerance = DEFAULT_TOLERANCE,
        extra_seeds: Sequence[np.ndarray] = (),
    ) -> list[IKSolution]:
        """Distinct solutions for ``pose``, the one nearest ``prefer`` first."""
        found: list[IKSolution] = []
        candidates: list[tuple[str, np.ndarray]] = [
            (f"seed{i}", np.asarray(s, dtype=float)) for i, s in enumerate(extra_seeds)
        ]
        candidates.extend(self.seeds(pose, prefer))
        for label, seed in candidates:
            solution = self.solve(pose, seed, tolerance=tolerance, branch=label)
            if solution is None:
                continue
            if prefer is not None:
                solution = IKSolution(
                    _unwrap_near(solution.q, prefer, self.device),
                    solution.branch,
                    solution.position_error,
                    solution.rotation_error,
                    solution.iterations,
                )
            if all(float(np.max(np.abs(solution.q - f.q))) > SAME_BRANCH for f in found):
                found.append(solution)
        if prefer is not None:
            found.sort(key=lambda s: float(np.max(np.abs(s.q - prefer) / self.device.speed)))
        return found


def _unwrap_near(q: np.ndarray, near: np.ndarray, device: DeviceModel) -> np.ndarray:
    """Continuous joints shifted by whole turns towards ``near`` (within limits)."""
    out = q.copy()
    for i in range(len(q)):
        if device.upper[i] - device.lower[i] > 2.0 * math.pi + 1e-6:
            out[i] = _wrap_into(float(q[i]), device.lower[i], device.upper[i], float(near[i]))
    return out


def arm_seeds(device: DeviceModel, pose: Pose) -> list[tuple[str, np.ndarray]]:
    """The eight spherical-wrist branches of a KR 120-like arm for a TCP pose."""
    geo = device.arm
    assert geo is not None
    local = pose.relative_to(device.mount)
    flange = local.compose(device.tcp.inverse())
    r_flange = pose_matrix(flange)
    # the link-6 frame: its x axis is the tool axis (the flange frame's z)
    r6 = r_flange @ _ry(math.pi / 2).T
    wc = np.array(flange.position) - geo.wrist * r_flange[:, 2]
    l3 = math.hypot(geo.forearm, geo.elbow_offset)
    phi0 = math.atan2(geo.forearm, geo.elbow_offset)  # forearm direction from local vertical
    seeds: list[tuple[str, np.ndarray]] = []
    for front in (True, False):
        on_axis = math.hypot(wc[0], wc[1]) < 1e-6  # J1 is free: keep it at 0 / pi
        j1 = (0.0 if on_axis else math.atan2(wc[1], wc[0])) + (0.0 if front else math.pi)
        r = math.hypot(wc[0], wc[1]) * (1.0 if front else -1.0)
        du, dw = r - geo.shoulder_offset, wc[2] - geo.base_height
        dist = math.hypot(du, dw)
        alpha = math.atan2(du, dw)
        cos_b = (geo.upper_arm**2 + dist**2 - l3**2) / (2.0 * geo.upper_arm * max(dist, 1e-9))
        if abs(cos_b) > 1.02:  # the wrist centre is out of reach on this side
            continue
        beta = math.acos(max(-1.0, min(1.0, cos_b)))
        for elbow, sign in (("up", -1.0), ("down", 1.0)):
            j2 = alpha + sign * beta
            eu, ew = geo.upper_arm * math.sin(j2), geo.upper_arm * math.cos(j2)
            theta = math.atan2(du - eu, dw - ew) - phi0
            j3 = theta - j2
            r03 = _rz(j1) @ _ry(theta)
            m = r03.T @ r6  # = Rx(j4) Ry(j5) Rx(j6)
            b = math.atan2(math.hypot(m[1, 0], m[2, 0]), m[0, 0])
            if abs(math.sin(b)) < 1e-6:
                a, c = 0.0, math.atan2(m[2, 1], m[1, 1])
            else:
                a, c = math.atan2(m[1, 0], -m[2, 0]), math.atan2(m[0, 1], m[0, 2])
            for wrist, (j4, j5, j6) in (
                ("noflip", (a, b, c)),
                ("flip", (a + math.pi, -b, c + math.pi)),
            ):
                q = np.array([j1, j2, j3, j4, j5, j6])
                for i in range(6):
                    q[i] = _wrap_into(float(q[i]), device.lower[i], device.upper[i])
                outside = np.maximum(device.lower - q, 0.0) + np.maximum(q - device.upper, 0.0)
                if float(np.max(outside)) > SEED_SLACK:  # the branch lies beyond the limits
                    continue
                label = f"{'front' if front else 'back'}-{elbow}-{wrist}"
                seeds.append((label, q))
    return seeds


def machine_seeds(
    solver: IKSolver, pose: Pose, current: np.ndarray | None = None
) -> list[tuple[str, np.ndarray]]:
    """The two head flips of the CNC portal, axes placed exactly under the TCP."""
    device = solver.device
    local = pose.relative_to(device.mount)
    r_ee = pose_matrix(local) @ pose_matrix(device.tcp).T
    m = r_ee @ _rx(math.pi).T  # = Rz(c) Ry(b) Rz(-a)
    beta = math.atan2(math.hypot(m[2, 0], m[2, 1]), m[2, 2])
    seeds: list[tuple[str, np.ndarray]] = []
    if abs(math.sin(beta)) < 1e-6:
        c0 = float(current[3]) if current is not None else 0.0
        total = math.atan2(m[1, 0], m[0, 0])
        options = [(c0, beta, -(total - c0))]
    else:
        alpha, gamma = math.atan2(m[1, 2], m[0, 2]), math.atan2(m[2, 1], -m[2, 0])
        options = [(alpha, beta, -gamma), (alpha + math.pi, -beta, -(gamma + math.pi))]
    target = np.array(pose.position)
    for i, (c, b, a) in enumerate(options):
        q = np.zeros(6)
        q[3:] = (c, b, a)
        for k in range(3, 6):
            q[k] = _wrap_into(float(q[k]), device.lower[k], device.upper[k])
        pos, _ = solver.fk(q)
        # the slides are pure translations along the base axes
        shift = pose_matrix(device.mount).T @ (target - pos)
        q[:3] = shift
        seeds.append((f"head{i}", q))
    return seeds
