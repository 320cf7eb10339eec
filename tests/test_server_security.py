"""The operator app, hardened: sign-in rate limits, equal cost of unknown ids, body caps,
and a removed user's WebSocket closed at once (TestClient and a real uvicorn)."""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx")

from fastapi import FastAPI
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

import apprentice.server.users as users_module
from apprentice.knowledge.kb import open_kb
from apprentice.server.app import create_app
from apprentice.server.security import MAX_BODY_BYTES, SignInLimiter, token_id
from apprentice.server.users import UserStore

from builders import serve_in_thread, two_panel_sheathing


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def store(tmp_path: Path) -> tuple[UserStore, dict[str, str]]:
    users = UserStore(tmp_path / "users.json")
    tokens = {n: users.add(n, r) for n, r in (("alice", "operator"), ("val", "viewer"))}
    return users, tokens


@pytest.fixture
def app(store: tuple[UserStore, dict[str, str]]) -> FastAPI:
    return create_app([two_panel_sheathing()], open_kb(None), store[0])


def _h(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def _wrong_secret(token: str) -> str:
    prefix = token[: len("ap_") + 16 + 1]
    return prefix + ("A" * 43 if not token.endswith("A" * 43) else "B" * 43)


def _ws_token(token: str) -> list[str]:
    return ["apprentice.v1", f"apprentice.token.{token}"]


def test_failed_sign_ins_are_limited_per_user_id_and_address_but_a_right_token_is_served(
    app: FastAPI, store: tuple[UserStore, dict[str, str]]
) -> None:
    clock = Clock()
    app.state.sign_in_limiter = SignInLimiter(per_key=3, per_address=100, window=60, clock=clock)
    client = TestClient(app)
    alice = store[1]["alice"]
    for _ in range(3):
        assert client.get("/api/me", headers=_h(_wrong_secret(alice))).status_code == 401
    refused = client.get("/api/me", headers=_h(_wrong_secret(alice)))
    assert refused.status_code == 429
    assert 1 <= int(refused.headers["Retry-After"]) <= 60
    # While (alice's id, this address) is limited, her right token is still served ...
    me = client.get("/api/me", headers=_h(alice))
    assert me.status_code == 200 and me.json()["name"] == "alice"
    # ... it clears that count, and other addresses were never limited.
    assert client.get("/api/me", headers=_h(_wrong_secret(alice))).status_code == 401
    other = TestClient(app, client=("198.51.100.7", 4000))
    assert other.get("/api/me", headers=_h(_wrong_secret(alice))).status_code == 401


def test_failed_sign_ins_are_limited_per_client_address(
    app: FastAPI, store: tuple[UserStore, dict[str, str]]
) -> None:
    clock = Clock()
    app.state.sign_in_limiter = SignInLimiter(per_key=100, per_address=4, window=30, clock=clock)
    attacker = TestClient(app, client=("203.0.113.9", 4000))
    for i in range(4):  # a different made-up id every time: only the address adds up
        token = f"ap_{i:016x}_" + "x" * 43
        assert attacker.get("/api/me", headers=_h(token)).status_code == 401
    refused = attacker.get("/api/me", headers=_h("nope"))
    assert refused.status_code == 429 and int(refused.headers["Retry-After"]) <= 30
    with (
        pytest.raises(WebSocketDisconnect) as closed,
        attacker.websocket_connect("/ws", subprotocols=_ws_token("nope")),
    ):
        pass
    assert closed.value.code == 1013
    # A right token from the same address is served; another address is not affected.
    assert attacker.get("/api/me", headers=_h(store[1]["val"])).status_code == 200
    other = TestClient(app, client=("198.51.100.7", 4000))
    assert other.get("/api/me", headers=_h("nope")).status_code == 401
    clock.now += 31
    assert attacker.get("/api/me", headers=_h("nope")).status_code == 401


def test_after_61_junk_tokens_a_supervisor_still_signs_in_and_stops(tmp_path: Path) -> None:
    """Junk from the operators' address (made-up ids, and wrong secrets of the very
    supervisor's id) must not keep a valid token from Stop."""
    users = UserStore(tmp_path / "users.json")
    sue = users.add("sue", "supervisor")
    ana = users.add("ana", "operator")
    app = create_app([two_panel_sheathing()], open_kb(None), users)  # the default limits
    tablet = TestClient(app, client=("10.0.0.23", 5000))
    codes = []
    for i in range(61):
        junk = _wrong_secret(sue) if i % 2 else f"ap_{i:016x}_" + "J" * 43
        codes.append(tablet.get("/api/me", headers=_h(junk)).status_code)
    assert set(codes) == {401, 429} and codes[-1] == 429  # the junk was limited
    me = tablet.get("/api/me", headers=_h(sue))  # first use of the token: a full check
    assert me.status_code == 200 and me.json()["role"] == "supervisor"
    stop = tablet.post("/api/stop", headers=_h(sue))
    assert stop.status_code == 200, stop.text
    assert stop.json()["state"]["halt"]["state"] == "stopped"
    assert tablet.get("/api/me", headers=_h(ana)).status_code == 200
    assert tablet.get("/api/me", headers=_h("ap_" + "0" * 16 + "_" + "J" * 43)).status_code == 429


def test_forwarded_addresses_only_from_the_allowed_proxies(
    app: FastAPI, store: tuple[UserStore, dict[str, str]]
) -> None:
    """X-Forwarded-For from loopback is not believed unless --forwarded-allow-ips says so."""
    import socket
    import threading

    import httpx

    pytest.importorskip("uvicorn")
    import uvicorn

    from apprentice.server.run import uvicorn_config

    for allow, counted in ((None, "127.0.0.1"), ("127.0.0.1", "203.0.113.77")):
        limiter = app.state.sign_in_limiter = SignInLimiter(per_key=50, per_address=50)
        sock = socket.socket()
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
        server = uvicorn.Server(uvicorn_config(app, "127.0.0.1", port, allow, log_level="warning"))
        thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
        thread.start()
        try:
            deadline = time.monotonic() + 10
            while not server.started and time.monotonic() < deadline:
                time.sleep(0.02)
            r = httpx.get(
                f"http://127.0.0.1:{port}/api/me",
                headers={**_h("nope"), "X-Forwarded-For": "203.0.113.77"},
            )
            assert r.status_code == 401
            assert {address for _, address in limiter._failures} == {counted}
        finally:
            server.should_exit = True
            thread.join(timeout=10)
            sock.close()


def test_unknown_ids_cost_the_same_scrypt_as_known_ones(
    monkeypatch: pytest.MonkeyPatch, store: tuple[UserStore, dict[str, str]]
) -> None:
    users, tokens = store
    calls: list[int] = []
    real = users_module._hash

    def counting(secret: str, salt: bytes) -> bytes:
        calls.append(len(salt))
        return real(secret, salt)

    users_module._dummy_hash()  # computed once per process, before counting
    monkeypatch.setattr(users_module, "_hash", counting)
    known_wrong = _wrong_secret(tokens["alice"])
    unknown = "ap_" + "f" * 16 + "_" + "A" * 43
    assert token_id(unknown) == "f" * 16
    assert users.authenticate(known_wrong) is None
    known_calls = len(calls)
    assert users.authenticate(unknown) is None
    assert known_calls == 1 and len(calls) - known_calls == 1
    assert calls[0] == calls[1] == 16  # the same scrypt: same parameters, same salt size


def test_request_bodies_are_capped_before_authentication(app: FastAPI) -> None:
    client = TestClient(app)
    big = b"{" + b" " * (MAX_BODY_BYTES + 10) + b"}"
    r = client.post("/api/decisions/1/approve", content=big)  # no token at all
    assert r.status_code == 413, r.text
    assert "too large" in r.json()["detail"]

    def chunks() -> Iterator[bytes]:  # streamed, no Content-Length
        for _ in range(MAX_BODY_BYTES // 1000 + 5):
            yield b" " * 1000

    r = client.post("/api/decisions/1/approve", content=chunks())
    assert r.status_code == 413
    # A small body still reaches authentication.
    assert client.post("/api/decisions/1/approve", json={}).status_code == 401


def test_a_removed_users_websocket_is_closed_at_once(
    app: FastAPI, store: tuple[UserStore, dict[str, str]], tmp_path: Path
) -> None:
    client = TestClient(app)
    token = store[1]["alice"]
    with client.websocket_connect("/ws", subprotocols=_ws_token(token)) as ws:
        assert ws.receive_json()["type"] == "hello"
        assert ws.receive_json()["type"] == "state"
        # `apprentice users remove alice` in another process: another store on the file.
        assert UserStore(tmp_path / "users.json").remove("alice")
        started = time.monotonic()
        with pytest.raises(WebSocketDisconnect) as closed:
            while True:
                ws.receive_json()
        assert closed.value.code == 1008
        assert time.monotonic() - started < 10  # re-checked every 0.2 s
    assert client.get("/api/me", headers=_h(token)).status_code == 401


# -- a real server ----------------------------------------------------------------------
@pytest.fixture
def served(app: FastAPI) -> Iterator[str]:
    pytest.importorskip("uvicorn")
    with serve_in_thread(app) as port:
        yield f"127.0.0.1:{port}"


def test_real_server_caps_bodies_limits_sign_ins_and_closes_removed_users(
    served: str, app: FastAPI, store: tuple[UserStore, dict[str, str]], tmp_path: Path
) -> None:
    import httpx

    websockets = pytest.importorskip("websockets")
    app.state.sign_in_limiter = SignInLimiter(per_key=2, per_address=100)
    base = f"http://{served}"
    big = httpx.post(f"{base}/api/policy", content=b"x" * (MAX_BODY_BYTES + 1))
    assert big.status_code == 413
    wrong = _wrong_secret(store[1]["val"])
    codes = [httpx.get(f"{base}/api/me", headers=_h(wrong)).status_code for _ in range(3)]
    assert codes == [401, 401, 429]

    async def removed_is_closed() -> tuple[Any, float]:
        token = store[1]["alice"]
        async with websockets.connect(f"ws://{served}/ws", subprotocols=_ws_token(token)) as ws:
            assert json.loads(await ws.recv())["type"] == "hello"
            UserStore(tmp_path / "users.json").remove("alice")
            started = time.monotonic()
            with pytest.raises(websockets.ConnectionClosed) as closed:
                while True:
                    await asyncio.wait_for(ws.recv(), timeout=10)
            return closed.value.rcvd, time.monotonic() - started

    frame, seconds = asyncio.run(removed_is_closed())
    assert frame is not None and frame.code == 1008 and frame.reason == "user removed"
    assert seconds < 10


def test_serve_refuses_bad_proxy_addresses_and_record_paths(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from apprentice.cli import main

    site = Path(__file__).resolve().parents[1] / "examples" / "sheathing.yaml"
    kb = tmp_path / "kb.sqlite"
    base = ["serve", str(site), "--kb", str(kb), "--users", str(tmp_path / "users.json")]
    assert main([*base, "--forwarded-allow-ips", "10.0.0.1,bogus"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "apprentice: error: --forwarded-allow-ips: 'bogus' is not an IP address or network"
    ]
    assert main([*base, "--record", str(tmp_path / "no" / "job.mcap")]) == 2
    assert "--record" in capsys.readouterr().err
    assert not kb.exists()  # nothing changed
