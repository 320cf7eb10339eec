"""The IFC file itself: opening it (schema check, IFC2X3 migrated to IFC4 in memory)
and naming its entities the way errors do (``#id (GlobalId)``).

Imports nothing else of :mod:`apprentice.bim`, so the geometry and discovery readers
(and :mod:`apprentice.bim.framing`) can use it without the site assembly.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from apprentice.errors import InputError

SUPPORTED_SCHEMAS: tuple[str, ...] = ("IFC4", "IFC4X3")


# --------------------------------------------------------------------------- basics
def entity_label(entity: Any) -> str:
    """``#id (GlobalId)``, the way errors name an IFC entity."""
    guid = entity[0] if entity.is_a("IfcRoot") else None
    return f"#{entity.id()} ({guid})" if guid else f"#{entity.id()}"


def schema_family(identifier: str) -> str | None:
    """``IFC4`` / ``IFC4X3`` for the schema identifiers apprentice reads, else None."""
    upper = identifier.upper()
    if upper.startswith("IFC4X3"):
        return "IFC4X3"
    if upper == "IFC4" or upper.startswith("IFC4_"):
        return "IFC4"
    return None


def _header_schema(path: Path) -> str | None:
    """The FILE_SCHEMA of a STEP file, read from its header (without parsing the data)."""
    try:
        with path.open("rb") as handle:
            head = handle.read(65536).decode("latin-1")
    except OSError:
        return None
    marker = head.upper().find("FILE_SCHEMA")
    if marker < 0:
        return None
    start = head.find("'", marker)
    end = head.find("'", start + 1)
    if start < 0 or end < 0:
        return None
    return head[start + 1 : end]


#: Schemas read by migrating them in memory to IFC4 (IfcOpenShell's schema migrator).
MIGRATED_SCHEMAS: tuple[str, ...] = ("IFC2X3",)


def migrate_to_ifc4(model: Any) -> Any:
    """An IFC4 copy of an IFC2X3 model, made in memory by IfcOpenShell's migrator.

    The migrator reports every attribute it cannot carry over on stdout (one line
    each, thousands on a Revit export); those lines are swallowed here: what matters
    to apprentice (placements, shapes, types, materials, relations) migrates.
    """
    import contextlib
    import io

    import ifcopenshell
    import ifcopenshell.util.schema

    _replace_2d_composite_curves(model)
    new = ifcopenshell.file(schema="IFC4")
    migrator = ifcopenshell.util.schema.Migrator()
    with contextlib.redirect_stdout(io.StringIO()):
        for element in model:
            migrator.migrate(element, new)
    return new


def _replace_2d_composite_curves(model: Any) -> None:
    """IFC2X3's Ifc2DCompositeCurve (gone in IFC4, where the migrator stops on it) as the
    IfcCompositeCurve it specialises: the same segments, the same self-intersection."""
    try:
        curves = [
            c for c in model.by_type("Ifc2DCompositeCurve") if c.is_a() == "Ifc2DCompositeCurve"
        ]
    except RuntimeError:  # not in this schema
        return
    for old in curves:
        plain = model.create_entity(
            "IfcCompositeCurve", Segments=old.Segments, SelfIntersect=old.SelfIntersect
        )
        for holder in model.get_inverse(old):
            for index in range(len(holder)):
                value = holder[index]
                if value == old:
                    holder[index] = plain
                elif isinstance(value, tuple) and any(v == old for v in value):
                    holder[index] = tuple(plain if v == old else v for v in value)
        model.remove(old)


# --------------------------------------------------------------------------- placements
#: The longest PlacementRelTo chain read (a building nests a handful: site, building,
#: storey, wall, member); deeper is a malformed or hostile file, refused by name.
MAX_PLACEMENT_DEPTH = 256


def _products_of(model: Any, placement: Any) -> str:
    try:
        users = [e for e in model.get_inverse(placement) if e.is_a("IfcProduct")]
    except Exception:
        users = []
    return f" (placement of {entity_label(users[0])})" if users else ""


def check_placement_graph(model: Any, source: str | None = None) -> None:
    """Every IfcObjectPlacement's PlacementRelTo chain ends, within
    :data:`MAX_PLACEMENT_DEPTH` steps; a cycle is refused with its entity ids.
    Iterative and memoised: each placement is visited once, however the file nests."""
    depth: dict[int, int] = {}
    for start in model.by_type("IfcObjectPlacement"):
        path: list[Any] = []
        on_path: dict[int, int] = {}
        current = start
        while current is not None and current.id() not in depth:
            number = current.id()
            if number in on_path:
                cycle = [f"#{p.id()}" for p in path[on_path[number] :]] + [f"#{number}"]
                raise InputError(
                    f"placement cycle: {' -> '.join(cycle)} (each PlacementRelTo the next)"
                    f"{_products_of(model, current)}",
                    file=source,
                    component=f"#{number}",
                    field="PlacementRelTo",
                )
            on_path[number] = len(path)
            path.append(current)
            if len(path) > MAX_PLACEMENT_DEPTH:
                break
            current = getattr(current, "PlacementRelTo", None)
        base = 0 if current is None or current.id() not in depth else depth[current.id()]
        for placement in reversed(path):
            base += 1
            depth[placement.id()] = base
        if base > MAX_PLACEMENT_DEPTH:
            raise InputError(
                f"placement chain deeper than {MAX_PLACEMENT_DEPTH} (PlacementRelTo from "
                f"#{start.id()}){_products_of(model, start)}",
                file=source,
                component=f"#{start.id()}",
                field="PlacementRelTo",
            )


def open_ifc(path: str | Path, notes: list[str] | None = None) -> Any:
    """Open an IFC file: IFC4 / IFC4X3 as they are, IFC2X3 migrated to IFC4 in memory.

    A migration is said in one line appended to ``notes``; any other schema is
    refused with an InputError.
    """
    import ifcopenshell

    path = Path(path)
    source = str(path)
    from apprentice.inputs.files import check_regular_file

    check_regular_file(path, "IFC")  # a device or a FIFO would block: refused first
    declared = _header_schema(path)
    readable = (*SUPPORTED_SCHEMAS, *MIGRATED_SCHEMAS, *NEAREST_SCHEMAS)
    nearest = nearest_schema(declared) if declared is not None else None
    if declared is not None and _family_or_old(declared) is None and nearest is None:
        raise InputError(
            f"unsupported IFC schema {declared!r}",
            file=source,
            field="FILE_SCHEMA",
            valid=readable,
        )
    from apprentice.bim.ifc_integrity import check_ifc_file

    check_ifc_file(path)  # truncated / damaged STEP text: exit 2 naming the line
    try:
        if nearest is not None and declared is not None:
            model = _open_as(path, declared, nearest)
            if notes is not None:
                notes.append(
                    f"{source}: {declared} (a pre-release or older schema) read as {nearest}, "
                    "the nearest schema IfcOpenShell has"
                )
        else:
            model = ifcopenshell.open(source)
    except InputError:
        raise
    except Exception as exc:  # IfcOpenShell raises plain exceptions for parse errors
        raise InputError(f"cannot read IFC: {exc}", file=source) from None
    family = _family_or_old(model.schema_identifier)
    if family is None:
        raise InputError(
            f"unsupported IFC schema {model.schema_identifier!r}",
            file=source,
            field="FILE_SCHEMA",
            valid=readable,
        )
    check_placement_graph(model, source)  # a cycle would recurse for ever: refused first
    if family in MIGRATED_SCHEMAS:
        try:
            model = migrate_to_ifc4(model)
        except Exception as exc:  # the migrator raises plain exceptions too
            raise InputError(f"cannot migrate {family} to IFC4: {exc}", file=source) from None
        if notes is not None:
            notes.append(f"{source}: {family} file, migrated to IFC4 in memory")
    return model


#: Schema names IfcOpenShell has no schema for, read as the nearest one it has: the
#: IFC4 release candidates as IFC4, the IFC4X3 candidates as IFC4X3_ADD2, IFC2x / IFC2x2
#: as IFC2X3 (then migrated to IFC4 like any IFC2X3 file).
NEAREST_SCHEMAS: tuple[str, ...] = ("IFC4RC1-4", "IFC4X3_RC1-4", "IFC2X_FINAL", "IFC2X2_FINAL")


def nearest_schema(identifier: str) -> str | None:
    """The schema IfcOpenShell has nearest to a FILE_SCHEMA it has not, or None (it has
    it, or none is near)."""
    upper = identifier.upper().strip()
    if re.fullmatch(r"IFC4RC\d", upper):
        return "IFC4"
    if re.fullmatch(r"IFC4X3_RC\d", upper):
        return "IFC4X3_ADD2"
    if upper in ("IFC2X", "IFC2X_FINAL", "IFC2X2", "IFC2X2_FINAL"):
        return "IFC2X3"
    return None


def _open_as(path: Path, declared: str, nearest: str) -> Any:
    """Parse a file as ``nearest`` (its FILE_SCHEMA rewritten in memory, the file kept)."""
    import ifcopenshell

    text = path.read_text(encoding="latin-1")
    pattern = re.compile(r"(FILE_SCHEMA\s*\(\s*\(\s*')" + re.escape(declared) + "'", re.I)
    rewritten, n = pattern.subn(lambda m: m.group(1) + nearest + "'", text, count=1)
    if n != 1:
        raise InputError("cannot find FILE_SCHEMA in the header", file=str(path))
    try:
        return ifcopenshell.file.from_string(rewritten)
    except Exception as exc:
        raise InputError(
            f"cannot read {declared} as {nearest}: {exc}", file=str(path), field="FILE_SCHEMA"
        ) from None


def _family_or_old(identifier: str) -> str | None:
    family = schema_family(identifier)
    if family is None and identifier.upper() in MIGRATED_SCHEMAS:
        return identifier.upper()
    return family
