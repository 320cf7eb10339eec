"""Every answer names the decision version it acts on (If-Match or ?version=: 428 without,
409 naming what changed); a plan is approved by its content hash; "another plan" keeps
the decision and moves its version on, for a plan and for a learned proposal's plan;
static files are cached once however their path is spelled."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx")

from fastapi.routing import APIRoute
from fastapi.testclient import TestClient

from apprentice.jobs.run import run_site
from apprentice.knowledge.kb import open_kb
from apprentice.server.app import create_app
from apprentice.server.users import UserStore

from builders import answer_query, sheathing_teacher, two_panel_sheathing


@pytest.fixture
def tokens(tmp_path: Path) -> tuple[UserStore, dict[str, str]]:
    store = UserStore(tmp_path / "users.json")
    made = {n: store.add(n, r) for n, r in (("alice", "operator"), ("bob", "operator"))}
    return store, made


def _client(tokens: tuple[UserStore, dict[str, str]], taught: bool = False) -> TestClient:
    kb = open_kb(None)
    if taught:  # a KB that has seen the job once: every step is proposed
        run_site(two_panel_sheathing(), sheathing_teacher(), kb)
    return TestClient(create_app([two_panel_sheathing()], kb, tokens[0]))


def _h(token: str, **extra: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}", **extra}


def _decision(client: TestClient, token: str) -> dict[str, Any]:
    data: dict[str, Any] = client.get("/api/state", headers=_h(token)).json()["state"]
    return data["decision"]


def _steps(client: TestClient, token: str) -> int:
    return int(client.get("/api/state", headers=_h(token)).json()["state"]["job"]["steps"])


def test_every_decision_route_refuses_an_answer_without_a_version(tokens: Any) -> None:
    client = _client(tokens)
    alice = tokens[1]["alice"]
    d = _decision(client, alice)
    routes = [
        r
        for r in client.app.routes  # type: ignore[attr-defined]
        if isinstance(r, APIRoute) and r.path.startswith("/api/decisions/")
    ]
    assert len(routes) >= 9
    for route in routes:
        path = route.path.replace("{decision}", str(d["id"]))
        r = client.post(path, headers=_h(alice), json={"choice": "x", "target": "x"})
        assert r.status_code == 428, (path, r.text)
        assert "version" in r.json()["detail"]
    assert _decision(client, alice) == d  # nothing changed


def test_if_match_names_the_version_and_a_stale_one_is_refused(tokens: Any) -> None:
    client = _client(tokens)
    alice = tokens[1]["alice"]
    d = _decision(client, alice)
    assert d["kind"] == "target"
    path = f"/api/decisions/{d['id']}/approve"
    assert client.post(path, headers=_h(alice, **{"If-Match": '"nope"'})).status_code == 400
    mismatch = client.post(f"{path}?version=3", headers=_h(alice, **{"If-Match": '"0"'}))
    assert mismatch.status_code == 400
    stale = client.post(path, headers=_h(alice, **{"If-Match": f'"{d["version"] + 1}"'}))
    assert stale.status_code == 409 and stale.json()["changed"]["version"] == d["version"]
    ok = client.post(path, headers=_h(alice, **{"If-Match": f'"{d["version"]}"'}))
    assert ok.status_code == 200, ok.text


def _to_a_plan(client: TestClient, token: str) -> dict[str, Any]:
    d = _decision(client, token)
    client.post(f"/api/decisions/{d['id']}/approve{answer_query(d)}", headers=_h(token))
    d = _decision(client, token)
    r = client.post(
        f"/api/decisions/{d['id']}/demonstrate{answer_query(d, 'demonstrate')}",
        json={"choice": "Reach(material)"},
        headers=_h(token),
    )
    assert r.status_code == 200, r.text
    plan: dict[str, Any] = r.json()["state"]["decision"]
    assert plan["kind"] == "plan" and len(plan["plan"]["hash"]) == 16
    return plan


def test_a_plan_is_approved_by_its_content_hash(tokens: Any) -> None:
    client = _client(tokens)
    alice = tokens[1]["alice"]
    plan = _to_a_plan(client, alice)
    steps = _steps(client, alice)
    path = f"/api/decisions/{plan['id']}/approve?version={plan['version']}"
    missing = client.post(path, headers=_h(alice))
    assert missing.status_code == 428 and missing.json()["plan"] == plan["plan"]["hash"]
    wrong = client.post(f"{path}&plan=0123456789abcdef", headers=_h(alice))
    assert wrong.status_code == 409 and "look at it again" in wrong.json()["detail"]
    assert _steps(client, alice) == steps  # nothing ran
    ok = client.post(f"{path}&plan={plan['plan']['hash']}", headers=_h(alice))
    assert ok.status_code == 200, ok.text
    assert _steps(client, alice) == steps + 1


def test_another_plan_keeps_the_decision_and_moves_its_version_on(tokens: Any) -> None:
    client = _client(tokens)
    alice, bob = tokens[1]["alice"], tokens[1]["bob"]
    plan = _to_a_plan(client, alice)
    steps = _steps(client, alice)
    r = client.post(
        f"/api/decisions/{plan['id']}/another-plan{answer_query(plan, 'another-plan')}",
        headers=_h(bob),
    )
    assert r.status_code == 200, r.text
    now = r.json()["state"]["decision"]
    assert now["id"] == plan["id"] and now["version"] == plan["version"] + 1
    assert now["plan"]["hash"] != plan["plan"]["hash"]
    # alice approves what she saw: refused, saying what changed; nothing runs
    stale = client.post(
        f"/api/decisions/{plan['id']}/approve{answer_query(plan)}", headers=_h(alice)
    )
    assert stale.status_code == 409
    assert stale.json()["changed"]["what"] == "bob asked for another plan"
    assert _steps(client, alice) == steps
    # the old version with the new plan's hash is refused too
    mixed = f"?version={plan['version']}&plan={now['plan']['hash']}"
    assert (
        client.post(f"/api/decisions/{plan['id']}/approve{mixed}", headers=_h(alice)).status_code
        == 409
    )
    ok = client.post(f"/api/decisions/{now['id']}/approve{answer_query(now)}", headers=_h(alice))
    assert ok.status_code == 200, ok.text
    assert _steps(client, alice) == steps + 1


def test_another_plan_for_a_learned_proposal(tokens: Any) -> None:
    client = _client(tokens, taught=True)
    alice = tokens[1]["alice"]
    d = _decision(client, alice)
    client.post(f"/api/decisions/{d['id']}/approve{answer_query(d)}", headers=_h(alice))
    d = _decision(client, alice)
    assert d["kind"] == "choose" and d["proposal"]["plan"]
    assert "another_plan" in d["verbs"] and "approve_with_plan" in d["verbs"]
    steps = _steps(client, alice)
    r = client.post(
        f"/api/decisions/{d['id']}/another-plan{answer_query(d, 'another-plan')}",
        headers=_h(alice),
    )
    assert r.status_code == 200, r.text
    now = r.json()["state"]["decision"]
    assert now["id"] == d["id"] and now["version"] == d["version"] + 1
    assert now["kind"] == "choose" and _steps(client, alice) == steps  # nothing ran
    assert now["proposal"]["plan"]["hash"] != d["proposal"]["plan"]["hash"]
    stale = client.post(
        f"/api/decisions/{d['id']}/approve-with-plan{answer_query(d, 'approve-with-plan')}",
        headers=_h(alice),
    )
    assert stale.status_code == 409 and "asked for another plan" in stale.json()["detail"]
    ok = client.post(
        f"/api/decisions/{now['id']}/approve-with-plan{answer_query(now, 'approve-with-plan')}",
        headers=_h(alice),
    )
    assert ok.status_code == 200, ok.text
    state = ok.json()["state"]
    assert state["job"]["steps"] == steps + 1 and state["log"][-1]["success"]


def test_static_files_are_cached_once_however_the_path_is_spelled(tokens: Any) -> None:
    client = _client(tokens)
    files = client.app.state.static_files  # type: ignore[attr-defined]
    for spelling in ("app.js", "./app.js", ".//app.js", "vendor/../app.js", "./././app.js"):
        assert files._load(spelling) is files._load("app.js")
    for i in range(50):
        files._load("./" * (i + 1) + "vendor/three/three.core.js")
    assert sorted(files._cache) == ["app.js", "vendor/three/three.core.js"]
    for escape in ("../app.py", "vendor/../../app.py", "/etc/passwd", "..\\app.py"):
        with pytest.raises(Exception) as refused:
            files._load(escape)
        assert getattr(refused.value, "status_code", None) == 404
    assert client.get("/static/app.js").status_code == 200
