"""`bim validate` of a robot-ready export: where-rules (grouped by rule), the shipped IDS
(ifctester) and its failures as BCF (bcf-client), on real exports of authored walls."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("ifcopenshell")
pytest.importorskip("ifctester")
pytest.importorskip("bcf")

import ifc_authoring as authoring
from apprentice.bim.framing import frame_ifc
from apprentice.bim.ifc_export import write_ifc_site
from apprentice.bim.validate import validate_file


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "apprentice.cli", *args], capture_output=True, text=True, check=False
    )


@pytest.fixture(scope="module")
def export(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("export")
    result = frame_ifc(authoring.nailed_wall(tmp / "nailed.ifc"))
    return write_ifc_site(result.site, tmp / "job.ifc", openings=result.wall_openings)


def _broken(export: Path, tmp_path: Path) -> tuple[Path, list[Any]]:
    """The export with 5 fasteners unsized and every assembly's ObjectType removed (which
    breaks IfcElementAssembly.CorrectPredefinedType: USERDEFINED needs an ObjectType)."""
    import ifcopenshell

    model = ifcopenshell.open(str(export))
    unsized = model.by_type("IfcMechanicalFastener")[:5]
    for nail in unsized:
        nail.NominalLength = None
    for assembly in model.by_type("IfcElementAssembly"):
        assembly.ObjectType = None
    path = tmp_path / "broken.ifc"
    model.write(str(path))
    return path, unsized


def test_the_export_passes_the_shipped_ids(export: Path, tmp_path: Path) -> None:
    run = _cli("bim", "validate", str(export), "--ids", "--json")
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout)
    assert report["valid"] and report["ids"]["failing_elements"] == 0
    rules = report["ids"]["rules"]
    assert len(rules) == 9 and all(r["passed"] for r in rules)
    import ifcopenshell

    fasteners = len(ifcopenshell.open(str(export)).by_type("IfcMechanicalFastener"))
    sized = [r for r in rules if r["specification"] == "fasteners are sized"]
    assert fasteners > 0 and [r["applicable"] for r in sized] == [fasteners, fasteners]


def test_failures_are_grouped_by_rule_with_counts_and_written_as_bcf(
    export: Path, tmp_path: Path
) -> None:
    from bcf.v2.bcfxml import BcfXml

    path, unsized = _broken(export, tmp_path)
    bcf = tmp_path / "issues.bcf"
    for _ in range(2):  # the second run uses the cached compiled where-rules
        run = _cli("bim", "validate", str(path), "--ids", "--bcf", str(bcf))
        assert run.returncode == 2
        errors = run.stderr.splitlines()
        assert len(errors) == 2, run.stderr  # one line per broken rule, not per entity
        assert "2 entities: IfcElementAssembly.CorrectPredefinedType" in errors[0]
        assert "fasteners are sized: The NominalLength shall be provided: 5 of" in errors[1]
    opened = BcfXml.load(str(bcf))
    topics = opened.topics
    assert len(topics) == 5  # one per failing element
    titles = sorted(t.topic.title for t in topics.values())
    opened.close()
    assert sorted(n.GlobalId for n in unsized) == sorted(t.rsplit(" - ", 1)[1] for t in titles)


def test_a_broken_ids_file_is_refused_in_one_line(export: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.ids"
    bad.write_text("<ids>not IDS</ids>")
    run = _cli("bim", "validate", str(export), "--ids", str(bad))
    assert run.returncode == 2 and len(run.stderr.splitlines()) == 1
    assert f"{bad}: not a valid IDS 1.0 file" in run.stderr


def test_validate_file_reports_ids_rules_in_its_json(export: Path, tmp_path: Path) -> None:
    path, _ = _broken(export, tmp_path)
    found = validate_file(path, ids=None, bcf=tmp_path / "x.bcf")
    failed = [r for r in found.report["ids"]["rules"] if not r["passed"]]
    assert [r["failed"] for r in failed] == [5]
    assert found.report["bcf"]["topics"] == 5
