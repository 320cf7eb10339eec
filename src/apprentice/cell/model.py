"""The MuJoCo model of a site's cell, generated in code from ``site.cell`` and the BIM.

No downloaded assets: every robot, machine, table and workpiece is built from
primitive geoms (capsules, boxes, cylinders) so that the model is small, fast to
collide and reproducible.

* Every ``arm`` device is a 6-axis industrial arm sized like a KUKA KR 120 R2700
  (2.7 m reach to the wrist centre, spherical wrist, KUKA-like joint limits) at its
  ``base`` pose, carrying the end-effector its primitives call for (vacuum gripper,
  nail gun, screwdriver / drill, or a combined gripper + nail gun head).
* Every ``machine`` device is a CNC portal: three prismatic axes over a frame
  sized from the poses the machine works at, and a three-axis rotary head with a
  spindle (six joints, so it can meet every Eq. 3 orientation).
* Targets are translucent ghosts without collision. Materials are rigid bodies
  with a free joint, their exact board size, and a mass from their size and a
  density per material type (:data:`DENSITIES`: OSB, gypsum board, SPF lumber;
  a component's ``attributes.density`` in kg/m^3 or ``attributes.mass`` in kg
  wins). Gravity is on: a board rests on its stand, falls when released and is
  held by the vacuum gripper through a weld constraint (one, inactive until a
  grasp, per gripper and material). The assembly table and material stands are
  static boxes exactly under them.
* ``Site.obstacles`` (obstacles, fixtures, existing structure: boxes, cylinders,
  meshes) are static scene geoms named ``obstacle/<name>``.
* Every joint is driven by a torque motor limited to :data:`KR120_TORQUE` (the
  machine's slides and head to :data:`MACHINE_FORCE`); the twin closes a
  computed-torque position loop around it (see ``twin.mujoco.servo``).

Collision classes (``contype`` / ``conaffinity`` bits): robot links collide with
robots, the scene and materials; scene geoms never collide with each other;
materials collide with robots, the scene and each other. The per-geom margins
written into the MJCF are planning margins (``CellModel.margins``); the compiled
simulation model has none, so a contact there is a real touch.

An arm whose base is within 0.6 m of a table, stand or board (at any pose of its
sequence) stands on a pedestal that clears them (see :func:`riser_height`): a
KR 120's shoulder is 0.35 m out and 0.675 m up, and would otherwise cut through
the paper's tables. When a site leaves ``tcp_offset`` at the identity, the
end-effector gets its own length (:data:`TOOL_LENGTHS`).

Frames: z up. A component's pose is its grip / installed frame whose z axis points
into the work (tool-down = roll 0, pitch pi), so a box hangs from its pose along
+z of that frame. A device's flange frame has z along the tool axis and
``Device.tcp_offset`` maps it to the tool centre point (site ``<device>/tcp``).

The model is written and compiled by these modules (this one is the entry point:
:func:`build_cell` and the lookup tables the twin, the planner and the front ends use):

* :mod:`apprentice.cell.frames`: poses <-> MuJoCo rotation matrices and quaternions;
* :mod:`apprentice.cell.geometry`: board sizes, densities, the arm's geometry
  and limits, tool lengths, machine travel, supports and risers;
* :mod:`apprentice.cell.mjcf`: the XML writer and the collision classes;
* :mod:`apprentice.cell.robots`: arms, machines and end-effectors in MJCF;
* :mod:`apprentice.cell.scene`: the whole cell's MJCF (:func:`cell_xml`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import mujoco
import numpy as np

from apprentice.cell.frames import matrix_pose, pose_matrix, pose_quat, rotation_error
from apprentice.cell.geometry import (
    KR120_ACCEL,
    KR120_R2700,
    KR120_TORQUE,
    MACHINE_ACCEL,
    MACHINE_FORCE,
    ArmGeometry,
    _tool_of,
    box_centre,
    box_size,
    machine_travel,
    material_mass,
    mount_pose,
    riser_height,
    tcp_offset,
)
from apprentice.cell.mjcf import ROBOT_AFFINITY, ROBOT_BIT, SCENE_BIT
from apprentice.cell.robots import _joint_names
from apprentice.cell.scene import GRAVITY, cell_xml
from apprentice.scene.pose import Pose
from apprentice.site.model import Device, Site

__all__ = [
    # re-exported for the twin, the planner, the markers and the ROS 2 cell
    "GRAVITY",
    "ROBOT_AFFINITY",
    "ROBOT_BIT",
    "SCENE_BIT",
    "SERVO_BANDWIDTH",
    "BoxModel",
    "CellModel",
    "DeviceModel",
    "box_size",
    "build_cell",
    "cell_xml",
    "material_mass",
    "matrix_pose",
    "pose_matrix",
    "pose_quat",
    "riser_height",
    "rotation_error",
]


# -- model descriptions ---------------------------------------------------------
@dataclass
class DeviceModel:
    """A device in the compiled model: its joints, actuators, TCP site and geoms."""

    name: str
    kind: str
    tool: str
    device: Device
    joint_names: tuple[str, ...]
    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    actuator_ids: np.ndarray
    #: unused (the servo is a computed-torque loop on the motors); kept for callers
    damper_ids: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    speed: np.ndarray
    tcp_site: int
    geoms: frozenset[int]
    tip_geoms: frozenset[int]
    #: the end-effector's geoms (what a held material may touch)
    tool_geoms: frozenset[int]
    #: the kinematic base (``Device.base`` raised by a riser) and the flange-to-TCP offset
    mount: Pose = Pose()
    tcp: Pose = Pose()
    arm: ArmGeometry | None = None
    #: machine: height of the bridge's rails above the base (m)
    rail_z: float = 0.0
    #: machine axes: the base-frame box the x, y, z slides span
    travel: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    home_q: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: joint torque (N m) / force (N) limits of the motors
    torque: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: joint acceleration limits (rad/s^2, m/s^2) the trajectories keep to
    accel: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: rated payload (kg) of an arm, from ``Device.spec``; None for machines
    payload: float | None = None
    #: the suction cups (grippers): tip geoms that hold a board
    cups: tuple[int, ...] = ()
    #: the end-effector body (what a held board is welded to)
    ee_body: int = -1

    @property
    def ndof(self) -> int:
        return len(self.joint_names)


@dataclass
class BoxModel:
    """A workpiece box: a material (a free body with collision) or a target ghost."""

    name: str
    size: tuple[float, float, float]
    body: int
    geom: int
    mocap: int | None
    #: the box centre in the component's pose frame (the body frame of a material)
    centre: Pose
    #: materials: kg, the free joint's qpos / dof addresses, and the weld per gripper
    mass: float = 0.0
    qpos_adr: int = -1
    dof_adr: int = -1
    welds: dict[str, int] = field(default_factory=dict)


@dataclass
class CellModel:
    """The compiled cell: MJCF text, MuJoCo model and the lookup tables the twin needs."""

    site: Site
    xml: str
    model: mujoco.MjModel
    devices: dict[str, DeviceModel]
    materials: dict[str, BoxModel]
    targets: dict[str, BoxModel]
    scene_geoms: frozenset[int]
    #: per-geom collision margins for planning (the simulation itself uses none: a
    #: contact there is a real touch)
    margins: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: ``Site.obstacles`` by name: their geoms
    obstacles: dict[str, int] = field(default_factory=dict)

    @property
    def thinnest(self) -> float:
        """The thinnest colliding obstacle, support or board (m): edge checks resolve it."""
        model = self.model
        sizes: list[float] = []
        for g in self.scene_geoms | {b.geom for b in self.materials.values()}:
            kind = model.geom_type[g]
            size = model.geom_size[g]
            if kind == mujoco.mjtGeom.mjGEOM_BOX:
                sizes.append(2.0 * float(np.min(size)))
            elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
                sizes.append(2.0 * float(min(size[0], size[1])))
            elif kind in (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CAPSULE):
                sizes.append(2.0 * float(size[0]))
            elif kind == mujoco.mjtGeom.mjGEOM_MESH:
                sizes.append(2.0 * float(np.min(model.geom_aabb[g][3:])))
        return min(sizes) if sizes else 0.1

    def geom_name(self, geom: int) -> str:
        name = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, geom)
        return name if name else f"geom{geom}"

    def geom_owner(self, geom: int) -> str:
        """The device or workpiece a geom belongs to, or ``scene``."""
        for device in self.devices.values():
            if geom in device.geoms:
                return device.name
        for box in self.materials.values():
            if geom == box.geom:
                return box.name
        return "scene"


def _body_geoms(model: mujoco.MjModel, root: int) -> set[int]:
    """Geoms of the subtree of body ``root`` (the root's own geoms included)."""
    bodies = {root}
    for b in range(model.nbody):
        parent = b
        while parent not in (0, root):
            parent = int(model.body_parentid[parent])
        if parent == root:
            bodies.add(b)
    return {g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in bodies}


#: Servo bandwidth (rad/s) of the computed-torque position loop: about 8 Hz, what
#: the position loop of a large industrial arm achieves (critically damped).
SERVO_BANDWIDTH = 50.0


def build_cell(site: Site, *, xml: str | None = None) -> CellModel:
    """Generate and compile the cell model of ``site`` (or compile ``xml`` made for it)."""
    if xml is None:
        xml = cell_xml(site)
    model = mujoco.MjModel.from_xml_string(xml)
    devices: dict[str, DeviceModel] = {}
    obj = mujoco.mjtObj
    for device in site.cell:
        names = _joint_names(device)
        joints = [mujoco.mj_name2id(model, obj.mjOBJ_JOINT, j) for j in names]
        actuators = [mujoco.mj_name2id(model, obj.mjOBJ_ACTUATOR, f"{j}/motor") for j in names]
        dampers: list[int] = []
        lower = np.array([model.jnt_range[j][0] for j in joints])
        upper = np.array([model.jnt_range[j][1] for j in joints])
        arm = KR120_R2700 if device.kind == "arm" else None
        if arm is not None:
            speed = np.array(arm.speed)
        else:
            speed = np.array([1.0, 1.0, 0.8, 3.0, 3.0, 4.0])
        first = mujoco.mj_name2id(
            model, obj.mjOBJ_BODY, f"{device.name}/link1" if arm else f"{device.name}/bridge"
        )
        moving = frozenset(_body_geoms(model, first))
        tips = frozenset(
            g
            for g in moving
            if (mujoco.mj_id2name(model, obj.mjOBJ_GEOM, g) or "").endswith("_tip")
        )
        ee = mujoco.mj_name2id(model, obj.mjOBJ_BODY, f"{device.name}/ee")
        tool_geoms = frozenset(_body_geoms(model, ee))
        cups = tuple(
            sorted(
                g
                for g in tips
                if re.search(r"/cup\d+_tip$", mujoco.mj_id2name(model, obj.mjOBJ_GEOM, g) or "")
            )
        )
        travel = None
        if arm is None:
            travel = machine_travel(site, device)
        devices[device.name] = DeviceModel(
            name=device.name,
            kind=device.kind,
            tool=_tool_of(device),
            device=device,
            joint_names=names,
            qpos_adr=np.array([model.jnt_qposadr[j] for j in joints], dtype=int),
            dof_adr=np.array([model.jnt_dofadr[j] for j in joints], dtype=int),
            actuator_ids=np.array(actuators, dtype=int),
            damper_ids=np.array(dampers, dtype=int),
            lower=lower,
            upper=upper,
            speed=speed,
            tcp_site=mujoco.mj_name2id(model, obj.mjOBJ_SITE, f"{device.name}/tcp"),
            rail_z=float(model.body_pos[first][2]) if arm is None else 0.0,
            geoms=moving,
            tip_geoms=tips,
            tool_geoms=tool_geoms,
            mount=mount_pose(site, device),
            tcp=tcp_offset(device),
            arm=arm,
            travel=travel,
            torque=np.array(KR120_TORQUE if arm is not None else MACHINE_FORCE),
            accel=np.array(KR120_ACCEL if arm is not None else MACHINE_ACCEL),
            payload=device.spec.payload if device.spec is not None else None,
            cups=cups,
            ee_body=ee,
        )
    scale = site.units.length_scale
    materials: dict[str, BoxModel] = {}
    for c in site.materials:
        body = mujoco.mj_name2id(model, obj.mjOBJ_BODY, f"material/{c.name}")
        size = box_size(c, scale, site)
        joint = mujoco.mj_name2id(model, obj.mjOBJ_JOINT, f"material/{c.name}")
        welds = {}
        for name in devices:
            weld = mujoco.mj_name2id(model, obj.mjOBJ_EQUALITY, f"grip/{name}/{c.name}")
            if weld >= 0:
                welds[name] = weld
        materials[c.name] = BoxModel(
            c.name,
            size,
            body,
            mujoco.mj_name2id(model, obj.mjOBJ_GEOM, f"material/{c.name}"),
            None,
            box_centre(size),
            mass=float(model.body_mass[body]),
            qpos_adr=int(model.jnt_qposadr[joint]),
            dof_adr=int(model.jnt_dofadr[joint]),
            welds=welds,
        )
    targets: dict[str, BoxModel] = {}
    for c in site.targets:
        body = mujoco.mj_name2id(model, obj.mjOBJ_BODY, f"target/{c.name}")
        size = box_size(c, scale, site)
        targets[c.name] = BoxModel(
            c.name,
            size,
            body,
            mujoco.mj_name2id(model, obj.mjOBJ_GEOM, f"target/{c.name}"),
            None,
            box_centre(size),
        )
    robot = set().union(*(d.geoms for d in devices.values())) if devices else set()
    material_geoms = {b.geom for b in materials.values()}
    scene = frozenset(
        g
        for g in range(model.ngeom)
        if g not in robot and g not in material_geoms and model.geom_contype[g] != 0
    )
    margins = model.geom_margin.copy()
    model.geom_margin[:] = 0.0
    model.geom_gap[:] = 0.0
    obstacles = {
        o.name: mujoco.mj_name2id(model, obj.mjOBJ_GEOM, f"obstacle/{o.name}")
        for o in site.obstacles
    }
    return CellModel(site, xml, model, devices, materials, targets, scene, margins, obstacles)
