"""Motion execution in the MuJoCo twin: the servo loop, simulated trajectories, contacts.

Every joint's torque motor is driven by a computed-torque position loop
(:meth:`MujocoServo._step`) following a C1 Hermite reference through the
planned waypoints (:func:`hermite_reference`). :meth:`MujocoServo._simulate`
runs a plan, records every touching contact (:class:`ContactRecord`, one
:class:`ExecutionLog` per plan), and fails (restoring the simulation) on an
unplanned contact or a device that did not arrive.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from apprentice.cell.model import GRAVITY, SERVO_BANDWIDTH, DeviceModel
from apprentice.planning.executed import hermite_reference
from apprentice.twin.base import Outcome, Plan
from apprentice.twin.mujoco.state import MujocoState

#: How long a motionless primitive (vacuum on/off, a nail shot, a screw) takes (s).
DWELL = {"Grasp": 0.3, "Release": 0.3}
TOOL_DWELL = 0.4
#: Extra simulated time after a trajectory for the servos to settle (s).
SETTLE = 0.4
#: A trajectory must end within this joint error (rad / m) of its last waypoint.
ARRIVAL = 1e-4
#: A motion that leaves its planned path by more than this (rad / m) is stopped.
DEVIATION = 0.05
#: A released board has come to rest below this speed (m/s), or after REST_MAX s.
REST_SPEED = 0.002
REST_MAX = 2.5
#: A held board may rest on what it is picked from or put on this deep (m), near the
#: start or the end of its motion (soft contacts sink a fraction of a millimetre).
RESTING_DEPTH = 0.002
RESTING_RADIUS = 0.05


@dataclass(frozen=True, slots=True)
class ContactRecord:
    """A touching contact seen during execution (distance < 0)."""

    time: float
    primitive: str
    device: str
    geom1: str
    geom2: str
    distance: float
    intended: bool


@dataclass
class ExecutionLog:
    """What one ``execute`` did in the simulation."""

    primitive: str
    device: str
    duration: float
    steps: int
    contacts: list[ContactRecord] = field(default_factory=list)
    #: largest joint deviation from the planned path while following it (rad or m)
    max_lag: float = 0.0
    #: largest simulated joint speed / rated speed, and motor command / torque limit
    max_speed_ratio: float = 0.0
    max_command_ratio: float = 0.0

    @property
    def unintended(self) -> list[ContactRecord]:
        return [c for c in self.contacts if not c.intended]


class MujocoServo(MujocoState):
    """The servo loop and trajectory execution of the MuJoCo twin."""

    executions: list[ExecutionLog]
    _want: np.ndarray
    _torque: np.ndarray
    _jacp: np.ndarray

    @property
    def contacts(self) -> list[ContactRecord]:
        """Every touching contact recorded during execution so far."""
        return [c for log in self.executions for c in log.contacts]

    def _save(self) -> tuple[Any, ...]:
        data = self.data
        return (
            data.qpos.copy(),
            data.qvel.copy(),
            data.ctrl.copy(),
            data.eq_active.copy(),
            data.time,
            {k: v.copy() for k, v in self._hold.items()},
        )

    def _restore(self, saved: tuple[Any, ...]) -> None:
        data = self.data
        data.qpos[:], data.qvel[:], data.ctrl[:] = saved[0], saved[1], saved[2]
        data.eq_active[:] = saved[3]
        data.time = saved[4]
        self._hold = {k: v.copy() for k, v in saved[5].items()}
        data.qacc_warmstart[:] = 0.0
        mujoco.mj_forward(self.model, data)

    # -- the servo loop ------------------------------------------------------------------
    def _step(self, references: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]) -> None:
        """One physics step under the computed-torque position loop of every device.

        ``tau = M(q) (a_ref + w^2 (q_ref - q) + 2 w (v_ref - v)) + bias(q, v) + J^T m g``
        (the last term is the held board's weight, from its load data, as an industrial
        controller is told its payload), saturated at the motors' torque limits. A
        device without a reference holds its last configuration.
        """
        model, data, cell = self.model, self.data, self.cell
        mujoco.mj_step1(model, data)
        w = SERVO_BANDWIDTH
        want = self._want
        want[:] = 0.0
        for name, dm in cell.devices.items():
            ref = references.get(name)
            q = data.qpos[dm.qpos_adr]
            v = data.qvel[dm.dof_adr]
            if ref is None:
                want[dm.dof_adr] = w * w * (self._hold[name] - q) - 2.0 * w * v
            else:
                want[dm.dof_adr] = ref[2] + w * w * (ref[0] - q) + 2.0 * w * (ref[1] - v)
        torque = self._torque
        mujoco.mj_mulM(model, data, torque, want)
        torque += data.qfrc_bias
        for name, part in self._held.items():
            dm = cell.devices[name]
            box = cell.materials[part.material]
            mujoco.mj_jac(model, data, self._jacp, None, data.xipos[box.body], dm.ee_body)
            torque += self._jacp.T @ np.array([0.0, 0.0, box.mass * GRAVITY])
        for dm in cell.devices.values():
            data.ctrl[dm.actuator_ids] = np.clip(torque[dm.dof_adr], -dm.torque, dm.torque)
        mujoco.mj_step2(model, data)

    def _simulate(
        self, plan: Plan, rest: Sequence[str] = ()
    ) -> tuple[ExecutionLog, Outcome | None]:
        """Run the trajectory under the servo loop; restore everything if it fails.

        ``rest``: materials that must come to rest (a released board) before it ends.
        """
        cell, model, data = self.cell, self.model, self.data
        request = plan.request
        dm = cell.devices[request.device]
        saved = self._save()
        if plan.joint_trajectory:
            path = np.array(plan.joint_trajectory)
            times = (
                np.array(plan.times)
                if len(plan.times) == len(path)
                else np.linspace(0.0, max(0.2, 0.05 * len(path)), len(path))
            )
        else:
            q = self.configuration(request.device)
            path, times = np.array([q, q]), np.array([0.0, TOOL_DWELL])
        dt = model.opt.timestep
        total = float(times[-1])
        grid = np.arange(1, math.ceil(total / dt) + 1) * dt
        reference, velocity, accel = hermite_reference(path, times, grid)
        settle = math.ceil(SETTLE / dt)
        log = ExecutionLog(request.primitive, request.device, total, 0)
        # contacts caused by this motion: the moving device's geoms and every held board
        robot = np.zeros(model.ngeom, dtype=bool)
        robot[list(dm.geoms)] = True
        for part in self._held.values():
            robot[part.geom] = True
        tips = np.zeros(model.ngeom, dtype=bool)
        for each in cell.devices.values():
            tips[list(each.tip_geoms)] = True
        material = np.zeros(model.ngeom, dtype=bool)
        for box in cell.materials.values():
            material[box.geom] = True
        ends = np.array(
            [plan.tool_path[0].position, plan.tool_path[-1].position]
            if plan.tool_path
            else [data.site_xpos[dm.tcp_site].copy()]
        )
        goal = path[-1]
        start_time = data.time
        step = 0
        limit = len(reference) + 4 * settle
        resting = [cell.materials[m] for m in rest]
        rest_limit = len(reference) + math.ceil(REST_MAX / dt)
        zero = np.zeros(dm.ndof)
        while True:
            if step < len(reference):
                refs = {dm.name: (reference[step], velocity[step], accel[step])}
            else:
                refs = {dm.name: (goal, zero, zero)}
            self._step(refs)
            step += 1
            if data.ncon:
                self._record(log, robot, tips, material, data.time - start_time, dm, ends)
                if log.unintended:  # the monitor stops the motion at the first touch
                    break
            if step <= len(reference):  # distance to the path (a small delay is no error)
                near = reference[max(step - 6, 0) : step + 1]
                lag = float(np.min(np.max(np.abs(near - data.qpos[dm.qpos_adr]), axis=1)))
                log.max_lag = max(log.max_lag, lag)
                if lag > DEVIATION:  # ... or where it leaves the planned path
                    break
            speed = float(np.max(np.abs(data.qvel[dm.dof_adr]) / dm.speed))
            log.max_speed_ratio = max(log.max_speed_ratio, speed)
            command = float(np.max(np.abs(data.ctrl[dm.actuator_ids]) / dm.torque))
            log.max_command_ratio = max(log.max_command_ratio, command)
            if step >= len(reference) + settle:
                error = float(np.max(np.abs(data.qpos[dm.qpos_adr] - goal)))
                moving = any(
                    float(np.linalg.norm(data.qvel[b.dof_adr : b.dof_adr + 3])) > REST_SPEED
                    for b in resting
                )
                if (error <= ARRIVAL or step >= limit) and (not moving or step >= rest_limit):
                    break
        self._hold[dm.name] = goal.copy()
        log.steps = step
        log.duration = step * dt
        self.executions.append(log)
        arrived = float(np.max(np.abs(data.qpos[dm.qpos_adr] - goal)))
        failure: Outcome | None = None
        if log.unintended:
            first = log.unintended[0]
            other = first.geom2 if first.geom1.startswith(request.device) else first.geom1
            failure = Outcome(
                False,
                "collision",
                f"{request.device} touched {other} during {request.primitive} "
                f"({first.geom1} with {first.geom2} at {first.time:.2f} s): stopped",
                {
                    "contacts": sorted({(c.geom1, c.geom2) for c in log.unintended}),
                    "stopped_at": first.time,
                },
            )
        elif log.max_lag > DEVIATION:
            failure = Outcome(
                False,
                "deviation",
                f"{request.device} left its planned path by {log.max_lag:.3f} "
                f"(> {DEVIATION}) during {request.primitive}: stopped",
                {"deviation": round(log.max_lag, 4), "stopped_at": round(log.duration, 3)},
            )
        elif arrived > 10 * ARRIVAL:
            failure = Outcome(
                False,
                "tracking",
                f"{request.device} did not arrive ({arrived:.2e} from the goal; "
                "torque limits or load)",
                {"error": arrived},
            )
        if failure is not None:
            self._restore(saved)
            return log, failure
        return log, None

    def _record(
        self,
        log: ExecutionLog,
        robot: np.ndarray,
        tips: np.ndarray,
        material: np.ndarray,
        t: float,
        dm: DeviceModel,
        ends: np.ndarray,
    ) -> None:
        data = self.data
        name = self.cell.geom_name
        held = {h.geom for h in self._held.values()}
        near_end: bool | None = None
        for i in range(data.ncon):
            contact = data.contact[i]
            if contact.dist >= 0.0:
                continue
            g1, g2 = int(contact.geom[0]), int(contact.geom[1])
            if not (robot[g1] or robot[g2]):
                continue
            intended = bool((tips[g1] and material[g2]) or (tips[g2] and material[g1]))
            if g1 in held or g2 in held:
                # a held board on its own gripper is intended; on another link it is not
                owner = [d for d, h in self._held.items() if h.geom in (g1, g2)]
                tools = self.cell.devices[owner[0]].tool_geoms if owner else frozenset()
                intended = intended or g1 in tools or g2 in tools
                other = g2 if g1 in held else g1
                if not intended and not robot[other] and contact.dist > -RESTING_DEPTH:
                    # resting on what it is lifted from or put down on (or, held by a
                    # device that is not moving, where it lies)
                    if owner and owner[0] != dm.name:
                        continue
                    if near_end is None:
                        tcp = data.site_xpos[dm.tcp_site]
                        near_end = bool(
                            np.min(np.linalg.norm(ends - tcp, axis=1)) <= RESTING_RADIUS
                        )
                    if near_end:
                        continue
            log.contacts.append(
                ContactRecord(
                    round(t, 4),
                    log.primitive,
                    log.device,
                    name(g1),
                    name(g2),
                    round(float(contact.dist), 5),
                    intended,
                )
            )

    def _simulate_drop(self, plan: Plan, at: float = 0.5) -> tuple[ExecutionLog, str, float]:
        """Run ``plan`` while the vacuum fails ``at`` (fraction) of the way: nothing rewinds.

        The weld opens, the board falls under gravity, the arm stops where it is (its
        servo holds the configuration it had) and the simulation runs on until the
        board comes to rest. Returns the log, the material that fell and the time (s,
        from the start of the motion) it was lost.
        """
        cell, model, data = self.cell, self.model, self.data
        request = plan.request
        dm = cell.devices[request.device]
        held = self._held[request.device]
        path, times = np.array(plan.joint_trajectory), np.array(plan.times)
        dt = model.opt.timestep
        grid = np.arange(1, math.ceil(float(times[-1]) / dt) + 1) * dt
        reference, velocity, accel = hermite_reference(path, times, grid)
        lost = max(1, int(at * len(reference)))
        log = ExecutionLog(request.primitive, request.device, 0.0, 0)
        start = data.time
        for step in range(lost):
            self._step({dm.name: (reference[step], velocity[step], accel[step])})
        # the vacuum is lost: the weld opens, the board is a free body
        self._held.pop(request.device, None)
        weld = cell.materials[held.material].welds.get(request.device)
        if weld is not None:
            data.eq_active[weld] = 0
        here = data.qpos[dm.qpos_adr].copy()
        self._hold[dm.name] = here
        box = cell.materials[held.material]
        steps = lost
        rest_steps = math.ceil(REST_MAX / dt)
        for k in range(rest_steps):
            self._step({})
            steps += 1
            speed = float(np.linalg.norm(data.qvel[box.dof_adr : box.dof_adr + 3]))
            if k > 10 and speed < REST_SPEED:
                break
        log.steps = steps
        log.duration = round(data.time - start, 4)
        self.executions.append(log)
        return log, held.material, round(lost * dt, 4)
