"""The operator app's REST + WebSocket API: access control, conflicts, the schema."""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import re
import stat
import threading
from pathlib import Path
from typing import Any, cast

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx")

from fastapi import FastAPI
from fastapi.routing import APIRoute, APIWebSocketRoute
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from apprentice.cli.serve import register as add_server_commands
from apprentice.jobs.run import run_job, run_site
from apprentice.knowledge.kb import open_kb
from apprentice.sequencing.teacher import SimulatedCoworker, Teacher
from apprentice.server.app import create_app
from apprentice.server.users import UserStore

from builders import answer_query, sheathing_teacher, two_panel_sheathing

STATE_CHANGING = {"POST", "PUT", "PATCH", "DELETE"}
WRONG_TOKENS = ("nope", "ap_0123456789abcdef_" + "x" * 43)


@pytest.fixture
def users(tmp_path: Path) -> tuple[UserStore, dict[str, str]]:
    store = UserStore(tmp_path / "users.json")
    tokens = {
        name: store.add(name, role)
        for name, role in (
            ("alice", "operator"),
            ("bob", "operator"),
            ("val", "viewer"),
            ("sue", "supervisor"),
        )
    }
    return store, tokens


@pytest.fixture
def app(users: tuple[UserStore, dict[str, str]]) -> FastAPI:
    return create_app([two_panel_sheathing()], open_kb(None), users[0])


@pytest.fixture
def client(app: FastAPI) -> TestClient:
    return TestClient(app)


def _app(client: TestClient) -> FastAPI:
    return cast(FastAPI, client.app)


def _h(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def _ws(token: str) -> list[str]:
    """The subprotocols a page offers: the token travels in the header, not the URL."""
    return ["apprentice.v1", f"apprentice.token.{token}"]


def _state(client: TestClient, token: str) -> dict[str, Any]:
    r = client.get("/api/state", headers=_h(token))
    assert r.status_code == 200, r.text
    data: dict[str, Any] = r.json()
    return data


def _concrete(path: str) -> str:
    out, depth = [], 0
    for part in path.split("/"):
        if part.startswith("{") and part.endswith("}"):
            out.append("1")
            depth += 1
        else:
            out.append(part)
    return "/".join(out)


def _body_for(route: APIRoute) -> dict[str, Any]:
    return {"choice": "Grasp", "target": "panel-1", "mode": "auto-approval"}


def _state_changing(app: FastAPI) -> list[tuple[str, str, APIRoute]]:
    found = []
    for route in app.routes:
        if isinstance(route, APIRoute):
            for method in sorted((route.methods or set()) & STATE_CHANGING):
                found.append((method, route.path, route))
    return found


def test_every_state_changing_route_refuses_missing_and_wrong_tokens(
    client: TestClient, users: tuple[UserStore, dict[str, str]]
) -> None:
    routes = _state_changing(_app(client))
    assert len(routes) >= 8, routes
    before = _state(client, users[1]["alice"])["version"]
    for method, path, route in routes:
        url = _concrete(path)
        body = _body_for(route)
        r = client.request(method, url, json=body)
        assert r.status_code == 401, (method, path, r.status_code, r.text)
        assert "missing token" in r.json()["detail"]
        for wrong in WRONG_TOKENS:
            r = client.request(method, url, json=body, headers=_h(wrong))
            assert r.status_code == 401, (method, path, wrong, r.status_code)
            assert r.json()["detail"] == "invalid token"
        r = client.request(method, url, json=body, headers={"Authorization": "Basic abc"})
        assert r.status_code == 401, (method, path)
    assert _state(client, users[1]["alice"])["version"] == before


def test_every_state_changing_route_refuses_a_viewer(
    client: TestClient, users: tuple[UserStore, dict[str, str]]
) -> None:
    tokens = users[1]
    pending = _state(client, tokens["alice"])["state"]["decision"]["id"]
    for method, path, route in _state_changing(_app(client)):
        url = path.replace("{decision}", str(pending))
        r = client.request(method, url, json=_body_for(route), headers=_h(tokens["val"]))
        assert r.status_code == 403, (method, path, r.status_code, r.text)
    after = _state(client, tokens["alice"])
    assert after["state"]["decision"]["id"] == pending
    assert any(a["user"] == "val" and a["result"] == "refused" for a in after["state"]["actions"])


def test_reads_need_a_token_but_the_page_and_schema_do_not(
    client: TestClient, users: tuple[UserStore, dict[str, str]]
) -> None:
    for path in (
        "/api/state",
        "/api/site",
        "/api/log",
        "/api/metrics",
        "/api/knowledge",
        "/api/me",
    ):
        assert client.get(path).status_code == 401, path
        assert client.get(path, headers=_h(WRONG_TOKENS[1])).status_code == 401, path
        assert client.get(path, headers=_h(users[1]["val"])).status_code == 200, path
    assert client.get("/").status_code == 200
    assert "Content-Security-Policy" in client.get("/").headers
    assert client.get("/static/app.js").status_code == 200
    assert client.get("/static/vendor/three/three.module.js").status_code == 200


def test_openapi_schema_is_served(client: TestClient) -> None:
    r = client.get("/openapi.json")
    assert r.status_code == 200
    schema = r.json()
    assert schema["openapi"].startswith("3.")
    paths = schema["paths"]
    for path in (
        "/api/state",
        "/api/decisions/{decision}/approve",
        "/api/decisions/{decision}/demonstrate",
        "/api/decisions/{decision}/reject",
        "/api/decisions/{decision}/another-plan",
        "/api/decisions/{decision}/cancel",
        "/api/decisions/{decision}/reselect-target",
        "/api/policy",
    ):
        assert path in paths, path
    assert "HTTPBearer" in schema["components"]["securitySchemes"]
    assert paths["/api/decisions/{decision}/approve"]["post"]["security"]


def test_websocket_needs_a_token_and_a_same_origin(
    client: TestClient, users: tuple[UserStore, dict[str, str]]
) -> None:
    ws_routes = [r for r in _app(client).routes if isinstance(r, APIWebSocketRoute)]
    assert [r.path for r in ws_routes] == ["/ws"]
    for offered in ([], _ws(WRONG_TOKENS[0]), _ws(WRONG_TOKENS[1])):
        with (
            pytest.raises(WebSocketDisconnect) as refused,
            client.websocket_connect("/ws", subprotocols=offered),
        ):
            pass
        assert refused.value.code == 1008
    token = users[1]["val"]
    # A token in the URL is refused even when it is right (URLs end up in logs).
    with (
        pytest.raises(WebSocketDisconnect) as refused,
        client.websocket_connect(f"/ws?token={token}"),
    ):
        pass
    assert refused.value.code == 1008 and "subprotocol" in (refused.value.reason or "")
    with (
        pytest.raises(WebSocketDisconnect),
        client.websocket_connect(
            "/ws", subprotocols=_ws(token), headers={"Origin": "http://evil.example"}
        ),
    ):
        pass
    with client.websocket_connect(
        "/ws", subprotocols=_ws(token), headers={"Origin": "http://testserver"}
    ) as ws:
        assert ws.accepted_subprotocol == "apprentice.v1"
        assert ws.receive_json() == {"type": "hello", "user": {"name": "val", "role": "viewer"}}
        assert ws.receive_json()["type"] == "state"


def test_explicit_allowed_origins(users: tuple[UserStore, dict[str, str]]) -> None:
    app = create_app(
        [two_panel_sheathing()], open_kb(None), users[0], allowed_origins=["https://site-pc:8443"]
    )
    client = TestClient(app)
    token = users[1]["alice"]
    with (
        pytest.raises(WebSocketDisconnect),
        client.websocket_connect(
            "/ws", subprotocols=_ws(token), headers={"Origin": "http://testserver"}
        ),
    ):
        pass
    with client.websocket_connect(
        "/ws", subprotocols=_ws(token), headers={"Origin": "https://site-pc:8443"}
    ) as ws:
        assert ws.receive_json()["type"] == "hello"


def test_a_second_approval_of_the_same_decision_is_a_conflict(
    client: TestClient, users: tuple[UserStore, dict[str, str]], caplog: pytest.LogCaptureFixture
) -> None:
    tokens = users[1]
    caplog.set_level(logging.INFO, logger="apprentice.server")
    decision = _state(client, tokens["alice"])["state"]["decision"]
    assert decision["kind"] == "target"
    first = client.post(
        f"/api/decisions/{decision['id']}/approve{answer_query(decision, 'approve')}",
        headers=_h(tokens["alice"]),
    )
    assert first.status_code == 200
    second = client.post(
        f"/api/decisions/{decision['id']}/approve{answer_query(decision, 'approve')}",
        headers=_h(tokens["bob"]),
    )
    assert second.status_code == 409
    detail = second.json()["detail"]
    assert f"decision {decision['id']} was already taken by alice" in detail
    assert second.json()["pending"] == first.json()["state"]["decision"]["id"]
    assert any("alice (operator) approve decision" in m for m in caplog.messages)
    assert any(
        "bob (operator) approve decision" in m and "refused (409)" in m for m in caplog.messages
    )


def test_racing_approvals_take_the_decision_once(
    client: TestClient, users: tuple[UserStore, dict[str, str]]
) -> None:
    tokens = users[1]
    d = _state(client, tokens["alice"])["state"]["decision"]
    decision = d["id"]
    codes: list[int] = []
    barrier = threading.Barrier(6)

    def approve(token: str) -> None:
        barrier.wait()
        codes.append(
            client.post(
                f"/api/decisions/{decision}/approve{answer_query(d)}", headers=_h(token)
            ).status_code
        )

    threads = [
        threading.Thread(target=approve, args=(tokens[n],)) for n in ("alice", "bob", "sue") * 2
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(codes) == [200, 409, 409, 409, 409, 409]
    state = _state(client, tokens["alice"])["state"]
    assert [line["primitive"] for line in state["log"]] == ["Start"]


def test_actions_are_recorded_with_who_took_them(
    client: TestClient, users: tuple[UserStore, dict[str, str]]
) -> None:
    tokens = users[1]
    d = _state(client, tokens["alice"])["state"]["decision"]
    client.post(
        f"/api/decisions/{d['id']}/approve{answer_query(d, 'approve')}", headers=_h(tokens["alice"])
    )
    d = _state(client, tokens["alice"])["state"]["decision"]
    assert d["kind"] == "choose" and d["proposal"] is None
    r = client.post(
        f"/api/decisions/{d['id']}/demonstrate{answer_query(d, 'demonstrate')}",
        headers=_h(tokens["bob"]),
        json={"choice": "Reach(material)", "parameters": {"component": "osb-2"}},
    )
    assert r.status_code == 200, r.text
    plan = r.json()["state"]["decision"]
    assert plan["kind"] == "plan" and plan["parameters"]["component"] == "osb-2"
    r = client.post(
        f"/api/decisions/{plan['id']}/approve{answer_query(plan, 'approve')}",
        headers=_h(tokens["alice"]),
    )
    state = r.json()["state"]
    line = state["log"][-1]
    assert line["primitive"] == "Reach(material)" and line["by"] == "bob"
    assert line["parameters"]["plan_approved_by"] == "alice"
    assert [(a["user"], a["verb"]) for a in state["actions"]] == [
        ("alice", "approve"),
        ("bob", "demonstrate"),
        ("alice", "approve"),
    ]
    knowledge = client.get("/api/knowledge", headers=_h(tokens["val"])).json()
    assert knowledge["coworkers"] == [{"name": "bob", "demonstrated": 1, "learned": 0, "total": 1}]
    assert knowledge["entries"][0]["taught_by"] == {"bob": 1}


def test_bad_parameters_are_refused_and_leave_the_decision_pending(
    client: TestClient, users: tuple[UserStore, dict[str, str]]
) -> None:
    token = users[1]["alice"]
    d = _state(client, token)["state"]["decision"]
    client.post(f"/api/decisions/{d['id']}/approve{answer_query(d, 'approve')}", headers=_h(token))
    d = _state(client, token)["state"]["decision"]
    assert d["material"]["available"] == ["osb-1", "osb-2"]
    for body in (
        {"choice": "Reach(material)", "parameters": {"component": "nail-1-0"}},
        {"choice": "Reach(material)", "parameters": {"colour": "red"}},
        {"choice": "Grasp", "parameters": {"component": "osb-1"}},
        {"choice": "Nail"},
        {"choice": "not a primitive!"},
    ):
        r = client.post(
            f"/api/decisions/{d['id']}/demonstrate{answer_query(d, 'demonstrate')}",
            headers=_h(token),
            json=body,
        )
        assert r.status_code == 400, (body, r.text)
        assert _state(client, token)["state"]["decision"]["id"] == d["id"]
    r = client.post(
        f"/api/decisions/{d['id']}/reject{answer_query(d, 'reject')}",
        headers=_h(token),
        json={"choice": "Grasp"},
    )
    assert r.status_code == 400 and "no proposal" in r.json()["detail"]


def test_plans_another_plan_and_cancel(
    client: TestClient, users: tuple[UserStore, dict[str, str]]
) -> None:
    token = users[1]["alice"]
    d = _state(client, token)["state"]["decision"]
    d = client.post(
        f"/api/decisions/{d['id']}/approve{answer_query(d, 'approve')}", headers=_h(token)
    ).json()["state"]["decision"]
    d = client.post(
        f"/api/decisions/{d['id']}/demonstrate{answer_query(d, 'demonstrate')}",
        headers=_h(token),
        json={"choice": "Reach(material)"},
    ).json()["state"]["decision"]
    assert d["kind"] == "plan" and d["plan"]["alternative"] == 0
    assert len(d["plan"]["tool_path"]) == 4
    d = client.post(
        f"/api/decisions/{d['id']}/another-plan{answer_query(d, 'another-plan')}", headers=_h(token)
    ).json()["state"]["decision"]
    assert d["kind"] == "plan" and d["plan"]["alternative"] == 1
    d = client.post(
        f"/api/decisions/{d['id']}/cancel{answer_query(d, 'cancel')}", headers=_h(token)
    ).json()["state"]["decision"]
    assert d["kind"] == "choose"
    d = client.post(
        f"/api/decisions/{d['id']}/demonstrate{answer_query(d, 'demonstrate')}",
        headers=_h(token),
        json={"choice": "Grasp"},
    ).json()["state"]["decision"]
    r = client.post(
        f"/api/decisions/{d['id']}/another-plan{answer_query(d, 'another-plan')}", headers=_h(token)
    )
    assert r.status_code == 422 and r.json()["kind"] == "no_alternative"
    assert _state(client, token)["state"]["decision"]["id"] == d["id"]


def test_reselect_target(client: TestClient, users: tuple[UserStore, dict[str, str]]) -> None:
    token = users[1]["alice"]
    d = _state(client, token)["state"]["decision"]
    assert d["options"] == ["panel-1", "panel-2"]
    r = client.post(
        f"/api/decisions/{d['id']}/reselect-target{answer_query(d, 'reselect-target')}",
        headers=_h(token),
        json={"target": "nowhere"},
    )
    assert r.status_code == 400
    r = client.post(
        f"/api/decisions/{d['id']}/reselect-target{answer_query(d, 'reselect-target')}",
        headers=_h(token),
        json={"target": "panel-2"},
    )
    assert r.status_code == 200
    assert r.json()["state"]["scene"]["current"] == "panel-2"


def _teach_over_rest(client: TestClient, token: str, teacher: Teacher) -> dict[str, Any]:
    """Answer every decision over REST the way the simulated co-worker would."""
    job = _app(client).state.job
    session = job.session
    coworker = SimulatedCoworker(teacher).attach(session)
    state: dict[str, Any] = _state(client, token)["state"]
    while (d := state["decision"]) is not None:
        if job.session is not session:  # the next site
            session = job.session
            coworker = SimulatedCoworker(teacher).attach(session)
        if d["kind"] in ("target", "plan"):
            r = client.post(
                f"/api/decisions/{d['id']}/approve{answer_query(d, 'approve')}", headers=_h(token)
            )
        else:
            step = coworker.next_step(job.session.pending)
            if d["proposal"] is None or d["proposal"]["primitive"] != step:
                verb = "demonstrate" if d["proposal"] is None else "reject"
                r = client.post(
                    f"/api/decisions/{d['id']}/{verb}{answer_query(d, verb)}",
                    headers=_h(token),
                    json={"choice": step},
                )
            else:
                r = client.post(
                    f"/api/decisions/{d['id']}/approve{answer_query(d, 'approve')}",
                    headers=_h(token),
                )
        assert r.status_code == 200, r.text
        state = r.json()["state"]
    return state


def test_teaching_over_rest_counts_like_the_simulated_coworker(
    client: TestClient, users: tuple[UserStore, dict[str, str]]
) -> None:
    teacher = sheathing_teacher()
    state = _teach_over_rest(client, users[1]["alice"], teacher)
    expected = run_site(two_panel_sheathing(), teacher, open_kb(None)).report()
    assert state["job"]["done"]
    got = {k: state["metrics"]["total"][k] for k in expected["total"]}
    assert got == expected["total"]
    full = client.get("/api/metrics", headers=_h(users[1]["val"])).json()
    assert [
        {k: w[k] for k in ("name", "steps", "demonstrated", "learned", "default", "rejected")}
        for w in full["workpieces"]
    ] == expected["workpieces"]
    assert full["metrics"] == expected["metrics"]
    log = client.get("/api/log", headers=_h(users[1]["val"])).json()
    assert log["total"] == expected["total"]["steps"] == len(log["lines"])


def test_supervisor_switches_auto_approval(
    client: TestClient, users: tuple[UserStore, dict[str, str]]
) -> None:
    tokens = users[1]
    r = client.put("/api/policy", headers=_h(tokens["alice"]), json={"mode": "auto-approval"})
    assert r.status_code == 403 and "supervisor" in r.json()["detail"]
    teacher = sheathing_teacher()
    # Teach the first panel, then let the supervisor's policy take learned steps.
    job = _app(client).state.job
    coworker = SimulatedCoworker(teacher).attach(job.session)
    state = _state(client, tokens["alice"])["state"]
    while state["scene"]["targets"]["panel-1"] != "built":
        d = state["decision"]
        step = coworker.next_step(job.session.pending) if d["kind"] == "choose" else None
        if step is None or (d["proposal"] and d["proposal"]["primitive"] == step):
            r = client.post(
                f"/api/decisions/{d['id']}/approve{answer_query(d, 'approve')}",
                headers=_h(tokens["alice"]),
            )
        else:
            r = client.post(
                f"/api/decisions/{d['id']}/demonstrate{answer_query(d, 'demonstrate')}",
                headers=_h(tokens["alice"]),
                json={"choice": coworker.next_step(job.session.pending)},
            )
        state = r.json()["state"]
    r = client.put("/api/policy", headers=_h(tokens["sue"]), json={"mode": "auto-approval"})
    assert r.status_code == 200, r.text
    assert r.json()["state"]["policy"]["mode"] == "auto-approval"
    state = r.json()["state"]
    d = state["decision"]
    assert d["kind"] == "target"
    state = client.post(
        f"/api/decisions/{d['id']}/approve{answer_query(d, 'approve')}", headers=_h(tokens["alice"])
    ).json()["state"]
    # Reaching, grasping and placing were learned; only the irreversible Nail plans
    # (and the target confirmations) still need a person.
    d = state["decision"]
    assert d["kind"] == "plan" and d["chosen"] == "Nail" and d["irreversible"]
    assert any(line["by"].startswith("policy:auto-approval by sue") for line in state["log"])


def test_users_store_keeps_only_salted_hashes(tmp_path: Path) -> None:
    path = tmp_path / "users.json"
    store = UserStore(path)
    token = store.add("carol", "operator")
    text = path.read_text()
    secret = token.rsplit("_", 1)[1]
    assert token not in text and secret not in text
    data = json.loads(text)
    assert data["kdf"]["name"] == "scrypt"
    assert set(data["users"][0]) == {"id", "name", "role", "salt", "hash", "created"}
    if os.name == "posix":
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert store.authenticate(token) is not None
    assert store.authenticate(token[:-1] + ("A" if token[-1] != "A" else "B")) is None
    other = UserStore(path)  # a second process, e.g. the CLI, sees the same users
    assert other.authenticate(token).name == "carol"  # type: ignore[union-attr]
    with pytest.raises(Exception, match="exists"):
        other.add("carol", "viewer")
    assert other.remove("carol")
    assert store.authenticate(token) is None  # the running server re-reads the file
    with pytest.raises(Exception, match="role"):
        store.add("dave", "admin")


def test_users_cli_prints_the_token_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    parser = argparse.ArgumentParser(prog="apprentice")
    add_server_commands(parser.add_subparsers(dest="command"))
    path = str(tmp_path / "u.json")
    args = parser.parse_args(["users", "add", "erin", "--role", "viewer", "--users", path])
    assert args.func(args) == 0
    out = capsys.readouterr()
    token = out.out.strip()
    assert token.startswith("ap_") and "shown only this once" in out.err
    assert UserStore(path).authenticate(token).role == "viewer"  # type: ignore[union-attr]
    args = parser.parse_args(["users", "list", "--users", path])
    assert args.func(args) == 0
    listing = capsys.readouterr().out
    assert "erin\tviewer" in listing and token not in listing
    args = parser.parse_args(["users", "remove", "erin", "--users", path])
    assert args.func(args) == 0
    args = parser.parse_args(["users", "remove", "erin", "--users", path])
    assert args.func(args) == 2
    args = parser.parse_args(["serve", "a.yaml", "--kb", "kb.sqlite"])
    assert (args.host, args.port, args.twin) == ("127.0.0.1", 8000, None)


def test_websocket_broadcasts_every_decision(
    client: TestClient, users: tuple[UserStore, dict[str, str]]
) -> None:
    tokens = users[1]
    with (
        client.websocket_connect("/ws", subprotocols=_ws(tokens["val"])) as viewer,
        client.websocket_connect("/ws", subprotocols=_ws(tokens["bob"])) as bob,
    ):
        for ws in (viewer, bob):
            assert ws.receive_json()["type"] == "hello"
            first = ws.receive_json()
        d = first["state"]["decision"]
        r = client.post(
            f"/api/decisions/{d['id']}/approve{answer_query(d, 'approve')}",
            headers=_h(tokens["alice"]),
        )
        version = r.json()["version"]
        for ws in (viewer, bob):
            message = ws.receive_json()
            while message["version"] < version:
                message = ws.receive_json()
            assert message["state"]["decision"]["id"] == d["id"] + 1
            assert message["state"]["actions"][-1]["user"] == "alice"


def test_several_sites_run_one_after_another(users: tuple[UserStore, dict[str, str]]) -> None:
    sites = [two_panel_sheathing(), dataclasses.replace(two_panel_sheathing(), name="second")]
    client = TestClient(create_app(sites, open_kb(None), users[0], confirm_targets=False))
    token = users[1]["alice"]
    seen: list[tuple[int, int]] = []
    first = _state(client, token)["state"]
    assert first["decision"]["kind"] == "choose"  # no target confirmations asked
    state = _teach_over_rest(client, token, sheathing_teacher())
    seen = [
        (line["site_index"], line["step"])
        for line in client.get("/api/log", headers=_h(token)).json()["lines"]
    ]
    assert [i for i, _ in seen] == sorted(i for i, _ in seen) and seen[-1][0] == 1
    assert [step for _, step in seen] == list(range(1, len(seen) + 1))
    expected = run_job(sites, sheathing_teacher(), open_kb(None)).report()
    assert {k: state["metrics"]["total"][k] for k in expected["total"]} == expected["total"]
    assert [s["name"] for s in state["metrics"]["sites"]] == ["sheathing-2", "second"]
    assert state["job"] == {**state["job"], "site_index": 1, "site": "second", "done": True}
    r = client.get("/api/site", params={"index": 0}, headers=_h(token))
    assert r.json()["name"] == "sheathing-2" and len(r.json()["targets"]) == 2
    assert client.get("/api/site", params={"index": 5}, headers=_h(token)).status_code == 404
    r = client.post("/api/decisions/1/approve?version=0", headers=_h(token))
    assert r.status_code == 409 and "finished" in r.json()["detail"]


def test_tokens_stay_out_of_server_logs() -> None:
    from apprentice.server.app import RedactTokens

    record = logging.LogRecord(
        "uvicorn.error",
        logging.INFO,
        __file__,
        1,
        '%s - "WebSocket %s" [accepted]',
        ("127.0.0.1:5", "/ws?token=ap_0123456789abcdef_secret&x=1"),
        None,
    )
    assert RedactTokens().filter(record)
    assert "secret" not in record.getMessage() and "token=***&x=1" in record.getMessage()


def test_the_page_needs_nothing_from_the_internet() -> None:
    static = Path(__file__).resolve().parents[1] / "src" / "apprentice" / "server" / "static"
    for name in ("index.html", "app.js", "twin3d.js", "style.css"):
        text = (static / name).read_text(encoding="utf-8")
        urls = [
            u
            for u in re.findall(r"https?://[^\s\"'`)]+", text)
            if u != "http://www.w3.org/2000/svg"
        ]
        assert urls == [], (name, urls)
    assert (static / "vendor" / "three" / "three.module.js").stat().st_size > 100_000
    assert (static / "vendor" / "three" / "three.core.js").exists()
    assert "./three.module.js" in (static / "vendor" / "three" / "OrbitControls.js").read_text()
