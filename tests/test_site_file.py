"""Site files: the shipped examples, round trips and one test per malformed case."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import sys
import types
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from apprentice.errors import InputError
from apprentice.primitives import Method, Primitive, default_registry
from apprentice.scene.pose import Pose
from apprentice.site.file import (
    load_site,
    site_from_mapping,
    site_to_mapping,
    validate_site,
    write_site,
)
from apprentice.site.model import Component, Device, Site, Units

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SITES = ("sheathing", "drywall", "timber", "wooden_frame")
PI = math.pi
DOWN = [0.0, PI, 0.0]  # roll, pitch, yaw of a tool pointing down


def example(name: str) -> Site:
    return load_site(EXAMPLES / f"{name}.yaml")


# --------------------------------------------------------------------------- examples
def test_examples_symlink_points_into_the_package() -> None:
    assert (EXAMPLES / "sheathing.yaml").is_file()
    assert EXAMPLES.resolve() == (EXAMPLES.parent / "src/apprentice/data/examples").resolve()
    for name in ("teacher-case-studies.yaml", "teacher-wooden-frame.yaml", "README.md"):
        assert (EXAMPLES / name).is_file()


@pytest.mark.parametrize("name", SITES)
def test_example_loads_in_metres(name: str) -> None:
    site = example(name)
    assert site.units == Units("m", "rad")
    assert site.source == str(EXAMPLES / f"{name}.yaml")
    assert site.targets and site.materials


def methods_of(site: Site, target: str) -> list[str]:
    return [c.method or "" for c in site.instances_of(target)]


def test_sheathing_counts() -> None:
    site = example("sheathing")
    assert site.name == "Exterior wall sheathing"
    assert [d.name for d in site.cell] == ["handling-arm", "tool-arm", "cnc"]
    (panel,) = site.targets
    assert panel.type == "osb-sheathing" and panel.connection == ("nailing",)
    assert len(panel.poses) == 3
    assert methods_of(site, panel.name) == ["nailing"] * 4
    (material,) = site.materials
    assert material.type == panel.type and len(material.poses) == 2
    assert all(len(c.poses) == 1 for c in site.instances_of(panel.name))


def test_drywall_counts() -> None:
    site = example("drywall")
    (board,) = site.targets
    assert board.type == "gypsum-board" and board.connection == ("screwing",)
    assert methods_of(site, board.name) == ["screwing"] * 4
    assert len(site.materials) == 1


def test_timber_counts() -> None:
    site = example("timber")
    (stud,) = site.targets
    assert stud.type == "stud-2x4"
    assert stud.processing_m == ("cutting", "drilling")
    assert stud.connection == ("screwing",)
    found = methods_of(site, stud.name)
    assert (found.count("cutting"), found.count("drilling"), found.count("screwing")) == (1, 4, 4)
    families = {c.method: c.family for c in site.instances_of(stud.name)}
    assert families == {"cutting": "processing", "drilling": "processing", "screwing": "connection"}
    assert "four" in (EXAMPLES / "timber.yaml").read_text().lower()


def test_wooden_frame_counts() -> None:
    site = example("wooden_frame")
    assert site.name == "Wooden frame"
    (robot,) = site.cell
    assert robot.name == "kr120"
    assert robot.primitives == ("Reach", "Grasp", "Release", "Withdraw", "Nail")
    assert robot.end_effectors == ("vacuum-gripper", "nail-gun")
    assert [t.order for t in site.targets] == [1, 2, 3, 4, 5]
    assert [len(site.instances_of(t.name, "nailing")) for t in site.targets] == [0, 0, 8, 8, 8]
    assert [t.connection for t in site.targets] == [(), ()] + [("nailing",)] * 3
    assert len(site.materials) == 5
    assert {c.type for c in site.components if c.family == "workpiece"} == {"stud-2x4"}
    # "four on each side": four nails over each of the two base studs
    base_y = [t.pose.y for t in site.targets[:2]]
    for top in site.targets[2:]:
        for y in base_y:
            near = [n for n in site.instances_of(top.name) if abs(n.pose.y - y) < 0.0445]
            assert len(near) == 4


def executing_device(site: Site, component_name: str) -> Device:
    component = site.component(component_name)
    if component.family == "workpiece":
        return site.devices_with("Grasp")[0]
    method = default_registry().method(component.method or "")
    needed = ("Reach", *method.motions, "Withdraw")
    return next(d for d in site.cell if all(p in d.primitives for p in needed))


def executed_poses(site: Site, component: Component) -> list[Pose]:
    """Where the device goes: material-preparation indicators are given on the
    installed target and carried onto the material (held at its grip pose)."""
    if component.family != "processing":
        return list(component.poses)
    method = default_registry().method(component.method or "")
    if method.operation != "material_processing":
        return list(component.poses)
    target = site.component(component.parent or "")
    material = next(m for m in site.materials if m.type == target.type)
    return [material.pose.compose(p.relative_to(target.pose)) for p in component.poses]


@pytest.mark.parametrize("name", SITES)
def test_every_pose_is_reachable(name: str) -> None:
    site = example(name)
    for component in site.components:
        device = executing_device(site, component.name)
        for index, pose in enumerate(executed_poses(site, component)):
            where = f"{component.name} pose[{index}] by {device.name}"
            assert pose.distance_to(device.base) <= 2.5, where
            assert pose.z >= 0.2, where
        for pose in component.poses:
            assert (pose.roll, pose.pitch) == (0.0, PI), component.name  # tool down


@pytest.mark.parametrize("name", SITES)
def test_pose_sequences_approach_from_above(name: str) -> None:
    site = example(name)
    for component in site.components:
        if component.family != "workpiece":
            continue
        assert len(component.poses) == (3 if component.is_target else 2)
        heights = [p.z for p in component.poses]
        assert heights == sorted(heights, reverse=True)
        assert all(p.position[:2] == component.pose.position[:2] for p in component.poses)


def test_timber_holes_line_up_with_screws_and_lie_on_the_stock() -> None:
    site = example("timber")
    (stud,) = site.targets
    assert len(site.materials) == 1
    holes = site.instances_of(stud.name, "drilling")
    screws = site.instances_of(stud.name, "screwing")
    for hole, screw in zip(holes, screws, strict=True):
        assert hole.pose.position == screw.pose.position
    # on the rack the stock lies along y at x = -0.2, from y = 0.6 to 3.05, top z = 0.538
    for instance in site.instances_of(stud.name):
        if instance.family != "processing":
            continue
        (on_rack,) = executed_poses(site, instance)
        assert abs(on_rack.x + 0.2) <= 0.0445 + 1e-9, instance.name
        assert 0.6 <= on_rack.y <= 3.05, instance.name
        assert on_rack.z == pytest.approx(0.538, abs=1e-9), instance.name
    (cut,) = site.instances_of(stud.name, "cutting")
    assert executed_poses(site, cut)[0].y == pytest.approx(3.0, abs=1e-9)  # a 50 mm offcut


# --------------------------------------------------------------------------- round trips
def assert_same_site(a: Site, b: Site) -> None:
    assert (a.name, a.units) == (b.name, b.units)
    assert a.tolerance.position == pytest.approx(b.tolerance.position, abs=1e-9)
    assert a.tolerance.orientation == pytest.approx(b.tolerance.orientation, abs=1e-9)
    assert dict(a.method_tolerances).keys() == dict(b.method_tolerances).keys()
    for ca, cb in zip(a.components, b.components, strict=True):
        assert (ca.name, ca.family, ca.layer, ca.type, ca.order) == (
            cb.name,
            cb.family,
            cb.layer,
            cb.type,
            cb.order,
        )
        assert (ca.parent, ca.method, ca.connection, ca.processing_m, ca.processing_t) == (
            cb.parent,
            cb.method,
            cb.connection,
            cb.processing_m,
            cb.processing_t,
        )
        assert dict(ca.attributes) == dict(cb.attributes)
        assert len(ca.poses) == len(cb.poses)
        for pa, pb in zip(ca.poses, cb.poses, strict=True):
            assert pa.as_tuple() == pytest.approx(pb.as_tuple(), abs=1e-9)
    for da, db in zip(a.cell, b.cell, strict=True):
        assert (da.name, da.kind, da.primitives, da.end_effectors, da.model) == (
            db.name,
            db.kind,
            db.primitives,
            db.end_effectors,
            db.model,
        )
        for pa, pb in ((da.base, db.base), (da.tcp_offset, db.tcp_offset)):
            assert pa.as_tuple() == pytest.approx(pb.as_tuple(), abs=1e-9)
        assert (da.home is None) == (db.home is None)
        if da.home is not None and db.home is not None:
            assert da.home.as_tuple() == pytest.approx(db.home.as_tuple(), abs=1e-9)
        assert da.reach == pytest.approx(db.reach, abs=1e-9)
        assert da.withdraw_distance == pytest.approx(db.withdraw_distance, abs=1e-9)
    assert len(a.simulation.faults) == len(b.simulation.faults)
    assert a.simulation.seed == b.simulation.seed


@pytest.mark.parametrize("name", SITES)
@pytest.mark.parametrize("units", [None, Units("mm", "deg"), Units("in", "deg"), Units("cm")])
@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_round_trip(name: str, units: Units | None, suffix: str, tmp_path: Path) -> None:
    site = example(name)
    path = tmp_path / f"{name}{suffix}"
    write_site(site, path, units=units)
    again = load_site(path)
    assert again.units == (units or site.units)
    assert_same_site(site, dataclasses.replace(again, units=site.units))
    # and once more through the written units: dump -> load -> dump is stable
    path2 = tmp_path / f"again{suffix}"
    write_site(load_site(path), path2)
    assert_same_site(load_site(path), load_site(path2))
    if units is None:  # metres and radians are written exactly
        assert path2.read_text() == path.read_text()


def test_units_are_converted_on_load(tmp_path: Path) -> None:
    site = example("sheathing")
    data = site_to_mapping(site, units=Units("mm", "deg"))
    assert data["units"] == {"length": "mm", "angle": "deg"}
    panel = next(c for c in data["components"] if c["name"] == "panel-1")
    assert panel["pose"][-1] == [1500.0, 0.0, 900.0, 0.0, 180.0, 0.0]
    arm = data["cell"][0]
    assert arm["reach"] == 2700.0
    back = site_from_mapping(data, source="mm.yaml")
    assert back.component("panel-1").pose.z == pytest.approx(0.9, abs=1e-12)
    assert back.component("panel-1").pose.pitch == pytest.approx(PI, abs=1e-12)
    assert back.cell[0].reach == pytest.approx(2.7, abs=1e-12)


def test_written_yaml_is_tidy(tmp_path: Path) -> None:
    path = tmp_path / "out.yaml"
    write_site(example("sheathing"), path)
    text = path.read_text()
    assert "units: {length: m, angle: rad}" in text
    assert "    pose:\n      - [1.5, 0.0, 1.05, 0.0, 3.141592653589793, 0.0]" in text
    assert "processing_m" not in text  # empty lists are left out
    assert "withdraw_distance" not in text  # default 0.1 m
    json_path = tmp_path / "out.json"
    write_site(example("sheathing"), json_path)
    assert json.loads(json_path.read_text()) == site_to_mapping(example("sheathing"))


def test_mapping_round_trip_keeps_optional_sections() -> None:
    data = small_site()
    data["tolerance"] = {
        "position": 0.02,
        "orientation": 0.01,
        "methods": {"nailing": {"position": 0.005}},
    }
    data["simulation"] = {
        "faults": [{"primitive": "Grasp", "workpiece": "panel-1", "times": 2, "offset": 0.05}],
        "noise": {"position": 0.001, "orientation": 0.002},
        "seed": 7,
    }
    data["components"][0]["attributes"] = {"ifc_guid": "2O2Fr$t4X7Zf8NOew3FLOH"}
    site = site_from_mapping(data, source="s.yaml")
    assert site.tolerance_for("nailing").position == pytest.approx(0.005)
    assert site.tolerance_for("nailing").orientation == pytest.approx(0.01)  # inherited
    assert site.simulation.faults[0].times == 2 and site.simulation.seed == 7
    assert site.simulation.noise.orientation == pytest.approx(0.002)
    out = site_to_mapping(site)
    assert out["tolerance"]["methods"]["nailing"] == {"position": 0.005, "orientation": 0.01}
    assert out["simulation"]["faults"] == [
        {"primitive": "Grasp", "workpiece": "panel-1", "times": 2, "offset": 0.05}
    ]
    assert site_to_mapping(site_from_mapping(out, source="s.yaml")) == out


# --------------------------------------------------------------------------- malformed files
def pose(x: float, y: float, z: float) -> list[float]:
    return [x, y, z, *DOWN]


def small_site() -> dict[str, Any]:
    return {
        "name": "small",
        "units": {"length": "m", "angle": "rad"},
        "cell": [
            {
                "name": "handling-arm",
                "kind": "arm",
                "primitives": ["Reach", "Grasp", "Release", "Withdraw"],
            },
            {"name": "tool-arm", "kind": "arm", "primitives": ["Reach", "Withdraw", "Nail"]},
        ],
        "components": [
            {
                "name": "panel-1",
                "family": "workpiece",
                "layer": "target",
                "type": "osb",
                "order": 1,
                "connection": ["nailing"],
                "pose": [pose(1.5, 0, 1.05), pose(1.5, 0, 0.9)],
            },
            {
                "name": "stack-1",
                "family": "workpiece",
                "layer": "material",
                "type": "osb",
                "pose": [pose(0, 1.5, 0.4)],
            },
            {
                "name": "nail-1",
                "family": "connection",
                "parent": "panel-1",
                "method": "nailing",
                "pose": [pose(1.0, 0.5, 0.9)],
            },
        ],
    }


def write(tmp_path: Path, data: object, name: str = "site.yaml") -> Path:
    path = tmp_path / name
    if name.endswith(".json"):
        path.write_text(json.dumps(data))
    else:
        path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def load_error(tmp_path: Path, data: object, name: str = "site.yaml") -> tuple[InputError, Path]:
    path = write(tmp_path, data, name)
    with pytest.raises(InputError) as info:
        load_site(path)
    return info.value, path


def check(
    err: InputError, path: Path, component: str | None, field: str | None, *words: str
) -> None:
    assert err.file == str(path)
    assert err.component == component
    assert err.field == field
    text = str(err)
    assert text.startswith(f"{path}: ")
    if component is not None:
        assert f"component {component}: " in text
    if field is not None:
        assert f"{field}: " in text
    for word in words:
        assert word in text, text


def component(data: dict[str, Any], name: str) -> dict[str, Any]:
    found: dict[str, Any] = next(c for c in data["components"] if c["name"] == name)
    return found


def test_small_site_is_valid(tmp_path: Path) -> None:
    site = load_site(write(tmp_path, small_site()))
    assert [c.name for c in site.components] == ["panel-1", "stack-1", "nail-1"]
    before = sorted(p.name for p in tmp_path.iterdir())
    data = small_site()
    component(data, "nail-1")["parent"] = "panel-9"
    with pytest.raises(InputError):
        load_site(write(tmp_path, data, "bad.yaml"))
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([*before, "bad.yaml"])


def test_parent_does_not_exist(tmp_path: Path) -> None:
    data = small_site()
    component(data, "nail-1")["parent"] = "panel-9"
    err, path = load_error(tmp_path, data)
    check(err, path, "nail-1", "parent", "'panel-9' does not exist")
    assert str(err).startswith(f"{path}: component nail-1: parent: 'panel-9' does not exist")
    assert err.valid == ("panel-1",)


def test_missing_parent(tmp_path: Path) -> None:
    data = small_site()
    del component(data, "nail-1")["parent"]
    err, path = load_error(tmp_path, data)
    check(err, path, "nail-1", "parent", "needs a parent")


def test_missing_method(tmp_path: Path) -> None:
    data = small_site()
    del component(data, "nail-1")["method"]
    err, path = load_error(tmp_path, data)
    check(err, path, "nail-1", "method", "needs a method")


def test_parent_is_not_a_target(tmp_path: Path) -> None:
    data = small_site()
    component(data, "nail-1")["parent"] = "stack-1"
    err, path = load_error(tmp_path, data)
    check(err, path, "nail-1", "parent", "'stack-1' is a material workpiece, not a target")


def test_unknown_method(tmp_path: Path) -> None:
    data = small_site()
    component(data, "nail-1")["method"] = "rivetting"
    err, path = load_error(tmp_path, data)
    check(err, path, "nail-1", "method", "'rivetting' is not a registered method", "'nailing'")
    assert err.valid is not None and "screwing" in err.valid


def test_method_of_the_wrong_operation(tmp_path: Path) -> None:
    data = small_site()
    component(data, "nail-1")["method"] = "cutting"
    err, path = load_error(tmp_path, data)
    check(err, path, "nail-1", "method", "material_processing method")
    assert err.valid == ("caulking", "nailing", "screwing")


def test_parent_does_not_list_the_method(tmp_path: Path) -> None:
    data = small_site()
    component(data, "panel-1")["connection"] = []
    err, path = load_error(tmp_path, data)
    check(err, path, "nail-1", "method", "does not list 'nailing' in its connection")


def test_listed_method_without_instances(tmp_path: Path) -> None:
    data = small_site()
    component(data, "panel-1")["connection"] = ["nailing", "screwing"]
    err, path = load_error(tmp_path, data)
    check(err, path, "panel-1", "connection", "'screwing'", "no connection component")


def test_listed_method_in_the_wrong_field(tmp_path: Path) -> None:
    data = small_site()
    component(data, "panel-1")["processing_m"] = ["nailing"]
    err, path = load_error(tmp_path, data)
    check(err, path, "panel-1", "processing_m", "'nailing' is a connection method")


def test_listed_method_not_registered(tmp_path: Path) -> None:
    data = small_site()
    component(data, "panel-1")["processing_t"] = ["polishing"]
    err, path = load_error(tmp_path, data)
    check(err, path, "panel-1", "processing_t", "'polishing' is not a registered method")
    assert err.valid == ("painting",)


@pytest.mark.parametrize(
    ("poses", "field", "words"),
    [
        ([pose(1, 0, 1), [1, 2, 3, 4, 5]], "pose[1]", "got 5 values"),
        ([[1, 2, 3, 4, 5, 6, 7]], "pose[0]", "got 7 values"),
        ([1, 2, 3, 4, 5], "pose", "got 5 values"),
        ([pose(1, 0, 1), 5], "pose[1]", "expected a pose"),
        ([[1, 2, "three", 4, 5, 6]], "pose[0]", "value 2 (z)"),
        ([[1, 2, True, 4, 5, 6]], "pose[0]", "boolean"),
        ([], "pose", "at least one pose"),
        ("up", "pose", "expected a list of poses"),
    ],
)
def test_bad_pose(tmp_path: Path, poses: object, field: str, words: str) -> None:
    data = small_site()
    component(data, "nail-1")["pose"] = poses
    err, path = load_error(tmp_path, data)
    check(err, path, "nail-1", field, words)


def test_non_finite_pose_in_json(tmp_path: Path) -> None:
    path = tmp_path / "site.json"
    text = json.dumps(small_site()).replace("3.141592653589793", "NaN", 1)
    path.write_text(text)
    with pytest.raises(InputError) as info:
        load_site(path)
    assert info.value.field is not None and info.value.field.startswith("pose[")
    assert "finite" in str(info.value)


def test_single_flat_pose_is_one_pose(tmp_path: Path) -> None:
    data = small_site()
    component(data, "nail-1")["pose"] = pose(1.0, 0.5, 0.9)
    site = load_site(write(tmp_path, data))
    assert len(site.component("nail-1").poses) == 1


@pytest.mark.parametrize(
    ("units", "field", "word"),
    [
        ({"length": "furlong"}, "units.length", "'furlong'"),
        ({"angle": "grad"}, "units.angle", "'grad'"),
    ],
)
def test_unknown_unit(tmp_path: Path, units: dict[str, str], field: str, word: str) -> None:
    data = small_site()
    data["units"] = units
    err, path = load_error(tmp_path, data)
    check(err, path, None, field, "unknown", word, "'mm'" if "length" in field else "'deg'")


@pytest.mark.parametrize(
    ("where", "key", "component_name", "field", "hint"),
    [
        ("top", "componets", None, "componets", "'components'"),
        ("component", "parnet", "nail-1", "parnet", "'parent'"),
        ("device", "primitvies", "tool-arm", "cell[1].primitvies", "'primitives'"),
        ("units", "lenght", None, "units.lenght", "'length'"),
    ],
)
def test_unknown_key(
    tmp_path: Path, where: str, key: str, component_name: str | None, field: str, hint: str
) -> None:
    data = small_site()
    target = {
        "top": data,
        "component": component(data, "nail-1"),
        "device": data["cell"][1],
        "units": data["units"],
    }[where]
    target[key] = "x"
    err, path = load_error(tmp_path, data)
    check(err, path, component_name, field, "unknown key", f"did you mean {hint}")
    assert err.valid is not None


def test_missing_required_key(tmp_path: Path) -> None:
    data = small_site()
    del data["cell"]
    err, path = load_error(tmp_path, data)
    check(err, path, None, "cell", "required key is missing")


def test_missing_component_name(tmp_path: Path) -> None:
    data = small_site()
    del component(data, "nail-1")["name"]
    err, path = load_error(tmp_path, data)
    check(err, path, None, "components[2].name", "required key is missing")


def test_duplicate_component_name(tmp_path: Path) -> None:
    data = small_site()
    data["components"].append(copy.deepcopy(component(data, "nail-1")))
    err, path = load_error(tmp_path, data)
    check(err, path, "nail-1", "name", "more than one component")


def test_duplicate_device_name(tmp_path: Path) -> None:
    data = small_site()
    data["cell"][1]["name"] = "handling-arm"
    err, path = load_error(tmp_path, data)
    check(err, path, "handling-arm", "cell[1].name", "used twice")


@pytest.mark.parametrize(
    ("edit", "component_name", "field", "word"),
    [
        (lambda d: component(d, "panel-1").update(order="1"), "panel-1", "order", "integer"),
        (lambda d: component(d, "panel-1").update(order=1.0), "panel-1", "order", "integer"),
        (lambda d: component(d, "panel-1").update(type=7), "panel-1", "type", "expected text"),
        (
            lambda d: component(d, "panel-1").update(connection="nailing"),
            "panel-1",
            "connection",
            "list",
        ),
        (
            lambda d: component(d, "panel-1").update(attributes={"a": 1}),
            "panel-1",
            "attributes",
            "text",
        ),
        (lambda d: d["cell"][0].update(reach=True), "handling-arm", "cell[0].reach", "boolean"),
        (
            lambda d: d["cell"][0].update(reach="2.7"),
            "handling-arm",
            "cell[0].reach",
            "without quotes",
        ),
        (lambda d: d["cell"][0].update(reach=-1), "handling-arm", "cell[0].reach", "> 0"),
        (
            lambda d: d["cell"][0].update(base=[0, 0, 0]),
            "handling-arm",
            "cell[0].base",
            "got 3 values",
        ),
        (lambda d: d["cell"][0].update(kind="crane"), "handling-arm", "cell[0].kind", "'crane'"),
        (lambda d: d.update(name=None), None, "name", "expected text"),
        (lambda d: d.update(cell={}), None, "cell", "list of devices"),
        (lambda d: d.update(components=[]), None, "components", "at least one"),
    ],
)
def test_bad_type(
    tmp_path: Path, edit: Any, component_name: str | None, field: str, word: str
) -> None:
    data = small_site()
    edit(data)
    err, path = load_error(tmp_path, data)
    check(err, path, component_name, field, word)


def test_unknown_family_and_layer(tmp_path: Path) -> None:
    data = small_site()
    component(data, "nail-1")["family"] = "fastener"
    err, path = load_error(tmp_path, data)
    check(err, path, "nail-1", "family", "unknown family 'fastener'", "'connection'")
    data = small_site()
    component(data, "panel-1")["layer"] = "goal"
    err, path = load_error(tmp_path, data)
    check(err, path, "panel-1", "layer", "unknown layer 'goal'", "'target'")


def test_workpiece_without_layer_or_type(tmp_path: Path) -> None:
    data = small_site()
    del component(data, "panel-1")["layer"]
    err, path = load_error(tmp_path, data)
    check(err, path, "panel-1", "layer", "needs a layer")
    data = small_site()
    del component(data, "stack-1")["type"]
    err, path = load_error(tmp_path, data)
    check(err, path, "stack-1", "type", "needs a type")


def test_operation_fields_only_on_workpieces(tmp_path: Path) -> None:
    data = small_site()
    component(data, "nail-1")["connection"] = ["nailing"]
    err, path = load_error(tmp_path, data)
    check(err, path, "nail-1", "connection", "only workpieces list operations")
    data = small_site()
    component(data, "nail-1")["layer"] = "target"
    err, path = load_error(tmp_path, data)
    check(err, path, "nail-1", "layer", "only workpieces have a layer")


def test_not_enough_materials(tmp_path: Path) -> None:
    data = small_site()
    component(data, "stack-1")["type"] = "gypsum"
    err, path = load_error(tmp_path, data)
    check(err, path, "panel-1", "type", "1 target(s) of type 'osb' but only 0 material(s)")


def test_missing_handling_robot(tmp_path: Path) -> None:
    data = small_site()
    data["cell"][0]["primitives"] = ["Reach", "Release", "Withdraw"]
    err, path = load_error(tmp_path, data)
    check(err, path, None, "cell", "no device owns Grasp")


def test_handling_robot_without_release(tmp_path: Path) -> None:
    data = small_site()
    data["cell"][0]["primitives"] = ["Reach", "Grasp", "Withdraw"]
    err, path = load_error(tmp_path, data)
    check(err, path, "handling-arm", "cell[0].primitives", "also needs Release")


def test_no_device_for_a_method(tmp_path: Path) -> None:
    data = small_site()
    data["cell"][1]["primitives"] = ["Reach", "Nail"]  # no Withdraw
    err, path = load_error(tmp_path, data)
    check(err, path, None, "cell", "Reach, Nail, Withdraw", "'nailing'", "nail-1")


def test_device_primitive_not_registered(tmp_path: Path) -> None:
    data = small_site()
    data["cell"][1]["primitives"] = ["Reach", "Withdraw", "Nail", "Weld"]
    err, path = load_error(tmp_path, data)
    check(err, path, "tool-arm", "cell[1].primitives", "'Weld' is not a registered primitive")
    assert err.valid is not None and "Nail" in err.valid and "start_connection" not in err.valid


def test_device_cannot_own_a_reasoning_primitive(tmp_path: Path) -> None:
    data = small_site()
    data["cell"][1]["primitives"].append("start_connection")
    err, path = load_error(tmp_path, data)
    check(err, path, "tool-arm", "cell[1].primitives", "reasoning primitive")


def test_duplicate_primitive_on_a_device(tmp_path: Path) -> None:
    data = small_site()
    data["cell"][1]["primitives"].append("Nail")
    err, path = load_error(tmp_path, data)
    check(err, path, "tool-arm", "cell[1].primitives", "'Nail' is listed twice")


@pytest.mark.parametrize(
    ("fault", "field", "word"),
    [
        ({"primitive": "Grab"}, "simulation.faults[0].primitive", "'Grab' is not a registered"),
        (
            {"primitive": "Grasp", "workpiece": "stack-1"},
            "simulation.faults[0].workpiece",
            "not a target",
        ),
        ({"primitive": "Grasp", "times": 0}, "simulation.faults[0].times", ">= 1"),
        ({"primitive": "Grasp", "kind": "explode"}, "simulation.faults[0].kind", "'explode'"),
        ({"workpiece": "panel-1"}, "simulation.faults[0].primitive", "required"),
    ],
)
def test_bad_fault(tmp_path: Path, fault: dict[str, Any], field: str, word: str) -> None:
    data = small_site()
    data["simulation"] = {"faults": [fault]}
    err, path = load_error(tmp_path, data)
    check(err, path, None, field, word)


@pytest.mark.parametrize(
    ("tolerance", "field", "word"),
    [
        ({"position": -0.01}, "tolerance.position", "> 0"),
        ({"orientation": 0}, "tolerance.orientation", "> 0"),
        ({"methods": {"nailing": {"position": 0}}}, "tolerance.methods.nailing.position", "> 0"),
        (
            {"methods": {"welding": {"position": 0.1}}},
            "tolerance.methods.welding",
            "not a registered method",
        ),
        (
            {"methods": {"nailing": {"angle": 0.1}}},
            "tolerance.methods.nailing.angle",
            "unknown key",
        ),
    ],
)
def test_bad_tolerance(tmp_path: Path, tolerance: dict[str, Any], field: str, word: str) -> None:
    data = small_site()
    data["tolerance"] = tolerance
    err, path = load_error(tmp_path, data)
    check(err, path, None, field, word)


def test_negative_noise(tmp_path: Path) -> None:
    data = small_site()
    data["simulation"] = {"noise": {"position": -0.1}}
    err, path = load_error(tmp_path, data)
    check(err, path, None, "simulation.noise.position", ">= 0")


def test_not_a_mapping(tmp_path: Path) -> None:
    err, path = load_error(tmp_path, ["a", "b"])
    check(err, path, None, None, "expected a mapping")
    path = tmp_path / "empty.yaml"
    path.write_text("")
    with pytest.raises(InputError, match="got null"):
        load_site(path)


def test_yaml_syntax_error_and_duplicate_key(tmp_path: Path) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text("name: x\ncell: [a, b\n")
    with pytest.raises(InputError, match=r"not valid YAML.*line") as info:
        load_site(path)
    assert info.value.file == str(path)
    path.write_text("name: x\nname: y\n")
    with pytest.raises(InputError, match="duplicate key 'name'"):
        load_site(path)
    path = tmp_path / "dup.json"
    path.write_text('{"name": "x", "name": "y"}')
    with pytest.raises(InputError, match="duplicate key 'name'"):
        load_site(path)


def test_yaml_reads_exponents_as_numbers(tmp_path: Path) -> None:
    path = write(tmp_path, small_site())
    path.write_text(path.read_text() + "tolerance: {position: 1e-2, orientation: 5E-3}\n")
    site = load_site(path)
    assert site.tolerance.position == 0.01 and site.tolerance.orientation == 0.005


def test_json_site(tmp_path: Path) -> None:
    site = load_site(write(tmp_path, small_site(), "site.json"))
    assert site.component("nail-1").method == "nailing"


def test_unknown_suffix_and_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "site.txt"
    path.write_text("name: x")
    with pytest.raises(InputError, match="unknown site file suffix") as info:
        load_site(path)
    assert info.value.valid is not None and ".yaml" in info.value.valid
    with pytest.raises(InputError, match="cannot read"):
        load_site(tmp_path / "nope.yaml")
    with pytest.raises(InputError, match="cannot write"):
        write_site(example("sheathing"), tmp_path / "site.txt")


def test_ifc_is_dispatched_lazily(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[Path, object]] = []
    site = example("sheathing")

    def load_ifc_site(path: Path, registry: object) -> Site:
        calls.append((path, registry))
        return site

    fake = types.ModuleType("apprentice.bim.ifc_import")
    fake.load_ifc_site = load_ifc_site  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "apprentice.bim.ifc_import", fake)
    assert load_site(tmp_path / "model.IFC") is site
    assert calls == [(tmp_path / "model.IFC", None)]


def test_readers_register_by_suffix(tmp_path: Path) -> None:
    from apprentice.site import readers

    site = example("sheathing")
    readers.register_reader(".fake", lambda path, registry: site)
    try:
        assert load_site(tmp_path / "x.FAKE") is site
    finally:
        readers._READERS.pop(".fake")
    with pytest.raises(InputError, match="unknown site file suffix"):
        load_site(tmp_path / "x.fake")


def test_custom_registry(tmp_path: Path) -> None:
    registry = default_registry().copy()
    registry.register(Primitive("Staple", "motion", irreversible=True))
    registry.register_method(Method("stapling", "connection", 4, "Staple"))
    data = small_site()
    data["cell"][1]["primitives"] = ["Reach", "Withdraw", "Staple"]
    component(data, "panel-1")["connection"] = ["stapling"]
    component(data, "nail-1")["method"] = "stapling"
    path = write(tmp_path, data)
    assert load_site(path, registry).component("nail-1").method == "stapling"
    with pytest.raises(InputError, match="'Staple' is not a registered primitive"):
        load_site(path)  # the default registry does not know it


def test_validate_site_checks_models_built_in_code() -> None:
    site = site_from_mapping(small_site(), source="s.yaml")
    validate_site(site)
    broken = Site(
        name=site.name,
        components=(*site.components, site.component("nail-1")),
        cell=site.cell,
        source="built.ifc",
    )
    with pytest.raises(InputError, match="more than one component") as info:
        validate_site(broken)
    assert info.value.file == "built.ifc"


def test_model_errors_become_input_errors(tmp_path: Path) -> None:
    data = small_site()
    data["cell"][0]["withdraw_distance"] = 0
    err, path = load_error(tmp_path, data)
    check(err, path, "handling-arm", "cell[0].withdraw_distance", "> 0")
    data = small_site()
    data["cell"][0]["primitives"] = []
    err, path = load_error(tmp_path, data)
    check(err, path, "handling-arm", "cell[0].primitives", "at least one primitive")


# -- the large-site YAML writer ------------------------------------------------------------
_scalars = (
    st.none()
    | st.booleans()
    | st.integers(-(2**62), 2**62)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(st.characters(exclude_categories=("Cs",)), max_size=12)
    | st.sampled_from(["yes", "No", "ON", "null", "~", "1e5", "0x1f", "-", "a: b", "a #b", "x "])
)
_keys = st.text(st.characters(exclude_categories=("Cs",)), min_size=1, max_size=8)
_values = st.recursive(
    _scalars,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(_keys, inner, max_size=4),
    max_leaves=12,
)


@settings(max_examples=400, deadline=None)
@given(st.dictionaries(_keys, _values, min_size=1, max_size=5))
def test_the_large_site_yaml_writer_reads_back_equal(mapping: dict[str, Any]) -> None:
    from apprentice.site.file.writer import _yaml_text

    assert yaml.safe_load(_yaml_text(mapping)) == mapping


def test_the_large_site_yaml_writer_keeps_the_site_layout() -> None:
    from apprentice.site.file.writer import _FlowMap, _yaml_text

    text = _yaml_text(
        {
            "name": "walls: job",
            "units": _FlowMap({"length": "m", "angle": "rad"}),
            "components": [
                {"name": "w1-stud-1", "pose": [[0.5, 1e-05, 2.0]], "attributes": _FlowMap({"a": 1})}
            ],
        }
    )
    assert text == (
        'name: "walls: job"\n'
        "units: {length: m, angle: rad}\n"
        "components:\n"
        "- name: w1-stud-1\n"
        "  pose:\n"
        "  - [0.5, 1.0e-05, 2.0]\n"
        "  attributes: {a: 1}\n"
    )
