"""`serve --journal`: a restarted server comes back on the same pending decision."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

from apprentice.jobs.journal import JournalError
from apprentice.jobs.serving import open_served_journal
from apprentice.knowledge.kb import open_kb
from apprentice.sequencing.teacher import SimulatedCoworker
from apprentice.server.app import create_app
from apprentice.server.users import UserStore
from apprentice.site.file import write_site

from builders import answer_query, sheathing_teacher, two_panel_sheathing

Answer = tuple[str, str | None]
ROOT = Path(__file__).resolve().parent.parent


def _h(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


@pytest.fixture
def token(tmp_path: Path) -> tuple[UserStore, str]:
    store = UserStore(tmp_path / "users.json")
    return store, store.add("alice", "operator")


def _state(client: TestClient, token: str) -> dict[str, Any]:
    r = client.get("/api/state", headers=_h(token))
    assert r.status_code == 200, r.text
    data: dict[str, Any] = r.json()["state"]
    return data


def _answer(
    client: TestClient, token: str, decision: dict[str, Any], answer: Answer
) -> dict[str, Any]:
    verb, choice = answer
    body = {"choice": choice} if choice is not None else None
    path = f"/api/decisions/{decision['id']}/{verb.replace('_', '-')}" + answer_query(
        decision, verb
    )
    r = client.post(path, headers=_h(token), json=body)
    assert r.status_code == 200, r.text
    data: dict[str, Any] = r.json()["state"]
    return data


def _teach(client: TestClient, token: str) -> tuple[list[Answer], list[str]]:
    """Teach the whole job over REST as the simulated co-worker would: the answers given
    and the kinds of decision they answered."""
    job = client.app.state.job  # type: ignore[attr-defined]
    coworker = SimulatedCoworker(sheathing_teacher()).attach(job.session)
    answers: list[Answer] = []
    kinds: list[str] = []
    state = _state(client, token)
    while (d := state["decision"]) is not None:
        kinds.append(d["kind"])
        if d["kind"] in ("target", "plan"):
            answer: Answer = ("approve", None)
        else:
            step = coworker.next_step(job.session.pending)
            if d["proposal"] is None:
                answer = ("demonstrate", step)
            elif d["proposal"]["primitive"] != step:
                answer = ("reject", step)
            else:
                answer = ("approve", None)
        answers.append(answer)
        state = _answer(client, token, d, answer)
    return answers, kinds


def _kb(path: Path) -> dict[str, Any]:
    kb = open_kb(path)
    data = kb.to_json()
    kb.close()
    for line in data["provenance"]:
        line.pop("time")
        line.pop("decision_id", None)
    return data


def _durable(state: dict[str, Any]) -> dict[str, Any]:
    """What must survive a restart: all but what belongs to one server process (its
    activity list, the news lines it said, its boot id)."""
    # The plan shown before "another plan" (side by side, and "use plan" to go back to
    # it) is kept: the restored session still holds it, so the restarted server offers it.
    return {k: v for k, v in state.items() if k not in ("actions", "news", "boot")}


def test_a_restarted_server_comes_back_on_the_same_pending_decision(
    tmp_path: Path, token: tuple[UserStore, str]
) -> None:
    users, alice = token
    site = tmp_path / "site.yaml"
    write_site(two_panel_sheathing(), site)
    from apprentice.site.file import load_site

    sites = [load_site(site)]
    reference_kb = tmp_path / "reference.sqlite"
    reference = TestClient(create_app(sites, open_kb(reference_kb), users))
    answers, kinds = _teach(reference, alice)
    final = _state(reference, alice)
    # A stop while a chosen motion's plan awaits approval (an answer that made no step yet).
    stop = next(
        i
        for i in range(len(answers) // 2, len(answers) - 1)
        if kinds[i] == "choose" and kinds[i + 1] == "plan"
    )
    kb_path, journal_path = tmp_path / "kb.sqlite", tmp_path / "job.journal"

    def server() -> TestClient:
        journal = open_served_journal(str(journal_path), [str(site)], str(kb_path), "kinematic")
        return TestClient(create_app(sites, open_kb(kb_path), users, journal=journal))

    first = server()
    state = _state(first, alice)
    for answer in answers[: stop + 1]:
        state = _answer(first, alice, state["decision"], answer)
    assert state["decision"]["kind"] == "plan"
    before = _state(first, alice)
    # The process dies here: nothing is flushed by hand; its journal lock goes with it.
    first.app.state.job.journal.journal.close()  # type: ignore[attr-defined]
    second = server()
    after = _state(second, alice)
    assert json.dumps(_durable(after), sort_keys=True) == json.dumps(
        _durable(before), sort_keys=True
    )
    for answer in answers[stop + 1 :]:
        after = _answer(second, alice, after["decision"], answer)
    assert after["job"]["done"]
    assert after["metrics"] == final["metrics"] and after["log_total"] == final["log_total"]
    assert _kb(kb_path) == _kb(reference_kb)
    # A third start of a finished job shows it finished, counting nothing again.
    with pytest.raises(JournalError, match="running in another process"):
        server()
    second.app.state.job.journal.journal.close()  # type: ignore[attr-defined]
    third = _state(server(), alice)
    assert third["job"]["done"] and third["metrics"] == final["metrics"]
    assert _kb(kb_path) == _kb(reference_kb)


def test_serve_journal_refuses_other_sites(tmp_path: Path) -> None:
    site = tmp_path / "site.yaml"
    write_site(two_panel_sheathing(), site)
    other = tmp_path / "other.yaml"
    write_site(two_panel_sheathing(), other)
    journal = tmp_path / "job.journal"
    open_served_journal(
        str(journal), [str(site)], str(tmp_path / "kb.sqlite"), None
    ).journal.close()
    from apprentice.errors import InputError

    with pytest.raises(InputError, match="this journal is the job of"):
        open_served_journal(str(journal), [str(other)], str(tmp_path / "kb.sqlite"), None)
    with pytest.raises(InputError, match="knowledge base"):
        open_served_journal(str(journal), [str(site)], str(tmp_path / "other.sqlite"), None)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _start(args: list[str], port: int) -> subprocess.Popen[bytes]:
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    process = subprocess.Popen(
        [sys.executable, "-m", "apprentice.cli", "serve", *args, "--port", str(port)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise AssertionError(process.stderr.read().decode() if process.stderr else "")
        try:
            if httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=1).status_code == 200:
                return process
        except httpx.HTTPError:
            time.sleep(0.1)
    process.kill()
    raise AssertionError("the server did not start")


def test_serve_killed_with_sigkill_comes_back_on_the_same_decision(
    tmp_path: Path, token: tuple[UserStore, str]
) -> None:
    users, alice = token
    site = tmp_path / "site.yaml"
    write_site(two_panel_sheathing(), site)
    from apprentice.site.file import load_site

    reference_kb = tmp_path / "reference.sqlite"
    reference = TestClient(create_app([load_site(site)], open_kb(reference_kb), users))
    answers, kinds = _teach(reference, alice)
    stop = next(
        i
        for i in range(len(answers) // 3, len(answers) - 1)
        if kinds[i] == "choose" and kinds[i + 1] == "plan"
    )
    kb, journal = tmp_path / "kb.sqlite", tmp_path / "job.journal"
    args = [str(site), "--kb", str(kb), "--journal", str(journal), "--users", str(users.path)]
    port = _free_port()
    base = f"http://127.0.0.1:{port}"
    headers = _h(alice)

    def state() -> dict[str, Any]:
        data: dict[str, Any] = httpx.get(f"{base}/api/state", headers=headers).json()["state"]
        return data

    def answer(decision: dict[str, Any], given: Answer) -> None:
        verb, choice = given
        body = {"choice": choice} if choice is not None else None
        query = answer_query(decision, verb)
        r = httpx.post(
            f"{base}/api/decisions/{decision['id']}/{verb}{query}", headers=headers, json=body
        )
        assert r.status_code == 200, r.text

    server = _start(args, port)
    try:
        for given in answers[: stop + 1]:
            answer(state()["decision"], given)
        before = state()
    finally:
        server.send_signal(signal.SIGKILL)
        server.wait()
    assert before["decision"]["kind"] == "plan"
    server = _start(args, port)
    try:
        after = state()
        assert json.dumps(_durable(after), sort_keys=True) == json.dumps(
            _durable(before), sort_keys=True
        )
        for given in answers[stop + 1 :]:
            answer(state()["decision"], given)
        assert state()["job"]["done"]
    finally:
        server.terminate()
        server.wait(timeout=30)
    assert _kb(kb) == _kb(reference_kb)


def test_another_plan_survives_a_restart(tmp_path: Path, token: tuple[UserStore, str]) -> None:
    """An approved alternative plan is re-executed as that alternative; an alternative
    asked for but not yet approved is shown again after the restart."""
    users, alice = token
    site = tmp_path / "site.yaml"
    write_site(two_panel_sheathing(), site)
    from apprentice.site.file import load_site

    sites = [load_site(site)]
    reference_kb = tmp_path / "reference.sqlite"
    answers, _ = _teach(TestClient(create_app(sites, open_kb(reference_kb), users)), alice)
    kb_path, journal_path = tmp_path / "kb.sqlite", tmp_path / "job.journal"

    def server() -> TestClient:
        journal = open_served_journal(str(journal_path), [str(site)], str(kb_path), "kinematic")
        return TestClient(create_app(sites, open_kb(kb_path), users, journal=journal))

    first = server()
    state = _state(first, alice)
    reaches = 0
    position = 0
    while reaches < 2:
        d = state["decision"]
        if d["kind"] == "plan" and str(d["chosen"]).startswith("Reach"):
            state = _answer(first, alice, d, ("another_plan", None))
            assert state["decision"]["plan"]["alternative"] == 1
            reaches += 1
            if reaches == 2:
                break  # the alternative is on screen, not approved
        state = _answer(first, alice, state["decision"], answers[position])
        position += 1
    before = _state(first, alice)
    first.app.state.job.journal.journal.close()  # type: ignore[attr-defined]
    second = server()
    after = _state(second, alice)
    assert after["decision"]["plan"]["alternative"] == 1
    # The plan shown before it is still there to compare with and to go back to.
    assert [p["alternative"] for p in after["decision"]["previous_plans"]] == [0]
    assert "use_plan" in after["decision"]["verbs"]
    assert json.dumps(_durable(after), sort_keys=True) == json.dumps(
        _durable(before), sort_keys=True
    )
    for answer in answers[position:]:
        after = _answer(second, alice, after["decision"], answer)
    assert after["job"]["done"]
    assert _kb(kb_path) == _kb(reference_kb)
