"""Playback: the served job records its decisions, executed motions and joint states;
the page's timeline reads them as JSON, Foxglove as MCAP (read back with ``mcap``)."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx")
pytest.importorskip("mcap")

from fastapi.testclient import TestClient

from apprentice.jobs.run import run_site
from apprentice.knowledge.kb import open_kb
from apprentice.server.app import create_app
from apprentice.server.recording import KINDS, read_mcap
from apprentice.server.users import UserStore

from builders import answer_query, sheathing_teacher, two_panel_sheathing


def _h(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def _run(client: TestClient, token: str, answers: int) -> dict[str, Any]:
    state: dict[str, Any] = client.get("/api/state", headers=_h(token)).json()["state"]
    for _ in range(answers):
        d = state["decision"]
        if d is None:
            break
        verb = "approve-with-plan" if "approve_with_plan" in d["verbs"] else "approve"
        r = client.post(
            f"/api/decisions/{d['id']}/{verb}{answer_query(d, verb)}", headers=_h(token)
        )
        assert r.status_code == 200, r.text
        state = r.json()["state"]
    return state


def test_a_job_is_recorded_and_written_as_mcap(tmp_path: Path) -> None:
    users = UserStore(tmp_path / "users.json")
    alice = users.add("alice", "operator")
    val = users.add("val", "viewer")
    kb = open_kb(None)
    run_site(two_panel_sheathing(), sheathing_teacher(), kb)
    record = tmp_path / "job.mcap"
    app = create_app([two_panel_sheathing()], kb, users, record=record)
    with TestClient(app) as client:
        assert client.get("/api/cell", headers=_h(alice)).status_code == 200  # joints by IK
        state = _run(client, alice, 12)
        steps = state["job"]["steps"]
        assert steps >= 8
        data = client.get("/api/playback", headers=_h(val)).json()
        entries = data["entries"]
        kinds = [e["kind"] for e in entries]
        assert kinds.count("decision") == 12
        motions = [e for e in entries if e["kind"] == "motion"]
        assert motions and all(m["joint_trajectory"] and m["joint_names"] for m in motions)
        assert {m["device"] for m in motions} <= set(data["limits"])
        joints = [e for e in entries if e["kind"] == "joint_state"]
        assert len(joints) == steps  # one per executed step
        # every recorded joint angle lies within its joint's limits
        for entry in joints:
            for device, q in entry["devices"].items():
                limits = data["limits"][device]
                assert len(q) == len(limits["joints"])
                for v, lo, hi in zip(q, limits["lower"], limits["upper"], strict=True):
                    assert lo - 1e-6 <= v <= hi + 1e-6, (device, v, lo, hi)
        assert [e["seq"] for e in entries] == sorted(e["seq"] for e in entries)
        r = client.get("/api/playback.mcap", headers=_h(val))
        assert r.status_code == 200 and r.content[:8] == b"\x89MCAP0\r\n"
        messages = read_mcap(io.BytesIO(r.content))
        assert [m["seq"] for _, m in messages] == [e["seq"] for e in entries]
        assert {topic for topic, _ in messages} == set(KINDS.values())
        assert client.get("/api/playback.mcap").status_code == 401
    # the server stopped: the whole recording is in the file
    with record.open("rb") as f:
        written = read_mcap(f)
    assert len(written) == len(entries)
    assert [m for _, m in written] == [m for _, m in messages]
