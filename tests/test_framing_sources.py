"""`bim frame` on walls as authoring tools write them, and on the public web-ifc models.

The walls are authored here with ifcopenshell.api (tests/ifc_walls.py): rotated, in an
IfcElementAssembly or loose in the storey, IFC2X3 / IFC4 / IFC4X3, studs as IfcMember
or as IfcColumn / IfcBeam with framing object types, mm / inch / metre units.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("ifcopenshell")

from apprentice.bim.framing import frame_ifc
from apprentice.bim.ifc_merge import ROBOT_FRAME
from apprentice.site.model import Site
from ifc_walls import IN, Opening, author_wall

REPO = Path(__file__).resolve().parents[1]
WEB_IFC = REPO / "tests" / "data" / "web-ifc"
WINDOW = Opening(40 * IN, 76 * IN, 36 * IN, 84 * IN)


def _fasteners(site: Site) -> list[Any]:
    return [c for c in site.components if c.family == "connection"]


def _local(site: Site, yaw_deg: float, origin: tuple[float, float, float]) -> np.ndarray:
    """Fastener entry points of a job, turned back into the unrotated wall's frame."""
    c, s = math.cos(math.radians(-yaw_deg)), math.sin(math.radians(-yaw_deg))
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    pts = np.array([f.pose.position for f in _fasteners(site)]) - np.array(origin)
    return np.asarray(pts @ rot.T)


def _same_points(a: np.ndarray, b: np.ndarray) -> bool:
    key = np.lexsort(np.round(a, 6).T[::-1])
    key_b = np.lexsort(np.round(b, 6).T[::-1])
    return a.shape == b.shape and bool(np.allclose(a[key], b[key_b], atol=1e-6))


@pytest.fixture(scope="module")
def straight(tmp_path_factory: pytest.TempPathFactory) -> Any:
    path = author_wall(tmp_path_factory.mktemp("w") / "straight.ifc", openings=[WINDOW])
    return frame_ifc(path)


@pytest.mark.parametrize(
    "how",
    [
        {"container": "assembly", "yaw": 30.0},  # Tekla / hsbcad / cadwork: the assembly turns
        {"container": "storey", "yaw": 30.0},  # loose members, each placed turned
        {"container": "wall", "yaw": 30.0},
    ],
    ids=["assembly", "storey", "wall"],
)
def test_a_wall_rotated_30_deg_gets_the_same_fasteners_rotated(
    tmp_path: Path, straight: Any, how: dict[str, Any]
) -> None:
    origin = (2.0, -1.0, 0.0)
    path = author_wall(tmp_path / "turned.ifc", openings=[WINDOW], origin=origin, **how)
    turned = frame_ifc(path)
    assert dict(turned.counts) == dict(straight.counts)
    assert turned.counts["fasteners"] == len(_fasteners(straight.site)) > 300
    back = _local(turned.site, how["yaw"], origin)
    assert _same_points(back, _local(straight.site, 0.0, (0.0, 0.0, 0.0)))

    # grasp poses: the same places on the same pieces, turned; the stacks no taller
    # than stacks.max_height (1.5 m) and each pick pose on top of its stack
    def placed(result: Any, yaw: float, org: tuple[float, float, float]) -> np.ndarray:
        c, s_ = math.cos(math.radians(-yaw)), math.sin(math.radians(-yaw))
        rot = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
        pts = np.array([t.poses[-1].position for t in result.site.targets]) - np.array(org)
        return np.asarray(pts @ rot.T)

    assert _same_points(placed(turned, how["yaw"], origin), placed(straight, 0.0, (0, 0, 0)))
    for m in turned.site.components:
        if m.is_material:
            assert 0.5 < m.poses[-1].z <= 1.5 + 1e-9
    roles = sorted(t.attributes["role"] for t in turned.site.targets)
    assert roles == sorted(t.attributes["role"] for t in straight.site.targets)
    assert roles.count("panel-front") == 3 and roles.count("panel-back") == 3


@pytest.mark.parametrize(
    "variant",
    [
        {"schema": "IFC2X3"},
        {"schema": "IFC4X3", "unit": "mm"},
        {"unit": "in", "stud_class": "IfcColumn"},
        {"unit": "mm", "stud_class": "IfcBeam"},
    ],
    ids=["ifc2x3", "ifc4x3-mm", "columns-inch", "beams-mm"],
)
def test_the_same_wall_said_another_way_gives_the_same_job(
    tmp_path: Path, straight: Any, variant: dict[str, Any]
) -> None:
    other = frame_ifc(author_wall(tmp_path / "other.ifc", openings=[WINDOW], **variant))
    assert dict(other.counts) == dict(straight.counts)
    assert _same_points(_local(other.site, 0, (0, 0, 0)), _local(straight.site, 0, (0, 0, 0)))
    # IFC2X3 materials have no Category ("Wood"), so only the stock's type names may differ
    names = [c.name for c in other.site.components if not c.is_material]
    assert names == [c.name for c in straight.site.components if not c.is_material]
    if variant.get("schema") == "IFC2X3":
        assert any("IFC2X3 file, migrated to IFC4 in memory" in w for w in other.warnings)


def test_glazing_mullions_and_steel_are_skipped_one_line_per_kind(tmp_path: Path) -> None:
    result = frame_ifc(author_wall(tmp_path / "mixed.ifc", extra=("glass", "steel")))
    lines = [w for w in result.warnings if w.startswith("skipped")]
    assert any("parts of IfcCurtainWall" in w and w.startswith("skipped 3 ") for w in lines)
    assert any("IfcBeam of steel" in w for w in lines)
    assert len(lines) == 2
    sources = {t.attributes["ifc_class"] for t in result.site.targets}
    assert sources == {"IfcMember", "IfcPlate"}


def test_a_zero_length_direction_reads_as_the_default_axis_naming_the_element(
    tmp_path: Path,
) -> None:
    import ifcopenshell

    plain = frame_ifc(author_wall(tmp_path / "plain.ifc", panels=()))
    path = author_wall(tmp_path / "wall.ifc", panels=())
    model = ifcopenshell.open(str(path))
    member = model.by_type("IfcMember")[3]  # a stud: Axis z, RefDirection x (the default)
    member.ObjectPlacement.RelativePlacement.RefDirection.DirectionRatios = (0.0, 0.0, 0.0)
    model.write(str(path))
    result = frame_ifc(path)
    assert dict(result.counts) == dict(plain.counts)
    (note,) = [w for w in result.warnings if "degenerate IfcDirection" in w]
    assert "of 1 elements as the default axis" in note and member.GlobalId in note


def test_an_element_that_cannot_be_read_is_skipped_by_name_and_the_rest_frames(
    tmp_path: Path,
) -> None:
    import ifcopenshell

    plain = frame_ifc(author_wall(tmp_path / "plain.ifc", panels=()))
    path = author_wall(tmp_path / "wall.ifc", panels=())
    model = ifcopenshell.open(str(path))
    broken = [m for m in model.by_type("IfcMember") if m.Name.startswith("stud")][2:4]
    for member in broken:
        member.ObjectPlacement = None
    model.write(str(path))
    result = frame_ifc(path)
    (line,) = [w for w in result.warnings if "cannot be read" in w]
    assert line.startswith("skipped 2 elements that cannot be read: ")
    assert broken[0].GlobalId in line and "IfcLocalPlacement" in line and "1 more" in line
    assert result.counts["targets stud"] == plain.counts["targets stud"] - 2
    assert 0 < result.counts["fasteners"] < plain.counts["fasteners"]


# --------------------------------------------------------------------------- public models
def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "apprentice.cli", *args],
        capture_output=True,
        text=True,
        check=False,
    )


@pytest.mark.parametrize(
    ("name", "lacks"),
    [
        ("duplex.ifc", ["57 IfcWall without framing", "8 IfcBeam of steel", "IfcStair"]),
        ("tested_sample_project.ifc", ["43 parts of IfcCurtainWall", "3 IfcWall"]),
        ("IfcOpenHouse_IFC4.ifc", ["parts of IfcWindow", "4 IfcWall"]),
    ],
)
def test_public_models_are_refused_in_one_line_naming_what_they_lack(
    tmp_path: Path, name: str, lacks: list[str]
) -> None:
    path = WEB_IFC / name
    run = _cli("bim", "frame", str(path), "--out", str(tmp_path / "job.yaml"))
    assert run.returncode == 2, run.stdout + run.stderr
    errors = [line for line in run.stderr.splitlines() if line.startswith("apprentice: error")]
    assert len(errors) == 1 and "Traceback" not in run.stderr
    assert "no wall framing to frame" in errors[0]
    for text in lacks:
        assert text in errors[0], errors[0]
    assert not (tmp_path / "job.yaml").exists()


def test_cli_says_an_ifc2x3_file_was_migrated(tmp_path: Path) -> None:
    path = author_wall(tmp_path / "old.ifc", schema="IFC2X3", panels=("back",))
    run = _cli("bim", "frame", str(path), "--out", str(tmp_path / "job.json"), "--json")
    assert run.returncode == 0, run.stderr
    assert f"{path}: IFC2X3 file, migrated to IFC4 in memory" in run.stderr
    assert json.loads(run.stdout)["counts"]["targets"] == 15


def test_write_site_round_trips_a_rotated_job_exactly(tmp_path: Path) -> None:
    from apprentice.site.file import load_site, write_site

    job = frame_ifc(author_wall(tmp_path / "w.ifc", yaw=30.0, openings=[WINDOW])).site
    for suffix in (".yaml", ".json"):
        first = tmp_path / f"a{suffix}"
        write_site(job, first)
        loaded = load_site(first)
        for a, b in zip(job.components, loaded.components, strict=True):
            assert [p.as_tuple() for p in a.poses] == [p.as_tuple() for p in b.poses], a.name
        assert [d.base.as_tuple() for d in job.cell] == [d.base.as_tuple() for d in loaded.cell]
        again = tmp_path / f"b{suffix}"
        write_site(loaded, again)
        assert again.read_text() == first.read_text()


def test_structure_near_the_job_becomes_obstacles(tmp_path: Path) -> None:
    from apprentice.site.file import load_site, write_site

    result = frame_ifc(author_wall(tmp_path / "w.ifc", extra=("slab", "steel", "glass")))
    obstacles = result.site.obstacles
    # the floor slab under the wall; the steel beam (8 m off) and the glazing (5 m off) are
    # farther than the obstacle distance (3 m) from the job
    assert [(o.type, o.kind) for o in obstacles] == [("IfcSlab", "structure")]
    slab = obstacles[0]
    assert sorted(slab.size) == pytest.approx(sorted((144 * IN + 2.0, 4.0, 0.2)))
    assert slab.pose.z == pytest.approx(-0.1)
    assert result.counts["obstacles"] == 1
    write_site(result.site, tmp_path / "job.yaml")
    assert load_site(tmp_path / "job.yaml").obstacles == obstacles
    # framing one wall of two: the other wall's framing is structure next to it
    two = author_wall(tmp_path / "two.ifc", walls=2, panels=())
    one = frame_ifc(two, wall="w1")
    others = [o for o in one.site.obstacles if o.attributes["why"] == "framing of another wall"]
    # the second wall starts 0.5 m past the first: its members up to 3 m from the job count
    assert 0 < len(others) < len(frame_ifc(two, wall="w2").site.targets) == 12
    job_end = one.bbox[1][0]
    for o in others:
        assert o.pose.x - max(o.size) / 2 <= job_end + 3.0 + 1e-9


def test_a_robot_ready_export_frames_its_targets_not_its_staging_stock(tmp_path: Path) -> None:
    from apprentice.bim.ifc_export import write_ifc_site

    job = frame_ifc(author_wall(tmp_path / "w.ifc")).site
    ready = write_ifc_site(job, tmp_path / "ready.ifc")
    again = frame_ifc(ready)
    assert again.counts["targets"] == len(job.targets) == 18
    assert any(
        w.startswith("skipped 18 staging stock of a robot-ready file") for w in again.warnings
    )


def test_export_keeps_walls_openings_materials_guids_and_fastener_sizes(tmp_path: Path) -> None:
    import ifcopenshell
    import ifcopenshell.util.element
    import ifcopenshell.validate

    from apprentice.bim.ifc_export import write_ifc_site
    from apprentice.bim.ifc_import import load_ifc_site
    from apprentice.site.file import site_to_mapping

    source = author_wall(tmp_path / "w.ifc", openings=[WINDOW], yaw=30.0)
    result = frame_ifc(source)
    out = write_ifc_site(result.site, tmp_path / "job.ifc", openings=result.wall_openings)
    logger = ifcopenshell.validate.json_logger()
    ifcopenshell.validate.validate(str(out), logger, express_rules=True)
    assert [s for s in logger.statements if s.get("level") == "error"] == []
    model = ifcopenshell.open(str(out))
    original = ifcopenshell.open(str(source))
    # the source wall (an assembly here) keeps its GlobalId; it aggregates a new
    # robot-ready frame assembly, which aggregates every target and fastener
    (frame,) = [a for a in model.by_type("IfcElementAssembly") if a.ObjectType == ROBOT_FRAME]
    wall = frame.Decomposes[0].RelatingObject
    assert wall.GlobalId == original.by_type("IfcElementAssembly")[0].GlobalId
    assert frame.GlobalId != wall.GlobalId
    parts = [p for p in ifcopenshell.util.element.get_decomposition(wall) if p != frame]
    assert len([p for p in parts if not p.is_a("IfcOpeningElement")]) == len(
        result.site.targets
    ) + len(_fasteners(result.site))
    # source GlobalIds kept on the pieces
    source_ids = {e.GlobalId for e in original.by_type("IfcMember") + original.by_type("IfcPlate")}
    kept = {e.GlobalId for e in model.by_type("IfcMember") + model.by_type("IfcPlate")}
    assert source_ids <= kept
    # the window opening voids the wall
    (opening,) = model.by_type("IfcOpeningElement")
    assert opening.VoidsElements[0].RelatingBuildingElement == wall
    # materials
    names = {m.Name for m in model.by_type("IfcMaterial")}
    assert {"Wood SPF lumber", "Wood OSB sheathing", "Gypsum Gypsum board"} <= names
    # fastener length and diameter, on the entity and in Pset_MechanicalFastenerCommon
    fasteners = model.by_type("IfcMechanicalFastener")
    assert len(fasteners) == result.counts["fasteners"]
    for f in fasteners:
        common = ifcopenshell.util.element.get_pset(f, "Pset_MechanicalFastenerCommon")
        assert common["NominalLength"] == pytest.approx(f.NominalLength)
        assert common["NominalDiameter"] == pytest.approx(f.NominalDiameter)
        assert 0.03 < f.NominalLength < 0.1 and 0.002 < f.NominalDiameter < 0.005
    # reads back as the same site, and frames back to the same job
    assert site_to_mapping(load_ifc_site(out)) == site_to_mapping(result.site)
    again = frame_ifc(out)
    skipped = {"skipped in openings"}
    assert {k: v for k, v in again.counts.items() if k not in skipped} == {
        k: v for k, v in result.counts.items() if k not in skipped
    }


def test_obstacles_survive_export_and_import_and_other_elements_become_structure(
    tmp_path: Path,
) -> None:
    import ifcopenshell
    import ifcopenshell.api.spatial

    from apprentice.bim.ifc_export import write_ifc_site
    from apprentice.bim.ifc_import import load_ifc_site

    job = frame_ifc(author_wall(tmp_path / "w.ifc", extra=("slab",), panels=("back",))).site
    assert len(job.obstacles) == 1
    out = write_ifc_site(job, tmp_path / "job.ifc")
    assert load_ifc_site(out).obstacles == job.obstacles
    # an element the job does not build (no RBT_Table9): the frame the boards go on
    model = ifcopenshell.open(str(out))
    storey = model.by_type("IfcBuildingStorey")[0]
    stud = model.by_type("IfcMember")[0]
    copy = ifcopenshell.api.root.create_entity(model, ifc_class="IfcMember", name="old stud")
    copy.ObjectPlacement = stud.ObjectPlacement
    copy.Representation = stud.Representation
    ifcopenshell.api.spatial.assign_container(model, products=[copy], relating_structure=storey)
    model.write(str(tmp_path / "more.ifc"))
    site = load_ifc_site(tmp_path / "more.ifc")
    extra = [o for o in site.obstacles if o.kind == "structure" and o.type == "IfcMember"]
    assert len(extra) == 1 and extra[0].attributes["ifc_source"].startswith(f"#{copy.id()} ")
    assert max(extra[0].size) > 1.0  # a whole stud, not a point


def test_a_large_job_is_written_fast_and_still_round_trips_exactly(tmp_path: Path) -> None:
    from apprentice.site.file import LARGE_SITE, load_site, write_site

    rules = (REPO / "src/apprentice/data/rules/wood-framing.yaml").read_text(encoding="utf-8")
    (tmp_path / "long.yaml").write_text(rules.replace("track_length: 12.0", "track_length: 60.0"))
    path = author_wall(tmp_path / "row.ifc", walls=8, double_top=True, openings=[WINDOW])
    job = frame_ifc(path, tmp_path / "long.yaml").site
    assert len(job.components) > LARGE_SITE  # the C emitter's path
    write_site(job, tmp_path / "a.yaml")
    back = load_site(tmp_path / "a.yaml")
    assert [p.as_tuple() for c in back.components for p in c.poses] == [
        p.as_tuple() for c in job.components for p in c.poses
    ]
    write_site(back, tmp_path / "b.yaml")
    assert (tmp_path / "b.yaml").read_text() == (tmp_path / "a.yaml").read_text()
