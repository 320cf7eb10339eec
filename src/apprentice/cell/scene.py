"""The MJCF of a whole cell: physics options, floor, camera, supports, boards, devices.

:func:`cell_xml` writes the options (timestep, gravity, solver), the floor and
the overview camera and light, the table and stands (static boxes), the
targets (ghosts without collision), operation-instance markers, the site's
obstacles, the materials (free bodies with mass), every device, the
self-collision exclusions, one inactive weld per gripper and material (the
vacuum), and a torque motor per joint.
"""

from __future__ import annotations

import re

import numpy as np

from apprentice.cell.geometry import (
    KR120_R2700,
    KR120_TORQUE,
    MACHINE_FORCE,
    _tool_of,
    box_centre,
    box_size,
    material_mass,
    riser_height,
    supports,
)
from apprentice.cell.mjcf import (
    MATERIAL_AFFINITY,
    MATERIAL_BIT,
    MATERIAL_SHRINK,
    SCENE_BIT,
    _quat_attr,
    _scene_geom,
    _Xml,
)
from apprentice.cell.robots import _arm, _joint_names, _machine
from apprentice.site.model import Obstacle, Site


def cell_xml(site: Site) -> str:
    """The MJCF of ``site``'s cell (plain text, inspectable)."""
    scale = site.units.length_scale
    x = _Xml()
    x.open("mujoco", model=re.sub(r"[^A-Za-z0-9_\-]", "_", site.name) or "cell")
    x.leaf("compiler", angle="radian", autolimits="true")
    # Gravity is on: the servos carry the arms (computed torque), boards rest, fall
    # and are held by welds. Contacts are stiff (solref below) so a resting board
    # sinks a fraction of a millimetre, not millimetres.
    x.leaf(
        "option",
        timestep=TIMESTEP,
        gravity=(0, 0, -GRAVITY),
        integrator="implicitfast",
        cone="elliptic",
        impratio=5,
    )
    x.open("visual")
    x.leaf("global", offwidth=1920, offheight=1440)
    x.leaf("quality", shadowsize=2048)
    x.leaf("headlight", ambient=(0.35, 0.35, 0.35), diffuse=(0.5, 0.5, 0.5))
    x.close("visual")
    x.open("asset")
    x.leaf(
        "texture",
        name="grid",
        type_="2d",
        builtin="checker",
        rgb1=(0.82, 0.82, 0.8),
        rgb2=(0.74, 0.74, 0.72),
        width=512,
        height=512,
    )
    x.leaf("material", name="floor", texture="grid", texrepeat=(12, 12), reflectance=0.0)
    for obstacle in site.obstacles:
        if obstacle.shape == "mesh":
            x.leaf(
                "mesh",
                name=f"obstacle/{obstacle.name}",
                file=obstacle.mesh,
                scale=(obstacle.size[0],) * 3,
            )
    x.close("asset")
    x.open("worldbody")
    x.leaf(
        "geom",
        name="floor",
        type_="plane",
        size=(12, 12, 0.1),
        material="floor",
        contype=SCENE_BIT,
        conaffinity=0,
    )
    # camera: looking at the cell's centre from a raised corner
    pts = [c.pose.position for c in site.components] + [d.base.position for d in site.cell]
    arr = np.array(pts) if pts else np.zeros((1, 3))
    centre = (arr.min(axis=0) + arr.max(axis=0)) / 2
    extent = float(max(np.ptp(arr[:, 0]), np.ptp(arr[:, 1]), 3.0))
    eye = centre + np.array([0.9 * extent, -1.2 * extent, 0.8 * extent + 1.5])
    fwd = centre - eye
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, np.array([0.0, 0.0, 1.0]))
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    x.leaf("camera", name="overview", pos=eye, xyaxes=(*right, *up), fovy=55)
    x.leaf(
        "light",
        name="sun",
        pos=centre + np.array([1.0, -2.0, 6.0]),
        dir=(-0.15, 0.3, -1),
        diffuse=(0.6, 0.6, 0.6),
        castshadow="true",
    )

    sizes = {c.name: box_size(c, scale, site) for c in site.components if c.family == "workpiece"}
    for sp in supports(site):
        lo, hi = np.array(sp.lo), np.array(sp.hi)
        _scene_geom(x, sp.name, type_="box", size=(hi - lo) / 2, pos=(lo + hi) / 2, rgba=sp.rgba)
    targets = [(c, sizes[c.name]) for c in site.targets]
    materials = [(c, sizes[c.name]) for c in site.materials]
    # targets: translucent ghosts, no collision
    for c, size in targets:
        centre_pose = c.pose.compose(box_centre(size))
        x.open(
            "body", name=f"target/{c.name}", pos=centre_pose.position, quat=_quat_attr(centre_pose)
        )
        x.leaf(
            "geom",
            name=f"target/{c.name}",
            type_="box",
            size=np.array(size) / 2,
            contype=0,
            conaffinity=0,
            group=1,
            rgba="0.2 0.8 0.3 0.25",
        )
        x.close("body")
    # operation instances: small markers (visual)
    for c in site.components:
        if c.family != "workpiece":
            x.leaf(
                "site",
                name=f"instance/{c.name}",
                pos=c.pose.position,
                size=(0.015,),
                rgba="1 0.2 0.2 0.8" if c.family == "connection" else "0.2 0.2 1 0.8",
            )
    # obstacles, fixtures, existing structure: static scene geoms
    for obstacle in site.obstacles:
        _obstacle(x, obstacle)
    # materials: rigid boards on free joints
    for c, size in materials:
        centre_pose = c.pose.compose(box_centre(size))
        x.open(
            "body",
            name=f"material/{c.name}",
            pos=centre_pose.position,
            quat=_quat_attr(centre_pose),
        )
        x.leaf("freejoint", name=f"material/{c.name}")
        half = np.maximum(np.array(size) / 2 - (MATERIAL_SHRINK, MATERIAL_SHRINK, 0.0), 0.001)
        x.leaf(
            "geom",
            name=f"material/{c.name}",
            type_="box",
            size=half,
            mass=material_mass(c, size),
            contype=MATERIAL_BIT,
            conaffinity=MATERIAL_AFFINITY,
            condim=4,
            friction=(0.5, 0.005, 0.0001),
            solref=CONTACT_SOLREF,
            solimp=CONTACT_SOLIMP,
            rgba="0.85 0.7 0.45 1",
        )
        x.close("body")
    # devices
    for device in site.cell:
        tool = _tool_of(device)
        if device.kind == "arm":
            _arm(x, device, tool, KR120_R2700, riser_height(site, device))
        else:
            _machine(x, site, device, tool)
    x.close("worldbody")
    # self-collision exclusions between bodies that overlap at their joints
    x.open("contact")
    for device in site.cell:
        n = device.name
        if device.kind == "arm":
            for a, b in (
                ("base", "link1"),
                ("link4", "link6"),
                ("link4", "ee"),
                ("link3", "link5"),
                ("link1", "link3"),
                ("base", "link2"),
            ):
                x.leaf("exclude", body1=f"{n}/{a}", body2=f"{n}/{b}")
        else:
            for a, b in (
                ("ram", "head_b"),
                ("ram", "head_a"),
                ("head_c", "head_a"),
                ("head_c", "ee"),
                ("bridge", "ram"),
                ("head_b", "ee"),
                ("base", "bridge"),
                ("base", "carriage"),
                ("base", "ram"),
            ):
                x.leaf("exclude", body1=f"{n}/{a}", body2=f"{n}/{b}")
    x.close("contact")
    # the vacuum: one weld per gripper and material, switched on by a grasp
    grippers = [d for d in site.cell if _tool_of(d).startswith("gripper")]
    if grippers and materials:
        x.open("equality")
        for device in grippers:
            for c, _ in materials:
                x.leaf(
                    "weld",
                    name=f"grip/{device.name}/{c.name}",
                    body1=f"{device.name}/ee",
                    body2=f"material/{c.name}",
                    active="false",
                    solref=WELD_SOLREF,
                )
        x.close("equality")
    x.open("actuator")
    for device in site.cell:
        limits = KR120_TORQUE if device.kind == "arm" else MACHINE_FORCE
        for joint, limit in zip(_joint_names(device), limits, strict=True):
            # a torque motor; the twin closes the position loop (computed torque)
            x.leaf(
                "motor",
                name=f"{joint}/motor",
                joint=joint,
                ctrlrange=(-limit, limit),
                ctrllimited="true",
            )
    x.close("actuator")
    x.close("mujoco")
    return x.text()


#: Physics step (s), gravity (m/s^2); contact and weld stiffness (MuJoCo solref /
#: solimp: a time constant of two steps, hard impedance).
TIMESTEP = 0.004
GRAVITY = 9.81
CONTACT_SOLREF = (0.008, 1.0)
CONTACT_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
WELD_SOLREF = (0.008, 1.0)

_OBSTACLE_RGBA = {
    "obstacle": "0.75 0.3 0.3 1",
    "fixture": "0.4 0.4 0.55 1",
    "structure": "0.72 0.62 0.45 1",
}


def _obstacle(x: _Xml, obstacle: Obstacle) -> None:
    """One of ``Site.obstacles`` as a static scene geom centred on its pose."""
    pose = obstacle.pose
    attrs: dict[str, object] = {
        "pos": pose.position,
        "quat": _quat_attr(pose),
        "rgba": _OBSTACLE_RGBA.get(obstacle.kind, "0.6 0.6 0.6 1"),
    }
    if obstacle.shape == "box":
        attrs.update(type_="box", size=np.array(obstacle.size) / 2.0)
    elif obstacle.shape == "cylinder":
        attrs.update(type_="cylinder", size=(obstacle.size[0], obstacle.size[1] / 2.0))
    else:
        attrs.update(type_="mesh", mesh=f"obstacle/{obstacle.name}")
    _scene_geom(x, f"obstacle/{obstacle.name}", **attrs)
