"""The cell as a URDF (``/robot_description``), and a robot description checked against
the site file's joint mapping.

:func:`cell_urdf` is generated from the compiled cell model (the arms are built to the
KR 120 R2700-2's catalogue dimensions, see ``cell/geometry.py``), so the URDF and the
twin's kinematics are one model: one chain per device from ``world`` (its mount) through
its six joints to the flange (``<device>_ee``) and the tool centre point
(``<device>_tcp``). Joints carry the names, zeros and directions the site file maps to the
device's controller (``ros2.joint_names``, ``joint_offsets``, ``joint_signs``): a joint at
``v`` on the wire is the model's joint at ``(v - offset) * sign``.

:func:`check_description` compares a URDF a real cell publishes (e.g. kuka_robot_descriptions'
KR 120 R2700-2) with the site's mapping: every mapped joint exists, moves the way the
model's does (revolute / prismatic), and the device's home configuration, mapped, lies
within the URDF's limits (a wrong zero offset or sign would put it outside).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from typing import Any

import numpy as np

from apprentice.ros2.config import CellWire, ros_token


def _rpy(matrix: np.ndarray) -> tuple[float, float, float]:
    """URDF's fixed-axis roll, pitch, yaw of a rotation matrix (R = Rz(y) Ry(p) Rx(r))."""
    pitch = math.asin(max(-1.0, min(1.0, -float(matrix[2, 0]))))
    if abs(math.cos(pitch)) > 1e-9:
        roll = math.atan2(float(matrix[2, 1]), float(matrix[2, 2]))
        yaw = math.atan2(float(matrix[1, 0]), float(matrix[0, 0]))
    else:  # gimbal lock: yaw absorbs roll
        roll = 0.0
        yaw = math.atan2(-float(matrix[0, 1]), float(matrix[1, 1]))
    return roll, pitch, yaw


def _matrix(quat: np.ndarray) -> np.ndarray:
    import mujoco

    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, dtype=float))
    return out.reshape(3, 3)


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    x, y, z = axis / np.linalg.norm(axis)
    c, s, t = math.cos(angle), math.sin(angle), 1 - math.cos(angle)
    return np.array(
        [
            [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
            [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
            [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
        ]
    )


def _origin(parent: ET.Element, pos: np.ndarray, rot: np.ndarray) -> None:
    ET.SubElement(
        parent,
        "origin",
        xyz=" ".join(f"{float(v):.6g}" for v in pos),
        rpy=" ".join(f"{v:.6g}" for v in _rpy(rot)),
    )


def _fixed(robot: ET.Element, name: str, parent: str, child: str, pos: Any, rot: Any) -> None:
    ET.SubElement(robot, "link", name=child)
    joint = ET.SubElement(robot, "joint", name=name, type="fixed")
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=child)
    _origin(joint, np.asarray(pos, dtype=float), np.asarray(rot, dtype=float))


def cell_urdf(cell: Any, wire: CellWire, name: str = "apprentice_cell") -> str:
    """The URDF of ``cell`` (a compiled :class:`~apprentice.cell.model.CellModel`)."""
    import mujoco

    model = cell.model
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    robot = ET.Element("robot", name=name)
    ET.SubElement(robot, "link", name="world")
    for device, dm in cell.devices.items():
        w = wire.devices[device]
        token = ros_token(device)
        joints = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in dm.joint_names]
        base = int(model.body_parentid[model.jnt_bodyid[joints[0]]])
        _fixed(
            robot,
            f"{token}_mount",
            "world",
            f"{token}_base",
            data.xpos[base],
            data.xmat[base].reshape(3, 3),
        )
        parent = f"{token}_base"
        for k, j in enumerate(joints):
            body = int(model.jnt_bodyid[j])
            child = f"{token}_link{k + 1}"
            ET.SubElement(robot, "link", name=child)
            sign, offset = w.joint_signs[k], w.joint_offsets[k]
            axis = np.asarray(model.jnt_axis[j], dtype=float)
            pos = np.asarray(model.body_pos[body], dtype=float)
            rot = _matrix(model.body_quat[body])
            revolute = int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_HINGE)
            if revolute:  # model q = (v - offset) * sign: turn the origin back by the offset
                rot = rot @ _axis_angle(axis, -sign * offset)
            else:
                pos = pos - rot @ (axis * sign * offset)
            joint = ET.SubElement(
                robot, "joint", name=w.joint_names[k], type="revolute" if revolute else "prismatic"
            )
            ET.SubElement(joint, "parent", link=parent)
            ET.SubElement(joint, "child", link=child)
            _origin(joint, pos, rot)
            ET.SubElement(joint, "axis", xyz=" ".join(f"{v:.6g}" for v in axis * sign))
            lo, hi = sorted(sign * float(v) + offset for v in model.jnt_range[j])
            ET.SubElement(
                joint,
                "limit",
                lower=f"{lo:.6g}",
                upper=f"{hi:.6g}",
                velocity=f"{float(dm.speed[k]):.6g}",
                effort=f"{float(dm.torque[k]) if len(dm.torque) else 0.0:.6g}",
            )
            parent = child
        ee = int(dm.ee_body)
        _fixed(
            robot,
            f"{token}_flange",
            parent,
            f"{token}_ee",
            model.body_pos[ee],
            _matrix(model.body_quat[ee]),
        )
        site = int(dm.tcp_site)
        _fixed(
            robot,
            f"{token}_tool",
            f"{token}_ee",
            f"{token}_tcp",
            model.site_pos[site],
            _matrix(model.site_quat[site]),
        )
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def check_description(urdf: str, wire: CellWire, cell: Any, homes: dict[str, Any]) -> list[str]:
    """What in ``urdf`` disagrees with the site's joint mapping (empty: nothing)."""
    import mujoco

    try:
        robot = ET.fromstring(urdf)
    except ET.ParseError as exc:
        return [f"/robot_description is not valid XML ({exc})"]
    joints = {j.get("name"): j for j in robot.iter("joint")}
    problems: list[str] = []
    for device, dm in cell.devices.items():
        w = wire.devices[device]
        home = w.to_wire(homes[device])
        for k, name in enumerate(w.joint_names):
            entry = joints.get(name)
            if entry is None:
                problems.append(f"{device}: joint {name} is not in the robot description")
                continue
            j = mujoco.mj_name2id(cell.model, mujoco.mjtObj.mjOBJ_JOINT, dm.joint_names[k])
            hinge = int(cell.model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_HINGE)
            kind = entry.get("type")
            if kind not in (("revolute", "continuous") if hinge else ("prismatic",)):
                problems.append(
                    f"{device}: joint {name} is {kind} in the robot description, the model's "
                    f"is {'revolute' if hinge else 'prismatic'}"
                )
                continue
            limit = entry.find("limit")
            if kind == "continuous" or limit is None:
                continue
            lo, hi = float(limit.get("lower", "-inf")), float(limit.get("upper", "inf"))
            if not lo - 1e-6 <= home[k] <= hi + 1e-6:
                problems.append(
                    f"{device}: joint {name} at home is {home[k]:.3f} on the wire, outside the "
                    f"description's [{lo:.3f}, {hi:.3f}] (check ros2.joint_offsets / joint_signs)"
                )
    return problems
