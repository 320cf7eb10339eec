"""Site files: round trips through YAML and JSON in any units, and the written layout."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from apprentice.site.file import load_site, site_from_mapping, site_to_mapping, write_site
from apprentice.site.model import Site, Units
from site_samples import PI, SITES, example, small_site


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
