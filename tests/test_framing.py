"""The framing generator on buildingSMART's wall-elemented-case.ifc (inches, mapped items)."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("ifcopenshell")
import ifcopenshell
import ifcopenshell.validate

from apprentice.bim.framing import frame_ifc, load_rules
from apprentice.bim.ifc_export import write_ifc_site
from apprentice.bim.ifc_import import load_ifc_site
from apprentice.errors import InputError
from apprentice.site.file import load_site, site_to_mapping, validate_site, write_site
from apprentice.site.model import Component, Site

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "tests" / "data" / "buildingsmart" / "wall-elemented-case.ifc"
TEACHER = REPO / "src" / "apprentice" / "data" / "examples" / "teacher-case-studies.yaml"
RULES = REPO / "src" / "apprentice" / "data" / "rules" / "wood-framing.yaml"
IN = 0.0254

pytestmark = pytest.mark.skipif(
    not SAMPLE.exists(), reason=f"buildingSMART sample not found at {SAMPLE}"
)

# Read off the IFC by hand (world inches): the wall #123 sits at (48, 48, 0), runs
# 144 in along x; panels 0.5 in + frame 3.5 in + panels 0.5 in; 120 in tall.
WALL_LO = np.array([48.0, 48.0, 0.0]) * IN
WALL_HI = np.array([192.0, 52.5, 120.0]) * IN
# Openings in the wall plane (x, z), world inches: door 32 x 80, window 36 x 48.
DOOR = ((72.0 * IN, 104.0 * IN), (0.0, 80.0 * IN))
WINDOW = ((132.0 * IN, 168.0 * IN), (32.0 * IN, 80.0 * IN))

#: The fastener schedule documented in src/apprentice/data/rules/README.md.
EXPECTED_COUNTS = {
    "stud-plate toe nail": 96,
    "stud-plate end nail": 32,
    "track end nail": 12,
    "stud to stud face nail": 18,
    "gypsum-board-walls (edge)": 232,
    "gypsum-board-walls (field)": 90,
}


@pytest.fixture(scope="module")
def result() -> Any:
    return frame_ifc(SAMPLE)


@pytest.fixture(scope="module")
def site(result: Any) -> Site:
    return result.site


def numbers(text: str) -> list[float]:
    return [float(v) for v in re.findall(r"[-+]?\d*\.?\d+(?:[eE][-+]?\d+)?", text)]


def box_of(component: Component) -> tuple[np.ndarray, np.ndarray]:
    """World box of a piece: ``size`` along the pose's x, y, z, hanging along +z."""
    sx, sy, sz = numbers(component.attributes["size"])
    r = np.array(component.pose.rotation())
    o = np.array(component.pose.position)
    corners = np.array(
        [
            o + r @ np.array([i * sx / 2, j * sy / 2, k * sz])
            for i in (-1, 1)
            for j in (-1, 1)
            for k in (0, 1)
        ]
    )
    return corners.min(axis=0), corners.max(axis=0)


def inside(p: Any, lo: np.ndarray, hi: np.ndarray, eps: float = 1e-9) -> bool:
    q = np.asarray(p)
    return bool(np.all(q >= lo - eps) and np.all(q <= hi + eps))


# --------------------------------------------------------------------------- pieces
def test_one_workpiece_per_stud_track_and_panel(site: Site) -> None:
    targets = site.targets
    roles = [t.attributes["role"] for t in targets]
    studs = [r for r in roles if r in ("stud", "king-stud", "jack-stud", "cripple")]
    tracks = [r for r in roles if r in ("bottom-plate", "top-plate", "header", "sill")]
    panels = [r for r in roles if r.startswith("panel")]
    assert (len(studs), len(tracks), len(panels), len(targets)) == (20, 12, 12, 44)
    assert roles.count("bottom-plate") == 4 and roles.count("top-plate") == 5
    assert roles.count("header") == 2 and roles.count("sill") == 1
    assert roles.count("panel-front") == 6 and roles.count("panel-back") == 6
    # the pieces come from the three mapped-item occurrences
    sources = {t.attributes["ifc_source"].split(" item")[0] for t in targets}
    assert sources == {
        "#130 (3E4igxyD1F5w4vj3LTAREz)",
        "#133 (0y81T5OQ921PKefugNkz2z)",
        "#145 (1dhqqYR5v9EPzs7Ts1dOEX)",
        "#146 (3dca$PAJT1XA6b06dQW26g)",
    }


def test_pieces_have_the_sizes_of_the_ifc(site: Site) -> None:
    lengths = sorted(
        round(max(numbers(t.attributes["size"])) / IN, 6)
        for t in site.targets
        if t.attributes["role"] in ("stud", "king-stud", "cripple")
    )
    assert lengths == [29.0] * 4 + [37.0] * 7 + [117.0] * 9  # 92.5 in x 0.3135 / 0.4 / 1.2649
    tracks = sorted(
        round(numbers(t.attributes["size"])[0] / IN, 6)
        for t in site.targets
        if t.attributes["role"] in ("bottom-plate", "top-plate", "header", "sill")
    )
    assert tracks == [24.0] * 4 + [28.0] * 2 + [32.0] * 2 + [36.0] * 4


def test_construction_order(site: Site) -> None:
    roles = [t.attributes["role"] for t in site.targets]
    phase = {
        "bottom-plate": 0,
        "stud": 1,
        "king-stud": 1,
        "jack-stud": 1,
        "cripple": 1,
        "header": 1,
        "sill": 1,
        "top-plate": 2,
        "panel-front": 3,
        "panel-back": 3,
    }
    assert [phase[r] for r in roles] == sorted(phase[r] for r in roles)
    assert [t.order for t in site.targets] == list(range(1, 45))
    # every frame member rests on the floor or on a member placed before it, or is held
    # between two placed members (a header between its jamb studs)
    placed: list[tuple[np.ndarray, np.ndarray]] = []
    for t in site.targets:
        lo, hi = box_of(t)
        if not t.attributes["role"].startswith("panel"):
            on_top = any(
                abs(lo[2] - top[2]) < 1e-6 and min(hi[0], top[0]) - max(lo[0], bottom[0]) > 1e-3
                for bottom, top in placed
            )
            left = any(abs(lo[0] - h[0]) < 1e-6 and h[2] >= hi[2] for _l, h in placed)
            right = any(abs(hi[0] - low[0]) < 1e-6 and h[2] >= hi[2] for low, h in placed)
            assert lo[2] <= WALL_LO[2] + 1e-9 or on_top or (left and right), t.name
        placed.append((lo, hi))


def test_materials_stacked_by_type(site: Site) -> None:
    materials = site.materials
    assert len(materials) == len(site.targets)
    by_type: dict[str, list[Component]] = {}
    for m in materials:
        by_type.setdefault(m.type or "", []).append(m)
    assert {t.type for t in site.targets} == set(by_type)
    for stack in by_type.values():
        xs = {round(m.pose.x, 9) for m in stack}
        ys = {round(m.pose.y, 9) for m in stack}
        assert len(xs) == 1 and len(ys) == 1  # one stack per type
        zs = [m.pose.z for m in stack]
        assert zs == sorted(zs, reverse=True)  # the first of a type is the top
        for m in stack:
            assert (m.pose.roll, m.pose.pitch) == (0.0, math.pi)  # tool down
            assert m.poses[0].z == pytest.approx(m.pose.z + 0.15)
            assert m.poses[1].z == pytest.approx(m.pose.z + 0.02)
            assert not inside(m.pose.position, WALL_LO, WALL_HI)  # the staging area


def test_grip_and_place_sequences(site: Site) -> None:
    for t in site.targets:
        assert len(t.poses) == 3
        final = np.array(t.pose.position)
        d1 = np.array(t.poses[0].position) - final
        d2 = np.array(t.poses[1].position) - final
        assert np.linalg.norm(d1) == pytest.approx(0.15) and np.linalg.norm(d2) == pytest.approx(
            0.02
        )
        assert np.allclose(d1 / 0.15, d2 / 0.02)  # one approach direction
        assert all(
            p.roll == t.pose.roll and p.pitch == t.pose.pitch and p.yaw == t.pose.yaw
            for p in t.poses
        )
        # the TCP's z axis points into the piece, from its outer face
        z = np.array(t.pose.rotation())[:, 2]
        lo, hi = box_of(t)
        assert inside(final + 1e-3 * z, lo, hi)
    lowered = [t for t in site.targets if t.poses[0].z > t.pose.z]
    slid = [t for t in site.targets if t not in lowered]
    assert {t.attributes["role"] for t in slid} == {"top-plate"}  # no room above the top plates


# --------------------------------------------------------------------------- the three checks
def test_every_pose_inside_the_walls_bounding_box(result: Any, site: Site) -> None:
    lo, hi = np.array(result.bbox[0]), np.array(result.bbox[1])
    assert lo == pytest.approx(WALL_LO) and hi == pytest.approx(WALL_HI)
    for c in site.components:
        if c.is_material:
            continue
        for p in c.poses:
            assert inside(p.position, WALL_LO, WALL_HI), (c.name, p)


def test_no_fastener_in_the_door_or_window(result: Any, site: Site) -> None:
    openings = sorted((o[0][0], o[1][0], o[0][2], o[1][2]) for o in result.openings)
    expected = sorted((x0, x1, z0, z1) for (x0, x1), (z0, z1) in (DOOR, WINDOW))
    assert [v for o in openings for v in o] == pytest.approx([v for o in expected for v in o])
    fasteners = [c for c in site.components if c.family == "connection"]
    for c in fasteners:
        x, _y, z = c.pose.position
        for (x0, x1), (z0, z1) in (DOOR, WINDOW):
            assert not (x0 <= x <= x1 and z0 <= z <= z1), c.name  # not even on the edge


def test_fasteners_by_the_rules(result: Any, site: Site) -> None:
    counts = {k: v for k, v in result.counts.items() if k in EXPECTED_COUNTS}
    assert counts == EXPECTED_COUNTS
    fasteners = [c for c in site.components if c.family == "connection"]
    assert len(fasteners) == sum(EXPECTED_COUNTS.values()) == 480
    readme = (RULES.parent / "README.md").read_text(encoding="utf-8")
    for rule, n in EXPECTED_COUNTS.items():
        assert re.search(rf"{re.escape(rule)}.*\b{n}\b", readme), rule
    # Type X gypsum board: the gypsum rule (screws), not wood structural panel nails
    panels = [t for t in site.targets if t.attributes["role"].startswith("panel")]
    assert {t.attributes["fastening"] for t in panels} == {"gypsum-board-walls"}
    assert {t.connection for t in panels} == {("screwing",)}
    for panel in panels:
        screws = sorted(
            (c for c in fasteners if c.parent == panel.name), key=lambda c: c.pose.position
        )
        lines: dict[tuple[str, float], list[float]] = {}
        for s in screws:
            member = site.component(s.attributes["joins"])
            vertical = member.attributes["role"] in ("stud", "king-stud", "cripple")
            key = (member.name, round(s.pose.x if vertical else s.pose.z, 9))
            lines.setdefault(key, []).append(s.pose.z if vertical else s.pose.x)
        for values in lines.values():
            gaps = np.diff(sorted(values))
            assert np.all(gaps <= 16 * IN + 1e-9)  # R702.3.5: 16 in on walls


def test_fasteners_enter_and_end_in_the_members_they_join(site: Site) -> None:
    for c in site.components:
        if c.family != "connection":
            continue
        assert site.component(c.parent or "").is_target
        through, into = (
            site.component(c.attributes["through"]),
            site.component(c.attributes["into"]),
        )
        entry = np.array(c.pose.position)
        axis = np.array(c.pose.rotation())[:, 2]
        tip = entry + axis * float(c.attributes["length"])
        assert inside(entry, *box_of(through)), c.name
        # 16d face nails through two 2x members come out of the far face by 1/2 in
        out = float(c.attributes.get("protrudes", 0.0))
        assert out <= 0.5 * IN + 1e-9
        assert inside(tip - axis * out, *box_of(into)), c.name
        assert c.attributes["joins"] != c.parent
        parent = site.component(c.parent or "")
        joins = site.component(c.attributes["joins"])
        assert (parent.order or 0) > (joins.order or 0)  # driven when the later piece is placed


def test_devices_reach_what_they_work_at(site: Site) -> None:
    handling, tool = site.device("handling-arm"), site.device("tool-arm")
    assert handling.reach is not None and tool.reach is not None
    for c in site.components:
        device = handling if c.family == "workpiece" else tool
        for p in c.poses:
            assert p.distance_to(device.base) <= device.reach, c.name
    assert [d.name for d in site.cell] == ["handling-arm", "tool-arm", "cnc"]


# --------------------------------------------------------------------------- outputs
def test_the_job_is_a_valid_site_and_round_trips(tmp_path: Path, site: Site) -> None:
    validate_site(site)
    write_site(site, tmp_path / "wall.yaml")
    assert site_to_mapping(load_site(tmp_path / "wall.yaml")) == site_to_mapping(site)
    path = write_ifc_site(site, tmp_path / "wall.ifc")
    logger = ifcopenshell.validate.json_logger()
    ifcopenshell.validate.validate(str(path), logger, express_rules=True)
    assert [s for s in logger.statements if s.get("level") == "error"] == []
    assert site_to_mapping(load_ifc_site(path)) == site_to_mapping(site)
    model = ifcopenshell.open(str(path))
    assert len(model.by_type("IfcMechanicalFastener")) == 480
    assert len(model.by_type("IfcRelConnectsWithRealizingElements")) > 0


def _cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "apprentice.cli", *args],
        capture_output=True,
        text=True,
        check=False,
        cwd=cwd,
    )


def test_cli_frame_then_simulate(tmp_path: Path) -> None:
    out = tmp_path / "wall.yaml"
    framed = _cli("bim", "frame", str(SAMPLE), "--out", str(out), "--json")
    assert framed.returncode == 0, framed.stderr
    assert json.loads(framed.stdout)["counts"]["targets"] == 44
    if not TEACHER.exists():
        pytest.skip("teacher-case-studies.yaml not shipped")
    run = _cli("simulate", str(out), "--teacher", str(TEACHER), "--json")
    if run.returncode != 0 and "invalid choice" in run.stderr:
        pytest.skip("apprentice simulate not available")
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout)
    assert len(report["workpieces"]) == 44
    assert all(w["steps"] > 0 for w in report["workpieces"])


def test_custom_rules(tmp_path: Path) -> None:
    text = RULES.read_text(encoding="utf-8")
    closer = text.replace("spacing_edge: 16", "spacing_edge: 8").replace(
        "spacing_field: 16", "spacing_field: 8"
    )
    (tmp_path / "close.yaml").write_text(closer, encoding="utf-8")
    dense = frame_ifc(SAMPLE, tmp_path / "close.yaml")
    assert dense.counts["gypsum-board-walls (edge)"] > EXPECTED_COUNTS["gypsum-board-walls (edge)"]
    # no rule for gypsum: the panels are unmatched -> an error naming the element
    (tmp_path / "nogyp.yaml").write_text(
        re.sub(r"match: \[gypsum[^\]]*\]", "match: [unobtainium]", text)
    )
    with pytest.raises(InputError) as info:
        frame_ifc(SAMPLE, tmp_path / "nogyp.yaml")
    assert info.value.component is not None and info.value.component.startswith("#145")
    (tmp_path / "bad.yaml").write_text(text.replace("length: 1.25", "length: -1"))
    with pytest.raises(InputError) as info:
        frame_ifc(SAMPLE, tmp_path / "bad.yaml")
    assert info.value.file == str(tmp_path / "bad.yaml") and info.value.field == "panels[0].length"


def test_default_rules_load() -> None:
    rules = load_rules()
    assert rules.panels[0].spacing_edge == pytest.approx(16 * IN)
    assert rules.panels[1].spacing_edge == pytest.approx(6 * IN)
    assert rules.panels[1].spacing_field == pytest.approx(12 * IN)
    assert rules.stud_plate.end_nail.count == 2 and rules.clearances == (0.15, 0.02)
