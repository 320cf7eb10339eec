"""The physics twin: MuJoCo simulation of the cell, IK + OMPL plans, re-sensed poses.

``MujocoTwin`` keeps the semantics of :class:`apprentice.twin.kinematic.KinematicTwin`
-- which primitive changes what, which outcome fails, when an injected fault fires
-- so that a session counts the same steps on either backend, but every motion is
planned (IK branches, OMPL RRTConnect, MuJoCo collision checking) and executed
under position control in MuJoCo:

* ``plan`` returns the joint trajectory with its times and the TCP path along it;
  ``rejected`` plans yield a genuinely different one (another IK branch, a route
  through a via point, another planner) or ``PlanningError("no_alternative")``.
* ``execute`` simulates the trajectory; the servo targets follow the trajectory,
  contacts are recorded at every physics step, and a board is attached to the
  gripper (a weld constraint from the gripper to the board, :mod:`.grasp`) when the vacuum
  closes with the TCP At its grip pose. An unplanned contact or a TCP that did
  not arrive fails the motion and restores the simulation: the world is
  unchanged. Afterwards the TCPs are re-sensed from the simulation into the
  shared :class:`~apprentice.twin.world.WorldState`, and :meth:`sense` applies
  the site's detection noise through :class:`~apprentice.twin.world.WorldScene`.
* faults (``simulation.faults``): slip on grasp, unreachable, misfire and drift
  on release fire exactly when and where the kinematic twin's do.

The twin never draws from the session's random generator except through
``WorldScene`` (as the kinematic twin does); planning seeds derive from the
site's ``simulation.seed`` and the request, so seeded runs are reproducible.

The twin's concerns live in mixins over :class:`~apprentice.twin.mujoco.state.MujocoState`
(the shared world, cell, simulation data and planner): sensing in
:mod:`~apprentice.twin.mujoco.sensing`, grasp and weld handling in
:mod:`~apprentice.twin.mujoco.grasp`, the servo loop and trajectory execution in
:mod:`~apprentice.twin.mujoco.servo`. This module sets the cell up, plans, and
gives every primitive its meaning.
"""

from __future__ import annotations

import math
import os
import random
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np

from apprentice.cell.model import CellModel, DeviceModel, build_cell
from apprentice.errors import InputError, PlanningError
from apprentice.planning.ompl_planner import (
    HeldPart,
    MotionPlan,
    MotionPlanner,
    PlannerConfig,
    ompl_path,
)
from apprentice.primitives.registry import Registry, default_registry
from apprentice.scene.pose import Pose
from apprentice.site.model import Device, Site
from apprentice.twin.base import MotionRequest, Outcome, Plan, Twin
from apprentice.twin.mujoco.grasp import MujocoGrasp
from apprentice.twin.mujoco.sensing import SENSING, STALE_WAIT, MujocoSensing
from apprentice.twin.mujoco.servo import DWELL, TOOL_DWELL, ExecutionLog, MujocoServo
from apprentice.twin.world import WorldState

#: Time the world is given to settle after setup (s).
SETUP_SETTLE = 0.3


#: A target may touch an obstacle (a fixture it is built against), not cut into it (m).
TARGET_OVERLAP = 0.001


class MujocoTwin(MujocoSensing, MujocoGrasp, MujocoServo, Twin):
    """The MuJoCo backend (``make_twin("mujoco")``)."""

    name = "mujoco"

    def __init__(
        self,
        registry: Registry | None = None,
        *,
        planner: str = "RRTConnect",
        config: PlannerConfig | None = None,
        sensing: str | None = None,
    ) -> None:
        self._registry = registry or default_registry()
        #: "truth": board poses from the simulation; "markers": from the marker camera
        self.sensing = sensing or os.environ.get("APPRENTICE_SENSING") or "truth"
        if self.sensing not in SENSING:
            raise ValueError(f"sensing {self.sensing!r} is not one of {SENSING}")
        self._markers: Any = None
        #: the last marker readings' errors against ground truth (``marker_errors``)
        self.marker_report: dict[str, Any] = {}
        self._planner_name = planner
        self._config = config
        self._world: WorldState | None = None
        self._rng: random.Random | None = None
        self._cell: CellModel | None = None
        self._data: mujoco.MjData | None = None
        self._planner: MotionPlanner | None = None
        self._held: dict[str, HeldPart] = {}
        #: the configuration each device's servo holds when it is not moving
        self._hold: dict[str, np.ndarray] = {}
        self._closed_checks = 0
        #: one entry per executed plan, in order (contacts recorded at every step)
        self.executions: list[ExecutionLog] = []

    # -- setup -----------------------------------------------------------------------
    def setup(self, site: Site, *, rng: random.Random | None = None) -> None:
        self._world = WorldState(site, self._registry)
        self._rng = rng if rng is not None else random.Random(site.simulation.seed)
        if self.sensing == "markers":
            from apprentice.twin.mujoco.markers import MarkerSensor, marker_cell

            self._cell = marker_cell(site)
            self._markers = MarkerSensor(self._cell)
        else:
            self._cell = build_cell(site)
        model = self._cell.model
        self._data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, self._data)
        self._refuse_blocked_targets(site)
        self._want = np.zeros(model.nv)
        self._torque = np.zeros(model.nv)
        self._jacp = np.zeros((3, model.nv))
        if self._config is not None:
            config = self._config
        else:  # seeded from the site: a seeded run plans the same motions
            config = PlannerConfig(planner=self._planner_name, seed=site.simulation.seed)
        self._planner = MotionPlanner(self._cell, config)
        self._held = {}
        self._hold = {}
        self.executions = []
        #: plans that failed in execution (unplanned contact, deviation), by request and
        #: start configuration: a retry of the same step must differ from them
        self._failed: dict[str, list[np.ndarray]] = {}
        self._last_seen = {}
        for device in site.cell:  # everyone parked first, then to their homes
            dm = self._cell.devices[device.name]
            park = self._park(dm)
            self._data.qpos[dm.qpos_adr] = park
        mujoco.mj_kinematics(model, self._data)
        for device in site.cell:
            self._place_home(device)
        mujoco.mj_forward(model, self._data)
        for device in site.cell:
            self._hold[device.name] = self.configuration(device.name)
        # the boards come to rest on their stands under gravity, the servos hold the arms
        for _ in range(math.ceil(SETUP_SETTLE / model.opt.timestep)):
            self._step({})
        for device in site.cell:
            dm = self._cell.devices[device.name]
            dm.home_q = self.configuration(device.name)
            self.world.tcp[device.name] = self._sensed_tcp(dm, device.home_pose)
        self._sense_materials()

    def _place_home(self, device: Device) -> None:
        """Start configuration: IK of ``home`` when it is collision-free, else a park pose."""
        cell, data = self.cell, self.data
        dm = cell.devices[device.name]
        nominal = self._park(dm)
        planner = self.planner
        chosen = nominal
        if device.home is not None:
            planner.prepare(data.qpos, data.mocap_pos, data.mocap_quat, device.name, None, ())
            for solution in planner.solvers[device.name].branches(device.home, prefer=nominal):
                # collision-free, and not a pocket the arm cannot leave for its park pose
                if (
                    planner.checker.valid(solution.q)
                    and ompl_path(
                        planner.checker,
                        dm,
                        solution.q,
                        nominal,
                        max_checks=20000,
                        resolution=planner.config.resolution,
                    )
                    is not None
                ):
                    chosen = solution.q
                    break
        data.qpos[dm.qpos_adr] = chosen
        mujoco.mj_kinematics(cell.model, data)

    def _refuse_blocked_targets(self, site: Site) -> None:
        """A target whose installed box cuts into an obstacle can never be built: bad input."""
        cell, data = self.cell, self.data
        for target, box in cell.targets.items():
            for obstacle, geom in cell.obstacles.items():
                depth = mujoco.mj_geomDistance(cell.model, data, box.geom, geom, 0.01, None)
                if depth < -TARGET_OVERLAP:
                    raise InputError(
                        f"target {target} intersects obstacle {obstacle} "
                        f"({-depth * 1000:.0f} mm deep where it is installed)",
                        file=site.source,
                        component=target,
                        field="pose",
                    )

    @staticmethod
    def _park(dm: DeviceModel) -> np.ndarray:
        if dm.arm is not None:
            park: np.ndarray = np.clip(np.array(dm.arm.home), dm.lower, dm.upper)
            return park
        q = np.zeros(dm.ndof)
        q[:3] = dm.upper[:3]  # the head parked high in a corner, tool down
        return q

    # -- planning ---------------------------------------------------------------------
    def _held_part(self, device: str) -> HeldPart | None:
        return self._held.get(device)

    def _reach_check(self, request: MotionRequest, path: Sequence[Pose]) -> None:
        """The kinematic twin's reach test, with the same message and data."""
        device = self.world.site.device(request.device)
        if device.reach is None:
            return
        for index, pose in enumerate(path[1:], start=1):
            if pose.distance_to(device.base) > device.reach:
                raise PlanningError(
                    "unreachable",
                    f"{request.device} cannot reach pose {index} of {request.component} "
                    f"({pose.distance_to(device.base):.3f} m > reach {device.reach} m)",
                    {"pose_index": index - 1, "partial_path": [p.as_list() for p in path[:index]]},
                )

    def plan(self, request: MotionRequest, *, rejected: Sequence[Plan] = ()) -> Plan:
        world = self.world
        data = self.data
        name = request.device
        dm = self.cell.devices[name]
        start_pose = world.tcp[name]
        q = self.configuration(name)
        alternative = len(rejected)
        primitive = request.primitive
        if primitive != "Reach" and alternative:
            raise PlanningError(
                "no_alternative",
                f"no alternative plan for {primitive} on {name} after {alternative} rejected",
                {"rejected": alternative},
            )
        planner = self.planner
        points: list[tuple[float, float, float]] = [start_pose.position]
        key = self._request_key(request, q)
        if primitive == "Reach":
            self._reach_check(request, (start_pose, *request.poses))
            self._refuse_stale(request)
            poses = tuple(request.poses)
            if poses and self._held_part(name) is not None:
                points.append(poses[-1].position)  # where the carried board is put down
            if poses and request.role in ("material", "indicator"):
                points.append(poses[-1].position)
                if len(poses) == 1:  # a lone contact pose: come in straight along the tool axis
                    device = world.site.device(name)
                    poses = (
                        poses[0].translated_local(0.0, 0.0, -device.withdraw_distance),
                        poses[0],
                    )
            planner.prepare(
                data.qpos, data.mocap_pos, data.mocap_quat, name, self._held_part(name), points
            )
            earlier = [
                np.array(p.joint_trajectory)
                for p in rejected
                if p.joint_names == dm.joint_names and p.joint_trajectory
            ]
            failed = self._failed.get(key, [])
            if failed and not earlier:
                # a retry after an unplanned contact: another route, not the same one
                try:
                    motion = planner.plan_poses(
                        name,
                        q,
                        poses,
                        start_pose=start_pose,
                        rejected=failed,
                        key=key + f"|retry{len(failed)}",
                        lift=world.site.device(name).withdraw_distance
                        if self._held_part(name) is not None
                        else 0.0,
                    )
                except PlanningError as error:
                    raise PlanningError(
                        error.kind,
                        f"{error} (after {len(failed)} failed execution(s) of this step)",
                        {**error.data, "failed_executions": len(failed)},
                    ) from error
                return self._as_plan(request, motion, alternative, failed=len(failed))
            held = self._held_part(name)
            motion = planner.plan_poses(
                name,
                q,
                poses,
                start_pose=start_pose,
                rejected=earlier,
                key=key,
                lift=world.site.device(name).withdraw_distance if held is not None else 0.0,
            )
        elif primitive == "Withdraw":
            device = world.site.device(name)
            target = start_pose.translated_local(0.0, 0.0, -device.withdraw_distance)
            planner.prepare(
                data.qpos, data.mocap_pos, data.mocap_quat, name, self._held_part(name), points
            )
            motion = planner.plan_poses(
                name, q, (target,), start_pose=start_pose, key=key, cartesian_only=True
            )
        else:
            dwell = DWELL.get(primitive, TOOL_DWELL)
            motion = MotionPlan(
                name,
                dm.joint_names,
                np.array([q, q]),
                np.array([0.0, dwell]),
                (start_pose,),
                "none",
                "current",
                0,
                0,
                0.0,
            )
        return self._as_plan(request, motion, alternative)

    @staticmethod
    def _request_key(request: MotionRequest, q: Sequence[float] | np.ndarray) -> str:
        return f"{request.primitive}|{request.device}|{request.component}|{request.instance}|" + (
            ",".join(f"{v:.4f}" for v in q)
        )

    def _as_plan(
        self,
        request: MotionRequest,
        motion: MotionPlan,
        alternative: int,
        *,
        failed: int = 0,
    ) -> Plan:
        extra: dict[str, Any] = {"retry_after_failures": failed} if failed else {}
        return Plan(
            request,
            motion.tool_path,
            tuple(float(t) for t in motion.times),
            motion.joint_names,
            tuple(tuple(float(v) for v in w) for w in motion.waypoints),
            planner=motion.planner if motion.planner != "none" else "mujoco",
            alternative=alternative,
            data={
                "branch": motion.branch,
                "seed": motion.seed,
                "collision_checks": motion.checks,
                "planning_time": round(motion.planning_time, 6),
                **motion.data,
                **extra,
            },
        )

    # -- execution --------------------------------------------------------------------
    def execute(self, plan: Plan) -> Outcome:
        world = self.world
        request = plan.request
        device = request.device
        primitive = request.primitive
        carrying = world.holding.get(device) is not None
        moving = primitive in ("Reach", "Withdraw")
        # a slip on a motion is lost suction during a carry: kept for one with a board
        fault = (
            None
            if moving and not carrying and self._slip_pending(primitive, request.workpiece)
            else world.faults.take(primitive, request.workpiece)
        )
        tolerance = world.site.tolerance_for(request.method)

        if (
            fault is not None
            and fault.effective_kind in ("unreachable", "misfire", "slip")
            and not (moving and fault.kind == "slip")
        ):
            kind = fault.effective_kind
            return Outcome(
                False,
                kind,
                f"injected {kind} fault on {primitive} ({request.workpiece})",
                {"injected": True},
            )

        if moving and carrying and fault is not None and fault.kind == "slip":
            return self._drop(plan)

        if primitive in ("Reach", "Withdraw"):
            if plan.joint_trajectory and self._stale(plan):
                try:
                    plan = self.plan(request)
                except PlanningError as error:
                    return Outcome(False, error.kind, str(error), error.data)
            log, failed = self._simulate(plan)
            if failed is not None:
                if plan.joint_trajectory and failed.kind in ("collision", "deviation", "tracking"):
                    key = self._request_key(request, plan.joint_trajectory[0])
                    self._failed.setdefault(key, []).append(np.array(plan.joint_trajectory))
                return failed
            reference = plan.tool_path[-1]
            world.move_tcp(device, self._sensed_tcp(self.cell.devices[device], reference))
            self._sense_materials()
            if primitive == "Reach":
                world.withdrawn_from[device] = None
                if request.role == "material" and request.component is not None:
                    world.assigned[request.workpiece] = request.component
                return Outcome(True, data={"duration": round(log.duration, 3)})
            world.withdrawn_from[device] = request.workpiece
            return Outcome(True, data={"duration": round(log.duration, 3)})

        if primitive == "Grasp":
            if world.holding[device] is not None:
                return Outcome(
                    False, "gripper_full", f"{device} already holds {world.holding[device]}"
                )
            material = world.material_under(device, request.component, tolerance)
            if material is None:
                return Outcome(
                    False, "nothing_to_grasp", f"no material under the gripper of {device}"
                )
            _, failed = self._simulate(plan)  # the vacuum closes
            if failed is not None:
                return failed
            refusal = self._grasp_refusal(device, material)
            if refusal is not None:
                return refusal
            world.attach(device, material)
            self._attach(device, material)
            return Outcome(
                True, data={"material": material, "mass": round(self.material_mass(material), 2)}
            )

        if primitive == "Release":
            if world.holding.get(device) is None:
                return Outcome(False, "nothing_held", f"{device} holds nothing")
            held = world.holding[device]
            assert held is not None
            saved = self._save()
            self._detach(device)  # the vacuum opens: the board is free
            log, failed = self._simulate(plan, rest=(held,))
            if failed is not None:
                self._restore(saved)
                self._attach(device, held)
                return failed
            world.detach(device)
            if fault is not None and fault.effective_kind == "drift":
                drifted = world.drift(held, fault)
                self._place_material(held, world.poses[held])
                self._sense_materials()
                return drifted
            self._sense_materials()  # where it came to rest
            placed = world.poses[held]
            return Outcome(
                True,
                data={
                    "material": held,
                    "rest": [round(v, 5) for v in placed.as_list()],
                    "settle_time": round(log.duration, 3),
                },
            )

        # Tool motions (Nail, Screw, Cut, Drill, Caulk, Paint, custom) act on an instance.
        instance = request.instance
        refusal = world.tool_refusal(device, instance, primitive, tolerance)
        if refusal is not None or instance is None:
            return refusal or Outcome(False, "no_instance")
        _, failed = self._simulate(plan)  # the tool works in place
        if failed is not None:
            return failed
        world.complete(instance, primitive)
        self._sense_materials()
        return Outcome(True, data={"instance": instance})

    def _refuse_stale(self, request: MotionRequest) -> None:
        """A Reach to a board whose pose is stale waits for a sighting, then asks."""
        name = request.component
        if self._markers is None or request.role != "material" or name is None:
            return
        if name not in self.stale_materials():
            return
        self.settle(STALE_WAIT)  # wait: the board may come back into view
        age = self.stale_materials().get(name)
        if age is not None:
            raise PlanningError(
                "stale",
                f"{name}'s marker has not been seen for {age:.1f} s: its pose is stale "
                "(occluded or moved); waiting did not help, a person must look",
                {"material": name, "unseen_s": round(age, 2)},
            )

    def _slip_pending(self, primitive: str, workpiece: str) -> bool:
        for key in ((primitive, workpiece), (primitive, None)):
            entry = self.world.faults.remaining.get(key)
            if entry is not None and entry[1] > 0:
                return entry[0].kind == "slip"
        return False

    def _drop(self, plan: Plan) -> Outcome:
        """Suction lost half-way through a carry: the board falls, the step fails."""
        world = self.world
        device = plan.request.device
        if self._stale(plan):
            plan = self.plan(plan.request)
        _, material, lost = self._simulate_drop(plan)
        world.detach(device)
        dm = self.cell.devices[device]
        world.move_tcp(device, self._sensed_tcp(dm, world.tcp[device]))
        self._sense_materials()  # where it came to rest, as the sensors see it
        rest = self.material_pose(material, world.poses[material])
        return Outcome(
            False,
            "dropped",
            f"{device} lost suction {lost:.2f} s into {plan.request.primitive}: {material} "
            f"fell and rests at ({rest.x:.2f}, {rest.y:.2f}, {rest.z:.2f})",
            {"material": material, "lost_at": lost, "rest": [round(v, 4) for v in rest.as_list()]},
        )

    def _stale(self, plan: Plan) -> bool:
        start = np.array(plan.joint_trajectory[0])
        current = self.configuration(plan.request.device)
        return bool(len(start) != len(current) or np.max(np.abs(start - current)) > 1e-3)

    @property
    def collision_checks(self) -> int:
        """State validity checks made by the planner so far (kept after ``close``)."""
        if self._planner is not None:
            return self._planner.checker.checks
        return self._closed_checks

    def close(self) -> None:
        if self._planner is not None:
            self._closed_checks = self._planner.checker.checks
        self._planner = None
        if self._markers is not None:
            self._markers.close()
            self._markers = None

    # -- for front ends ------------------------------------------------------------------
    def summary(self) -> dict[str, Any]:
        """Sizes of the generated model (for logs and the snapshot command)."""
        model = self.model
        return {
            "bodies": model.nbody,
            "geoms": model.ngeom,
            "joints": model.njnt,
            "actuators": model.nu,
            "devices": sorted(self.cell.devices),
        }

    def settle(self, seconds: float) -> None:
        """Let the simulation run (servos holding) and re-sense where the boards are."""
        for _ in range(math.ceil(seconds / self.model.opt.timestep)):
            self._step({})
        self._sense_materials()
