"""IFC integrity: a fastener that lost its robot property set, placement cycles and
placement chains too deep to be real are refused by every command that reads IFC."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from apprentice.bim.ifc_file import MAX_PLACEMENT_DEPTH, check_placement_graph
from apprentice.cli import main
from apprentice.errors import InputError

EXAMPLES = Path(__file__).resolve().parents[1] / "src" / "apprentice" / "data" / "examples"
SHEATHING = EXAMPLES / "sheathing.ifc"
TEACHER = str(EXAMPLES / "teacher-case-studies.yaml")


def _fastener_lines(text: str) -> dict[str, str]:
    """{fastener entity id: the IfcRelDefinesByProperties line giving it RBT_Table9}."""
    found = {}
    for number in re.findall(r"^#(\d+)=IFCMECHANICALFASTENER\(", text, re.M):
        match = re.search(
            rf"^#\d+=IFCRELDEFINESBYPROPERTIES\([^;]*\(#{number}\),#\d+\);\n", text, re.M
        )
        assert match is not None
        found[number] = match.group(0)
    return found


def _without_pset(tmp_path: Path) -> tuple[Path, str]:
    text = SHEATHING.read_text(encoding="utf-8")
    lines = _fastener_lines(text)
    assert len(lines) == 4  # the sheathing's four nails
    number, line = sorted(lines.items())[0]
    broken = tmp_path / "lost-pset.ifc"
    broken.write_text(text.replace(line, ""), encoding="utf-8")  # one line deleted
    return broken, number


def test_the_example_passes_validate(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bim", "validate", str(SHEATHING)]) == 0
    assert "valid" in capsys.readouterr().out


@pytest.mark.parametrize(
    "command",
    [
        ["bim", "validate", "{ifc}"],
        ["bim", "import", "{ifc}", "--out", "{tmp}/site.yaml"],
        ["simulate", "{ifc}", "--teacher", TEACHER],
    ],
)
def test_a_fastener_without_its_property_set_is_reported(
    command: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    broken, number = _without_pset(tmp_path)
    args = [a.format(ifc=broken, tmp=tmp_path) for a in command]
    assert main(args) == 2
    captured = capsys.readouterr()
    err = captured.err
    assert err.count("\n") == 1, err
    assert f"#{number}" in err and "RBT_Table9" in err and "fastener" in err
    assert "valid" not in captured.out
    assert not (tmp_path / "site.yaml").exists()


def _with_cycle(tmp_path: Path) -> tuple[Path, str, str]:
    text = SHEATHING.read_text(encoding="utf-8")
    # the storey's placement (#18, relative to the building's #15) made relative to a
    # nail's placement, which is relative to the storey: #18 -> #75 -> #18
    storey = re.search(r"^#(\d+)=IFCLOCALPLACEMENT\(#(\d+),", text, re.M)
    assert storey is not None
    fastener = re.search(r"^#\d+=IFCMECHANICALFASTENER\([^;]*?,#(\d+),#\d+,", text, re.M)
    assert fastener is not None
    # pick the placement every element hangs on: the one the fastener's placement names
    nail_placement = fastener.group(1)
    parent = re.search(rf"^#{nail_placement}=IFCLOCALPLACEMENT\(#(\d+),", text, re.M)
    assert parent is not None
    host = parent.group(1)
    line = re.search(rf"^#{host}=IFCLOCALPLACEMENT\(#(\d+),", text, re.M)
    assert line is not None
    cyclic = text.replace(line.group(0), f"#{host}=IFCLOCALPLACEMENT(#{nail_placement},", 1)
    path = tmp_path / "cycle.ifc"
    path.write_text(cyclic, encoding="utf-8")
    return path, host, nail_placement


@pytest.mark.parametrize(
    "command",
    [
        ["bim", "validate", "{ifc}"],
        ["bim", "import", "{ifc}", "--out", "{tmp}/site.yaml"],
        ["bim", "frame", "{ifc}", "--out", "{tmp}/frame.yaml"],
        ["simulate", "{ifc}", "--teacher", TEACHER],
    ],
)
def test_a_placement_cycle_is_refused_everywhere_with_its_ids(
    command: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, host, nail = _with_cycle(tmp_path)
    assert main([a.format(ifc=path, tmp=tmp_path) for a in command]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert "placement cycle" in err and f"#{host}" in err and f"#{nail}" in err
    assert "recursion" not in err


def _chain_model(length: int):  # type: ignore[no-untyped-def]
    import ifcopenshell

    model = ifcopenshell.file(schema="IFC4")
    origin = model.createIfcAxis2Placement3D(model.createIfcCartesianPoint((0.0, 0.0, 0.0)))
    placement = None
    for _ in range(length):
        placement = model.createIfcLocalPlacement(placement, origin)
    return model, placement


def test_a_placement_chain_too_deep_is_refused_without_recursion(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    model, _ = _chain_model(MAX_PLACEMENT_DEPTH + 50)
    with pytest.raises(InputError, match=f"deeper than {MAX_PLACEMENT_DEPTH}"):
        check_placement_graph(model, "deep.ifc")
    # as a file, through the command line
    path = tmp_path / "deep.ifc"
    model.write(str(path))
    assert main(["bim", "validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"deeper than {MAX_PLACEMENT_DEPTH}" in err


def test_an_ordinary_chain_passes(tmp_path: Path) -> None:
    model, _ = _chain_model(MAX_PLACEMENT_DEPTH)
    check_placement_graph(model, "ok.ifc")  # deep but within the limit: no error


def test_a_placement_relative_to_itself_is_a_cycle() -> None:
    model, last = _chain_model(3)
    last.PlacementRelTo = last
    with pytest.raises(InputError, match=rf"placement cycle: #{last.id()} -> #{last.id()}"):
        check_placement_graph(model, "self.ifc")
