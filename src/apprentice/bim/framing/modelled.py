"""Fasteners the designer modelled (IfcMechanicalFastener, IfcFastener): kept, not replaced.

A modelled fastener is read as a shaft: its placement's origin is where it enters, its
placement z where it goes, its length ``NominalLength`` (else the body's longest side).
It joins the member its entry lies in (``through``) to the member its tip lies in
(``into``). Where the designer modelled fasteners for a pair of members, the job uses
those and generates none for that pair; every other joint gets the rules' fasteners.
Each kind is counted (``fasteners modelled (kept)``, ``fasteners generated``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from apprentice.bim.framing.discovery import Group, Piece
from apprentice.bim.framing.geometry import world_placement
from apprentice.bim.framing.layout import Builder
from apprentice.bim.ifc_file import entity_label

__all__ = ["ModelledFastener", "modelled_fasteners", "use_modelled"]

FASTENER_CLASSES = ("IfcMechanicalFastener", "IfcFastener")
_INSIDE = 0.001  # how far into a member the entry and tip points are looked up (m)


@dataclass(frozen=True)
class ModelledFastener:
    entity: Any
    entry: np.ndarray  # world, metres
    direction: np.ndarray  # unit, world
    length: float  # metres
    diameter: float  # metres (0 if not given)

    @property
    def label(self) -> str:
        return entity_label(self.entity)

    @property
    def spec(self) -> str:
        e = self.entity
        kind = str(getattr(e, "PredefinedType", None) or "fastener").lower()
        if kind in ("notdefined", "userdefined"):
            kind = str(getattr(e, "ObjectType", None) or "fastener")
        size = f"{self.length * 1000:.3g} mm"
        if self.diameter:
            size += f" x {self.diameter * 1000:.3g} mm"
        return f"{kind} {size} (modelled)"


def modelled_fasteners(
    model: Any, scale: float, skip: Any = None
) -> tuple[list[ModelledFastener], list[str]]:
    """The file's fasteners with a placement, and the labels of those that cannot be read;
    ``skip(entity)`` names those to leave out (a robot-ready file's own job fasteners)."""
    from apprentice.bim.framing.geometry import element_shapes
    from apprentice.errors import InputError

    out: list[ModelledFastener] = []
    unreadable: list[str] = []
    for cls in FASTENER_CLASSES:
        for e in model.by_type(cls):
            if e.is_a() != cls or e.ObjectPlacement is None:
                continue
            if skip is not None and skip(e):
                continue
            try:
                world = world_placement(e)
                length = getattr(e, "NominalLength", None)
                length = float(length) * scale if length else 0.0
                if length <= 0.0 and e.Representation is not None:
                    shapes = element_shapes(e, scale)
                    length = max((float(np.max(s.extents)) for s in shapes), default=0.0)
            except (InputError, ValueError):
                unreadable.append(entity_label(e))
                continue
            direction = np.asarray(world[:3, 2], dtype=float)
            norm = float(np.linalg.norm(direction))
            if length <= 0.0 or norm < 1e-12:
                unreadable.append(entity_label(e))
                continue
            diameter = getattr(e, "NominalDiameter", None)
            out.append(
                ModelledFastener(
                    e,
                    np.asarray(world[:3, 3], dtype=float) * scale,
                    direction / norm,
                    length,
                    float(diameter) * scale if diameter else 0.0,
                )
            )
    return out, unreadable


def _holder(group: Group, point: np.ndarray, skip: Piece | None = None) -> Piece | None:
    for piece in group.pieces:
        if piece is not skip and piece.kind != "panel" and piece.box.contains(point, 1e-7):
            return piece
    for piece in group.pieces:  # a board fastener: its entry lies in the board
        if piece is not skip and piece.box.contains(point, 1e-7):
            return piece
    return None


def use_modelled(builder: Builder, groups: list[Group], modelled: list[ModelledFastener]) -> None:
    """Replace the generated fasteners of every member pair the designer fastened with
    the modelled ones; say which modelled fasteners join no two members (not used)."""
    joined: dict[tuple[int, ...], list[dict[str, Any]]] = {}
    loose: list[str] = []
    for m in modelled:
        placed = False
        for group in groups:
            inverse = group.inverse
            entry = inverse[:3, :3] @ m.entry + inverse[:3, 3]
            direction = inverse[:3, :3] @ m.direction
            through = _holder(group, entry + direction * _INSIDE)
            tip = entry + direction * (m.length - _INSIDE)
            into = _holder(group, tip, skip=through) if through is not None else None
            if through is None or into is None:
                continue
            parent, other = (through, into) if through.order > into.order else (into, through)
            template = next(
                (
                    f
                    for f in builder.fasteners
                    if f["group"] is group
                    and {id(f["through"]), id(f["into"])}
                    == {
                        id(through),
                        id(into),
                    }
                ),
                None,
            )
            rules = builder.rules
            method = template["method"] if template else rules.stud_plate.method
            prefix = template["prefix"] if template else rules.stud_plate.prefix
            key = (id(group), *sorted((id(through), id(into))))
            joined.setdefault(key, []).append(
                {
                    "group": group,
                    "parent": parent,
                    "joins": other,
                    "through": through,
                    "into": into,
                    "method": method,
                    "prefix": prefix,
                    "rule": "modelled",
                    "fastener": m.spec,
                    "length": m.length,
                    "diameter": m.diameter,
                    "protrudes": 0.0,
                    "entry": entry,
                    "direction": direction,
                    "ifc_source": m.label,
                }
            )
            if method not in parent.connection:
                parent.connection.append(method)
            placed = True
            break
        if not placed:
            loose.append(m.label)
    kept: list[dict[str, Any]] = []
    replaced = 0
    for f in builder.fasteners:
        key = (id(f["group"]), *sorted((id(f["through"]), id(f["into"]))))
        if key in joined:
            replaced += 1
            builder.count(f["rule"], -1)
            continue
        kept.append(f)
    generated = len(kept)
    for group_fasteners in joined.values():
        kept += group_fasteners
    builder.fasteners[:] = kept
    for name in [k for k, v in builder.counts.items() if v == 0]:
        del builder.counts[name]
    n_modelled = sum(len(v) for v in joined.values())
    if modelled:
        builder.count("fasteners modelled (kept)", n_modelled)
        builder.count("fasteners generated", generated)
        builder.warnings.append(
            f"kept {n_modelled} modelled fasteners on {len(joined)} member pairs (replacing "
            f"{replaced} the rules would give there); generated {generated} elsewhere"
        )
    if loose:
        more = f" and {len(loose) - 1} more" if len(loose) > 1 else ""
        builder.warnings.append(
            f"{len(loose)} modelled fasteners join no two framing members, not used: "
            f"{loose[0]}{more}"
        )


def protrusion_lines(fasteners: list[dict[str, Any]]) -> list[str]:
    """One line per rule whose fasteners come out past the far face of the members they
    join (the README's promise is that none lies outside them): how many, how far."""
    by_rule: dict[str, list[dict[str, Any]]] = {}
    for f in fasteners:
        if f.get("protrudes", 0.0) > 1e-6:
            by_rule.setdefault(f["rule"], []).append(f)
    out = []
    for rule, group in by_rule.items():
        worst = max(group, key=lambda f: f["protrudes"])
        out.append(
            f"{rule}: {len(group)} fasteners ({worst['fastener']}) come out up to "
            f"{worst['protrudes'] * 1000:.1f} mm past the far face of the members they join, "
            f"e.g. {worst['through'].name} into {worst['into'].name} (no shorter fastener "
            "in the rules for this joint; clinch or cut them, or give the rule a shorter one)"
        )
    return out
