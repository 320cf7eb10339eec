"""Framing rules on authored walls: double top plates, splices, openings, nail lengths.

Every count here follows from the wall's layout and the row of IRC 2018 Table
R602.3(1) the rule cites (see src/apprentice/data/rules/README.md).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("ifcopenshell")

from apprentice.bim.framing import frame_ifc
from apprentice.errors import InputError
from apprentice.site.model import Site
from ifc_walls import IN, STUD_W, Opening, author_wall

RULES = Path(__file__).resolve().parents[1] / "src" / "apprentice" / "data" / "rules"
LENGTH = 144 * IN
WINDOW = Opening(40 * IN, 76 * IN, 36 * IN, 84 * IN)


def _nails(site: Site, rule: str) -> list[Any]:
    return [c for c in site.components if c.family == "connection" and c.attributes["rule"] == rule]


def _roles(site: Site) -> dict[str, int]:
    out: dict[str, int] = {}
    for t in site.targets:
        out[t.attributes["role"]] = out.get(t.attributes["role"], 0) + 1
    return out


@pytest.fixture(scope="module")
def double(tmp_path_factory: pytest.TempPathFactory) -> Any:
    path = author_wall(
        tmp_path_factory.mktemp("w") / "double.ifc",
        double_top=True,
        panels=(),
        plate_joints=((48 * IN,), (96 * IN,)),
    )
    return frame_ifc(path)


def test_a_double_top_plate_is_a_top_and_a_cap_plate_not_cripples(double: Any) -> None:
    roles = _roles(double.site)
    assert roles == {"bottom-plate": 1, "stud": 10, "top-plate": 2, "cap-plate": 2}
    # every stud gets end nails through the lower top plate, none into the cap
    end = _nails(double.site, "stud-plate end nail")
    assert len(end) == 2 * 10
    caps = {t.name for t in double.site.targets if t.attributes["role"] == "cap-plate"}
    assert not any(n.attributes["through"] in caps for n in end)


def test_cap_plate_face_nails_at_16_in_and_splices_in_the_lap(double: Any) -> None:
    site = double.site
    face = _nails(site, "top plate to top plate face nail")
    # cap [0, 96] over plates [0, 48] and [48, 144]; cap [96, 144] over [48, 144]
    spans = [48, 48, 48]  # overlapped lengths (in)
    expected = sum(max(2, math.ceil((s - 0.75) / 16 - 1e-9) + 1) for s in spans)
    assert len(face) == expected
    by_line: dict[tuple[str, str], list[float]] = {}
    for n in face:
        assert n.pose.rotation()[2][2] == pytest.approx(-1.0)  # driven down through the cap
        by_line.setdefault((n.parent or "", n.attributes["joins"]), []).append(n.pose.x)
    for xs in by_line.values():
        assert np.all(np.diff(sorted(xs)) <= 16 * IN + 1e-9)
    splice = _nails(site, "double top plate splice")
    assert len(splice) == 2 * 8  # two joints (x = 48 in the plate, 96 in the cap), 8 each
    for n in splice:
        near = min(abs(n.pose.x - 48 * IN), abs(n.pose.x - 96 * IN))
        assert near <= 24 * IN + 1e-9
    # joints 48 in apart: no offset warning (R602.3.2 wants 24 in)
    # (16d through two 1-1/2 in plates come out 1/2 in: reported as such, nothing else)
    assert not any("splice" in w and "past the far face" not in w for w in double.warnings)


def test_splice_joints_too_close_are_reported(tmp_path: Path) -> None:
    path = author_wall(
        tmp_path / "close.ifc", double_top=True, panels=(), plate_joints=((48 * IN,), (60 * IN,))
    )
    result = frame_ifc(path)
    lines = [w for w in result.warnings if w.startswith("top plate splice")]
    assert lines and all("12 in away, 24 in required" in w for w in lines)


@pytest.fixture(scope="module")
def window(tmp_path_factory: pytest.TempPathFactory) -> Any:
    path = author_wall(tmp_path_factory.mktemp("w") / "window.ifc", openings=[WINDOW])
    return frame_ifc(path)


def test_kings_jacks_header_sill_and_cripples(window: Any) -> None:
    roles = _roles(window.site)
    assert roles["king-stud"] == 2 and roles["jack-stud"] == 2
    assert roles["header"] == 1 and roles["sill"] == 1
    assert (
        roles["cripple"] == 4
    )  # at 48 and 64 in (16 in layout), under the sill and over the header
    # 5.5 in header: no 16d end nails into the jacks, toe nails per 'Continuous header to stud'
    toe = _nails(window.site, "header-stud toe nail")
    assert len(toe) == 2 * 4
    assert {site_role(window.site, n.parent or "") for n in toe} == {"header"}
    assert {site_role(window.site, n.attributes["joins"]) for n in toe} == {"jack-stud"}
    assert any("header-1 is 5.5 in deep" in w and "jack-stud" in w for w in window.warnings)
    # king to jack: 16d face nails at 24 in o.c.
    kj = _nails(window.site, "stud to stud face nail")
    pairs = {(n.parent, n.attributes["joins"]) for n in kj}
    assert len(pairs) == 2 and all(len(p) == 2 for p in pairs)


def site_role(site: Site, name: str) -> str:
    return site.component(name).attributes["role"]


def test_sheathing_edges_at_a_window_cut_out_get_edge_spacing(window: Any) -> None:
    site = window.site
    osb = [
        n
        for n in site.components
        if n.family == "connection" and n.attributes["rule"].startswith("wood-structural")
    ]
    jacks = {t.name for t in site.targets if t.attributes["role"] == "jack-stud"}
    on_jacks = [n for n in osb if n.attributes["joins"] in jacks]
    assert on_jacks and all(n.attributes["rule"].endswith("(edge)") for n in on_jacks)
    for jack in jacks:
        zs = sorted(n.pose.z for n in on_jacks if n.attributes["joins"] == jack)
        assert np.all(np.diff(zs) <= 6 * IN + 1e-9)  # 6 in at panel edges, not 12 in
    # the line runs next to the cut-out's edge, on the jack
    for n in on_jacks:
        x = n.pose.x
        assert min(abs(x - WINDOW.x0), abs(x - WINDOW.x1)) <= STUD_W / 2 + 1e-9
    # no fastener in the window (3D: within the wall's depth)
    for n in osb:
        assert not (WINDOW.x0 < n.pose.x < WINDOW.x1 and WINDOW.z0 < n.pose.z < WINDOW.z1)


def test_a_nail_too_short_for_the_member_is_a_warning_naming_it(tmp_path: Path) -> None:
    text = (RULES / "wood-framing.yaml").read_text(encoding="utf-8")
    short = text.replace(
        "end_nail: {count: 2, fastener: 16d common nail 3-1/2 in x 0.162 in, length: 3.5,\n"
        "               diameter: 0.162}\n    # Toe",
        "end_nail: {count: 2, fastener: 6d common nail 2 in x 0.113 in, length: 2.0,\n"
        "               diameter: 0.113}\n    # Toe",
    )
    assert short != text
    (tmp_path / "short.yaml").write_text(short, encoding="utf-8")
    path = author_wall(tmp_path / "w.ifc", panels=())
    result = frame_ifc(path, tmp_path / "short.yaml")
    # 2 in through a 1.5 in plate leaves 0.5 in, 6 x 0.113 = 0.678 in required: toe nails
    lines = [w for w in result.warnings if "6d common nail 2 in x 0.113 in end nails" in w]
    assert len(lines) == 10  # one per stud under the top plate
    assert all(w.startswith("top-plate-1 is 1.5 in deep") for w in lines)
    assert all("cannot reach stud-" in w and "0.678 in penetration required" in w for w in lines)
    assert result.counts.get("stud-plate end nail", 0) == 0
    assert result.counts["stud-plate toe nail"] == 20 * 4
    # a toe nail too short to reach 6 D into the plate is not generated, and said so
    tiny = short.replace(
        "length: 2.5,\n               diameter: 0.131, angle: 30",
        "length: 1.5,\n               diameter: 0.131, angle: 30",
    )
    assert tiny != short
    (tmp_path / "tiny.yaml").write_text(tiny, encoding="utf-8")
    # ... and a wall whose every nail is too short is no job: refused, saying why
    with pytest.raises(InputError) as info:
        frame_ifc(path, tmp_path / "tiny.yaml")
    message = str(info.value)
    assert "0 fasteners" in message and "stud-plate toe nail: 8d" in message
    assert "through stud-" in message and "20 member pairs" in message


def test_the_cli_prints_each_kind_of_warning_once_with_how_many_more(tmp_path: Path) -> None:
    """A row of walls repeats each wall's warnings: one line per kind, the count, and
    ``--all-warnings`` for every line."""
    import subprocess
    import sys

    from apprentice.cli.bim import warning_lines

    rules = (RULES / "wood-framing.yaml").read_text(encoding="utf-8")
    (tmp_path / "long.yaml").write_text(rules.replace("track_length: 12.0", "track_length: 60.0"))
    path = author_wall(tmp_path / "row.ifc", walls=4, openings=[WINDOW])
    warnings = frame_ifc(path, tmp_path / "long.yaml").warnings
    headers = [w for w in warnings if "header-" in w and "cannot reach" in w]
    assert len(headers) == 4 * 2  # two jacks per wall
    shown = warning_lines(warnings)
    assert [w for w in shown if "cannot reach" in w] == [
        headers[0] + (" (and 7 more like it; --all-warnings lists them)")
    ]
    assert warning_lines(warnings, every=True) == list(warnings)
    assert warning_lines(["skipped 3 parts of IfcStair", "skipped 2 parts of IfcWindow"]) == [
        "skipped 3 parts of IfcStair",
        "skipped 2 parts of IfcWindow",
    ]
    cli = [sys.executable, "-m", "apprentice.cli", "bim", "frame", str(path)]
    cli += ["--rules", str(tmp_path / "long.yaml"), "--out", str(tmp_path / "job.yaml")]
    short = subprocess.run(cli, capture_output=True, text=True, check=True).stderr.splitlines()
    every = subprocess.run([*cli, "--all-warnings"], capture_output=True, text=True, check=True)
    assert len(short) == len(shown) < len(every.stderr.splitlines()) == len(warnings)
