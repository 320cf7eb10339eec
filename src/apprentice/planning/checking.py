"""Collision checking for the motion planner: state validity, contacts, edge checks.

:class:`CollisionChecker` checks every state and every motion on a private copy of
the MuJoCo model with per-geom margins; only the moving device looks for contacts,
a held board (:class:`HeldPart`) is checked pair by pair, and a tool tip may touch a
board only near a contact point. It also bounds how far any point moves per joint
step (the edge checks a motion needs) and remembers deterministic searches made
under the same world (:attr:`CollisionChecker.memo`).
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from apprentice.cell.model import (
    ROBOT_AFFINITY,
    ROBOT_BIT,
    SCENE_BIT,
    CellModel,
    DeviceModel,
)
from apprentice.scene.pose import Pose


@dataclass(frozen=True, slots=True)
class HeldPart:
    """A board carried by the planning device: its geom and pose relative to the TCP."""

    material: str
    geom: int
    position: np.ndarray
    rotation: np.ndarray


#: What a contact between two geoms is (CollisionChecker._classify_pairs).
IGNORED, CAUSED, INTENDED = 0, 1, 2
#: Remembered searches per checker (see CollisionChecker.memo).
MEMO_SIZE = 512
#: A carried board may rest this deep (m) on what it is picked from or put down on.
TOUCH_DEPTH = 0.001
_ONES3 = np.ones(3)


class CollisionChecker:
    """State validity on its own MjData: the planning device moves, the rest is frozen."""

    def __init__(
        self, cell: CellModel, *, held_clearance: float = 0.02, edge_fraction: float = 0.5
    ) -> None:
        self.cell = cell
        # a private copy: a held board leaves MuJoCo's broad phase here (its geom is
        # moved by hand, not through its mocap body) and is checked pair by pair
        self.model = copy.deepcopy(cell.model)
        self.model.geom_margin[:] = cell.margins  # planning keeps its distance
        # cylinders collide through the general convex solver; for planning they are
        # boxes around them (box pairs have a dedicated, much faster test)
        cyl = self.model.geom_type == mujoco.mjtGeom.mjGEOM_CYLINDER
        self.model.geom_type[cyl] = mujoco.mjtGeom.mjGEOM_BOX
        radius, half = self.model.geom_size[cyl, 0].copy(), self.model.geom_size[cyl, 1].copy()
        self.model.geom_size[cyl] = np.stack((radius, radius, half), axis=1)
        self.model.geom_rbound[cyl] = np.linalg.norm(self.model.geom_size[cyl], axis=1)
        # boards rest on stands and on each other: in planning only the moving
        # device and the held board look for contacts with them
        for box in cell.materials.values():
            self.model.geom_conaffinity[box.geom] = 0
        self.data = mujoco.MjData(self.model)
        self.checks = 0
        self.seconds = 0.0
        model = cell.model
        self._is_material = np.zeros(model.ngeom, dtype=bool)
        for box in cell.materials.values():
            self._is_material[box.geom] = True
        self._robot_geom = np.zeros(model.ngeom, dtype=bool)
        for each in cell.devices.values():
            self._robot_geom[list(each.geoms)] = True
        self._device: DeviceModel | None = None
        self._moving = np.zeros(model.ngeom, dtype=bool)
        self._tips = np.zeros(model.ngeom, dtype=bool)
        self._tools = np.zeros(model.ngeom, dtype=bool)
        self._held: HeldPart | None = None
        self._held_against: np.ndarray = np.zeros(0, dtype=int)
        self._against_margin: np.ndarray = np.zeros(0)
        self._against_rbound: np.ndarray = np.zeros(0)
        self._against_plane: np.ndarray = np.zeros(0, dtype=bool)
        self._keep: np.ndarray = np.zeros(0)
        #: per geom the held board is checked against: the square of the distance (m) from
        #: the board's box within which its bounding sphere can reach the clearance kept
        #: (-1 where none can: that distance is negative)
        self._reach2: np.ndarray = np.zeros(0)
        self._still: np.ndarray = np.zeros(0, dtype=int)
        self._pair_codes = np.zeros((model.ngeom, model.ngeom), dtype=np.int8)
        self._contacts: np.ndarray = np.zeros((0, 3))
        self._radius = 0.05
        self._is_plane = model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE
        self.held_clearance = held_clearance
        self.edge_fraction = edge_fraction
        self.thinnest = cell.thinnest
        self._tilt_limit = math.inf
        self._height_limit = math.inf
        self._levers = np.zeros((0, 0))
        self.edge_steps = np.zeros(0)
        self.tilt_limit_used = math.radians(3.0)
        # What decides every check's answer -- the frozen world, the moving device and
        # its load, the contact points, the transport limits -- and the answers of
        # deterministic searches made under it (a Cartesian segment, an OMPL query): the
        # request for "another plan" asks them again in the same cell.
        self._world = b""
        self._setup: tuple[object, ...] = ()
        self.memo: dict[tuple[object, ...], Any] = {}

    def state_key(self) -> tuple[object, ...]:
        """Equal keys, equal answers to every check."""
        return (self._world, self._setup, self._tilt_limit, self._height_limit)

    def remember(self, key: tuple[object, ...], value: Any) -> None:
        if len(self.memo) >= MEMO_SIZE:  # a plain bound; the memo is a cache only
            self.memo.clear()
        self.memo[key] = value

    # -- the frozen world ------------------------------------------------------
    def sync(self, qpos: np.ndarray, mocap_pos: np.ndarray, mocap_quat: np.ndarray) -> None:
        """Copy the world (all joints, all boards) from the simulation."""
        self.data.qpos[:] = qpos
        self.data.mocap_pos[:] = mocap_pos
        self.data.mocap_quat[:] = mocap_quat
        mujoco.mj_kinematics(self.model, self.data)
        self._world = b"".join(
            np.ascontiguousarray(a).tobytes() for a in (qpos, mocap_pos, mocap_quat)
        )

    def begin(
        self,
        device: DeviceModel,
        held: HeldPart | None = None,
        contact_points: Sequence[Sequence[float]] = (),
        contact_radius: float = 0.05,
    ) -> None:
        """Set up the checks of one motion of ``device``."""
        model = self.model
        self._device = device
        self._moving[:] = False
        self._tips[:] = False
        self._tools[:] = False
        self._moving[list(device.geoms)] = True
        self._tips[list(device.tip_geoms)] = True
        self._tools[list(device.tool_geoms)] = True
        # Only the moving device looks for contacts: the other devices stand still and
        # are obstacles like the scene (no pairs among obstacles are computed).
        for other in self.cell.devices.values():
            geoms = list(other.geoms)
            if other.name == device.name:
                model.geom_contype[geoms] = ROBOT_BIT
                model.geom_conaffinity[geoms] = ROBOT_AFFINITY
            else:
                model.geom_contype[geoms] = SCENE_BIT
                model.geom_conaffinity[geoms] = 0
        if self._held is not None:  # back into the broad phase
            model.geom_contype[self._held.geom] = self.cell.model.geom_contype[self._held.geom]
            model.geom_conaffinity[self._held.geom] = 0
        self._held = held
        if held is not None:
            self._moving[held.geom] = True
            model.geom_contype[held.geom] = 0
            model.geom_conaffinity[held.geom] = 0
            against = [
                g
                for g in range(model.ngeom)
                if g != held.geom and self.cell.model.geom_contype[g] != 0 and not self._tools[g]
            ]
            self._held_against = np.array(against, dtype=int)
        else:
            self._held_against = np.zeros(0, dtype=int)
        self._against_margin = model.geom_margin[self._held_against].copy()
        self._against_rbound = model.geom_rbound[self._held_against].copy()
        self._against_plane = self._is_plane[self._held_against]
        # the clearance a carried board keeps: the configured one, or what it had at
        # the start when it starts closer (a stack next to a table's side)
        self._keep = np.maximum(self._against_margin, self.held_clearance)
        if held is not None and self._device is not None and len(self._held_against):
            self._place(self.data.qpos[device.qpos_adr].copy())
            for i, g in enumerate(self._held_against):
                d0 = mujoco.mj_geomDistance(model, self.data, held.geom, int(g), 0.1, None)
                if d0 < self._keep[i]:
                    self._keep[i] = max(d0, 0.0) - TOUCH_DEPTH
        reach = self._against_rbound + self._keep
        self._reach2 = np.where(reach >= 0.0, reach * reach, -1.0)
        # what the held board is checked against that does not move with the device
        # (the scene, the other boards and devices): see board_clear
        self._still = np.flatnonzero(~self._moving[self._held_against])
        self._contacts = np.array([list(p) for p in contact_points], dtype=float).reshape(-1, 3)
        self._radius = contact_radius
        self._tilt_limit = math.inf
        self._height_limit = math.inf
        self.tilt_limit_used = math.radians(3.0)
        self._levers = self._lever_arms(device, held)
        self._pair_codes = self._classify_pairs()
        self._setup = (
            device.name,
            None
            if held is None
            else (
                held.geom,
                held.position.tobytes(),
                held.rotation.tobytes(),
                self._keep.tobytes(),
            ),
            self._contacts.tobytes(),
            contact_radius,
        )

    def _classify_pairs(self) -> np.ndarray:
        """Per geom pair, what a contact between them is in this motion (symmetric).

        IGNORED: the rest of the cell touching itself, or the held board on its own
        gripper; INTENDED: a tool tip on a board (allowed near a contact point); CAUSED:
        any other contact of the moving device or its load. A lookup per contact instead
        of a dozen array operations per state check.
        """
        moving, tips, tools, material = self._moving, self._tips, self._tools, self._is_material
        caused = moving[:, None] | moving[None, :]
        if self._held is not None:
            held = np.zeros_like(moving)
            held[self._held.geom] = True
            caused &= ~((held[:, None] & tools[None, :]) | (tools[:, None] & held[None, :]))
        intended = caused & (
            (tips[:, None] & material[None, :]) | (material[:, None] & tips[None, :])
        )
        codes = np.where(intended, INTENDED, np.where(caused, CAUSED, IGNORED))
        return codes.astype(np.int8)

    @property
    def held_part(self) -> HeldPart | None:
        return self._held

    def device_name(self) -> str:
        assert self._device is not None
        return self._device.name

    def device_mount(self) -> Pose:
        assert self._device is not None
        return self._device.mount

    @property
    def height_limit(self) -> float:
        return self._height_limit

    def limit_transport(self, tilt: float, height: float) -> None:
        """While carrying: the board's tilt (rad) and centre height (m) stay below these."""
        if tilt != math.inf:
            self.tilt_limit_used = tilt
        self._tilt_limit = tilt
        self._height_limit = height

    def held_tilt(self, q: np.ndarray) -> tuple[float, float]:
        """Tilt of the held board's normal from vertical (rad) and its centre height (m)."""
        self._place(q)
        held = self._held
        if held is None:
            return 0.0, 0.0
        normal = self.data.geom_xmat[held.geom].reshape(3, 3)[:, 2]
        tilt = math.acos(min(1.0, abs(float(normal[2]))))
        return tilt, float(self.data.geom_xpos[held.geom][2])

    def _lever_arms(self, device: DeviceModel, held: HeldPart | None) -> np.ndarray:
        """Per moving geom and joint: how far (m) the geom moves per unit joint motion, at most.

        From the kinematic chain (triangle inequality over the joint anchors), so it
        bounds every configuration; slides move their geoms one for one. The result
        is divided by the geom's allowed step (:attr:`edge_step`), so
        ``max(levers @ |dq|)`` is the number of checks a joint step ``dq`` needs.
        """
        model, data = self.model, self.data
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        joints = [int(model.dof_jntid[d]) for d in device.dof_adr]
        anchors = np.array([data.xanchor[j] for j in joints])
        hinge = np.array([model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE for j in joints])
        links = np.concatenate(([0.0], np.linalg.norm(np.diff(anchors, axis=0), axis=1)))
        joint_bodies = [int(model.jnt_bodyid[j]) for j in joints]

        def last_joint(body: int) -> int:
            while body != 0:
                if body in joint_bodies:
                    return joint_bodies.index(body)
                body = int(model.body_parentid[body])
            return -1

        geoms = sorted(device.geoms)
        rows: list[np.ndarray] = []
        steps: list[float] = []
        thin = self.thinnest
        for g in [*geoms, *([held.geom] if held is not None else [])]:
            k = (
                len(joints) - 1
                if held is not None and g == held.geom
                else last_joint(int(model.geom_bodyid[g]))
            )
            pos = data.geom_xpos[g]
            extent = float(np.linalg.norm(pos - anchors[k])) + float(model.geom_rbound[g])
            lever = np.zeros(len(joints))
            for j in range(k + 1):
                lever[j] = (float(np.sum(links[j + 1 : k + 1])) + extent) if hinge[j] else 1.0
            size = model.geom_size[g]
            width = 2.0 * float(np.min(size[:3][size[:3] > 0])) if np.any(size[:3] > 0) else 0.0
            margin = float(model.geom_margin[g])
            if held is not None and g == held.geom:
                margin = self.held_clearance
            steps.append(self.edge_fraction * (thin + 2.0 * margin + width))
            rows.append(lever)
        self.edge_steps = np.array(steps)
        scaled: np.ndarray = np.array(rows) / self.edge_steps[:, None]
        return scaled

    # -- one state -----------------------------------------------------------------
    def _place(self, q: np.ndarray) -> None:
        device = self._device
        assert device is not None
        data = self.data
        data.qpos[device.qpos_adr] = q
        mujoco.mj_kinematics(self.model, data)
        held = self._held
        if held is not None:
            site = device.tcp_site
            rot = data.site_xmat[site].reshape(3, 3)
            data.geom_xpos[held.geom] = data.site_xpos[site] + rot @ held.position
            data.geom_xmat[held.geom] = (rot @ held.rotation).reshape(9)

    def _near_contact_point(self) -> bool:
        if not len(self._contacts):
            return False
        assert self._device is not None
        tcp = self.data.site_xpos[self._device.tcp_site]
        return bool(np.min(np.linalg.norm(self._contacts - tcp, axis=1)) <= self._radius)

    def _bad_contacts(self, first_only: bool) -> list[tuple[int, int, float]]:
        model, data = self.model, self.data
        mujoco.mj_collision(model, data)
        bad: list[tuple[int, int, float]] = []
        near: bool | None = None
        held = self._held.geom if self._held is not None else -1
        if data.ncon:
            # vectorised over the contact list: a Python loop over data.contact[i] built
            # one MjContact per contact and was most of a state check's time
            contact = data.contact
            pairs = contact.geom
            g1, g2 = pairs[:, 0], pairs[:, 1]
            codes = self._pair_codes[g1, g2]  # see _classify_pairs
            if (codes == INTENDED).any():
                near = self._near_contact_point()
            # the intended grasp / tool contact is allowed near a contact point only
            found = np.flatnonzero(codes == CAUSED if near else codes)
            if len(found):
                dist = contact.dist
                chosen = found[:1] if first_only else found
                bad.extend((int(g1[i]), int(g2[i]), float(dist[i])) for i in chosen)
                if first_only:
                    return bad
        if held >= 0 and len(self._held_against):
            against = self._held_against
            # broad phase: the other geoms' bounding spheres against the board's box
            # (a geom is close when its sphere comes within the clearance of the box:
            # |outside| - rbound - keep <= 0, compared squared, in place)
            rot = data.geom_xmat[held].reshape(3, 3)
            outside = (data.geom_xpos[against] - data.geom_xpos[held]) @ rot
            np.abs(outside, out=outside)
            outside -= model.geom_size[held]
            np.maximum(outside, 0.0, out=outside)
            outside *= outside
            close = ((outside @ _ONES3) <= self._reach2) | self._against_plane
            keep = self._keep
            for i in np.flatnonzero(close).tolist():
                g = int(against[i])
                dist = mujoco.mj_geomDistance(model, data, held, g, 0.1, None)
                if dist < float(keep[i]):
                    if near is None:
                        near = self._near_contact_point()
                    # picked up from / put down on it: it may rest there, not sink in
                    if near and not self._robot_geom[g] and dist > -TOUCH_DEPTH:
                        continue
                    bad.append((held, int(g), float(dist)))
                    if first_only:
                        return bad
        return bad

    def board_clear(self, tcp: np.ndarray, rot: np.ndarray) -> bool:
        """Can a state with the TCP at ``tcp`` / ``rot`` be valid, as far as the held
        board and what does not move with the device tell (no IK, no arm)?

        The board's pose follows from the TCP's alone, so where it breaks the transport
        limits or comes closer to the scene, another board or another device than
        :meth:`valid` allows, every configuration with that TCP pose is invalid. The
        same tests as :meth:`valid`'s, on the board only (False: certainly invalid).
        """
        held = self._held
        if held is None:
            return True
        model, data = self.model, self.data
        board_rot = rot @ held.rotation
        board_pos = tcp + rot @ held.position
        if float(board_pos[2]) > self._height_limit:
            return False
        if math.acos(min(1.0, abs(float(board_rot[2, 2])))) > self._tilt_limit:
            return False
        g = held.geom
        data.geom_xpos[g] = board_pos  # the next _place puts it back on the TCP
        data.geom_xmat[g] = board_rot.reshape(9)
        still = self._still
        against = self._held_against[still]
        outside = (data.geom_xpos[against] - board_pos) @ board_rot
        np.abs(outside, out=outside)
        outside -= model.geom_size[g]
        np.maximum(outside, 0.0, out=outside)
        outside *= outside
        close = ((outside @ _ONES3) <= self._reach2[still]) | self._against_plane[still]
        near: bool | None = None
        for i in np.flatnonzero(close).tolist():
            other = int(against[i])
            dist = mujoco.mj_geomDistance(model, data, g, other, 0.1, None)
            if dist < float(self._keep[still[i]]):
                if near is None:
                    near = bool(
                        len(self._contacts)
                        and np.min(np.linalg.norm(self._contacts - tcp, axis=1)) <= self._radius
                    )
                if near and not self._robot_geom[other] and dist > -TOUCH_DEPTH:
                    continue
                return False
        return True

    def _transport_ok(self) -> bool:
        held = self._held
        if held is None or (self._tilt_limit == math.inf and self._height_limit == math.inf):
            return True
        data = self.data
        if float(data.geom_xpos[held.geom][2]) > self._height_limit:
            return False
        normal_z = abs(float(data.geom_xmat[held.geom][8]))
        return math.acos(min(1.0, normal_z)) <= self._tilt_limit

    def valid(self, q: np.ndarray) -> bool:
        started = time.perf_counter()
        self.checks += 1
        self._place(q)
        ok = self._transport_ok() and not self._bad_contacts(first_only=True)
        self.seconds += time.perf_counter() - started
        return ok

    def edge_checks(self, a: np.ndarray, b: np.ndarray) -> int:
        """Checks the straight joint motion a -> b needs so that no point tunnels."""
        if not len(self._levers):
            return 1
        return max(1, math.ceil(float(np.max(self._levers @ np.abs(b - a)))))

    @property
    def joint_resolution(self) -> float:
        """A joint-space (L2) step that moves no geom more than its allowed step."""
        if not len(self._levers):
            return 0.02
        return float(1.0 / np.max(np.linalg.norm(self._levers, axis=1)))

    def report(self, q: np.ndarray) -> list[tuple[str, str, float]]:
        """The disallowed contacts at ``q``, by geom name."""
        self._place(q)
        name = self.cell.geom_name
        return [(name(a), name(b), round(d, 4)) for a, b, d in self._bad_contacts(False)]

    def motion_valid(self, a: np.ndarray, b: np.ndarray, resolution: float) -> int:
        """-1 if the straight joint motion a -> b is free, else the index of the first bad step.

        Steps are at most ``resolution`` (rad) apart in every joint and fine enough
        that no point of the arm or load moves more than its share of the thinnest
        obstacle between two checks (:meth:`edge_checks`).
        """
        steps = max(1, math.ceil(float(np.max(np.abs(b - a))) / resolution), self.edge_checks(a, b))
        for k in range(1, steps + 1):
            if not self.valid(a + (b - a) * (k / steps)):
                return k
        return -1

    def motion_free(self, a: np.ndarray, b: np.ndarray, resolution: float) -> bool:
        """Is the straight joint motion a -> b free? The same states as :meth:`motion_valid`
        checks, in bisection order (midpoints first, then the quarter points, ...): a
        blocked long motion is usually blocked somewhere inside, found after a few checks
        instead of after every state up to there."""
        steps = max(1, math.ceil(float(np.max(np.abs(b - a))) / resolution), self.edge_checks(a, b))
        stride = 1 << max(0, (steps - 1).bit_length())  # a power of two >= steps
        while stride > 1:
            half = stride // 2
            for k in range(half, steps, stride):  # the k whose lowest set bit is `half`
                if not self.valid(a + (b - a) * (k / steps)):
                    return False
            stride = half
        return self.valid(a + (b - a) * (steps / steps))

    def tcp(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        assert self._device is not None
        self._place(q)
        site = self._device.tcp_site
        return self.data.site_xpos[site].copy(), self.data.site_xmat[site].reshape(3, 3).copy()
