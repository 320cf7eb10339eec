"""The MuJoCo cell model as the operator page draws it: ``GET /api/cell`` and live joints.

The page renders the very model the MuJoCo twin simulates: every body, geom and
joint of the compiled ``MjModel`` is serialised generically (nothing here knows
what an arm looks like), so a change to ``cell/`` (robots.py, scene.py) shows up in the
browser without touching the page.

Joint angles come from the session's twin: a MuJoCo twin reports its
configuration; the kinematic twin only knows tool poses, so they are turned into
joint angles with the planner's DLS inverse kinematics on the same model (seeded
with the previous solution, so the arm moves continuously). A plan without a
joint trajectory (the kinematic twin's) gets one the same way, per waypoint: the
page interpolates between them, which is a preview, not the executed motion.

mujoco is imported lazily: a server whose pages never ask for the cell does not
load it.
"""

from __future__ import annotations

from typing import Any

from apprentice.scene.pose import Pose
from apprentice.site.model import Site
from apprentice.twin.base import Plan, Twin

GEOM_TYPES = {
    0: "plane",
    1: "hfield",
    2: "sphere",
    3: "capsule",
    4: "ellipsoid",
    5: "cylinder",
    6: "box",
    7: "mesh",
    8: "sdf",
}
JOINT_TYPES = {0: "free", 1: "ball", 2: "slide", 3: "hinge"}


def _r(values: Any, digits: int = 5) -> list[float]:
    return [round(float(v), digits) for v in values]


def _name(model: Any, kind: Any, index: int) -> str:
    import mujoco

    return mujoco.mj_id2name(model, kind, index) or ""


class CellView:
    """The compiled cell of one site and a joint-angle tracker for its devices."""

    def __init__(self, site: Site) -> None:
        from apprentice.cell.model import build_cell

        self.site = site
        self.cell = build_cell(site)
        self._solvers: dict[str, Any] = {}
        self._last: dict[str, tuple[Pose, list[float]]] = {}
        self._json: dict[str, Any] | None = None

    # -- the model ---------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        if self._json is None:
            self._json = self._serialise()
        return self._json

    def _serialise(self) -> dict[str, Any]:
        import mujoco

        cell, model = self.cell, self.cell.model
        obj = mujoco.mjtObj
        owner: dict[int, str] = {}
        for dm in cell.devices.values():
            for g in dm.geoms:
                owner[int(model.geom_bodyid[g])] = dm.name
            base = mujoco.mj_name2id(model, obj.mjOBJ_BODY, f"{dm.name}/base")
            if base >= 0:
                owner[base] = dm.name
        boxes = {b.body: ("material", b) for b in cell.materials.values()}
        boxes.update({b.body: ("target", b) for b in cell.targets.values()})
        bodies = []
        for b in range(model.nbody):
            name = _name(model, obj.mjOBJ_BODY, b)
            entry: dict[str, Any] = {
                "id": b,
                "name": name,
                "parent": int(model.body_parentid[b]),
                "pos": _r(model.body_pos[b]),
                "quat": _r(model.body_quat[b], 7),
                "mocap": int(model.body_mocapid[b]) >= 0,
                "device": owner.get(b)
                or next((d for d in cell.devices if name.startswith(f"{d}/")), None),
            }
            if b in boxes:
                role, box = boxes[b]
                entry["component"] = box.name
                entry["role"] = role
                entry["centre"] = _r(box.centre.as_tuple())
            bodies.append(entry)
        geoms = []
        for g in range(model.ngeom):
            kind = GEOM_TYPES.get(int(model.geom_type[g]), str(int(model.geom_type[g])))
            geom: dict[str, Any] = {
                "id": g,
                "name": _name(model, obj.mjOBJ_GEOM, g),
                "body": int(model.geom_bodyid[g]),
                "type": kind,
                "size": _r(model.geom_size[g]),
                "pos": _r(model.geom_pos[g]),
                "quat": _r(model.geom_quat[g], 7),
                "rgba": _r(model.geom_rgba[g], 3),
                "collides": bool(model.geom_contype[g] or model.geom_conaffinity[g]),
            }
            mesh = int(model.geom_dataid[g])
            if kind == "mesh" and mesh >= 0:
                start, count = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
                fstart, fcount = int(model.mesh_faceadr[mesh]), int(model.mesh_facenum[mesh])
                geom["vertices"] = _r(model.mesh_vert[start : start + count].ravel(), 4)
                geom["faces"] = [int(i) for i in model.mesh_face[fstart : fstart + fcount].ravel()]
            geoms.append(geom)
        joints = []
        for j in range(model.njnt):
            joints.append(
                {
                    "id": j,
                    "name": _name(model, obj.mjOBJ_JOINT, j),
                    "type": JOINT_TYPES.get(int(model.jnt_type[j]), str(int(model.jnt_type[j]))),
                    "body": int(model.jnt_bodyid[j]),
                    "axis": _r(model.jnt_axis[j]),
                    "pos": _r(model.jnt_pos[j]),
                    "limited": bool(model.jnt_limited[j]),
                    "range": _r(model.jnt_range[j]),
                    "qpos0": _r(model.qpos0[model.jnt_qposadr[j] : model.jnt_qposadr[j] + 1]),
                }
            )
        devices = {
            name: {
                "kind": dm.kind,
                "tool": dm.tool,
                "joints": list(dm.joint_names),
                "lower": _r(dm.lower),
                "upper": _r(dm.upper),
                "home": _r(self._home(name)),
            }
            for name, dm in cell.devices.items()
        }
        return {
            "site": self.site.name,
            "counts": {
                "bodies": int(model.nbody),
                "geoms": int(model.ngeom),
                "joints": int(model.njnt),
            },
            "bodies": bodies,
            "geoms": geoms,
            "joints": joints,
            "devices": devices,
        }

    def _home(self, device: str) -> list[float]:
        dm = self.cell.devices[device]
        if dm.arm is not None:
            return [
                min(max(v, lo), hi)
                for v, lo, hi in zip(dm.arm.home, dm.lower, dm.upper, strict=True)
            ]
        return [float(hi) if i < 3 else 0.0 for i, hi in enumerate(dm.upper)]

    # -- joint angles --------------------------------------------------------------
    def _solver(self, device: str) -> Any:
        solver = self._solvers.get(device)
        if solver is None:
            from apprentice.planning.ik import IKSolver

            solver = self._solvers[device] = IKSolver(self.cell.model, self.cell.devices[device])
        return solver

    def solve(self, device: str, pose: Pose, seed: list[float] | None) -> list[float] | None:
        """Joint angles putting ``device``'s TCP at ``pose`` (None if out of reach)."""
        import numpy as np

        if device not in self.cell.devices:
            return None
        solver = self._solver(device)
        start = np.array(seed if seed is not None else self._home(device), dtype=float)
        solution = solver.solve(pose, start)
        if solution is None:
            found = solver.branches(pose, prefer=start)
            solution = found[0] if found else None
        if solution is None:
            return None
        return [round(float(v), 5) for v in solution.q]

    def joints(self, twin: Twin | None, tcp: dict[str, Pose]) -> dict[str, list[float]]:
        """The current joint angles of every device (from the twin, or by IK of its TCP)."""
        out: dict[str, list[float]] = {}
        configuration = getattr(twin, "configuration", None)
        for name in self.cell.devices:
            if callable(configuration):
                try:
                    out[name] = [round(float(v), 5) for v in configuration(name)]
                    continue
                except (KeyError, RuntimeError):
                    pass
            pose = tcp.get(name)
            last = self._last.get(name)
            if pose is None:
                out[name] = last[1] if last else self._home(name)
                continue
            if last is not None and last[0] == pose:
                out[name] = last[1]
                continue
            q = self.solve(name, pose, last[1] if last else None)
            if q is None:  # out of reach: keep the last pose rather than invent one
                q = last[1] if last else self._home(name)
            self._last[name] = (pose, q)
            out[name] = q
        return out

    def preview(self, plan: Plan, start: list[float] | None) -> dict[str, Any] | None:
        """A joint trajectory for a plan that has none: IK at every tool-path waypoint."""
        device = plan.request.device
        if device not in self.cell.devices:
            return None
        if plan.joint_trajectory:
            return {
                "device": device,
                "joint_names": list(plan.joint_names),
                "times": list(plan.times)[: len(plan.joint_trajectory)]
                or [float(i) for i in range(len(plan.joint_trajectory))],
                "q": [list(q) for q in plan.joint_trajectory],
                "source": "planner",
            }
        seed = start
        qs: list[list[float]] = []
        times: list[float] = []
        plan_times = list(plan.times)
        for i, pose in enumerate(plan.tool_path):
            q = self.solve(device, pose, seed)
            if q is None:
                continue
            qs.append(q)
            times.append(plan_times[i] if i < len(plan_times) else float(i))
            seed = q
        if not qs:
            return None
        if len(qs) == 1:  # Nail, Grasp, Release: a short dwell at the pose
            qs.append(qs[0])
            times.append(times[0] + 0.6)
        return {
            "device": device,
            "joint_names": list(self.cell.devices[device].joint_names),
            "times": [round(t, 4) for t in times],
            "q": qs,
            "source": "ik",
        }
