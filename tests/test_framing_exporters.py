"""`bim frame` on walls in the styles framing tools export (tests/ifc_authoring.py):
each frames sensibly or is refused in one line; none gives exit 0 with 0 fasteners."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("ifcopenshell")

import ifc_authoring as authoring
from apprentice.bim.framing import frame_ifc
from apprentice.errors import InputError
from ifc_walls import author_wall


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "apprentice.cli", *args], capture_output=True, text=True, check=False
    )


def _roles(result: Any) -> dict[str, int]:
    return {k: v for k, v in result.counts.items() if k.startswith("targets ")}


@pytest.fixture(scope="module")
def plain(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """The wall the styles say differently, authored plainly (IfcMember STUD / PLATE)."""
    path = tmp_path_factory.mktemp("plain") / "plain.ifc"
    return frame_ifc(author_wall(path, openings=[authoring.WINDOW], panels=("back",)))


def test_xbim_columns_and_beams_with_empty_ref_directions_frame(tmp_path: Path) -> None:
    path = authoring.xbim_house(tmp_path / "xbim.ifc")
    assert "IFCDIRECTION(())" in path.read_text()
    twin = frame_ifc(author_wall(tmp_path / "twin.ifc", walls=2, openings=[authoring.WINDOW]))
    result = frame_ifc(path)
    assert dict(result.counts) == dict(twin.counts)  # read as IfcOpenShell reads them
    (note,) = [w for w in result.warnings if "degenerate IfcDirection" in w]
    assert "of 8 elements as the default axis" in note


def test_an_over_long_sill_is_skipped_by_name_and_the_house_still_frames(tmp_path: Path) -> None:
    path = authoring.xbim_house(tmp_path / "xbim.ifc", long_sill=True)
    run = _cli("bim", "frame", str(path), "--out", str(tmp_path / "job.yaml"))
    assert run.returncode == 0, run.stderr
    (line,) = [w for w in run.stderr.splitlines() if "over 20 m long" in w]
    assert "skipped 1 framing members" in line and "(31.8 m)" in line
    one = _cli("bim", "frame", str(path), "--wall", "w1", "--out", str(tmp_path / "w1.yaml"))
    assert one.returncode == 0, one.stderr
    full = frame_ifc(path, wall="w1")
    assert full.counts["targets bottom-plate"] == 1 and full.counts["fasteners"] > 300


def test_a_cadwork_wall_in_german_without_types_frames_like_the_plain_one(
    tmp_path: Path, plain: Any
) -> None:
    result = frame_ifc(authoring.cadwork_wall(tmp_path / "cadwork.ifc"))
    assert _roles(result) == _roles(plain)
    assert result.counts["fasteners"] == plain.counts["fasteners"]
    names = {t.attributes["ifc_source"] for t in result.site.targets}
    assert len(names) == len(result.site.targets)


def test_an_hsbcad_assembly_in_a_wall_with_french_names_frames_like_the_plain_one(
    tmp_path: Path, plain: Any
) -> None:
    result = frame_ifc(authoring.hsbcad_wall(tmp_path / "hsbcad.ifc"))
    assert _roles(result) == _roles(plain)
    assert result.counts["fasteners"] == plain.counts["fasteners"]
    walls = {t.attributes["wall"] for t in result.site.targets}
    assert len(walls) == 1 and walls.pop().startswith("Mur 1 (")


def test_a_wall_in_metres_with_the_unit_set_to_mm_is_refused_naming_the_unit(
    tmp_path: Path,
) -> None:
    path = authoring.wrong_unit_wall(tmp_path / "unit.ifc")
    run = _cli("bim", "frame", str(path), "--out", str(tmp_path / "job.yaml"))
    assert run.returncode == 2
    (line,) = run.stderr.splitlines()
    assert line.startswith(f"apprentice: error: {path}: ")
    assert "members too small (lengths read in the file's unit, mm = 0.001 m" in line
    assert "below the physical minimum" in line
    assert not (tmp_path / "job.yaml").exists()


def test_plates_without_studs_are_refused(tmp_path: Path) -> None:
    import ifcopenshell

    path = author_wall(tmp_path / "plates.ifc", panels=())
    model = ifcopenshell.open(str(path))
    for member in model.by_type("IfcMember"):
        if member.PredefinedType == "STUD":
            model.remove(member)
    model.write(str(path))
    with pytest.raises(InputError) as info:
        frame_ifc(path)
    assert "no studs to frame" in str(info.value) and "m = 1 m" in str(info.value)


def test_members_that_do_not_touch_give_no_job(tmp_path: Path) -> None:
    import ifcopenshell

    path = author_wall(tmp_path / "apart.ifc", panels=())
    model = ifcopenshell.open(str(path))
    for member in model.by_type("IfcMember"):
        if member.Name.startswith("top plate"):
            model.remove(member)
        elif member.PredefinedType == "STUD":  # lift every stud 5 cm off the bottom plate
            location = member.ObjectPlacement.RelativePlacement.Location
            x, y, z = location.Coordinates
            location.Coordinates = (x, y, z + 0.05)
    model.write(str(path))
    run = _cli("bim", "frame", str(path), "--out", str(tmp_path / "job.yaml"))
    assert run.returncode == 2 and "0 fasteners" in run.stderr, run.stderr


def test_modelled_fasteners_are_kept_and_generated_only_where_absent(tmp_path: Path) -> None:
    import ifcopenshell

    path = authoring.nailed_wall(tmp_path / "nailed.ifc")
    nails = ifcopenshell.open(str(path)).by_type("IfcMechanicalFastener")
    plain = frame_ifc(author_wall(tmp_path / "plain.ifc", panels=()))
    result = frame_ifc(path)
    counts = result.counts
    assert counts["fasteners modelled (kept)"] == 4
    # the 4 end nails of those two stud / top plate joints are the designer's, not ours
    assert counts["fasteners generated"] == plain.counts["fasteners"] - 4
    assert counts["fasteners"] == plain.counts["fasteners"]
    kept = [c for c in result.site.components if c.attributes.get("rule") == "modelled"]
    assert {c.attributes["ifc_source"].split()[1].strip("()") for c in kept} == {
        n.GlobalId for n in nails
    }
    assert all(c.attributes["into"].startswith("stud-") for c in kept)
    assert all(c.attributes["through"] == "top-plate-1" for c in kept)
    assert {round(c.pose.position[2], 4) for c in kept} == {round(96 * 0.0254 + 1.5 * 0.0254, 4)}
    assert any("kept 4 modelled fasteners on 2 member pairs" in w for w in result.warnings)


# --------------------------------------------------------------------------- merge-friendly export
def test_the_export_keeps_the_source_wall_and_storey_and_adds_a_robot_frame(
    tmp_path: Path,
) -> None:
    import ifcopenshell
    import ifcopenshell.util.element
    import ifcopenshell.validate

    from apprentice.bim.ifc_export import write_ifc_site
    from apprentice.bim.ifc_import import load_ifc_site
    from apprentice.bim.ifc_merge import ROBOT_FRAME
    from apprentice.site.file import site_to_mapping

    source = authoring.nailed_wall(tmp_path / "nailed.ifc")
    original = ifcopenshell.open(str(source))
    # the designer's wall is an IfcWall aggregating the assembly of members and nails
    src_storey = original.by_type("IfcBuildingStorey")[0]
    result = frame_ifc(source)
    out = write_ifc_site(result.site, tmp_path / "job.ifc")
    logger = ifcopenshell.validate.json_logger()
    ifcopenshell.validate.validate(str(out), logger, express_rules=True)
    assert [s for s in logger.statements if s.get("level") == "error"] == []
    model = ifcopenshell.open(str(out))
    (src_wall,) = original.by_type("IfcElementAssembly")
    wall = model.by_guid(src_wall.GlobalId)
    assert wall.is_a() == src_wall.is_a() and wall.Name == src_wall.Name
    storey = ifcopenshell.util.element.get_container(wall)
    assert (storey.GlobalId, storey.Name) == (src_storey.GlobalId, src_storey.Name)
    (frame,) = [e for e in model.by_type("IfcElementAssembly") if e.ObjectType == ROBOT_FRAME]
    assert frame.Decomposes[0].RelatingObject == wall and frame.GlobalId != wall.GlobalId
    fasteners = model.by_type("IfcMechanicalFastener")
    assert len(fasteners) == result.counts["fasteners"]
    for nail in fasteners:  # each belongs to the frame it joins, typed with its size
        assert nail.Decomposes[0].RelatingObject == frame
        kind = ifcopenshell.util.element.get_type(nail)
        assert kind.is_a("IfcMechanicalFastenerType")
        assert kind.NominalLength == pytest.approx(nail.NominalLength)
        assert kind.NominalDiameter == pytest.approx(nail.NominalDiameter)
    for nail in original.by_type("IfcMechanicalFastener"):  # the modelled nails keep ids
        assert model.by_guid(nail.GlobalId).is_a("IfcMechanicalFastener")
    studs = [m for m in model.by_type("IfcMember") if m.Name.startswith("stud-")]
    qto = ifcopenshell.util.element.get_pset(studs[0], "Qto_MemberBaseQuantities")
    assert qto["Length"] == pytest.approx(96 * 0.0254 - 1.5 * 0.0254, abs=1e-6)
    assert qto["NetVolume"] == pytest.approx(qto["Length"] * 1.5 * 3.5 * 0.0254**2, rel=1e-6)
    # round trip: the same site, and framing the export gives the same job
    assert site_to_mapping(load_ifc_site(out)) == site_to_mapping(result.site)
    again = frame_ifc(out)
    assert again.counts["targets"] == result.counts["targets"]
    assert {t.attributes["wall"] for t in again.site.targets} == {
        t.attributes["wall"] for t in result.site.targets
    }


def test_an_ifcwall_stays_an_ifcwall_in_the_export(tmp_path: Path) -> None:
    import ifcopenshell

    from apprentice.bim.ifc_export import write_ifc_site

    source = author_wall(tmp_path / "w.ifc", container="wall", walls=2, panels=("back",))
    result = frame_ifc(source)
    out = write_ifc_site(result.site, tmp_path / "job.ifc")
    model = ifcopenshell.open(str(out))
    ids = {w.GlobalId for w in ifcopenshell.open(str(source)).by_type("IfcWall")}
    assert {w.GlobalId for w in model.by_type("IfcWall")} == ids
    assert len(model.by_type("IfcBuildingStorey")) == 1


def test_face_nails_through_two_studs_report_how_far_they_come_out(plain: Any) -> None:
    # 16d (3-1/2 in) king-to-jack face nails through two 1-1/2 in studs: 1/2 in out
    (line,) = [w for w in plain.warnings if "past the far face" in w]
    assert line.startswith("stud to stud face nail: ") and "up to 12.7 mm" in line
    n = plain.counts["fasteners protruding"]
    assert n == plain.counts["stud to stud face nail"] and f": {n} fasteners" in line
    nails = [c for c in plain.site.components if c.attributes.get("protrudes")]
    assert len(nails) == n
    assert all(float(c.attributes["protrudes"]) == pytest.approx(0.0127) for c in nails)


# --------------------------------------------------------------------------- schema reach
@pytest.mark.parametrize(
    ("schema", "declared", "nearest"),
    [
        ("IFC4", "IFC4RC4", "IFC4"),
        ("IFC4X3", "IFC4X3_RC2", "IFC4X3_ADD2"),
        ("IFC2X3", "IFC2X_FINAL", "IFC2X3"),
    ],
)
def test_pre_release_schema_names_are_read_as_the_nearest_schema_saying_so(
    tmp_path: Path, schema: str, declared: str, nearest: str
) -> None:
    base = author_wall(tmp_path / "base.ifc", schema=schema, panels=("back",))
    text = base.read_text(encoding="latin-1")
    tag = "IFC4X3_ADD2" if schema == "IFC4X3" else schema
    assert f"FILE_SCHEMA(('{tag}'))" in text
    renamed = tmp_path / "renamed.ifc"
    renamed.write_text(text.replace(f"FILE_SCHEMA(('{tag}'))", f"FILE_SCHEMA(('{declared}'))"))
    expected = frame_ifc(base)
    result = frame_ifc(renamed)
    assert dict(result.counts) == dict(expected.counts)
    (line,) = [w for w in result.warnings if "nearest schema" in w]
    assert line == (
        f"{renamed}: {declared} (a pre-release or older schema) read as {nearest}, "
        "the nearest schema IfcOpenShell has"
    )
    run = _cli("bim", "frame", str(renamed), "--out", str(tmp_path / "job.yaml"))
    assert run.returncode == 0 and line in run.stderr


def test_a_5_in_cripple_over_a_deep_header_is_framed_not_skipped(tmp_path: Path) -> None:
    # double top plate: the cripples over the 5-1/2 in header are 5 in (127 mm) long
    path = author_wall(tmp_path / "w.ifc", openings=[authoring.WINDOW], double_top=True, panels=())
    result = frame_ifc(path)
    assert result.counts["targets cripple"] == 4
    assert not [w for w in result.warnings if w.startswith("skipped")]


def test_an_ifc2x3_profile_of_composite_and_trimmed_curves_migrates_and_frames(
    tmp_path: Path,
) -> None:
    path = authoring.ifc2x3_curved_profile(tmp_path / "curves.ifc")
    assert "IFC2DCOMPOSITECURVE" in path.read_text() and "IFCTRIMMEDCURVE" in path.read_text()
    plain = frame_ifc(author_wall(tmp_path / "plain.ifc", schema="IFC2X3", panels=("back",)))
    result = frame_ifc(path)
    assert dict(result.counts) == dict(plain.counts)
    assert any("IFC2X3 file, migrated to IFC4 in memory" in w for w in result.warnings)
