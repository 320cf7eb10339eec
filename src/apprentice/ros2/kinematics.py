"""Joint space <-> tool pose for the devices of a site, on the twin's MuJoCo cell model.

Both ends of the wire use it: ``--twin ros2`` turns a tool path into a joint
trajectory (IK from the sensed joint state) and a sensed joint state into a TCP
(FK); the simulated cell turns a received trajectory into TCP motion. A real arm
must match the model's kinematics (a KR 120 R2700-like six-axis arm per ``arm``
device; see the README's ROS 2 section).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from apprentice.cell.model import CellModel, build_cell, matrix_pose
from apprentice.errors import PlanningError
from apprentice.planning.ik import IKSolver
from apprentice.scene.pose import Pose
from apprentice.site.model import Site

#: Cartesian spacing of IK points along a tool path (m): a controller interpolates in
#: joint space between points, so the TCP stays near the planned straight segments.
PATH_STEP = 0.2


class JointModel:
    """FK and IK of every device of a site (one compiled MuJoCo model, one solver each)."""

    def __init__(self, site: Site, cell: CellModel | None = None) -> None:
        self.site = site
        self.cell = cell or build_cell(site)
        self.solvers = {
            name: IKSolver(self.cell.model, dm) for name, dm in self.cell.devices.items()
        }

    def joint_names(self, device: str) -> tuple[str, ...]:
        return self.cell.devices[device].joint_names

    def park(self, device: str) -> np.ndarray:
        dm = self.cell.devices[device]
        if dm.arm is not None:
            park: np.ndarray = np.clip(np.array(dm.arm.home), dm.lower, dm.upper)
            return park
        q = np.zeros(dm.ndof)
        q[:3] = dm.upper[:3]
        return q

    def home(self, device: str) -> np.ndarray:
        """The start configuration: IK of the device's home pose nearest its park pose."""
        spec = self.site.device(device)
        park = self.park(device)
        found = self.solvers[device].branches(spec.home_pose, prefer=park)
        if not found:
            raise PlanningError(
                "unreachable", f"{device}: no joint configuration reaches its home pose", {}
            )
        return found[0].q

    def fk(self, device: str, q: Sequence[float] | np.ndarray, reference: Pose) -> Pose:
        """The TCP pose at ``q``, its roll/pitch/yaw chosen near ``reference``'s."""
        position, rotation = self.solvers[device].fk(np.asarray(q, dtype=float))
        return matrix_pose(position, rotation, reference)

    def ik(self, device: str, pose: Pose, near: np.ndarray) -> np.ndarray | None:
        """A configuration reaching ``pose``: continued from ``near`` if it converges, else the
        nearest IK branch; None if there is none."""
        solver = self.solvers[device]
        solution = solver.solve(pose, near)
        if solution is not None and float(np.max(np.abs(solution.q - near))) < 1.5:
            return solution.q
        found = solver.branches(pose, prefer=near)
        if found:
            return found[0].q
        return solution.q if solution is not None else None

    def path(
        self, device: str, poses: Sequence[Pose], start: np.ndarray
    ) -> tuple[list[np.ndarray], list[Pose]]:
        """Joint points along the tool path ``poses`` (first = current TCP), densified to
        :data:`PATH_STEP`, and the tool poses they reach. Raises PlanningError if IK fails."""
        points = [np.asarray(start, dtype=float)]
        tool = [poses[0]]
        q = points[0]
        for index, (a, b) in enumerate(zip(poses, poses[1:], strict=False), start=1):
            pieces = max(1, int(np.ceil(a.distance_to(b) / PATH_STEP)))
            for k in range(1, pieces + 1):
                target = a.interpolate(b, k / pieces)
                nxt = self.ik(device, target, q)
                if nxt is None:
                    raise PlanningError(
                        "unreachable",
                        f"{device}: no joint configuration reaches pose {index} of the path "
                        f"({', '.join(f'{v:.3f}' for v in target.as_tuple())})",
                        {"pose_index": index - 1},
                    )
                q = nxt
                points.append(q)
                tool.append(target)
        return points, tool
