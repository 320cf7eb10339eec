"""The operator station's server side: the cell model, decision versions, one-click
approvals with the plan shown, pause/stop, forgetting, plain language, static files."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from apprentice.cell.model import build_cell
from apprentice.jobs.run import run_site
from apprentice.knowledge.base import KnowledgeStore, Provenance
from apprentice.knowledge.kb import open_kb
from apprentice.knowledge.memory import MemoryStore
from apprentice.knowledge.sqlite import SQLiteStore
from apprentice.server.app import create_app
from apprentice.server.users import UserStore

from builders import answer_query, sheathing_teacher, two_panel_sheathing


@pytest.fixture
def tokens(tmp_path: Path) -> tuple[UserStore, dict[str, str]]:
    store = UserStore(tmp_path / "users.json")
    made = {
        n: store.add(n, r)
        for n, r in (("alice", "operator"), ("bob", "operator"), ("sue", "supervisor"))
    }
    return store, made


def _client(tokens: tuple[UserStore, dict[str, str]], taught: bool = False) -> TestClient:
    kb = open_kb(None)
    if taught:  # a KB that has seen the job once: every step is proposed
        run_site(two_panel_sheathing(), sheathing_teacher(), kb)
    return TestClient(create_app([two_panel_sheathing()], kb, tokens[0]))


def _h(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def _state(client: TestClient, token: str) -> dict[str, Any]:
    data: dict[str, Any] = client.get("/api/state", headers=_h(token)).json()
    return data


def test_cell_serves_every_geom_and_the_arm_joints(tokens: Any) -> None:
    pytest.importorskip("mujoco")

    client = _client(tokens)
    cell = client.get("/api/cell", headers=_h(tokens[1]["alice"])).json()
    model = build_cell(two_panel_sheathing()).model
    assert len(cell["geoms"]) == model.ngeom
    assert len(cell["bodies"]) == model.nbody
    assert {g["type"] for g in cell["geoms"]} >= {"box", "capsule", "cylinder"}
    arm_joints = [j for d in cell["devices"].values() if d["kind"] == "arm" for j in d["joints"]]
    assert len(arm_joints) >= 12
    by_name = {j["name"]: j for j in cell["joints"]}
    for name in arm_joints:
        joint = by_name[name]
        assert joint["type"] == "hinge" and joint["limited"]
        assert (
            joint["range"][0] < joint["range"][1]
            and abs(sum(a * a for a in joint["axis"]) - 1) < 1e-6
        )
    # Materials and targets name their component and box centre; joints come live.
    assert {b.get("component") for b in cell["bodies"]} >= {"osb-1", "panel-1"}
    joints = _state(client, tokens[1]["alice"])["state"]["joints"]
    assert set(joints) == set(cell["devices"]) and all(len(q) == 6 for q in joints.values())


def test_a_proposal_comes_with_its_plan_and_one_approval_runs_both(tokens: Any) -> None:
    client = _client(tokens, taught=True)
    alice = tokens[1]["alice"]
    d = _state(client, alice)["state"]["decision"]
    assert d["kind"] == "target"
    client.post(f"/api/decisions/{d['id']}/approve{answer_query(d, 'approve')}", headers=_h(alice))
    d = _state(client, alice)["state"]["decision"]
    assert d["kind"] == "choose" and d["proposal"]["primitive"] == "Reach(material)"
    assert d["proposal"]["plan"]["waypoints"] >= 2 and "approve_with_plan" in d["verbs"]
    assert d["say"]["who"].startswith("robot's proposal, taught")
    steps = _state(client, alice)["state"]["job"]["steps"]
    r = client.post(
        f"/api/decisions/{d['id']}/approve-with-plan{answer_query(d, 'approve-with-plan')}",
        headers=_h(alice),
    )
    assert r.status_code == 200, r.text
    after = r.json()["state"]
    assert after["decision"]["proposal"]["primitive"] == "Grasp"
    assert after["job"]["steps"] == steps + 1
    assert after["log"][-1]["primitive"] == "Reach(material)" and after["log"][-1]["success"]
    assert any(n["text"].startswith("Done: ") for n in after["news"])


def test_an_action_on_a_decision_that_changed_is_refused_with_what_changed(tokens: Any) -> None:
    client = _client(tokens)
    alice, bob = tokens[1]["alice"], tokens[1]["bob"]
    d = _state(client, alice)["state"]["decision"]
    client.post(f"/api/decisions/{d['id']}/approve{answer_query(d, 'approve')}", headers=_h(alice))
    d = _state(client, alice)["state"]["decision"]
    client.post(
        f"/api/decisions/{d['id']}/demonstrate{answer_query(d, 'demonstrate')}",
        json={"choice": "Reach(material)"},
        headers=_h(bob),
    )
    plan = _state(client, alice)["state"]["decision"]
    assert plan["kind"] == "plan"
    # bob asks for another plan; alice's approval of the plan she saw must not take the new one
    assert (
        client.post(
            f"/api/decisions/{plan['id']}/another-plan{answer_query(plan, 'another-plan')}",
            headers=_h(bob),
        ).status_code
        == 200
    )
    r = client.post(
        f"/api/decisions/{plan['id']}/approve?version={plan['version']}", headers=_h(alice)
    )
    assert r.status_code == 409
    assert r.json()["changed"]["what"] == "bob asked for another plan"
    now = _state(client, alice)["state"]["decision"]
    assert now["kind"] == "plan" and now["plan"]["alternative"] == 1
    assert [p["alternative"] for p in now["previous_plans"]] == [0]  # side by side
    # Going back to the earlier plan offers it again (the newer one is then the "previous").
    back = client.post(
        f"/api/decisions/{now['id']}/use-plan{answer_query(now, 'use-plan')}",
        json={"alternative": 0},
        headers=_h(alice),
    )
    assert back.status_code == 200, back.text
    now = back.json()["state"]["decision"]
    assert now["plan"]["alternative"] == 0
    assert [p["alternative"] for p in now["previous_plans"]] == [1]
    stale = client.post(f"/api/decisions/{now['id']}/approve?version=99", headers=_h(alice))
    assert stale.status_code == 409 and "changed after you saw it" in stale.json()["detail"]
    assert _state(client, alice)["state"]["decision"]["id"] == now["id"]


def test_pause_and_stop_refuse_approvals_until_a_supervisor_resumes(tokens: Any) -> None:
    client = _client(tokens)
    alice, sue = tokens[1]["alice"], tokens[1]["sue"]
    d = _state(client, alice)["state"]["decision"]
    assert client.post("/api/stop", headers=_h(alice)).status_code == 200
    halted = _state(client, alice)["state"]
    assert halted["halt"]["state"] == "stopped" and halted["halt"]["by"] == "alice"
    r = client.post(
        f"/api/decisions/{d['id']}/approve{answer_query(d, 'approve')}", headers=_h(alice)
    )
    assert r.status_code == 423 and "until a supervisor resumes" in r.json()["detail"]
    assert client.post("/api/resume", headers=_h(alice)).status_code == 403
    halt = _state(client, sue)["state"]["halt"]
    assert client.post("/api/resume", headers=_h(sue)).status_code == 428  # which halt?
    assert (
        client.post(f"/api/resume?version={halt['version'] + 1}", headers=_h(sue)).status_code
        == 409
    )
    assert client.post(f"/api/resume?version={halt['version']}", headers=_h(sue)).status_code == 200
    assert _state(client, alice)["state"]["halt"] is None
    assert (
        client.post(
            f"/api/decisions/{d['id']}/approve{answer_query(d, 'approve')}", headers=_h(alice)
        ).status_code
        == 200
    )


def test_choices_that_do_not_fit_the_scene_say_why(tokens: Any) -> None:
    client = _client(tokens)
    alice = tokens[1]["alice"]
    d = _state(client, alice)["state"]["decision"]
    client.post(f"/api/decisions/{d['id']}/approve{answer_query(d, 'approve')}", headers=_h(alice))
    choices = {c["primitive"]: c for c in _state(client, alice)["state"]["decision"]["choices"]}
    assert choices["Reach(material)"]["ok"]
    assert not choices["Grasp"]["ok"] and "not at" in choices["Grasp"]["reason"]
    assert not choices["start_connection"]["ok"]
    assert "no OSB board placed" in choices["start_connection"]["reason"]
    assert not choices["Release"]["ok"] and choices["Release"]["reason"] == "nothing held"


def test_progress_is_said_in_plain_words(tokens: Any) -> None:
    client = _client(tokens)
    alice = tokens[1]["alice"]
    d = _state(client, alice)["state"]["decision"]
    client.post(f"/api/decisions/{d['id']}/approve{answer_query(d, 'approve')}", headers=_h(alice))
    state = _state(client, alice)["state"]
    p = state["progress"]
    assert (p["workpiece"], p["index"], p["of"]) == ("panel-1", 1, 2) and p["about"] >= p["step"]
    assert state["decision"]["say"]["next"] == "show the robot what comes next"


@pytest.mark.parametrize("kind", ["memory", "sqlite"])
def test_forget_one_mapping_or_one_coworkers_teaching(kind: str, tmp_path: Path) -> None:
    store: KnowledgeStore = MemoryStore() if kind == "memory" else SQLiteStore(tmp_path / "k.db")

    def teach(who: str, action: str) -> None:
        line = Provenance("M", "k1", action, "r", who, "demonstrated", "ok", "t")
        store.record("M", "k1", "", action, line)

    for who in ("ana", "ana", "ben"):
        teach(who, "Grasp")
    teach("ben", "Release")
    assert store.forget("M", "k1", "Grasp", "ana", by="sue", time="t2") == 2
    counts = {r.action: r.count for r in store.rows()}
    assert counts == {"Grasp": 1, "Release": 1}
    assert store.forget("M", "k1", "Grasp", "ana", by="sue", time="t3") == 0  # nothing left of ana
    assert store.forget("M", "k1", "Release", by="sue", time="t4") == 1
    assert {r.action: r.count for r in store.rows()} == {"Grasp": 1}
    corrections = [p for p in store.provenance() if p.outcome == "correction"]
    assert [(p.action, p.decided_by) for p in corrections] == [("Grasp", "sue"), ("Release", "sue")]
    store.close()


def test_supervisor_forgets_over_the_api(tokens: Any) -> None:
    client = _client(tokens, taught=True)
    sue, alice = tokens[1]["sue"], tokens[1]["alice"]
    entry = client.get("/api/knowledge", headers=_h(sue)).json()["entries"][0]
    body = {"session": entry["session"], "sda": entry["sda"], "primitive": entry["primitive"]}
    assert client.post("/api/knowledge/forget", json=body, headers=_h(alice)).status_code == 403
    r = client.post("/api/knowledge/forget", json=body, headers=_h(sue))
    assert r.status_code == 200 and r.json()["removed"] == entry["count"]
    left = client.get("/api/knowledge", headers=_h(sue)).json()["entries"]
    assert not any((e["session"], e["sda"], e["primitive"]) == tuple(body.values()) for e in left)


def test_forgetting_what_the_shown_proposal_rests_on_changes_it(tokens: Any) -> None:
    """The page must not go on proposing a mapping a supervisor just made it forget."""
    client = _client(tokens, taught=True)
    sue, alice = tokens[1]["sue"], tokens[1]["alice"]
    d = _state(client, alice)["state"]["decision"]
    client.post(
        f"/api/decisions/{d['id']}/approve{answer_query(d, 'approve')}", headers=_h(alice)
    )  # start the panel
    shown = _state(client, alice)["state"]["decision"]
    assert shown["kind"] == "choose" and shown["proposal"]["primitive"] == "Reach(material)"
    assert shown["proposal"]["plan"]  # planned with it, for one-click approval
    evidence = shown["proposal"]["evidence"]
    body = {"session": evidence["session"], "sda": evidence["matched"], "primitive": None}
    r = client.post("/api/knowledge/forget", json=body, headers=_h(sue))
    assert r.status_code == 200 and r.json()["removed"] >= 1
    state = _state(client, alice)["state"]
    said = f"forget every primitive under {evidence['session']} {evidence['matched']}"
    assert any(said in n["text"] for n in state["news"]), state["news"]
    now = state["decision"]
    assert now["id"] == shown["id"] and now["version"] == shown["version"] + 1
    assert now["proposal"] is None  # nothing learned is left for this scene: ask
    # an answer to what was shown before is refused, saying what changed
    stale = client.post(
        f"/api/decisions/{shown['id']}/approve-with-plan?version={shown['version']}",
        headers=_h(alice),
    )
    assert stale.status_code == 409 and "proposal" in stale.text
    r = client.post(
        f"/api/decisions/{now['id']}/demonstrate?version={now['version']}",
        json={"choice": "Reach(material)"},
        headers=_h(alice),
    )
    assert r.status_code == 200, r.text


def test_static_files_are_compressed_and_cached(tokens: Any) -> None:
    client = _client(tokens)
    path = "/static/vendor/three/three.core.js"
    plain = client.get(path, headers={"Accept-Encoding": "identity"})
    zipped = client.get(path, headers={"Accept-Encoding": "gzip"})
    assert zipped.headers["content-encoding"] == "gzip"
    assert int(zipped.headers["content-length"]) < int(plain.headers["content-length"]) / 3
    assert zipped.content == plain.content  # the client decompresses
    assert "max-age" in zipped.headers["cache-control"]
    again = client.get(path, headers={"If-None-Match": zipped.headers["etag"]})
    assert again.status_code == 304 and again.content == b""
    app_js = client.get("/static/app.js")
    assert app_js.headers["cache-control"] == "no-cache" and app_js.headers["etag"]
    assert client.get("/static/../app.py").status_code == 404


def test_a_failed_step_is_said_with_its_reason(tokens: Any) -> None:
    import dataclasses

    from apprentice.site.model import Fault, Simulation

    site = two_panel_sheathing()
    site = dataclasses.replace(site, simulation=Simulation(faults=(Fault("Grasp"),), seed=3))
    client = TestClient(create_app([site], open_kb(None), tokens[0]))
    alice = tokens[1]["alice"]
    for verb, body in (
        ("approve", None),
        ("demonstrate", {"choice": "Reach(material)"}),
        ("approve", None),
        ("demonstrate", {"choice": "Grasp"}),
        ("approve", None),
    ):
        d = _state(client, alice)["state"]["decision"]
        r = client.post(
            f"/api/decisions/{d['id']}/{verb}{answer_query(d, verb)}", json=body, headers=_h(alice)
        )
        assert r.status_code == 200, r.text
    news = _state(client, alice)["state"]["news"]
    failed = [n for n in news if n["kind"] == "error"]
    assert failed and failed[-1]["text"].startswith("Failed: pick up the OSB board")
    assert "slip" in failed[-1]["text"]
