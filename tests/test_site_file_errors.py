"""Site files: one test per malformed case, each error naming the file, component and field."""

from __future__ import annotations

import copy
import json
import sys
import types
from pathlib import Path
from typing import Any

import pytest
import yaml

from apprentice.errors import InputError
from apprentice.primitives import Method, Primitive, default_registry
from apprentice.site.file import load_site, site_from_mapping, validate_site, write_site
from apprentice.site.model import Site
from site_samples import example, pose, small_site


# --------------------------------------------------------------------------- malformed files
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
