"""The framing job: plain IFC wood framing -> a robot job (a :class:`Site`).

Input: IfcMember (STUD / PLATE, from the occurrence or its type; otherwise by
shape), IfcPlate and IfcBuildingElementPart panels, IfcOpeningElement voids. An
occurrence whose body holds several IfcMappedItem becomes one piece per item
(the mapped geometry is evaluated exactly, non-uniform scale included). Pieces
are grouped by the wall that aggregates them and worked in that wall's frame
(x along the wall, y through it, z up).

Output, all in WORLD coordinates, metres and radians:

* **Targets**, one per piece, in construction order: bottom plates (by x), then
  studs, cripples, headers and sills by the height they stand at (so each rests
  on what is already there), then top plates (by x), then the panels (front face,
  then back face, each bottom-up). The wall is assembled in place. A target's
  pose is the handling arm's TCP on the piece's outer face (frame members: the
  front face), z into the piece, x along the wall, y down (``size`` attribute:
  along x, y, z of that pose). Its pose sequence ends there; the two earlier
  poses are ``approach.clearances`` (0.15 m, 0.02 m) back along the approach
  direction: lowered from above where that keeps every pose inside the wall's
  bounding box and the swept piece clear of placed pieces, else slid in along
  the wall (top plates).
* **Materials**, one per target, stacked by type in a staging area in front of
  the wall; a material's pose is the centre of its top face, tool down
  (roll 0, pitch pi), approached from 0.15 m and 0.02 m above; the first of a
  type in the file is the top of its stack. Material and target of a piece have
  the same size in the gripper frame (the gripper holds the piece the same way).
* **Fasteners** from the rules file (:func:`load_rules`), each an indicator pose
  on the face it enters, z along the fastener into the work, with attributes
  ``joins`` (the member it fastens into), ``through``, ``rule``, ``fastener``
  and ``length`` (m). Its parent is the piece installed later. Fasteners whose
  entry point lies inside or on the edge of an opening are not generated (end
  nails there become toe nails).
* **The cell**: a handling arm in front of the wall, a tool arm behind it and a
  CNC saw by the staging area, each with a ``reach`` that covers every pose it
  works at plus a margin (think of arms on a gantry or linear track; the
  kinematic twin checks reach as a sphere about the base).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from apprentice.bim.framing.discovery import Discovery, Group, Piece, collect
from apprentice.bim.framing.geometry import (
    PI,
    Box,
    Shape,
    box_corners,
    element_shapes,
    to_world,
    tool_pose,
    tuple3,
)
from apprentice.bim.framing.layout import Builder
from apprentice.bim.framing.modelled import (
    FASTENER_CLASSES,
    modelled_fasteners,
    protrusion_lines,
    use_modelled,
)
from apprentice.bim.framing.rules import FramingRules, load_rules
from apprentice.bim.ifc_export import WallOpening
from apprentice.bim.ifc_geometry import length_unit_name
from apprentice.bim.ifc_import import entity_label, open_ifc, unit_scale
from apprentice.errors import InputError
from apprentice.primitives import Registry, default_registry
from apprentice.scene.pose import Pose, wrap_angle
from apprentice.site.model import (
    LENGTH_UNITS,
    Component,
    Device,
    Obstacle,
    Site,
    Units,
    arm_spec,
)


@dataclass
class FramingResult:
    """What :func:`frame_ifc` made, with the geometry the checks need (world, metres)."""

    site: Site
    bbox: tuple[tuple[float, float, float], tuple[float, float, float]]
    openings: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...]
    counts: Mapping[str, int]
    warnings: tuple[str, ...]
    rules: FramingRules
    wall_openings: tuple[WallOpening, ...] = ()


def fmt(v: float) -> str:
    return f"{v:.6g}"


def size_text(size: tuple[float, float, float]) -> str:
    return f"{fmt(size[0])} x {fmt(size[1])} x {fmt(size[2])} m"


def frame_ifc(
    path: str | Path,
    rules: FramingRules | str | Path | None = None,
    registry: Registry | None = None,
    *,
    wall: str | None = None,
) -> FramingResult:
    """Derive a robot job from a plain framing IFC (see the module docstring).

    ``wall`` frames one wall only: its host's GlobalId or Name, or ``w<N>`` (the
    prefix the job gives the N-th wall)."""
    path = Path(path)
    source = str(path)
    if not isinstance(rules, FramingRules):
        rules = load_rules(rules)
    registry = registry if registry is not None else default_registry()
    for method in [p.method for p in rules.panels] + [
        rules.stud_plate.method,
        rules.track_end.method,
    ]:
        if not registry.has_method(method):
            raise InputError(
                f"unknown method {method!r}",
                file=rules.source,
                field="method",
                valid=[m.name for m in registry.methods()],
            )
    notes: list[str] = []
    model = open_ifc(path, notes)
    scale = unit_scale(model)
    discovery = collect(model, scale, source, skip=_staging_stock_of(model))
    groups = discovery.groups
    unit = unit_text(scale)
    if not groups:
        raise InputError(_nothing_to_frame(discovery, unit), file=source)
    if wall is not None:
        groups = _pick_wall(groups, wall, source)
    builder = Builder(rules, source)
    builder.warnings += notes + discovery.notes + discovery.skip_lines()
    studless = [_wall_label(i, g) for i, g in enumerate(groups) if not _has_studs(g)]
    groups = [g for g in groups if _has_studs(g)]
    if not groups:
        raise InputError(
            f"no studs to frame: {len(studless)} walls have plates or panels but no upright "
            f"member ({unit}); " + "; ".join(discovery.skip_lines() or ["nothing was skipped"]),
            file=source,
        )
    if studless:
        more = f" and {len(studless) - 1} more" if len(studless) > 1 else ""
        builder.warnings.append(
            f"skipped {len(studless)} walls without studs (plates or panels only): "
            f"{studless[0]}{more}"
        )
    ordered_all: list[tuple[Group, Piece]] = []
    order = 0
    role_counts: dict[str, int] = {}
    prefix_walls = len(groups) > 1
    for g_index, group in enumerate(groups):
        builder.roles(group)
        ordered = builder.ordered(group)
        for piece in ordered:
            order += 1
            piece.order = order
            role_counts[piece.role] = role_counts.get(piece.role, 0) + 1
            stem = piece.role
            piece.name = (f"w{g_index + 1}-" if prefix_walls else "") + (
                f"{stem}-{role_counts[piece.role]}"
            )
            ordered_all.append((group, piece))
        builder.joints(group, ordered)
        builder.panels(group, ordered)
    has_fasteners = any(model.by_type(cls) for cls in FASTENER_CLASSES)
    job_own = _staging_stock_of(model, "any") if has_fasteners else None
    modelled, unreadable = modelled_fasteners(model, scale, skip=job_own)
    if modelled:
        use_modelled(builder, groups, modelled)
    if unreadable:
        more = f" and {len(unreadable) - 1} more" if len(unreadable) > 1 else ""
        builder.warnings.append(
            f"skipped {len(unreadable)} modelled fasteners that cannot be read: "
            f"{unreadable[0]}{more}"
        )

    # target poses (grip frame on the outer face) and approach
    first = groups[0]
    placed: dict[int, list[Box]] = {id(g): [] for g in groups}
    for group, piece in ordered_all:
        _target_poses(builder, group, piece, placed[id(group)])

    wall_label = {id(g): _wall_label(i, g) for i, g in enumerate(groups)}
    wall_meta = {id(g): _wall_meta(g) for g in groups}
    components: list[Component] = []
    for group, piece in ordered_all:
        components.append(
            Component(
                name=piece.name,
                family="workpiece",
                poses=piece.poses,
                layer="target",
                type=piece.type,
                order=piece.order,
                connection=tuple(piece.connection),
                attributes=MappingProxyType(
                    _piece_attributes(piece, wall_label[id(group)], wall_meta[id(group)])
                ),
            )
        )
    along = []
    for group in groups:  # the job's extent along the first wall's x
        for c in box_corners(group.bbox()):
            along.append(float((first.inverse @ np.append(to_world(group.frame, c), 1.0))[0]))
    span = (min(along), max(along))
    materials = _materials(builder, first, [p for _g, p in ordered_all], span)
    components += materials
    fastener_list = fastener_components(builder)
    if not fastener_list:
        short = builder.short_warnings()
        why = (
            f"{len(short)} member pairs whose nails are too short, e.g. {short[0]}"
            if short
            else "members that do not touch, or sizes the rules cannot nail"
        )
        raise InputError(
            f"the job would have 0 fasteners: no joint of {len(ordered_all)} pieces gets one "
            f"from the rules ({rules.name}; {unit}): {why}",
            file=source,
        )
    components += fastener_list
    cell = _cell(rules, first, span)
    problems = _check_cell(rules, first, cell, components)
    handling = cell[0].spec
    if handling is not None:
        limit = handling.payload - rules.gripper_mass
        heavy = [(p, _mass(rules, p)) for _g, p in ordered_all]
        heavy = [(p, m) for p, m in heavy if m > limit]
        if heavy:
            p, m = max(heavy, key=lambda pm: pm[1])
            problems.append(
                f"{len(heavy)} pieces too heavy for {cell[0].name} ({handling.name}, payload "
                f"{handling.payload:g} kg, gripper {rules.gripper_mass:g} kg): {p.name} "
                f"weighs {m:.0f} kg"
            )
    if problems:
        raise InputError(
            "the job does not fit the cell: " + "; ".join(problems) + " (frame one wall at a "
            "time, or change cell.arm_model / cell.track_length in the rules)",
            file=source,
        )

    bbox_lo = np.full(3, np.inf)
    bbox_hi = np.full(3, -np.inf)
    openings: list[tuple[tuple[float, float, float], tuple[float, float, float]]] = []
    for group in groups:
        corners = box_corners(group.bbox())
        world = np.array([to_world(group.frame, c) for c in corners])
        bbox_lo = np.minimum(bbox_lo, world.min(axis=0))
        bbox_hi = np.maximum(bbox_hi, world.max(axis=0))
        for o in group.openings:
            w = np.array([to_world(group.frame, c) for c in box_corners(o)])
            openings.append((tuple3(w.min(axis=0)), tuple3(w.max(axis=0))))
    project = model.by_type("IfcProject")
    title = (project[0].Name if project and project[0].Name else path.stem) or path.stem
    obstacles = _obstacles(model, scale, discovery, groups, (bbox_lo, bbox_hi), rules)
    site = Site(
        name=f"{title}: framing job ({path.name})",
        components=tuple(components),
        cell=cell,
        units=Units("m", "rad"),
        source=source,
        obstacles=tuple(obstacles),
    )
    from apprentice.site.file import validate_site

    validate_site(site, registry)
    counts = dict(builder.counts)
    counts.update({f"targets {k}": v for k, v in sorted(role_counts.items())})
    counts["targets"] = len(ordered_all)
    counts["materials"] = len(materials)
    counts["fasteners"] = len(fastener_list)
    protruding = sum(1 for f in builder.fasteners if f.get("protrudes", 0.0) > 1e-6)
    if protruding:
        counts["fasteners protruding"] = protruding
    counts["obstacles"] = len(obstacles)
    return FramingResult(
        site=site,
        bbox=(tuple3(bbox_lo), tuple3(bbox_hi)),
        openings=tuple(openings),
        counts=MappingProxyType(counts),
        warnings=tuple(
            dict.fromkeys(
                builder.warnings + builder.short_warnings() + protrusion_lines(builder.fasteners)
            )
        ),
        rules=rules,
        wall_openings=tuple(_wall_openings(groups)),
    )


def _piece_type(piece: Piece) -> str:
    s = piece.box.size * 1000.0
    if piece.kind == "panel":
        material = (piece.material or "panel").lower().replace(" ", "-")
        return f"panel-{material}-{round(s[0])}x{round(s[2])}x{round(s[1])}mm"
    length = s[2] if piece.kind == "stud" else s[0]
    section = piece.type_name.strip().lower().replace(" ", "-") or (
        f"{round(min(s[0], s[1]))}x{round(max(s[0], s[1]))}"
    )
    return f"{piece.kind}-{section}-{round(length)}mm"


def _wall_meta(group: Group) -> dict[str, str]:
    """The source wall's class and storey (``Name (GlobalId)``), kept by the export."""
    from apprentice.bim.framing.discovery import container_of

    meta: dict[str, str] = {}
    if group.wall is not None:
        meta["wall_class"] = group.wall.is_a()
    anchor = group.wall if group.wall is not None else group.pieces[0].entity
    storey = container_of(anchor)
    if storey is not None and getattr(storey, "GlobalId", None):
        meta["storey"] = f"{storey.Name or storey.is_a()} ({storey.GlobalId})"
    return meta


def _piece_attributes(piece: Piece, wall: str, meta: Mapping[str, str]) -> dict[str, str]:
    attrs = {
        "wall": wall,
        **meta,
        "role": piece.role,
        "size": size_text(piece.size),
        "ifc_source": piece.label,
        "ifc_class": piece.ifc_class,
    }
    if piece.predefined:
        attrs["ifc_predefined_type"] = piece.predefined
    if piece.material:
        attrs["material"] = piece.material
    if piece.rule is not None:
        attrs["fastening"] = piece.rule.name
    return attrs


def _target_poses(builder: Builder, group: Group, piece: Piece, placed: list[Box]) -> None:
    rules = builder.rules
    box = piece.box
    back = piece.kind == "panel" and piece.face == "back"
    c = box.centre
    face = np.array([c[0], box.hi[1] if back else box.lo[1], c[2]])
    x_axis = np.array([-1.0 if back else 1.0, 0.0, 0.0])
    z_axis = np.array([0.0, -1.0 if back else 1.0, 0.0])
    size = box.size
    piece.size = (float(size[0]), float(size[2]), float(size[1]))
    piece.type = _piece_type(piece)
    bbox = group.bbox()
    chosen: np.ndarray | None = None
    for d in rules.directions:
        direction = np.asarray(d, dtype=float)
        pre = [face - direction * clearance for clearance in rules.clearances]
        if not all(bbox.contains(p) for p in pre):
            continue
        far = max(rules.clearances)
        swept = box.union(box.moved(-direction * far))
        if any(swept.intersects(other) for other in placed):
            continue
        chosen = direction
        break
    if chosen is None:
        chosen = np.asarray(rules.directions[0], dtype=float)
        builder.warnings.append(f"{piece.name}: no clear approach inside the wall's box")
    placed.append(box)
    rot_x = group.frame[:3, :3] @ x_axis
    rot_z = group.frame[:3, :3] @ z_axis
    poses = [
        tool_pose(to_world(group.frame, face - chosen * clearance), rot_x, rot_z)
        for clearance in rules.clearances
    ]
    poses.append(tool_pose(to_world(group.frame, face), rot_x, rot_z))
    piece.poses = tuple(poses)


def _materials(
    builder: Builder, group: Group, pieces: list[Piece], span: tuple[float, float]
) -> list[Component]:
    """One material per target, stacked by type in front of the (first) wall."""
    rules = builder.rules
    by_type: dict[str, list[Piece]] = {}
    for piece in pieces:
        by_type.setdefault(piece.type, []).append(piece)
    bbox = group.bbox()
    wall_x = group.frame[:3, :3] @ np.array([1.0, 0.0, 0.0])
    heading = math.atan2(wall_x[1], wall_x[0])
    # rows along the wall, centred on the job, as long as the job or the arms' track
    row_length = max(rules.row_length, span[1] - span[0], rules.track_length)
    row_start = (span[0] + span[1]) / 2.0 - row_length / 2.0
    cursor_x = row_start
    row_y = float(bbox.lo[1]) - rules.stack_distance  # the row's edge nearest the wall
    row_depth = 0.0
    out: list[Component] = []
    stacks: list[tuple[str, list[Piece], int, str]] = []
    for type_name, members in by_type.items():
        # a stack no taller than stacks.max_height (stand included): split it
        sz = members[0].size[2]
        per = max(1, int((rules.max_stack_height - rules.stand_height + 1e-9) // max(sz, 1e-9)))
        for n, start in enumerate(range(0, len(members), per)):
            name = type_name if n == 0 else f"{type_name}-{n + 1}"
            stacks.append((type_name, members[start : start + per], start, name))
    for type_name, members, first, stack_name in stacks:
        sx, sy, sz = members[0].size
        along_y = sy >= sx  # the grip frame's y is the long side: lay it along the wall
        length, width = (sy, sx) if along_y else (sx, sy)
        if cursor_x > row_start and cursor_x + length > row_start + row_length:
            cursor_x = row_start
            row_y -= row_depth + rules.stack_gap
            row_depth = 0.0
        centre_local = np.array([cursor_x + length / 2.0, row_y - width / 2.0, 0.0])
        cursor_x += length + rules.stack_gap
        row_depth = max(row_depth, width)
        yaw = heading - PI / 2 if along_y else heading + PI
        count = len(members)
        for k, _piece in enumerate(members):
            top = rules.stand_height + (count - k) * sz
            local = centre_local + np.array([0.0, 0.0, top])
            world = to_world(group.frame, local)
            world[2] = top  # stacks stand on the floor, whatever the wall frame's z
            poses = [
                Pose(
                    float(world[0]),
                    float(world[1]),
                    float(world[2] + cl),
                    0.0,
                    PI,
                    wrap_angle(yaw),
                )
                for cl in rules.clearances
            ]
            poses.append(
                Pose(float(world[0]), float(world[1]), float(world[2]), 0.0, PI, wrap_angle(yaw))
            )
            out.append(
                Component(
                    name=f"{type_name}-{first + k + 1:02d}",
                    family="workpiece",
                    poses=tuple(poses),
                    layer="material",
                    type=type_name,
                    attributes=MappingProxyType(
                        {
                            "size": size_text(members[0].size),
                            "stack": stack_name,
                            "stack_level": str(count - k),
                        }
                    ),
                )
            )
    return out


def fastener_components(builder: Builder) -> list[Component]:
    ordered = sorted(enumerate(builder.fasteners), key=lambda kv: (kv[1]["parent"].order, kv[0]))
    numbers: dict[str, int] = {}
    out: list[Component] = []
    for _index, f in ordered:
        group: Group = f["group"]
        prefix = f["prefix"]
        numbers[prefix] = numbers.get(prefix, 0) + 1
        direction = f["direction"]
        wall_x = np.array([1.0, 0.0, 0.0])
        x_local = (
            wall_x if abs(float(np.dot(wall_x, direction))) < 0.9 else np.array([0.0, 0.0, 1.0])
        )
        x_world = group.frame[:3, :3] @ x_local
        z_world = group.frame[:3, :3] @ direction
        pose = tool_pose(to_world(group.frame, f["entry"]), x_world, z_world)
        out.append(
            Component(
                name=f"{prefix}-{numbers[prefix]:03d}",
                family="connection",
                poses=(pose,),
                parent=f["parent"].name,
                method=f["method"],
                attributes=MappingProxyType(_fastener_attributes(f)),
            )
        )
    return out


def _cell(rules: FramingRules, group: Group, span: tuple[float, float]) -> tuple[Device, ...]:
    """Two catalogue arms on pedestals (and tracks) in front of and behind the first
    wall, and a CNC saw by the staging area. No reach is derived from the job."""
    bbox = group.bbox()
    centre_x = (span[0] + span[1]) / 2.0  # the middle of the job along the first wall
    handling_local = np.array([centre_x, float(bbox.lo[1]) - rules.handling_offset, 0.0])
    tool_local = np.array([centre_x, float(bbox.hi[1]) + rules.tool_offset, 0.0])
    wall_x = group.frame[:3, :3] @ np.array([1.0, 0.0, 0.0])
    heading = math.atan2(wall_x[1], wall_x[0])
    handling_base = to_world(group.frame, handling_local)
    tool_base = to_world(group.frame, tool_local)
    handling_base[2] = tool_base[2] = rules.base_height
    spec = arm_spec(rules.arm_model)
    track = rules.track_length
    model = rules.arm_model + (f" on a {track:g} m linear track along the wall" if track else "")
    # an arm on a track reaches a sphere of catalogue reach about any point of the track;
    # the sphere about the base that holds all of them is what `reach` can say
    reach = spec.reach + track / 2.0 if track else None
    cnc_base = to_world(
        group.frame,
        np.array([float(bbox.lo[0]) - 1.0, float(bbox.lo[1]) - rules.stack_distance, 0.0]),
    )
    return (
        Device(
            "handling-arm",
            "arm",
            ("Reach", "Grasp", "Release", "Withdraw"),
            base=Pose(
                float(handling_base[0]),
                float(handling_base[1]),
                float(handling_base[2]),
                0.0,
                0.0,
                wrap_angle(heading + PI / 2),
            ),
            reach=reach,
            end_effectors=("vacuum-gripper",),
            model=model,
        ),
        Device(
            "tool-arm",
            "arm",
            ("Reach", "Withdraw", "Nail", "Screw", "Drill"),
            base=Pose(
                float(tool_base[0]),
                float(tool_base[1]),
                float(tool_base[2]),
                0.0,
                0.0,
                wrap_angle(heading - PI / 2),
            ),
            reach=reach,
            end_effectors=("nail-gun", "screwdriver", "drill"),
            model=model,
        ),
        Device(
            "cnc",
            "machine",
            ("Reach", "Withdraw", "Cut"),
            base=Pose(float(cnc_base[0]), float(cnc_base[1]), 0.0),
            end_effectors=("circular-saw",),
            model="CNC saw station",
        ),
    )


def _check_cell(
    rules: FramingRules, group: Group, cell: tuple[Device, ...], components: list[Component]
) -> list[str]:
    """Reach (catalogue reach about the track) and payload (piece + gripper against the
    catalogue payload) of the arms, checked against every pose and piece; the problems."""
    axis = group.frame[:3, :3] @ np.array([1.0, 0.0, 0.0])
    axis[2] = 0.0
    axis = axis / max(float(np.linalg.norm(axis)), 1e-12)
    problems: list[str] = []
    for device in cell:
        spec = device.spec
        if spec is None:
            continue
        tcp = device.tcp_offset
        radius = spec.reach + math.sqrt(tcp.x**2 + tcp.y**2 + tcp.z**2)
        handles = "Grasp" in device.primitives
        worst: tuple[float, str] | None = None
        names = [c.name for c in components if (c.family == "workpiece") == handles]
        pts = [
            [p.position for p in c.poses]
            for c in components
            if (c.family == "workpiece") == handles
        ]
        count = 0
        if pts:
            sizes = [len(x) for x in pts]
            flat = np.array([q for x in pts for q in x], dtype=float) - np.array(
                device.base.position
            )
            along = np.clip(flat @ axis, -rules.track_length / 2.0, rules.track_length / 2.0)
            dist = np.linalg.norm(flat - along[:, None] * axis[None, :], axis=1)
            far = dist > radius + 1e-9
            count = int(np.count_nonzero(far))
            if count:
                k = int(np.argmax(dist))
                owner = int(np.searchsorted(np.cumsum(sizes), k, side="right"))
                worst = (float(dist[k]), names[owner])
        if worst is not None:
            track = f" from its {rules.track_length:g} m track" if rules.track_length else ""
            problems.append(
                f"{count} poses out of reach of {device.name} ({spec.name}, reach "
                f"{spec.reach:g} m{track}): {worst[1]} is {worst[0]:.2f} m away"
            )
    return problems


def _mass(rules: FramingRules, piece: Piece) -> float:
    volume = float(np.prod(piece.box.size))
    density = next((d for w, d in rules.densities if w in piece.words), rules.default_density)
    return volume * density


#: Existing structure near the job: obstacles for the cell (the twin and the planner).
STRUCTURE_CLASSES: tuple[str, ...] = (
    "IfcWall",
    "IfcSlab",
    "IfcColumn",
    "IfcBeam",
    "IfcMember",
    "IfcPlate",
    "IfcFooting",
    "IfcRoof",
    "IfcStair",
    "IfcStairFlight",
    "IfcRailing",
    "IfcCurtainWall",
    "IfcBuildingElementPart",
)


def _obstacles(
    model: Any,
    scale: float,
    discovery: Discovery,
    groups: list[Group],
    bbox: tuple[np.ndarray, np.ndarray],
    rules: FramingRules,
) -> list[Obstacle]:
    """What stands near the job and is not built by it, as oriented boxes (kind
    ``structure``): solid walls and slabs, skipped members (sloped rafters, steel), the
    framing of other walls when one wall is framed. Only within the obstacle distance."""
    reach = rules.obstacle_distance
    lo, hi = bbox[0] - reach, bbox[1] + reach
    in_job = {p.entity.id() for g in groups for p in g.pieces}
    shapes: list[tuple[Any, Shape, str]] = list(discovery.obstacles)
    for g in discovery.groups:
        if g not in groups:
            shapes += [(p.entity, p.shape, "framing of another wall") for p in g.pieces if p.shape]
    seen = {e.id() for e, _s, _w in shapes} | in_job | discovery.ignored
    hosts = {g.wall.id() for g in discovery.groups if g.wall is not None}
    for cls in STRUCTURE_CLASSES:
        for entity in model.by_type(cls):
            if entity.id() in seen or entity.id() in hosts or entity.Representation is None:
                continue
            if getattr(entity, "IsDecomposedBy", None) and any(
                rel.RelatedObjects for rel in entity.IsDecomposedBy
            ):
                continue  # its parts stand for it
            seen.add(entity.id())
            try:
                found = element_shapes(entity, scale)
            except InputError:
                continue  # a broken neighbour is not the job's problem: no obstacle from it
            shapes += [(entity, s, "existing structure") for s in found]
    out: list[Obstacle] = []
    for entity, shape, why in shapes:
        p_lo, p_hi = shape.points.min(axis=0), shape.points.max(axis=0)
        if np.any(p_hi < lo) or np.any(p_lo > hi):
            continue
        size = tuple(float(max(v, 1e-3)) for v in shape.extents)
        rot = tuple(tuple(float(v) for v in row) for row in shape.axes)
        centre = shape.centre
        pose = Pose.from_rotation((float(centre[0]), float(centre[1]), float(centre[2])), rot)  # type: ignore[arg-type]
        out.append(
            Obstacle(
                name=f"{entity.is_a()[3:].lower()}-{entity.id()}-{shape.index + 1}",
                shape="box",
                size=size,
                pose=pose,
                kind="structure",
                type=entity.is_a(),
                attributes=MappingProxyType({"ifc_source": entity_label(entity), "why": why[:120]}),
            )
        )
    return out


def _wall_label(index: int, group: Group) -> str:
    """``Name (GlobalId)`` of the wall a piece builds, or ``wN`` for loose framing."""
    if group.wall is not None:
        return f"{group.wall.Name or 'wall'} ({group.wall.GlobalId})"
    return f"w{index + 1}"


def _wall_openings(groups: list[Group]) -> list[WallOpening]:
    out = []
    for index, group in enumerate(groups):
        label = _wall_label(index, group)
        x_axis = group.frame[:3, :3] @ np.array([1.0, 0.0, 0.0])
        yaw = math.atan2(float(x_axis[1]), float(x_axis[0]))
        for o in group.openings:
            c = np.array([(o.lo[0] + o.hi[0]) / 2.0, (o.lo[1] + o.hi[1]) / 2.0, o.lo[2]])
            base = to_world(group.frame, c)
            size = o.hi - o.lo
            out.append(WallOpening(label, tuple3(base), tuple3(size), yaw))
    return out


def _wall_names(index: int, group: Group) -> list[str]:
    names = [f"w{index + 1}"]
    if group.wall is not None:
        names += [str(group.wall.GlobalId), str(group.wall.Name or "")]
    return [n for n in names if n]


def _pick_wall(groups: list[Group], wall: str, source: str) -> list[Group]:
    for index, group in enumerate(groups):
        if wall in _wall_names(index, group):
            return [group]
    raise InputError(
        f"no wall {wall!r}",
        file=source,
        field="--wall",
        valid=[n for i, g in enumerate(groups) for n in _wall_names(i, g)][:30],
    )


def _fastener_attributes(f: dict[str, Any]) -> dict[str, str]:
    attrs = {
        "joins": f["joins"].name,
        "through": f["through"].name,
        "into": f["into"].name,
        "rule": f["rule"],
        "fastener": f["fastener"],
        "length": fmt(f["length"]),
    }
    if f.get("diameter"):
        attrs["diameter"] = fmt(f["diameter"])
    if f.get("ifc_source"):
        attrs["ifc_source"] = f["ifc_source"]  # a modelled fastener: the file's element
    if f.get("protrudes", 0.0) > 1e-9:
        attrs["protrudes"] = fmt(f["protrudes"])  # out of `into`'s far face (m)
    return attrs


def _staging_stock_of(model: Any, layer: str = "material") -> Any:
    """A test for a robot-ready file's staging stock (RBT_Table9 Layer ``material``),
    which is not framing: the file's targets are. ``layer="any"``: anything carrying
    RBT_Table9 (a robot-ready file's own fasteners, regenerated by the rules)."""
    from apprentice.bim.ifc_import import PSET_TABLE9, read_psets

    stock = {
        entity_id
        for entity_id, psets in read_psets(model, (PSET_TABLE9,)).items()
        if layer == "any" or str((psets.get(PSET_TABLE9) or {}).get("Layer", "")).lower() == layer
    }

    def skip(entity: Any) -> str | None:
        if entity.id() in stock:
            return (
                "staging stock of a robot-ready file (RBT_Table9 Layer material; frame the targets)"
            )
        return None

    return skip


def _has_studs(group: Group) -> bool:
    return any(p.kind == "stud" for p in group.pieces)


def unit_text(scale: float) -> str:
    """How the file's lengths were read, for refusals about sizes."""
    name = length_unit_name(scale)
    named = f"{name}" if math.isclose(LENGTH_UNITS[name], scale, rel_tol=1e-9) else "?"
    return f"lengths read in the file's unit, {named} = {scale:g} m"


def _nothing_to_frame(discovery: Discovery, unit: str) -> str:
    """The one-line refusal: what the file lacks, and what it has instead."""
    found = []
    if discovery.solid_walls:
        found.append(f"{discovery.solid_walls} IfcWall without framing inside (solid layers)")
    for kind, labels in discovery.skipped.items():
        example = f", e.g. {labels[0]}" if "physical minimum" in kind else ""
        found.append(f"{len(labels)} {kind}{example}")
    has = "; found " + ", ".join(found) if found else ""
    if any("physical minimum" in kind for kind in discovery.skipped):
        return f"no wall framing to frame: members too small ({unit}: is the unit right?){has}"
    return (
        "no wall framing to frame: no wood studs, plates or sheathing panels (IfcMember STUD / "
        "PLATE, IfcColumn / IfcBeam with framing types, IfcPlate) with geometry" + has
    )
