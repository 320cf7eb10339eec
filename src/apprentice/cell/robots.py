"""The devices in MJCF: the 6-axis arm, the CNC portal and their end-effectors.

* :func:`_arm`: a KR 120 R2700-like arm (:class:`~apprentice.cell.geometry.ArmGeometry`)
  on its base, raised by its riser, with a static foot.
* :func:`_machine`: a CNC portal whose column, canopy and rails are sized from
  :func:`~apprentice.cell.geometry.machine_travel`, with x, y, z slides and
  a C-B-A rotary head.
* :func:`_end_effector` / :func:`_tool_with_tcp`: vacuum gripper (suction cups),
  nail gun, screwdriver, spindle or combined head on the flange, and the TCP site.

Joint names (:func:`_joint_names`) are ``<device>/j1..j6`` for an arm and
``<device>/x, y, z, c, b, a`` for a machine.
"""

from __future__ import annotations

import math

from apprentice.cell.geometry import ArmGeometry, machine_travel, tcp_offset
from apprentice.cell.mjcf import _link, _quat_attr, _scene_geom, _tool_geom, _Xml
from apprentice.scene.pose import Pose
from apprentice.site.model import Device, Site


def _end_effector(x: _Xml, device: Device, tool: str) -> None:
    """Tool geoms in the flange frame (z along the tool axis), ending at the TCP."""
    n = device.name
    tcp = tcp_offset(device)
    length = max(tcp.z, 0.0)
    lateral = math.hypot(tcp.x, tcp.y)
    # mounting plate on the flange
    _tool_geom(
        x,
        f"{n}/tool_plate",
        type_="cylinder",
        size=(0.11, 0.015),
        pos=(0, 0, 0.015),
        rgba="0.25 0.25 0.28 1",
    )
    if lateral > 1e-6:  # a bracket out to the offset tool axis
        _tool_geom(
            x,
            f"{n}/tool_bracket",
            type_="capsule",
            size=(0.04,),
            fromto=(0, 0, 0.03, tcp.x, tcp.y, 0.03),
            rgba="0.3 0.3 0.32 1",
        )
    if length < 0.03:
        return
    tip = 0.012  # the tip: the only geom allowed to touch the work
    body_to = length - tip
    cx, cy = tcp.x, tcp.y
    if tool.startswith("gripper"):
        _tool_geom(
            x,
            f"{n}/gripper_column",
            type_="capsule",
            size=(0.035,),
            fromto=(cx, cy, 0.03, cx, cy, max(body_to - 0.05, 0.04)),
            rgba="0.55 0.55 0.6 1",
        )
        frame_z = max(body_to - 0.03, 0.05)
        _tool_geom(
            x,
            f"{n}/gripper_frame",
            type_="box",
            size=(0.26, 0.035, 0.012),
            pos=(cx, cy, frame_z),
            rgba="0.2 0.45 0.8 1",
        )
        # four suction cups in a row along the TCP's x axis (they fit a 38 mm stud)
        for i, sx in enumerate((-0.22, -0.1, 0.1, 0.22)):
            _tool_geom(
                x,
                f"{n}/suction_stem_{i}",
                type_="capsule",
                size=(0.012,),
                fromto=(cx + sx, cy, frame_z, cx + sx, cy, length - tip - 0.02),
                rgba="0.3 0.3 0.3 1",
            )
            _tool_geom(
                x,
                f"{n}/cup{i}_tip",
                tip=True,
                type_="cylinder",
                size=(0.017, tip / 2),
                pos=(cx + sx, cy, length - tip / 2),
                rgba="0.1 0.1 0.1 1",
            )
        if tool.endswith("nailer") or tool.endswith("screwdriver"):
            colour = "0.85 0.2 0.15 1" if tool.endswith("nailer") else "0.9 0.65 0.1 1"
            _tool_geom(
                x,
                f"{n}/tool_body",
                type_="capsule",
                size=(0.03,),
                fromto=(cx, cy, 0.05, cx, cy, body_to - 0.045),
                rgba=colour,
            )
            _tool_geom(
                x,
                f"{n}/tool_tip",
                tip=True,
                type_="cylinder",
                size=(0.012, tip / 2),
                pos=(cx, cy, length - tip / 2),
                rgba="0.15 0.15 0.15 1",
            )
        return
    if tool == "nailer":
        _tool_geom(
            x,
            f"{n}/nailer_body",
            type_="box",
            size=(0.05, 0.08, (body_to - 0.04) / 2),
            pos=(cx, cy, 0.03 + (body_to - 0.04) / 2),
            rgba="0.85 0.2 0.15 1",
        )
        _tool_geom(
            x,
            f"{n}/nailer_magazine",
            type_="capsule",
            size=(0.025,),
            fromto=(cx, cy - 0.12, 0.06, cx, cy - 0.04, max(body_to - 0.06, 0.07)),
            rgba="0.3 0.3 0.3 1",
        )
        _tool_geom(
            x,
            f"{n}/nailer_tip",
            tip=True,
            type_="cylinder",
            size=(0.014, tip / 2),
            pos=(cx, cy, length - tip / 2),
            rgba="0.15 0.15 0.15 1",
        )
        return
    if tool in ("screwdriver", "spindle"):
        colour = "0.9 0.65 0.1 1" if tool == "screwdriver" else "0.7 0.7 0.75 1"
        motor_len = max(body_to - 0.1, 0.04)
        _tool_geom(
            x,
            f"{n}/{tool}_motor",
            type_="cylinder",
            size=(0.06, motor_len / 2),
            pos=(cx, cy, 0.03 + motor_len / 2),
            rgba=colour,
        )
        _tool_geom(
            x,
            f"{n}/{tool}_chuck",
            type_="capsule",
            size=(0.015,),
            fromto=(cx, cy, 0.03 + motor_len, cx, cy, body_to - 0.025),
            rgba="0.4 0.4 0.42 1",
        )
        _tool_geom(
            x,
            f"{n}/{tool}_tip",
            tip=True,
            type_="cylinder",
            size=(0.006, tip / 2),
            pos=(cx, cy, length - tip / 2),
            rgba="0.2 0.2 0.2 1",
        )
        return
    _tool_geom(
        x,
        f"{n}/tool_rod",
        type_="capsule",
        size=(0.03,),
        fromto=(cx, cy, 0.03, cx, cy, body_to - 0.04),
        rgba="0.5 0.5 0.5 1",
    )
    _tool_geom(
        x,
        f"{n}/tool_tip",
        tip=True,
        type_="cylinder",
        size=(0.012, tip / 2),
        pos=(cx, cy, length - tip / 2),
        rgba="0.15 0.15 0.15 1",
    )


def _joint(
    x: _Xml, name: str, kind: str, axis: tuple[float, float, float], lo: float, hi: float
) -> None:
    x.leaf(
        "joint",
        name=name,
        type_=kind,
        axis=axis,
        range=(lo, hi),
        limited="true",
        damping=0.0,
        armature=5.0,
    )


def _arm(x: _Xml, device: Device, tool: str, geo: ArmGeometry, riser: float = 0.0) -> None:
    n = device.name
    base = device.base.compose(Pose(0.0, 0.0, riser))
    orange = "0.95 0.45 0.05 1"
    dark = "0.2 0.2 0.22 1"
    x.open("body", name=f"{n}/base", pos=base.position, quat=_quat_attr(base))
    if riser > 0.0:
        _scene_geom(
            x,
            f"{n}/riser",
            type_="cylinder",
            size=(0.2, riser / 2),
            pos=(0, 0, -riser / 2),
            rgba="0.45 0.45 0.48 1",
        )
    # the static foot is scene geometry (it never moves)
    _scene_geom(x, f"{n}/foot", type_="cylinder", size=(0.42, 0.12), pos=(0, 0, 0.12), rgba=dark)
    lo, hi = geo.lower, geo.upper
    x.open("body", name=f"{n}/link1", pos=(0, 0, 0.24))
    _joint(x, f"{n}/j1", "hinge", (0, 0, 1), lo[0], hi[0])
    x.leaf("inertial", pos=(0.1, 0, 0.2), mass=300.0, diaginertia=(30, 30, 30))
    _link(x, f"{n}/turret", type_="cylinder", size=(0.36, 0.07), pos=(0, 0, 0.07), rgba=orange)
    _link(x, f"{n}/column", type_="box", size=(0.2, 0.2, 0.16), pos=(0.12, 0, 0.3), rgba=orange)
    shoulder_z = geo.base_height - 0.24
    x.open("body", name=f"{n}/link2", pos=(geo.shoulder_offset, 0, shoulder_z))
    _joint(x, f"{n}/j2", "hinge", (0, 1, 0), lo[1], hi[1])
    x.leaf("inertial", pos=(0, 0, geo.upper_arm / 2), mass=200.0, diaginertia=(30, 30, 5))
    _link(
        x,
        f"{n}/shoulder",
        type_="cylinder",
        size=(0.17, 0.15),
        quat=(0.7071068, 0.7071068, 0, 0),
        pos=(0, -0.05, 0),
        rgba=dark,
    )
    _link(
        x,
        f"{n}/upper_arm",
        type_="box",
        size=(0.11, 0.1, (geo.upper_arm - 0.3) / 2),
        pos=(0, 0, geo.upper_arm / 2),
        rgba=orange,
    )
    x.open("body", name=f"{n}/link3", pos=(0, 0, geo.upper_arm))
    _joint(x, f"{n}/j3", "hinge", (0, 1, 0), lo[2], hi[2])
    x.leaf("inertial", pos=(0.3, 0, 0), mass=150.0, diaginertia=(5, 20, 20))
    _link(
        x,
        f"{n}/elbow",
        type_="cylinder",
        size=(0.14, 0.13),
        quat=(0.7071068, 0.7071068, 0, 0),
        rgba=dark,
    )
    _link(
        x,
        f"{n}/counterweight",
        type_="box",
        size=(0.11, 0.11, 0.1),
        pos=(-0.2, 0, geo.elbow_offset),
        rgba=orange,
    )
    _link(
        x,
        f"{n}/forearm1",
        type_="capsule",
        size=(0.11,),
        fromto=(0.12, 0, geo.elbow_offset, 0.45, 0, geo.elbow_offset),
        rgba=orange,
    )
    x.open("body", name=f"{n}/link4", pos=(0.5, 0, geo.elbow_offset))
    _joint(x, f"{n}/j4", "hinge", (1, 0, 0), lo[3], hi[3])
    x.leaf("inertial", pos=(0.3, 0, 0), mass=60.0, diaginertia=(1, 5, 5))
    forearm2 = geo.forearm - 0.5
    _link(
        x,
        f"{n}/forearm2",
        type_="capsule",
        size=(0.085,),
        fromto=(0.0, 0, 0, forearm2 - 0.2, 0, 0),
        rgba=orange,
    )
    x.open("body", name=f"{n}/link5", pos=(forearm2, 0, 0))
    _joint(x, f"{n}/j5", "hinge", (0, 1, 0), lo[4], hi[4])
    x.leaf("inertial", pos=(0.05, 0, 0), mass=20.0, diaginertia=(0.3, 0.3, 0.3))
    _link(
        x,
        f"{n}/wrist",
        type_="cylinder",
        size=(0.09, 0.1),
        quat=(0.7071068, 0.7071068, 0, 0),
        rgba=dark,
    )
    x.open("body", name=f"{n}/link6", pos=(0, 0, 0))
    _joint(x, f"{n}/j6", "hinge", (1, 0, 0), lo[5], hi[5])
    x.leaf("inertial", pos=(0.15, 0, 0), mass=15.0, diaginertia=(0.2, 0.2, 0.2))
    _link(
        x,
        f"{n}/flange",
        type_="cylinder",
        size=(0.075, 0.05),
        quat=(0.7071068, 0, 0.7071068, 0),
        pos=(geo.wrist - 0.05, 0, 0),
        rgba=dark,
    )
    # the flange frame: z along the tool axis (the arm's x)
    x.open("body", name=f"{n}/ee", pos=(geo.wrist, 0, 0), quat=(0.7071068, 0, 0.7071068, 0))
    x.leaf("inertial", pos=(0, 0, 0.1), mass=10.0, diaginertia=(0.1, 0.1, 0.1))
    _tool_with_tcp(x, device, tool, n)
    for _ in range(8):
        x.close("body")


def _tool_with_tcp(x: _Xml, device: Device, tool: str, n: str) -> None:
    """The end-effector geoms and the TCP site (``tcp_offset`` from the flange)."""
    _end_effector(x, device, tool)
    tcp = tcp_offset(device)
    x.leaf(
        "site",
        name=f"{n}/tcp",
        pos=tcp.position,
        quat=_quat_attr(tcp),
        size=(0.012,),
        rgba="0 1 0 0.6",
    )


def _machine(
    x: _Xml, site: Site, device: Device, tool: str
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """A CNC portal: x, y, z slides and a C-B-A rotary head carrying a spindle."""
    n = device.name
    (x0, y0, z0), (x1, y1, z1) = machine_travel(site, device)
    tool_len = max(tcp_offset(device).z, 0.05)
    head = 0.25 + tool_len  # rotary head + tool below the ram's end
    beam_z = max(z1 + head + 0.35, 2.6)
    grey = "0.6 0.62 0.66 1"
    blue = "0.15 0.35 0.65 1"
    x.open("body", name=f"{n}/base", pos=device.base.position, quat=_quat_attr(device.base))
    # static frame: one column carrying an overhead canopy with two rails, so
    # nothing but the column stands on the floor (the staging area and the arms
    # work under the canopy). The column stands at the base, or under the nearer
    # rail when the base lies inside the head's travel.
    top = beam_z + 0.48 - device.base.z
    px, py = 0.0, 0.0
    if x0 - 0.4 < 0.0 < x1 + 0.4 and y0 - 0.4 < 0.0 < y1 + 0.4:
        px = min(max(0.0, x0), x1)
        py = y0 - 0.35 if abs(y0) < abs(y1) else y1 + 0.35
    _scene_geom(
        x,
        f"{n}/column",
        type_="box",
        size=(0.15, 0.15, top / 2),
        pos=(px, py, top / 2),
        rgba=grey,
    )
    cx0, cx1 = min(x0 - 0.45, px - 0.15), max(x1 + 0.45, px + 0.15)
    cy0, cy1 = min(y0 - 0.45, py - 0.15), max(y1 + 0.45, py + 0.15)
    _scene_geom(
        x,
        f"{n}/canopy",
        type_="box",
        size=((cx1 - cx0) / 2, (cy1 - cy0) / 2, 0.03),
        pos=((cx0 + cx1) / 2, (cy0 + cy1) / 2, top + 0.03),
        rgba=grey,
    )
    for i, py in enumerate((y0 - 0.35, y1 + 0.35)):
        _scene_geom(
            x,
            f"{n}/rail{i}",
            type_="box",
            size=((x1 - x0) / 2 + 0.45, 0.1, 0.08),
            pos=((x0 + x1) / 2, py, beam_z + 0.08 - device.base.z),
            rgba=grey,
        )
    span = (y1 - y0) / 2 + 0.45
    rail_z = beam_z + 0.3 - device.base.z  # the beam hangs under the rails, clear of them
    x.open("body", name=f"{n}/bridge", pos=(0, 0, rail_z))
    x.leaf(
        "joint",
        name=f"{n}/x",
        type_="slide",
        axis=(1, 0, 0),
        range=(x0 - 0.3, x1 - 0.3),
        limited="true",
        damping=0.0,
        armature=50.0,
    )
    x.leaf("inertial", pos=(0, 0, 0), mass=200.0, diaginertia=(20, 20, 20))
    _link(x, f"{n}/beam", type_="box", size=(0.12, span, 0.1), pos=(0, (y0 + y1) / 2, 0), rgba=blue)
    x.open("body", name=f"{n}/carriage", pos=(0, 0, 0))
    x.leaf(
        "joint",
        name=f"{n}/y",
        type_="slide",
        axis=(0, 1, 0),
        range=(y0, y1),
        limited="true",
        damping=0.0,
        armature=50.0,
    )
    x.leaf("inertial", pos=(0, 0, 0), mass=80.0, diaginertia=(5, 5, 5))
    _link(x, f"{n}/saddle", type_="box", size=(0.2, 0.2, 0.14), pos=(0.3, 0, 0), rgba=blue)
    ram_len = rail_z - z0 + 0.2
    x.open("body", name=f"{n}/ram", pos=(0.3, 0, 0))
    x.leaf(
        "joint",
        name=f"{n}/z",
        type_="slide",
        axis=(0, 0, 1),
        range=(z0 + head - rail_z, z1 + head - rail_z),
        limited="true",
        damping=0.0,
        armature=50.0,
    )
    x.leaf("inertial", pos=(0, 0, 0), mass=60.0, diaginertia=(5, 5, 1))
    # the ram: from its lower end (the body origin) upwards
    _link(
        x,
        f"{n}/ram_bar",
        type_="box",
        size=(0.09, 0.09, ram_len / 2),
        pos=(0, 0, ram_len / 2 + 0.1),
        rgba=grey,
    )
    x.open("body", name=f"{n}/head_c", pos=(0, 0, 0))
    _joint(x, f"{n}/c", "hinge", (0, 0, 1), -6.3, 6.3)
    x.leaf("inertial", pos=(0, 0, 0), mass=20.0, diaginertia=(0.5, 0.5, 0.5))
    _link(x, f"{n}/c_housing", type_="cylinder", size=(0.11, 0.05), pos=(0, 0, 0.05), rgba=blue)
    x.open("body", name=f"{n}/head_b", pos=(0, 0, -0.1))
    _joint(x, f"{n}/b", "hinge", (0, 1, 0), -2.1, 2.1)
    x.leaf("inertial", pos=(0, 0, 0), mass=10.0, diaginertia=(0.2, 0.2, 0.2))
    _link(
        x,
        f"{n}/b_housing",
        type_="cylinder",
        size=(0.07, 0.08),
        quat=(0.7071068, 0.7071068, 0, 0),
        rgba=grey,
    )
    # flange frame: z pointing down at b = 0
    x.open("body", name=f"{n}/head_a", pos=(0, 0, -0.15), quat=(0, 1, 0, 0))
    _joint(x, f"{n}/a", "hinge", (0, 0, 1), -6.3, 6.3)
    x.leaf("inertial", pos=(0, 0, 0.05), mass=8.0, diaginertia=(0.1, 0.1, 0.1))
    x.open("body", name=f"{n}/ee", pos=(0, 0, 0))
    x.leaf("inertial", pos=(0, 0, 0.05), mass=1.0, diaginertia=(0.01, 0.01, 0.01))
    _tool_with_tcp(x, device, tool, n)
    for _ in range(8):
        x.close("body")
    return (x0, y0, z0), (x1, y1, z1)


def _joint_names(device: Device) -> tuple[str, ...]:
    n = device.name
    if device.kind == "arm":
        return tuple(f"{n}/j{i}" for i in range(1, 7))
    return (f"{n}/x", f"{n}/y", f"{n}/z", f"{n}/c", f"{n}/b", f"{n}/a")
