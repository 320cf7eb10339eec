"""Element discovery: which IFC elements are framing, grouped by the wall they build."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from apprentice.bim.framing.geometry import DEGENERATE, Box, Shape, element_shapes
from apprentice.bim.framing.rules import PanelRule
from apprentice.bim.ifc_file import entity_label
from apprentice.bim.ifc_geometry import orthonormal, placement_matrix
from apprentice.errors import InputError
from apprentice.scene.pose import Pose


# --------------------------------------------------------------------------- pieces
@dataclass
class Piece:
    entity: Any
    item: int
    kind: str  # stud | track | panel
    box: Box
    ifc_class: str
    predefined: str | None
    type_name: str
    material: str
    words: str
    role: str = ""
    face: str = ""  # panels: front | back
    name: str = ""
    order: int = 0
    type: str = ""
    rule: PanelRule | None = None
    poses: tuple[Pose, ...] = ()
    size: tuple[float, float, float] = (0.0, 0.0, 0.0)
    connection: list[str] = field(default_factory=list)
    multi: bool = False
    shape: Shape | None = None

    @property
    def label(self) -> str:
        base = entity_label(self.entity)
        return f"{base} item {self.item + 1}" if self.multi else base


def predefined_type(entity: Any) -> str | None:
    value = getattr(entity, "PredefinedType", None)
    if value in (None, "NOTDEFINED", "USERDEFINED"):
        import ifcopenshell.util.element

        element_type = ifcopenshell.util.element.get_type(entity)
        if element_type is not None:
            type_value = getattr(element_type, "PredefinedType", None)
            if type_value not in (None, "NOTDEFINED", "USERDEFINED"):
                return str(type_value)
    return None if value is None else str(value)


def material_words(entity: Any) -> tuple[str, str, str]:
    """(material name, all material / type / name words, material words only)."""
    import ifcopenshell.util.element

    names: list[str] = []
    material: Any = ifcopenshell.util.element.get_material(entity, should_inherit=True)
    mats: list[Any] = []
    if material is not None:
        if material.is_a("IfcMaterial"):
            mats = [material]
        else:
            for attr in ("MaterialLayers", "MaterialProfiles", "MaterialConstituents", "Materials"):
                for entry in getattr(material, attr, None) or ():
                    m = getattr(entry, "Material", entry)
                    if m is not None and m.is_a("IfcMaterial"):
                        mats.append(m)
            for attr in ("ForLayerSet", "ForProfileSet"):
                holder = getattr(material, attr, None)
                for attr2 in ("MaterialLayers", "MaterialProfiles"):
                    for entry in getattr(holder, attr2, None) or ():
                        if entry.Material is not None:
                            mats.append(entry.Material)
    for m in mats:
        names += [m.Name or "", getattr(m, "Category", None) or ""]
    element_type = ifcopenshell.util.element.get_type(entity)
    extra = [entity.Name or "", getattr(entity, "ObjectType", None) or ""]
    if element_type is not None:
        extra += [element_type.Name or "", getattr(element_type, "ElementType", None) or ""]
    main = next((f"{m.Name or ''}".strip() for m in mats if m.Name), "")
    category = next((f"{getattr(m, 'Category', '') or ''}".strip() for m in mats), "")
    label = " ".join(w for w in (category, main) if w).strip()
    return label, " ".join(names + extra).lower(), " ".join(names).lower()


#: Element classes that hold wall framing as authoring tools export it.
CANDIDATE_CLASSES: tuple[str, ...] = (
    "IfcMember",
    "IfcColumn",
    "IfcBeam",
    "IfcPlate",
    "IfcBuildingElementPart",
)
#: Hosts a framing element is grouped by (the nearest one that aggregates it).
WALL_HOSTS: tuple[str, ...] = ("IfcWall", "IfcElementAssembly")
#: Hosts whose parts are never wall framing (glazing, stairs, railings, ...).
FOREIGN_HOSTS: tuple[str, ...] = (
    "IfcCurtainWall",
    "IfcWindow",
    "IfcDoor",
    "IfcStair",
    "IfcStairFlight",
    "IfcRamp",
    "IfcRailing",
    "IfcRoof",
)
#: Predefined types (occurrence or type) that are framing, by class.
FRAMING_PREDEFINED: dict[str, frozenset[str]] = {
    "IfcMember": frozenset({"STUD", "PLATE", "MEMBER"}),
    "IfcPlate": frozenset({"SHEET"}),
}


def _framing_words() -> dict[str, tuple[str, ...]]:
    """The role synonyms (``data/rules/framing-words.yaml``): role -> words, all languages."""
    from importlib import resources

    import yaml

    text = (resources.files("apprentice") / "data" / "rules" / "framing-words.yaml").read_text(
        encoding="utf-8"
    )
    data = yaml.safe_load(text)
    return {
        role: tuple(str(w).lower() for words in by_language.values() for w in words)
        for role, by_language in data.items()
    }


_WORDS = _framing_words()
STUD_WORDS: tuple[str, ...] = _WORDS["stud"]
TRACK_WORDS: tuple[str, ...] = _WORDS["track"]
TIMBER_WORDS: tuple[str, ...] = _WORDS["timber"]
#: Words (in the name, object type or type name) that make a column or beam framing.
FRAMING_WORDS: tuple[str, ...] = STUD_WORDS + TRACK_WORDS + TIMBER_WORDS
#: Material words that are not wood or gypsum framing.
FOREIGN_MATERIALS: tuple[str, ...] = (
    "glass",
    "glazing",
    "cristal",
    "vidrio",
    "steel",
    "metal",
    "alumin",
    "concrete",
    "masonry",
    "brick",
    "cmu",
)
#: Light-framing sanity limits (metres).
MIN_SECTION = 0.010
MAX_SECTION = 0.60
MAX_LENGTH = 20.0
MAX_PANEL_THICKNESS = 0.06
#: The shortest member a robot frames (metres): a cripple over a deep header can be
#: 5 in (127 mm), a block 2 in; below 30 mm it is no framing member.
MIN_MEMBER_LENGTH = 0.03
#: The smallest panel (metres): thinner than 3 mm or narrower than 0.1 m is no board.
MIN_PANEL_THICKNESS = 0.003
MIN_PANEL_SIDE = 0.10
#: An untyped IfcColumn / IfcBeam is framing by its section alone when it is sawn-lumber
#: sized: the thin side 19-100 mm, the deep side at most 300 mm.
LUMBER_SECTION = (0.019, 0.100, 0.300)


def _host_chain(entity: Any) -> list[Any]:
    """The elements that (transitively) aggregate ``entity``, nearest first."""
    chain: list[Any] = []
    current = entity
    for _ in range(16):
        parent = None
        for rel in getattr(current, "Decomposes", None) or ():
            parent = rel.RelatingObject
        if parent is None or not parent.is_a("IfcElement"):
            break
        chain.append(parent)
        current = parent
    return chain


def _wall_host(chain: list[Any]) -> Any:
    """The wall a piece builds: the nearest IfcWall above it, else the nearest assembly
    (an IfcWall that aggregates a frame assembly is the wall, the assembly its frame)."""
    from apprentice.bim.ifc_merge import ROBOT_FRAME

    # a robot-ready export's frame assembly stands for the source wall that aggregates it
    hosts = [h for h in chain if getattr(h, "ObjectType", None) != ROBOT_FRAME] or chain
    for cls in WALL_HOSTS:
        for host in hosts:
            if host.is_a(cls):
                return host
    return None


def _container(entity: Any) -> Any:
    for rel in getattr(entity, "ContainedInStructure", None) or ():
        return rel.RelatingStructure
    return None


def container_of(entity: Any) -> Any:
    """The spatial structure (storey) an element, or the outermost element aggregating
    it, is contained in; None if there is none."""
    chain = _host_chain(entity)
    return _container(chain[-1] if chain else entity)


def _yaw_of(kind: str, shape: Shape) -> float | None:
    """The wall direction (radians, mod pi) a piece implies, or None."""
    ext = shape.extents
    axes = shape.axes
    if kind == "panel":
        thin = int(np.argmin(ext))
        normal = axes[:, thin]
        if abs(float(normal[2])) > 0.5:
            return None
        d = np.array([-normal[1], normal[0]])
    else:
        long_axis = axes[:, int(np.argmax(ext))]
        if abs(float(long_axis[2])) < 0.7:
            d = np.asarray(long_axis[:2])
        else:  # upright: the deeper side of the section runs through the wall
            order = [int(i) for i in np.argsort(ext)]
            deep = axes[:, order[1]]
            d = np.array([deep[1], -deep[0]])
    if float(np.linalg.norm(d)) < 1e-9:
        return None
    yaw = math.atan2(float(d[1]), float(d[0]))
    yaw = (yaw + math.pi / 2) % math.pi - math.pi / 2  # (-pi/2, pi/2]
    if yaw <= -math.pi / 2 + 1e-9:
        yaw += math.pi
    return yaw


def _rz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass
class Group:
    wall: Any
    frame: np.ndarray  # world <- wall frame
    pieces: list[Piece] = field(default_factory=list)
    openings: list[Box] = field(default_factory=list)
    how: str = ""  # how the frame was found (host placement / member axes)
    _bbox: tuple[int, Box] | None = None

    @property
    def inverse(self) -> np.ndarray:
        return np.asarray(np.linalg.inv(self.frame))

    def bbox(self) -> Box:
        """The wall's box (cached on the piece count: pieces are only ever added)."""
        if self._bbox is None or self._bbox[0] != len(self.pieces):
            lo = np.min([p.box.lo for p in self.pieces], axis=0)
            hi = np.max([p.box.hi for p in self.pieces], axis=0)
            self._bbox = (len(self.pieces), Box(lo, hi))
        return Box(self._bbox[1].lo.copy(), self._bbox[1].hi.copy())


@dataclass
class Discovery:
    """What :func:`collect` found: the wall groups, what it skipped and the rest."""

    groups: list[Group]
    skipped: dict[str, list[str]]  # kind -> labels
    obstacles: list[tuple[Any, Shape, str]]  # (entity, shape, why) not built by the job
    solid_walls: int
    ignored: set[int] = field(default_factory=set)  # step ids the caller's skip left out
    notes: list[str] = field(default_factory=list)  # what was read leniently

    def skip_lines(self) -> list[str]:
        out = []
        for kind, labels in self.skipped.items():
            more = f" and {len(labels) - 1} more" if len(labels) > 1 else ""
            out.append(f"skipped {len(labels)} {kind}: {labels[0]}{more}")
        return out


def _group_frame(host: Any, pieces: list[Piece], scale: float) -> tuple[np.ndarray, str]:
    """The wall frame (world <- wall, metres): the host's placement when the members lie
    along its axes, else z up and x along the members' dominant horizontal direction."""
    shapes = [p.shape for p in pieces if p.shape is not None]
    origin = np.zeros(3)
    if host is not None:
        m = placement_matrix(host)
        origin = m[:3, 3] * scale
        rotation = orthonormal(m[:3, :3])
        members = [p.shape for p in pieces if p.kind != "panel" and p.shape is not None]
        check = members or shapes
        aligned = sum(1 for s in check if s.aligned_with(rotation))
        if check and aligned * 2 >= len(check):
            out = np.eye(4)
            out[:3, :3], out[:3, 3] = rotation, origin
            return out, "host placement"
    else:
        origin = np.min(np.vstack([s.points for s in shapes]), axis=0) if shapes else origin
    weights: dict[float, float] = {}
    for p in pieces:
        if p.shape is None:
            continue
        yaw = _yaw_of(p.kind, p.shape)
        if yaw is None:
            continue
        key = round(math.degrees(yaw), 1)
        weights[key] = weights.get(key, 0.0) + float(np.max(p.shape.extents))
    yaw = math.radians(max(weights.items(), key=lambda kv: (kv[1], -kv[0]))[0]) if weights else 0.0
    # refine: the mean of the yaws within 0.2 deg of the mode (rounding noise)
    close = [
        _yaw_of(p.kind, p.shape)
        for p in pieces
        if p.shape is not None and _yaw_of(p.kind, p.shape) is not None
    ]
    near = [y for y in close if y is not None and abs(y - yaw) < math.radians(0.2)]
    if near:
        yaw = float(np.mean(near))
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = _rz(yaw), origin
    return out, "member axes"


def _framing_kind(entity: Any, cls: str, predefined: str | None, words: str) -> str | None:
    """``member`` / ``panel`` for framing, ``lumber?`` for an untyped column or beam
    that is framing if its section is sawn-lumber sized, None when the class and
    types say it is not."""
    if cls in ("IfcPlate", "IfcBuildingElementPart"):
        if predefined == "INSULATION":
            return None
        return "panel"
    if cls == "IfcMember":
        return "member"
    if any(w in words for w in FRAMING_WORDS):
        return "member"
    if predefined in (None, "NOTDEFINED", "USERDEFINED"):
        return "lumber?"
    return None


def _lumber_sized(shape: Shape) -> bool:
    thin, deep, _long = (float(v) for v in np.sort(shape.extents))
    low, high, deepest = LUMBER_SECTION
    return low - 1e-4 <= thin <= high + 1e-4 and deep <= deepest + 1e-4


def _member_kind(predefined: str | None, words: str, shape: Shape) -> str:
    """``stud`` (upright) or ``track`` (plates, headers, sills, blocking): by geometry
    first (an upright member is a stud, a level one a plate, whatever its name says),
    by the predefined type and the role words (any language) where it is sloped."""
    up = abs(float(shape.long_axis[2]))
    if up > 0.9:
        return "stud"
    if up < 0.1:
        return "track"
    if predefined == "STUD" or any(w in words for w in STUD_WORDS):
        return "stud"
    if predefined == "PLATE" or any(w in words for w in TRACK_WORDS):
        return "track"
    return "stud" if up > 0.7 else "track"


class _Skip(Exception):
    """An element that is not (usable) framing: the kind of skip, its shapes (obstacles)."""

    def __init__(self, kind: str, shapes: list[Shape] | None = None, detail: str = "") -> None:
        super().__init__(kind)
        self.kind, self.shapes, self.detail = kind, shapes or [], detail


def _pieces(
    entity: Any,
    cls: str,
    kind: str,
    predefined: str | None,
    material: str,
    words: str,
    scale: float,
    placements: dict[int, np.ndarray],
) -> list[Piece]:
    """The pieces of one framing element (one per mapped item); InputError where its
    placement or geometry cannot be read, :class:`_Skip` where it is no usable framing."""
    import ifcopenshell.util.element

    if entity.ObjectPlacement is None:
        raise InputError(
            "missing: a framing element with geometry needs an IfcLocalPlacement",
            component=entity_label(entity),
            field="ObjectPlacement",
        )
    shapes = element_shapes(entity, scale, placements)
    if not shapes:
        raise InputError(
            "cannot evaluate the body geometry",
            component=entity_label(entity),
            field="Representation",
        )
    if kind == "lumber?":
        if not all(_lumber_sized(shape) for shape in shapes):
            raise _Skip(f"{cls} without a framing type (stud, plate, header, ...)")
        kind = "member"
    element_type = ifcopenshell.util.element.get_type(entity)
    type_name = ""
    if element_type is not None:
        for candidate in (getattr(element_type, "ElementType", None), element_type.Tag):
            if candidate and len(str(candidate).strip()) <= 12:
                type_name = str(candidate).strip()
                break
    pieces: list[Piece] = []
    skips: list[_Skip] = []
    for shape in shapes:
        ext = np.sort(shape.extents)
        if kind == "panel":
            if ext[0] > MAX_PANEL_THICKNESS:
                what = f"{cls} thicker than {MAX_PANEL_THICKNESS * 1000:.0f} mm"
                skips.append(_Skip(what, [shape]))
                continue
            if ext[0] < MIN_PANEL_THICKNESS or ext[1] < MIN_PANEL_SIDE:
                skips.append(
                    _Skip(
                        f"panels below the physical minimum ({MIN_PANEL_THICKNESS * 1000:g} mm "
                        f"thick, {MIN_PANEL_SIDE * 1000:g} mm wide)",
                        [shape],
                        _mm(ext),
                    )
                )
                continue
        else:
            if ext[2] > MAX_LENGTH:
                skips.append(
                    _Skip(
                        f"framing members over {MAX_LENGTH:.0f} m long (is the file's length "
                        "unit right?)",
                        [shape],
                        f"{ext[2]:.1f} m",
                    )
                )
                continue
            if ext[0] < MIN_SECTION or ext[2] < MIN_MEMBER_LENGTH:
                skips.append(
                    _Skip(
                        f"members below the physical minimum ({MIN_SECTION * 1000:.0f} mm "
                        f"thick, {MIN_MEMBER_LENGTH * 1000:.0f} mm long)",
                        [shape],
                        _mm(ext),
                    )
                )
                continue
            if ext[1] > MAX_SECTION:
                what = f"{cls} with a section over {MAX_SECTION * 1000:.0f} mm (not light framing)"
                skips.append(_Skip(what, [shape]))
                continue
        piece_kind = kind if kind == "panel" else _member_kind(predefined, words, shape)
        pieces.append(
            Piece(
                entity=entity,
                item=shape.index,
                multi=len(shapes) > 1,
                kind=piece_kind,
                box=Box(np.zeros(3), np.zeros(3)),
                ifc_class=entity.is_a(),
                predefined=predefined,
                type_name=str(type_name),
                material=material,
                words=words,
                shape=shape,
            )
        )
    if not pieces and skips:
        raise skips[0]
    return pieces


def _mm(ext: np.ndarray) -> str:
    return " x ".join(f"{float(v) * 1000:.3g}" for v in ext) + " mm"


def collect(model: Any, scale: float, source: str, skip: Any = None) -> Discovery:
    """Find the framing pieces, grouped by wall, and say what was skipped and why.

    ``skip(entity) -> str | None`` may name a reason to leave an element out (the
    caller's: e.g. a robot-ready file's staging stock).
    """

    skipped: dict[str, list[str]] = {}
    placements: dict[int, np.ndarray] = {}
    DEGENERATE.clear()
    ignored: set[int] = set()
    obstacles: list[tuple[Any, Shape, str]] = []
    by_host: dict[tuple[str, int], tuple[Any, list[Piece]]] = {}

    def drop(kind: str, entity: Any, shapes: list[Shape] | None = None, detail: str = "") -> None:
        label = entity_label(entity)
        skipped.setdefault(kind, []).append(f"{label} ({detail})" if detail else label)
        for shape in shapes or ():
            obstacles.append((entity, shape, kind))

    candidates: list[Any] = []
    for cls in CANDIDATE_CLASSES:
        candidates += [e for e in model.by_type(cls) if e.is_a() == cls or cls != "IfcMember"]
    seen: set[int] = set()
    for entity in sorted(candidates, key=lambda e: e.id()):
        if entity.id() in seen:
            continue
        seen.add(entity.id())
        cls = next(c for c in CANDIDATE_CLASSES if entity.is_a(c))
        if entity.Representation is None:
            continue  # an abstract occurrence (no geometry): nothing to build
        reason = skip(entity) if skip is not None else None
        if reason:
            drop(reason, entity)
            ignored.add(entity.id())
            continue
        chain = _host_chain(entity)
        foreign_host = next((h for h in chain if any(h.is_a(f) for f in FOREIGN_HOSTS)), None)
        if foreign_host is not None:
            drop(f"parts of {foreign_host.is_a()} (not wall framing)", entity)
            continue
        host = _wall_host(chain)
        predefined = predefined_type(entity)
        material, words, mat_words = material_words(entity)
        foreign = next((w for w in FOREIGN_MATERIALS if w in mat_words), None)
        if foreign is not None:
            drop(f"{cls} of {foreign} (not wood or gypsum framing)", entity)
            continue
        allowed = FRAMING_PREDEFINED.get(cls)
        if (
            allowed is not None
            and predefined not in (None, "NOTDEFINED", "USERDEFINED")
            and predefined not in allowed
        ):
            drop(f"{cls} {predefined} (not wall framing)", entity)
            continue
        kind = _framing_kind(entity, cls, predefined, words)
        if kind is None:
            what = f" {predefined}" if predefined else ""
            drop(f"{cls}{what} without a framing type (stud, plate, header, ...)", entity)
            continue
        try:
            pieces = _pieces(entity, cls, kind, predefined, material, words, scale, placements)
        except _Skip as why:
            drop(why.kind, entity, why.shapes, why.detail)
            continue
        except InputError as error:  # one unreadable element does not stop the rest
            drop("elements that cannot be read", entity, None, error.detail)
            continue
        if not pieces:
            continue
        if host is not None:
            key: tuple[str, int] = ("host", host.id())
            holder = host
        else:
            top = chain[-1] if chain else entity
            container = _container(top)
            key = ("container", container.id() if container is not None else 0)
            holder = None
        by_host.setdefault(key, (holder, []))[1].extend(pieces)

    groups: list[Group] = []
    for (how, _key), (holder, pieces) in by_host.items():
        clusters = [pieces] if how == "host" else _clusters(pieces)
        for cluster in clusters:
            frame, found = _group_frame(holder, cluster, scale)
            group = Group(holder, frame, how=found)
            inverse = group.inverse
            rotation = frame[:3, :3]
            for piece in cluster:
                assert piece.shape is not None
                if piece.kind != "panel" and not piece.shape.aligned_with(rotation, 0.01):
                    drop(
                        "members sloped or turned against their wall (rafters, braces; the "
                        "rules cover upright studs and level plates)",
                        piece.entity,
                        [piece.shape],
                    )
                    continue
                piece.box = piece.shape.box_in(inverse)
                group.pieces.append(piece)
            if group.pieces:
                groups.append(group)

    for opening in model.by_type("IfcOpeningElement"):
        hosts = [rel.RelatingBuildingElement for rel in opening.VoidsElements or ()]
        try:
            shapes = element_shapes(opening, scale, placements)
        except InputError as error:
            drop("openings that cannot be read", opening, None, error.detail)
            continue
        for group in groups:
            bbox = group.bbox()
            own = group.wall is not None and any(
                h == group.wall or group.wall in _host_chain(h) for h in hosts
            )
            for shape in shapes:
                box = shape.box_in(group.inverse)
                # An opening of this wall cuts through its whole thickness (sheathing and
                # boards included): stretch its depth over the wall's. Another element's
                # opening counts only where it meets this wall in 3D.
                if not own and not box.intersects(bbox, 1e-6):
                    continue
                if own and not all(box.overlap(bbox, a) > 1e-6 for a in (0, 2)):
                    continue
                box.lo[1] = min(float(box.lo[1]), float(bbox.lo[1]))
                box.hi[1] = max(float(box.hi[1]), float(bbox.hi[1]))
                group.openings.append(box)

    framed_walls = {g.wall.id() for g in groups if g.wall is not None}
    solid = 0
    for wall in model.by_type("IfcWall"):
        if wall.id() in framed_walls or wall.Representation is None:
            continue
        if any(rel.RelatedObjects for rel in getattr(wall, "IsDecomposedBy", None) or ()):
            continue
        solid += 1
    notes = []
    if DEGENERATE:
        labels = [entity_label(model.by_id(i)) for i in sorted(DEGENERATE)]
        more = f" and {len(labels) - 1} more" if len(labels) > 1 else ""
        notes.append(
            f"read the degenerate IfcDirection (empty, zero-length or parallel) of "
            f"{len(labels)} elements as the default axis, as IfcOpenShell's geometry does: "
            f"{labels[0]}{more}"
        )
    return Discovery(groups, skipped, obstacles, solid, ignored, notes)


def _clusters(pieces: list[Piece], tol: float = 0.005) -> list[list[Piece]]:
    """Pieces contained loose in a storey, split into walls: by wall direction (1 deg),
    then into sets whose boxes touch (a union-find over world bounding boxes)."""
    by_yaw: dict[int, list[Piece]] = {}
    for p in pieces:
        assert p.shape is not None
        yaw = _yaw_of(p.kind, p.shape)
        key = round(math.degrees(yaw)) % 180 if yaw is not None else -1
        by_yaw.setdefault(key, []).append(p)
    out: list[list[Piece]] = []
    for members in by_yaw.values():
        lo = np.array([p.shape.points.min(axis=0) for p in members if p.shape is not None])
        hi = np.array([p.shape.points.max(axis=0) for p in members if p.shape is not None])
        n = len(members)
        parent = list(range(n))

        def find(i: int, parent: list[int] = parent) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        touching = np.all(
            (lo[:, None, :] <= hi[None, :, :] + tol) & (lo[None, :, :] <= hi[:, None, :] + tol),
            axis=2,
        )
        for i, j in zip(*np.nonzero(np.triu(touching, 1)), strict=True):
            ri, rj = find(int(i)), find(int(j))
            if ri != rj:
                parent[ri] = rj
        sets: dict[int, list[Piece]] = {}
        for i, p in enumerate(members):
            sets.setdefault(find(i), []).append(p)
        out += list(sets.values())
    return out
