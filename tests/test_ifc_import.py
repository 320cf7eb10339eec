"""IFC import: RBT_Table9 psets, relationships, task order, units, mapped items, errors."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import pytest

pytest.importorskip("ifcopenshell")
import ifcopenshell

from apprentice.bim.ifc_export import site_to_ifc, write_ifc_site
from apprentice.bim.ifc_import import (
    PSET_TABLE9,
    default_cell,
    load_ifc_site,
    orthonormal,
)
from apprentice.errors import InputError
from apprentice.scene.pose import Pose
from apprentice.site.file import load_site, site_to_mapping
from apprentice.site.model import Component, Site

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "src" / "apprentice" / "data" / "examples"
SAMPLE = REPO / "tests" / "data" / "buildingsmart" / "wall-elemented-case.ifc"
TOOL_DOWN = math.pi

needs_sample = pytest.mark.skipif(
    not SAMPLE.exists(), reason=f"buildingSMART sample not found at {SAMPLE}"
)


def small_site() -> Site:
    """Two targets joined by nails (one relation each way), materials, ordered 1, 2."""
    a = Pose(1.0, 0.0, 0.9, 0.0, TOOL_DOWN, 0.0)
    b = Pose(1.5, 0.0, 0.9, 0.0, TOOL_DOWN, 0.0)
    comps = [
        Component("plate-a", "workpiece", (a,), layer="target", type="stud-2x4", order=1),
        Component(
            "stud-b",
            "workpiece",
            (b.translated_local(0, 0, -0.15), b),
            layer="target",
            type="stud-2x4",
            order=2,
            connection=("nailing",),
        ),
        Component(
            "stock-1",
            "workpiece",
            (Pose(-1, 0, 0.5, 0, TOOL_DOWN, 0),),
            layer="material",
            type="stud-2x4",
        ),
        Component(
            "stock-2",
            "workpiece",
            (Pose(-1, 0.2, 0.5, 0, TOOL_DOWN, 0),),
            layer="material",
            type="stud-2x4",
        ),
    ]
    for k in range(3):
        comps.append(
            Component(
                f"nail-{k + 1}",
                "connection",
                (Pose(1.5, 0.01 * k, 0.9, 0.0, TOOL_DOWN, 0.0),),
                parent="stud-b",
                method="nailing",
                attributes=MappingProxyType({"joins": "plate-a"}),
            )
        )
    return Site("small", tuple(comps), default_cell())


def _element(model: Any, name: str) -> Any:
    return next(e for e in model.by_type("IfcElement") if e.Name == name)


def _prop(model: Any, element: Any, name: str) -> Any:
    for rel in element.IsDefinedBy:
        pset = rel.RelatingPropertyDefinition
        if pset.Name == PSET_TABLE9:
            for prop in pset.HasProperties:
                if prop.Name == name:
                    return prop
    raise KeyError(name)


def _remove_prop(model: Any, element: Any, name: str) -> None:
    for rel in element.IsDefinedBy:
        pset = rel.RelatingPropertyDefinition
        if pset.Name == PSET_TABLE9:
            pset.HasProperties = [p for p in pset.HasProperties if p.Name != name]


def _label(entity: Any) -> str:
    return f"#{entity.id()} ({entity.GlobalId})"


# --------------------------------------------------------------------------- basics
def test_load_site_dispatches_ifc(tmp_path: Path) -> None:
    site = small_site()
    path = write_ifc_site(site, tmp_path / "small.ifc")
    back = load_site(path)  # site_file.load_site -> ifc_import.load_ifc_site
    assert site_to_mapping(back) == site_to_mapping(site)
    assert back.source == str(path)


def test_parent_from_realizing_elements_without_pset(tmp_path: Path) -> None:
    model = site_to_ifc(small_site())
    rels = model.by_type("IfcRelConnectsWithRealizingElements")
    assert len(rels) == 1 and rels[0].RelatingElement.Name == "stud-b"
    for k in range(3):
        _remove_prop(model, _element(model, f"nail-{k + 1}"), "Parents")
    # the later-installed element of the pair is the parent, whichever is "relating"
    rels[0].RelatingElement, rels[0].RelatedElement = (
        rels[0].RelatedElement,
        rels[0].RelatingElement,
    )
    model.write(str(tmp_path / "rel.ifc"))
    site = load_ifc_site(tmp_path / "rel.ifc")
    assert {c.parent for c in site.components if c.family == "connection"} == {"stud-b"}


def test_fastener_without_pset_is_read_from_its_class(tmp_path: Path) -> None:
    model = site_to_ifc(small_site())
    nail = _element(model, "nail-1")
    for rel in list(nail.IsDefinedBy):  # one relation per element in exported files
        model.remove(rel)
    model.write(str(tmp_path / "nopset.ifc"))
    site = load_ifc_site(tmp_path / "nopset.ifc")
    nail_1 = site.component("nail-1")
    assert nail_1.family == "connection" and nail_1.method == "nailing"  # PredefinedType NAIL
    assert nail_1.parent == "stud-b"  # via IfcRelConnectsWithRealizingElements


def test_order_from_task_sequence(tmp_path: Path) -> None:
    model = site_to_ifc(small_site())
    for name in ("plate-a", "stud-b"):
        _remove_prop(model, _element(model, name), "Order")
    model.write(str(tmp_path / "tasks.ifc"))
    site = load_ifc_site(tmp_path / "tasks.ifc")
    assert [(c.name, c.order) for c in site.targets] == [("plate-a", 1), ("stud-b", 2)]


def test_task_sequence_wins_over_contradicting_pset_order(tmp_path: Path) -> None:
    model = site_to_ifc(small_site())
    _prop(model, _element(model, "plate-a"), "Order").NominalValue = model.createIfcInteger(7)
    model.write(str(tmp_path / "contra.ifc"))
    site = load_ifc_site(tmp_path / "contra.ifc")
    assert [(c.name, c.order) for c in site.targets] == [("plate-a", 1), ("stud-b", 2)]


def test_pset_order_kept_when_consistent_with_sequence(tmp_path: Path) -> None:
    base = small_site()
    comps = [
        Component(
            c.name,
            c.family,
            c.poses,
            layer=c.layer,
            type=c.type,
            order=(10 if c.name == "plate-a" else 30) if c.is_target else c.order,
            parent=c.parent,
            method=c.method,
            connection=c.connection,
            attributes=c.attributes,
        )
        for c in base.components
    ]
    site = Site("gaps", tuple(comps), base.cell)
    back = load_ifc_site(write_ifc_site(site, tmp_path / "gaps.ifc"))
    assert [c.order for c in back.targets] == [10, 30]


def test_task_cycle_is_an_error(tmp_path: Path) -> None:
    model = site_to_ifc(small_site())
    a, b = model.by_type("IfcTask")
    model.createIfcRelSequence(
        ifcopenshell.guid.new(), None, None, None, b, a, None, "FINISH_START", None
    )
    model.write(str(tmp_path / "cycle.ifc"))
    with pytest.raises(InputError) as info:
        load_ifc_site(tmp_path / "cycle.ifc")
    assert info.value.field == "IfcRelSequence"


def test_site_pset_round_trips_cell_and_simulation(tmp_path: Path) -> None:
    site = load_site(EXAMPLES / "timber.yaml") if (EXAMPLES / "timber.yaml").exists() else None
    if site is None:
        pytest.skip("examples/timber.yaml not shipped yet")
    back = load_ifc_site(write_ifc_site(site, tmp_path / "t.ifc"))
    assert back.cell == site.cell
    assert back.tolerance == site.tolerance and back.units == site.units
    assert back.simulation == site.simulation and back.name == site.name


def test_without_site_pset_the_default_cell_is_used(tmp_path: Path) -> None:
    model = site_to_ifc(small_site())
    project = model.by_type("IfcProject")[0]
    for rel in list(project.IsDefinedBy):
        model.remove(rel)
    model.write(str(tmp_path / "nocell.ifc"))
    site = load_ifc_site(tmp_path / "nocell.ifc")
    assert [d.name for d in site.cell] == ["handling-arm", "tool-arm", "cnc"]


def test_flat_and_comma_separated_values(tmp_path: Path) -> None:
    model = site_to_ifc(small_site())
    stud = _element(model, "stud-b")
    _prop(model, stud, "Connection").NominalValue = model.createIfcText("nailing")
    _prop(model, stud, "Pose").NominalValue = model.createIfcText("[1.5, 0, 0.9, 0, 3.14, 0]")
    model.write(str(tmp_path / "flat.ifc"))
    site = load_ifc_site(tmp_path / "flat.ifc")
    assert site.component("stud-b").connection == ("nailing",)
    assert site.component("stud-b").poses == (Pose(1.5, 0.0, 0.9, 0.0, 3.14, 0.0),)


# --------------------------------------------------------------------------- geometry
def test_orthonormal_drops_scale_and_mirroring() -> None:
    m = np.array([[0.0, 1.0, 0.0], [1.26, 0.0, 0.0], [0.0, 0.0, 1.0]])  # x scaled, y mirrored
    r = orthonormal(m)
    assert np.allclose(r.T @ r, np.eye(3)) and math.isclose(np.linalg.det(r), 1.0)
    assert np.allclose(r[:, 0], [0, 1, 0]) and np.allclose(r[:, 2], [0, 0, 1])


@needs_sample
def test_mapped_items_become_workpieces_in_metres(tmp_path: Path) -> None:
    """The plain sample with RBT_Table9 added to the stud and track occurrences."""
    model = ifcopenshell.open(str(SAMPLE))
    studs, tracks = model.by_id(133), model.by_id(130)

    def add_pset(element: Any, values: dict[str, str]) -> None:
        props = [
            model.createIfcPropertySingleValue(k, None, model.createIfcText(v), None)
            for k, v in values.items()
        ]
        pset = model.createIfcPropertySet(ifcopenshell.guid.new(), None, PSET_TABLE9, None, props)
        model.createIfcRelDefinesByProperties(
            ifcopenshell.guid.new(), None, None, None, [element], pset
        )

    add_pset(tracks, {"Family": "workpiece", "Layer": "target", "Type": "2x4"})
    add_pset(studs, {"Family": "workpiece", "Layer": "material", "Type": "2x4"})
    model.write(str(tmp_path / "rbt.ifc"))
    site = load_ifc_site(tmp_path / "rbt.ifc")
    assert len(site.targets) == 12 and len(site.materials) == 20
    assert site.units.length == "in"
    first = site.component("Studs-1")  # mapped item #238: origin (0.75, 1.5, -1.75) in
    assert first.pose.position == pytest.approx((48.75 * 0.0254, 50.25 * 0.0254, 1.5 * 0.0254))
    r = np.array(first.pose.rotation())
    assert np.allclose(r.T @ r, np.eye(3)) and math.isclose(np.linalg.det(r), 1.0, abs_tol=1e-12)
    assert np.allclose(r[:, 0], [0, 0, 1])  # Axis1 (the stud's length) is world up
    for c in site.components:
        x, y, z = c.pose.position
        assert 1.2 < x < 4.9 and 1.2 < y < 1.34 and -0.01 < z < 3.06  # metres, inside the wall


@needs_sample
def test_pose_per_mapped_item(tmp_path: Path) -> None:
    model = ifcopenshell.open(str(SAMPLE))
    tracks = model.by_id(130)
    poses = [[[0.1 * k, 0, 0, 0, 0, 0]] for k in range(12)]

    def add(values: dict[str, str], element: Any) -> None:
        props = [
            model.createIfcPropertySingleValue(k, None, model.createIfcText(v), None)
            for k, v in values.items()
        ]
        pset = model.createIfcPropertySet(ifcopenshell.guid.new(), None, PSET_TABLE9, None, props)
        model.createIfcRelDefinesByProperties(
            ifcopenshell.guid.new(), None, None, None, [element], pset
        )

    add({"Family": "workpiece", "Type": "t", "Pose": json.dumps(poses)}, tracks)
    add({"Family": "workpiece", "Type": "t", "Layer": "material"}, model.by_id(133))
    model.write(str(tmp_path / "items.ifc"))
    site = load_ifc_site(tmp_path / "items.ifc")
    assert [c.pose.x for c in site.targets] == pytest.approx([0.1 * k for k in range(12)])

    model2 = ifcopenshell.open(str(tmp_path / "items.ifc"))
    for rel in model2.by_type("IfcRelDefinesByProperties"):
        for p in rel.RelatingPropertyDefinition.HasProperties:
            if p.Name == "Pose":
                p.NominalValue = model2.createIfcText(json.dumps(poses[:3]))
    model2.write(str(tmp_path / "items-bad.ifc"))
    with pytest.raises(InputError) as info:
        load_ifc_site(tmp_path / "items-bad.ifc")
    assert info.value.field == "RBT_Table9.Pose" and "12 mapped items" in str(info.value)
    assert info.value.component == "#130 (3E4igxyD1F5w4vj3LTAREz)"


# --------------------------------------------------------------------------- bad IFC
def _bad(tmp_path: Path, mutate: Any, name: str) -> tuple[Path, Any]:
    model = site_to_ifc(small_site())
    entity = mutate(model)
    path = tmp_path / f"{name}.ifc"
    model.write(str(path))
    return path, entity


def test_unsupported_schema(tmp_path: Path) -> None:
    from apprentice.bim.ifc_file import NEAREST_SCHEMAS
    from apprentice.bim.ifc_import import open_ifc

    model = ifcopenshell.file(schema="IFC2X3")
    model.createIfcProject(ifcopenshell.guid.new())
    model.write(str(tmp_path / "old.ifc"))
    text = (tmp_path / "old.ifc").read_text(encoding="utf-8").replace("'IFC2X3'", "'IFC1_5'")
    (tmp_path / "older.ifc").write_text(text, encoding="utf-8")
    with pytest.raises(InputError) as info:
        load_ifc_site(tmp_path / "older.ifc")
    assert info.value.field == "FILE_SCHEMA" and "IFC1_5" in str(info.value)
    assert set(info.value.valid or ()) == {
        "IFC2X3",
        "IFC4",
        "IFC4X3",
        *NEAREST_SCHEMAS,
    }
    # IFC2x2 is near enough: read as IFC2X3 (then migrated), said in one line each
    (tmp_path / "ifc2x2.ifc").write_text(text.replace("'IFC1_5'", "'IFC2X2_FINAL'"))
    notes: list[str] = []
    model = open_ifc(tmp_path / "ifc2x2.ifc", notes)
    assert model.schema_identifier.upper().startswith("IFC4")
    assert "IFC2X2_FINAL (a pre-release or older schema) read as IFC2X3" in notes[0]


def test_ifc2x3_is_migrated_in_memory_and_said_so(tmp_path: Path) -> None:
    from apprentice.bim.ifc_import import open_ifc

    model = ifcopenshell.file(schema="IFC2X3")
    model.createIfcProject(ifcopenshell.guid.new(), Name="old project")
    model.write(str(tmp_path / "old.ifc"))
    notes: list[str] = []
    migrated = open_ifc(tmp_path / "old.ifc", notes)
    assert migrated.schema_identifier.upper().startswith("IFC4")
    assert migrated.by_type("IfcProject")[0].Name == "old project"
    assert notes == [f"{tmp_path / 'old.ifc'}: IFC2X3 file, migrated to IFC4 in memory"]


def test_missing_placement(tmp_path: Path) -> None:
    def mutate(model: Any) -> Any:
        element = _element(model, "stud-b")
        element.ObjectPlacement = None
        return element

    path, element = _bad(tmp_path, mutate, "placement")
    with pytest.raises(InputError) as info:
        load_ifc_site(path)
    assert info.value.component == _label(element)
    assert info.value.field == "ObjectPlacement"


def test_unknown_family(tmp_path: Path) -> None:
    def mutate(model: Any) -> Any:
        element = _element(model, "nail-2")
        _prop(model, element, "Family").NominalValue = model.createIfcLabel("fastener")
        return element

    path, element = _bad(tmp_path, mutate, "family")
    with pytest.raises(InputError) as info:
        load_ifc_site(path)
    assert info.value.component == _label(element)
    assert info.value.field == "RBT_Table9.Family"
    assert "workpiece" in (info.value.valid or ())


def test_dangling_parent(tmp_path: Path) -> None:
    def mutate(model: Any) -> Any:
        for rel in model.by_type("IfcRelConnectsWithRealizingElements"):
            model.remove(rel)
        element = _element(model, "nail-3")
        _prop(model, element, "Parents").NominalValue = model.createIfcText("panel-9")
        return element

    path, element = _bad(tmp_path, mutate, "parent")
    with pytest.raises(InputError) as info:
        load_ifc_site(path)
    assert info.value.component == _label(element)
    assert info.value.field == "RBT_Table9.Parents" and "panel-9" in str(info.value)


def test_unknown_method(tmp_path: Path) -> None:
    def mutate(model: Any) -> Any:
        element = _element(model, "nail-1")
        _prop(model, element, "Methods").NominalValue = model.createIfcText("welding")
        return element

    path, element = _bad(tmp_path, mutate, "method")
    with pytest.raises(InputError) as info:
        load_ifc_site(path)
    assert info.value.component == _label(element) and info.value.field == "RBT_Table9.Methods"


def test_bad_pose_json(tmp_path: Path) -> None:
    def mutate(model: Any) -> Any:
        element = _element(model, "plate-a")
        _prop(model, element, "Pose").NominalValue = model.createIfcText("[[1, 2, 3]")
        return element

    path, element = _bad(tmp_path, mutate, "pose")
    with pytest.raises(InputError) as info:
        load_ifc_site(path)
    assert info.value.component == _label(element) and info.value.field == "RBT_Table9.Pose"


def test_cross_reference_errors_name_the_entity(tmp_path: Path) -> None:
    def mutate(model: Any) -> Any:  # a connection the parent does not list
        element = _element(model, "stud-b")
        _prop(model, element, "Connection").NominalValue = model.createIfcText("[]")
        return _element(model, "nail-1")

    path, element = _bad(tmp_path, mutate, "xref")
    with pytest.raises(InputError) as info:
        load_ifc_site(path)
    assert info.value.component == _label(element)


def test_not_a_file_and_not_ifc(tmp_path: Path) -> None:
    with pytest.raises(InputError):
        load_ifc_site(tmp_path / "missing.ifc")
    (tmp_path / "junk.ifc").write_text("ISO-10303-21;\nHEADER;\nFILE_SCHEMA(('IFC4'));\n garbage")
    with pytest.raises(InputError):
        load_ifc_site(tmp_path / "junk.ifc")


@needs_sample
def test_plain_ifc_is_not_robot_ready() -> None:
    with pytest.raises(InputError) as info:
        load_ifc_site(SAMPLE)
    assert "bim frame" in str(info.value)


# --------------------------------------------------------------------------- CLI
def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "apprentice.cli", *args],
        capture_output=True,
        text=True,
        check=False,
    )


def test_cli_bad_ifc_exits_2_naming_entity_and_field(tmp_path: Path) -> None:
    def mutate(model: Any) -> Any:
        element = _element(model, "stud-b")
        element.ObjectPlacement = None
        return element

    path, element = _bad(tmp_path, mutate, "cli-placement")
    for command in (
        ["bim", "import", str(path), "--out", str(tmp_path / "x.yaml")],
        ["bim", "validate", str(path)],
    ):
        result = _cli(*command)
        assert result.returncode == 2, result.stderr
        assert f"#{element.id()}" in result.stderr and element.GlobalId in result.stderr
        assert "ObjectPlacement" in result.stderr
    assert not (tmp_path / "x.yaml").exists()


def test_cli_import_export_validate(tmp_path: Path) -> None:
    site_path = tmp_path / "small.yaml"
    from apprentice.site.file import write_site

    write_site(small_site(), site_path)
    assert _cli("bim", "export", str(site_path), "--out", str(tmp_path / "s.ifc")).returncode == 0
    result = _cli("bim", "validate", str(tmp_path / "s.ifc"), "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["valid"] and report["schema_errors"] == [] and report["targets"] == 2
    assert (
        _cli(
            "bim", "import", str(tmp_path / "s.ifc"), "--out", str(tmp_path / "back.yaml")
        ).returncode
        == 0
    )
    assert (tmp_path / "back.yaml").read_text() == site_path.read_text()
    bad = _cli("bim", "export", str(site_path), "--out", str(tmp_path / "s.txt"))
    assert bad.returncode == 2 and ".txt" in bad.stderr
