"""Walls as particular framing tools export them, authored with ifcopenshell.api at test time.

Each builder starts from :func:`ifc_walls.author_wall` (the same wall, so a job can be
compared with the plain one) and then says it the way that tool does:

* :func:`xbim_house` -- an IRC framing generator on Xbim (IFC4): studs as IfcColumn,
  plates as IfcBeam with framing object types, in IfcWall hosts; every horizontal
  member's RefDirection is an empty ``IFCDIRECTION(())`` (IfcOpenShell's geometry reads
  the default axis, and the profile is drawn for that default); optionally one bottom
  plate stretched to 31.8 m, as one such output has;
* :func:`cadwork_wall` -- IfcColumn / IfcBeam without types, object types or materials,
  with German names (Ständer, Schwelle, Rähm, Sturz), loose in the storey;
* :func:`hsbcad_wall` -- an IfcElementAssembly of untyped IfcMember (NOTDEFINED) with
  French names, inside an IfcWall;
* :func:`wrong_unit_wall` -- the coordinates in metres, the unit set to millimetres;
* :func:`nailed_wall` -- an assembly with modelled IfcMechanicalFastener 16d nails
  (top plate into studs) aggregated into it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import ifcopenshell
import ifcopenshell.api.aggregate
import ifcopenshell.api.root

from ifc_walls import IN, STUD_D, Opening, author_wall

WINDOW = Opening(40 * IN, 76 * IN, 36 * IN, 84 * IN)

GERMAN = {
    "stud": "Ständer",
    "king": "Ständer",
    "jack": "Ständer",
    "cripple": "Ständer",
    "bottom plate": "Schwelle",
    "top plate": "Rähm",
    "header": "Sturz",
    "sill": "Brüstungsriegel",
}
FRENCH = {
    "stud": "Montant",
    "king": "Montant",
    "jack": "Montant",
    "cripple": "Montant",
    "bottom plate": "Lisse basse",
    "top plate": "Lisse haute",
    "header": "Linteau",
    "sill": "Appui",
}


def _role_of(name: str) -> str:
    return name.rsplit(" ", 1)[0]


def _members(model: Any) -> list[Any]:
    return [e for cls in ("IfcColumn", "IfcBeam", "IfcMember") for e in model.by_type(cls)]


def xbim_house(path: Path, *, walls: int = 2, long_sill: bool = False) -> Path:
    """Xbim IRC generator style (see the module docstring); ``long_sill`` stretches the
    bottom plate of the last wall to 31.8 m."""
    author_wall(path, container="wall", stud_class="IfcColumn", walls=walls, openings=[WINDOW])
    model = ifcopenshell.open(str(path))
    empty = model.createIfcDirection(())
    for beam in model.by_type("IfcBeam"):
        axes = beam.ObjectPlacement.RelativePlacement
        axes.RefDirection = empty
        (solid,) = beam.Representation.Representations[0].Items
        profile = solid.SweptArea
        profile.XDim, profile.YDim = profile.YDim, profile.XDim
    if long_sill:
        last = model.by_type("IfcWall")[-1]
        parts = [e for rel in last.IsDecomposedBy for e in rel.RelatedObjects]
        plate = next(e for e in parts if e.Name.startswith("bottom plate"))
        (solid,) = plate.Representation.Representations[0].Items
        solid.Depth = 31.8
    model.write(str(path))
    return path


def cadwork_wall(path: Path) -> Path:
    """cadwork style: untyped IfcColumn / IfcBeam named in German, loose in the storey."""
    author_wall(
        path, container="storey", stud_class="IfcColumn", openings=[WINDOW], panels=("back",)
    )
    model = ifcopenshell.open(str(path))
    for element in _members(model):
        element.Name = f"{GERMAN[_role_of(element.Name)]} {element.Name.rsplit(' ', 1)[1]}"
        element.ObjectType = None
        element.PredefinedType = "NOTDEFINED"
    for rel in list(model.by_type("IfcRelAssociatesMaterial")):
        model.remove(rel)
    for plate in model.by_type("IfcPlate"):
        plate.Name = "Gipskartonplatte"
    model.write(str(path))
    return path


def hsbcad_wall(path: Path) -> Path:
    """hsbcad style: an IfcElementAssembly of untyped members (French names) in an IfcWall."""
    author_wall(path, container="assembly", openings=[WINDOW], panels=("back",))
    model = ifcopenshell.open(str(path))
    for rel in list(model.by_type("IfcRelDefinesByType")):
        model.remove(rel)
    for element in _members(model):
        element.Name = f"{FRENCH[_role_of(element.Name)]} {element.Name.rsplit(' ', 1)[1]}"
        element.PredefinedType = "NOTDEFINED"
    (assembly,) = model.by_type("IfcElementAssembly")
    storey = model.by_type("IfcBuildingStorey")[0]
    wall = ifcopenshell.api.root.create_entity(model, ifc_class="IfcWall", name="Mur 1")
    wall.ObjectPlacement = model.createIfcLocalPlacement(
        storey.ObjectPlacement, assembly.ObjectPlacement.RelativePlacement
    )
    for rel in list(assembly.ContainedInStructure):
        model.remove(rel)
    ifcopenshell.api.spatial.assign_container(model, products=[wall], relating_structure=storey)
    ifcopenshell.api.aggregate.assign_object(model, products=[assembly], relating_object=wall)
    model.write(str(path))
    return path


def wrong_unit_wall(path: Path) -> Path:
    """Modelled in metres, the length unit set to millimetres (every member 1000x small)."""
    author_wall(path, unit="m", openings=[WINDOW])
    model = ifcopenshell.open(str(path))
    for unit in model.by_type("IfcSIUnit"):
        if unit.UnitType == "LENGTHUNIT":
            unit.Prefix = "MILLI"
    model.write(str(path))
    return path


def nailed_wall(path: Path, nails: int = 4) -> Path:
    """An assembly whose designer modelled ``nails`` 16d end nails (3-1/2 x 0.162 in)
    down through the top plate into the first studs, aggregated into the assembly."""
    author_wall(path, container="assembly", panels=())
    model = ifcopenshell.open(str(path))
    (assembly,) = model.by_type("IfcElementAssembly")
    body = next(
        c
        for c in model.by_type("IfcGeometricRepresentationSubContext")
        if c.ContextIdentifier == "Body"
    )
    studs = sorted(
        (e for e in model.by_type("IfcMember") if e.Name.startswith("stud")),
        key=lambda e: e.ObjectPlacement.RelativePlacement.Location.Coordinates[0],
    )
    top = 8 * 12 * IN + 1.5 * IN
    length, diameter = 3.5 * IN, 0.162 * IN
    fasteners = []
    for k in range(nails):
        stud = studs[k // 2]
        x = stud.ObjectPlacement.RelativePlacement.Location.Coordinates[0]
        y = STUD_D * (0.25 if k % 2 == 0 else 0.75)
        nail = ifcopenshell.api.root.create_entity(
            model, ifc_class="IfcMechanicalFastener", name=f"16d nail {k + 1}"
        )
        nail.PredefinedType = "NAIL"
        nail.NominalLength = length
        nail.NominalDiameter = diameter
        nail.ObjectPlacement = model.createIfcLocalPlacement(
            assembly.ObjectPlacement,
            model.createIfcAxis2Placement3D(
                model.createIfcCartesianPoint((float(x), float(y), float(top))),
                model.createIfcDirection((0.0, 0.0, -1.0)),
                model.createIfcDirection((1.0, 0.0, 0.0)),
            ),
        )
        profile = model.createIfcCircleProfileDef("AREA", None, None, diameter / 2)
        solid = model.createIfcExtrudedAreaSolid(
            profile, None, model.createIfcDirection((0.0, 0.0, 1.0)), length
        )
        rep = model.createIfcShapeRepresentation(body, "Body", "SweptSolid", [solid])
        nail.Representation = model.createIfcProductDefinitionShape(None, None, [rep])
        fasteners.append(nail)
    ifcopenshell.api.aggregate.assign_object(model, products=fasteners, relating_object=assembly)
    model.write(str(path))
    return path


def ifc2x3_curved_profile(path: Path) -> Path:
    """IFC2X3, the first stud's rectangle drawn as an IfcArbitraryClosedProfileDef whose
    outer curve is an Ifc2DCompositeCurve of polylines and an IfcTrimmedCurve (as Revit
    and ArchiCAD IFC2X3 exports draw profiles); the same shape as the rectangle."""
    author_wall(path, schema="IFC2X3", panels=("back",))
    m = ifcopenshell.open(str(path))
    stud = next(e for e in m.by_type("IfcMember") if e.Name.startswith("stud"))
    (solid,) = stud.Representation.Representations[0].Items
    hx, hy = solid.SweptArea.XDim / 2, solid.SweptArea.YDim / 2
    p = [m.createIfcCartesianPoint(xy) for xy in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))]
    line = m.createIfcLine(p[2], m.createIfcVector(m.createIfcDirection((-1.0, 0.0)), 1.0))
    top = m.createIfcTrimmedCurve(
        line,
        [m.createIfcParameterValue(0.0)],
        [m.createIfcParameterValue(2 * hx)],
        True,
        "PARAMETER",
    )
    pieces = (m.createIfcPolyline(p[:3]), top, m.createIfcPolyline([p[3], p[0]]))
    segments = [m.createIfcCompositeCurveSegment("CONTINUOUS", True, c) for c in pieces]
    curve = m.create_entity("Ifc2DCompositeCurve", Segments=segments, SelfIntersect=False)
    solid.SweptArea = m.createIfcArbitraryClosedProfileDef("AREA", None, curve)
    m.write(str(path))
    return path
