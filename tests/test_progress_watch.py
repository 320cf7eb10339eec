"""A run whose every step succeeds but whose workpiece never finishes stops (exit 1)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from apprentice.cli import main

EXAMPLES = Path(__file__).resolve().parents[1] / "src" / "apprentice" / "data" / "examples"


def test_a_job_going_round_in_circles_stops_with_exit_1_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Every Release drifts: the board never stays on its target, so the co-worker places
    # it again and again, every step "ok". The per-workpiece step budget ends it.
    data = yaml.safe_load((EXAMPLES / "sheathing.yaml").read_text(encoding="utf-8"))
    data.setdefault("simulation", {})["faults"] = [
        {"primitive": "Release", "kind": "drift", "times": 100000}
    ]
    site = tmp_path / "site.yaml"
    site.write_text(yaml.safe_dump(data), encoding="utf-8")
    kb = tmp_path / "kb.sqlite"
    teacher = EXAMPLES / "teacher-case-studies.yaml"
    code = main(["simulate", str(site), "--teacher", str(teacher), "--kb", str(kb)])
    err = capsys.readouterr().err
    assert code == 1
    assert err.count("\n") == 1 and "no_progress" in err
    assert "go round in circles on panel-1" in err and "steps without finishing it" in err
    assert not kb.exists()  # the run's KB was rolled back and removed


def test_a_teacher_releasing_before_the_target_is_refused_by_the_scene(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    teacher = yaml.safe_load((EXAMPLES / "teacher-case-studies.yaml").read_text(encoding="utf-8"))
    # Release the board back onto the stack right after grasping it: found by the fuzzer,
    # this once ran forever (Grasp, Release, Reach(material), Grasp, ...). Release now
    # needs the board At its target: the co-worker, like a person, reaches the target
    # first and releases there.
    teacher["upper"] = [
        "Reach(material)",
        "Grasp",
        "Release",
        "Reach(target)",
        "start_connection",
        "start_material_processing",
        "Withdraw",
    ]
    path = tmp_path / "teacher.yaml"
    path.write_text(yaml.safe_dump(teacher), encoding="utf-8")
    log = tmp_path / "job.jsonl"
    code = main(
        ["simulate", str(EXAMPLES / "sheathing.yaml"), "--teacher", str(path), "--log", str(log)]
    )
    assert code == 0, capsys.readouterr().err
    upper = [
        line["primitive"]
        for line in map(json.loads, log.read_text(encoding="utf-8").splitlines())
        if line["layer"] == "upper" and line["decided_by"] != "default"
    ]
    assert upper == [
        "Reach(material)",
        "Grasp",
        "Reach(target)",
        "Release",
        "start_connection",
        "Withdraw",
    ]


@pytest.mark.parametrize(
    ("noise", "words"), [({"orientation": 1e308}, "orientation"), ({"position": 5}, "position")]
)
def test_absurd_detection_noise_is_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], noise: dict[str, float], words: str
) -> None:
    data = yaml.safe_load((EXAMPLES / "sheathing.yaml").read_text(encoding="utf-8"))
    data.setdefault("simulation", {})["noise"] = noise
    site = tmp_path / "site.yaml"
    site.write_text(yaml.safe_dump(data), encoding="utf-8")
    teacher = EXAMPLES / "teacher-case-studies.yaml"
    assert main(["simulate", str(site), "--teacher", str(teacher)]) == 2
    err = capsys.readouterr().err
    assert "simulation.noise" in err and f"noise {words} must be <=" in err
