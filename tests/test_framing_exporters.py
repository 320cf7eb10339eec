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
