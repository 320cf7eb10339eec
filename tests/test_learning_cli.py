"""`--learning`, `--approval`, `reproduce --learning improved`, `explain LOG STEP`, serve."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from apprentice.cli import main
from apprentice.knowledge.improved import ImprovedProposalPolicy
from apprentice.knowledge.kb import open_kb
from apprentice.sequencing.confidence import ConfidentApproval

from builders import sheathing_teacher, two_panel_sheathing

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "src" / "apprentice" / "data" / "examples"
FRAME = str(EXAMPLES / "wooden_frame.yaml")
FRAME_TEACHER = str(EXAMPLES / "teacher-wooden-frame.yaml")


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_reproduce_improved_json_has_the_same_shape(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "reproduce", "--json", "--learning", "improved")
    assert code == 0
    data = json.loads(out)
    code, paper_out, _ = run(capsys, "reproduce", "--json")
    paper = json.loads(paper_out)
    assert code == 0 and paper["match"] and paper["learning"] == "paper"
    assert data["learning"] == "improved" and set(data) == set(paper)
    for ours, theirs in zip(data["table10"], paper["table10"], strict=True):
        assert set(ours) == set(theirs) and set(ours["ours"]) == set(theirs["ours"])
        assert ours["paper"] == theirs["paper"]
    assert sum(r["ours"]["demonstrated"] for r in data["table10"]) <= 10
    assert data["wooden_frame"]["ours"]["demonstrated"] <= 7
    assert {"asked", "auto_irreversible"} <= set(data["wooden_frame"]["ours"])
    code, text, _ = run(capsys, "reproduce", "--learning", "improved")
    assert code == 0 and "improved learning" in text


def test_simulate_confident_with_a_standing_nail_then_explain(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    kb, log = str(tmp_path / "kb.sqlite"), tmp_path / "run.jsonl"
    code, out, _ = run(capsys, "simulate", FRAME, "--teacher", FRAME_TEACHER, "--kb", kb, "--json")
    assert code == 0 and json.loads(out)["total"]["asked"] == 191
    code, out, _ = run(
        capsys,
        *("simulate", FRAME, "--teacher", FRAME_TEACHER, "--kb", kb, "--json"),
        *("--learning", "improved", "--approval", "confident", "--standing", "Nail"),
        *("--log", str(log)),
    )
    assert code == 0
    total = json.loads(out)["total"]
    assert total["auto_irreversible"] == 24
    assert total["asked"] <= 0.25 * (total["demonstrated"] + total["learned"])
    lines = [json.loads(line) for line in log.read_text().splitlines()]
    auto = next(line for line in lines if str(line["by"]).startswith("policy:"))
    assert auto["explanation"]["confidence"] >= 0.75
    code, out, _ = run(capsys, "explain", str(log), str(auto["step"]), "--json")
    assert code == 0
    data = json.loads(out)
    assert data["evidence"]["match"] == "exact" and data["proposal"] == auto["primitive"]
    code, text, _ = run(capsys, "explain", str(log), str(auto["step"]))
    assert code == 0 and "confidence" in text and "matched      exact key" in text
    first = lines[0]
    code, text, _ = run(capsys, "explain", str(log), str(first["step"]))
    assert code == 0 and "default transition 5" in text


def test_bad_supervision_flags_exit_2(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    base = ("simulate", FRAME, "--teacher", FRAME_TEACHER)
    code, _, err = run(capsys, *base, "--approval", "confident", "--standing", "Grasp")
    assert code == 2 and "not irreversible" in err
    code, _, err = run(capsys, *base, "--standing", "Nail")
    assert code == 2 and "--approval confident" in err
    code, _, err = run(capsys, *base, "--approval", "confident", "--threshold", "2")
    assert code == 2 and "threshold" in err
    code, _, err = run(capsys, "explain", str(tmp_path / "missing.jsonl"), "3")
    assert code == 2
    log = tmp_path / "one.jsonl"
    log.write_text(json.dumps({"step": 1, "decided_by": "default", "primitive": "Start"}) + "\n")
    code, _, err = run(capsys, "explain", str(log), "9")
    assert code == 2 and "no step 9" in err and "steps 1..1" in err


def test_replay_accepts_the_learning_mode(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    log = tmp_path / "run.jsonl"
    code, _, _ = run(capsys, "simulate", FRAME, "--teacher", FRAME_TEACHER, "--log", str(log))
    assert code == 0
    code, out, _ = run(capsys, "replay", str(log), FRAME, "--learning", "improved", "--json")
    assert code == 0
    total = json.loads(out)["total"]
    assert total["steps"] == 158 and total["demonstrated"] == 7  # improved proposes more


def test_the_server_passes_learning_and_approval_to_its_sessions(tmp_path: Path) -> None:
    pytest.importorskip("fastapi")
    pytest.importorskip("httpx")
    from fastapi.testclient import TestClient

    from apprentice.jobs.run import run_site
    from apprentice.server.app import create_app
    from apprentice.server.users import UserStore

    users = UserStore(tmp_path / "users.json")
    token = users.add("alice", "operator")
    kb = open_kb(None)
    run_site(two_panel_sheathing(), sheathing_teacher(), kb)
    app = create_app(
        [two_panel_sheathing()],
        kb,
        users,
        confirm_targets=False,
        proposal_policy=ImprovedProposalPolicy(),
        approval_policy=ConfidentApproval("sue", 0.99),
    )
    client = TestClient(app)
    state = client.get("/api/state", headers={"Authorization": f"Bearer {token}"}).json()
    decision = state["state"]["decision"]
    assert decision["kind"] == "choose"
    evidence = decision["proposal"]["evidence"]
    assert evidence["match"] == "exact" and 0 < evidence["confidence"] < 0.99
    assert "reason" in evidence and "successes" in evidence
