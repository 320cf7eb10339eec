"""The command line: simulate, reproduce, replay, kb; bad input exits 2 and changes nothing."""

from __future__ import annotations

import hashlib
import json
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from apprentice.cli import main

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
CASES = EXAMPLES / "teacher-case-studies.yaml"


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_reproduce_json_equals_the_paper(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "reproduce", "--json")
    assert code == 0
    data = json.loads(out)
    assert [r["scenario"] for r in data["table10"]] == ["sheathing", "drywall", "timber"]
    for row in data["table10"]:
        for key in ("steps", "demonstrated", "learned", "default"):
            assert row["ours"][key] == row["paper"][key], (row["scenario"], key)
    frame = data["wooden_frame"]
    ours = [
        (w["steps"], w["demonstrated"], w["learned"], w["default"])
        for w in frame["ours"]["workpieces"]
    ]
    assert ours == [(7, 5, 0, 2), (7, 0, 5, 2), (48, 8, 21, 19), (48, 0, 29, 19), (48, 0, 29, 19)]
    assert frame["ours"]["metrics"]["default_transition_quality"] == 0.3861
    assert data["table10"][0]["ours"]["metrics"] == {
        "teaching_effort": 0.5,
        "teaching_quality": 0.5,
        "teaching_efficiency": 1.0,
        "default_transition_quality": 0.3793,
    }


def test_reproduce_plain_output_and_plots(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    code, out, _ = run(capsys, "reproduce", "--plot", str(tmp_path))
    assert code == 0
    assert "29 | 29" in out and "158 | 158" in out and "All figures match" in out
    for name in ("fig21_wooden_frame.png", "fig22_case_studies.png"):
        data = (tmp_path / name).read_bytes()
        assert data.startswith(b"\x89PNG") and len(data) > 5000


def test_three_simulate_commands_share_one_kb(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    kb = tmp_path / "robot.sqlite"
    got = []
    for scenario in ("sheathing", "drywall", "timber"):
        code, out, _ = run(
            capsys,
            "simulate",
            str(EXAMPLES / f"{scenario}.yaml"),
            "--teacher",
            str(CASES),
            "--kb",
            str(kb),
            "--json",
        )
        assert code == 0
        t = json.loads(out)["total"]
        got.append((t["steps"], t["demonstrated"], t["learned"], t["default"]))
    assert got == [(29, 9, 9, 11), (29, 2, 16, 11), (56, 9, 26, 21)]


def test_log_and_replay(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    log = tmp_path / "run.jsonl"
    code, out, _ = run(
        capsys,
        "simulate",
        str(EXAMPLES / "sheathing.yaml"),
        "--teacher",
        str(CASES),
        "--log",
        str(log),
        "--json",
    )
    assert code == 0
    lines = [json.loads(x) for x in log.read_text().splitlines()]
    assert len(lines) == 29
    for key in (
        "workpiece",
        "layer",
        "session",
        "sda",
        "decided_by",
        "proposal",
        "primitive",
        "parameters",
        "outcome",
        "time",
    ):
        assert key in lines[0]
    code, replayed, _ = run(capsys, "replay", str(log), str(EXAMPLES / "sheathing.yaml"), "--json")
    assert code == 0
    assert json.loads(replayed)["total"] == json.loads(out)["total"]


def test_kb_export_import_merge_show(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    a, b = tmp_path / "a.sqlite", tmp_path / "b.sqlite"
    run(
        capsys,
        "simulate",
        str(EXAMPLES / "sheathing.yaml"),
        "--teacher",
        str(CASES),
        "--kb",
        str(a),
        "--json",
    )
    code, _, _ = run(capsys, "kb", "export", str(a), "--out", str(tmp_path / "a.json"))
    assert code == 0
    exported = json.loads((tmp_path / "a.json").read_text())
    assert exported["format"] == "apprentice-knowledge" and exported["provenance"]
    code, _, _ = run(capsys, "kb", "import", str(tmp_path / "a.json"), "--kb", str(b))
    assert code == 0
    code, _, _ = run(capsys, "kb", "merge", str(b), str(a))
    assert code == 0
    code, out, _ = run(capsys, "kb", "show", str(b), "--json")
    shown = json.loads(out)
    upper = {
        (e["sda"], e["primitive"]): e["count"] for e in shown["entries"] if e["session"] == "M"
    }
    # a.json and a hold the same decisions (by decision id): counted once, not twice
    assert upper[("MT=1,RR=1,CC=1", "Reach(material)")] == 1
    assert len(shown["provenance"]) == len(exported["provenance"])
    code, out, _ = run(capsys, "kb", "show", str(b))
    # The default robot name is HOST/DEVICE (issue 22).
    assert "session C" in out and f"co-worker@{socket.gethostname()}/handling-arm" in out


BAD_SITES = {
    "missing parent": ("parent: panel-1", "parent: panel-9", "nail-1", "parent"),
    "unknown method": ("method: nailing", "method: hammering", "nail-1", "method"),
    "pose of the wrong length": (
        "pose: [[0.9, -0.59, 0.9, 0.0, 3.141592653589793, 0.0]]",
        "pose: [[0.9, -0.59, 0.9, 0.0, 3.141592653589793]]",
        "nail-1",
        "pose",
    ),
    "unknown unit": ("length: m", "length: furlong", None, "units.length"),
}


@pytest.mark.parametrize("case", sorted(BAD_SITES))
def test_malformed_site_exits_2_and_leaves_the_kb_byte_identical(
    case: str, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    kb = tmp_path / "kb.sqlite"
    run(
        capsys,
        "simulate",
        str(EXAMPLES / "sheathing.yaml"),
        "--teacher",
        str(CASES),
        "--kb",
        str(kb),
        "--json",
    )
    before = digest(kb)
    old, new, component, field = BAD_SITES[case]
    text = (EXAMPLES / "sheathing.yaml").read_text()
    assert old in text, f"example changed: {old!r} not found"
    bad = tmp_path / "bad-site.yaml"
    bad.write_text(text.replace(old, new, 1))
    code, out, err = run(capsys, "simulate", str(bad), "--teacher", str(CASES), "--kb", str(kb))
    assert code == 2 and out == ""
    assert "bad-site.yaml" in err and field.split(".")[-1] in err
    if component:
        assert f"component {component}" in err
    assert digest(kb) == before


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("Grasp", "Grab", "upper[1]"),
        ("nailing:", "hammering:", "operations.hammering"),
        ("upper:", "uper:", "uper"),
    ],
)
def test_malformed_teacher_exits_2(
    old: str, new: str, field: str, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    kb = tmp_path / "kb.sqlite"
    run(
        capsys,
        "simulate",
        str(EXAMPLES / "sheathing.yaml"),
        "--teacher",
        str(CASES),
        "--kb",
        str(kb),
        "--json",
    )
    before = digest(kb)
    bad = tmp_path / "teacher.yaml"
    bad.write_text(CASES.read_text().replace(old, new, 1))
    code, _, err = run(
        capsys, "simulate", str(EXAMPLES / "sheathing.yaml"), "--teacher", str(bad), "--kb", str(kb)
    )
    assert code == 2 and "teacher.yaml" in err and field in err
    assert digest(kb) == before


def test_not_a_kb_exits_2(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    fake = tmp_path / "kb.sqlite"
    fake.write_text("hello")
    code, _, err = run(
        capsys,
        "simulate",
        str(EXAMPLES / "sheathing.yaml"),
        "--teacher",
        str(CASES),
        "--kb",
        str(fake),
    )
    assert code == 2 and "kb.sqlite" in err
    assert fake.read_text() == "hello"


def test_console_script_runs_in_a_fresh_process(tmp_path: Path) -> None:
    exe = shutil.which("apprentice", path=str(Path(sys.executable).parent))
    assert exe, "the apprentice console script is not installed in this environment"
    result = subprocess.run(
        [
            exe,
            "simulate",
            str(EXAMPLES / "wooden_frame.yaml"),
            "--teacher",
            str(EXAMPLES / "teacher-wooden-frame.yaml"),
            "--json",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["total"]["steps"] == 158
