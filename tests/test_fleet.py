"""The fleet knowledge base on a real PostgreSQL (127.0.0.1:5432, trust auth, user postgres).

Every test module run creates its own database (unique name) and drops it afterwards.
Locally the tests skip when no server answers; in CI (``CI`` set) they fail instead.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from apprentice.cli import main
from apprentice.jobs.run import run_site
from apprentice.knowledge import open_kb, postgres
from apprentice.knowledge.kb import KnowledgeBase
from apprentice.scene.sda import TransitSDA

from builders import case_teacher, panel_site, timber_site

psycopg = pytest.importorskip("psycopg")

SERVER = os.environ.get("APPRENTICE_TEST_PG", "postgresql://postgres@127.0.0.1:5432")
SRC = str(Path(__file__).resolve().parents[1] / "src")


def _admin() -> object:
    try:
        return psycopg.connect(f"{SERVER}/postgres", autocommit=True, connect_timeout=3)
    except psycopg.OperationalError as exc:
        if os.environ.get("CI"):
            pytest.fail(f"PostgreSQL is not answering at {SERVER}: {exc}")
        pytest.skip(f"PostgreSQL is not answering at {SERVER}")


@pytest.fixture(scope="module")
def server() -> Iterator[str]:
    """A fresh database for this module: its URL."""
    name = f"apprentice_test_{os.getpid()}_{uuid.uuid4().hex[:8]}"
    with _admin() as conn:  # type: ignore[attr-defined]
        conn.execute(f'CREATE DATABASE "{name}"')
    try:
        yield f"{SERVER}/{name}"
    finally:
        with _admin() as conn:  # type: ignore[attr-defined]
            conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@pytest.fixture
def url(server: str) -> str:
    """The module's database, emptied for each test."""
    with psycopg.connect(server, autocommit=True) as conn:
        conn.execute("DROP SCHEMA IF EXISTS apprentice CASCADE")
        conn.execute("DROP TABLE IF EXISTS knowledge, provenance, apprentice_meta CASCADE")
        conn.execute("DROP SEQUENCE IF EXISTS kb_seq")
    return server


def counts(report: dict) -> tuple[int, int, int, int]:
    t = report["total"]
    return (t["steps"], t["demonstrated"], t["learned"], t["default"])


def test_table10_chain_on_one_fleet_database(url: str) -> None:
    teacher = case_teacher()
    got = []
    for site in (panel_site("nailing"), panel_site("screwing"), timber_site()):
        kb = open_kb(url)  # a new process each time in the CLI: reopen
        got.append(counts(run_site(site, teacher, kb).report()))
        kb.close()
    assert got == [(29, 9, 9, 11), (29, 2, 16, 11), (56, 9, 26, 21)]
    kb = open_kb(url)
    lines = list(kb.store.provenance())
    assert len(lines) == sum(s - d for s, _, _, d in got)  # every non-default step, once
    assert all(p.site and p.robot and p.coworker for p in lines)
    kb.close()


def test_a_decision_id_counts_once_across_connections(url: str) -> None:
    a, b = open_kb(url), open_kb(url)
    first = a.record("M", "MT=1", "Reach(material)", robot="r1", decision_id="job-1:7")
    again = b.record("M", "MT=1", "Reach(material)", robot="r2", decision_id="job-1:7")
    other = b.record("M", "MT=1", "Reach(material)", decision_id="job-1:8")
    plain = a.record("M", "MT=1", "Reach(material)")
    assert (first.count, again.count, other.count, plain.count) == (1, 1, 2, 3)
    assert a.has_decision("job-1:7") and not a.has_decision("job-1:9")
    lines = list(a.store.provenance())
    assert [(p.robot, p.decision_id) for p in lines] == [
        ("r1", "job-1:7"),
        ("robot", "job-1:8"),
        ("robot", ""),
    ]
    a.close()
    b.close()


def test_fuzzy_search_matches_the_memory_store(url: str) -> None:
    import random

    rng = random.Random(5)
    pg, mem = open_kb(url), open_kb(None)
    starts = ("start_cutting", "start_drilling")
    for _ in range(300):
        sda = TransitSDA(((1, rng.randint(1, 9)), (2, rng.randint(1, 9))))
        action = rng.choice(starts)
        for kb in (pg, mem):
            kb.record("TM", sda.key, action, methods=sda.methods_key)
    for _ in range(60):
        wanted = [rng.randint(0, 12), rng.randint(0, 12)]
        exclude = f"1:{wanted[0]},2:{wanted[1]}"
        got = pg.nearest("TM", "1+2", exclude, wanted, starts)
        want = mem.nearest("TM", "1+2", exclude, wanted, starts)
        assert got is not None and want is not None
        assert (got.key, got.entry.action, got.distance, got.candidates) == (
            want.key,
            want.entry.action,
            want.distance,
            want.candidates,
        )
    pg.close()


def test_forget_in_the_fleet_database(url: str) -> None:
    kb = open_kb(url)
    for who in ("ana", "ana", "ben"):
        kb.record("M", "MT=1", "Grasp", coworker=who)
    kb.record("M", "MT=1", "Reach(material)", coworker="ben")
    assert kb.store.forget("M", "MT=1", "Grasp", "ana", by="sup", time="t") == 2
    assert {e.action: e.count for e in kb.entries("M", "MT=1")} == {
        "Grasp": 1,
        "Reach(material)": 1,
    }
    assert kb.store.forget("M", "MT=1", by="sup", time="t") == 2
    assert kb.entries("M", "MT=1") == []
    assert list(kb.store.provenance())[-1].outcome == "correction"
    kb.close()


def test_conflicts_list_disagreeing_robots(url: str, capsys: pytest.CaptureFixture[str]) -> None:
    kb = open_kb(url)
    for _ in range(3):
        kb.record("M", "MT=1", "Grasp", robot="r1")
    kb.record("M", "MT=1", "Reach(material)", robot="r2")
    kb.record("M", "RR=1", "Withdraw", robot="r1")
    kb.record("M", "RR=1", "Withdraw", robot="r2")
    kb.close()
    assert main(["kb", "conflicts", url, "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["conflicts"] == [
        {
            "session": "M",
            "sda": "MT=1",
            "best": {
                "r1": {"primitive": "Grasp", "count": 3},
                "r2": {"primitive": "Reach(material)", "count": 1},
            },
            "counts": {"Grasp": 3, "Reach(material)": 1},
        }
    ]


def test_migrate_creates_and_reports_the_schema(
    url: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["kb", "migrate", url, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["from"] == 0
    assert main(["kb", "migrate", url, "--json"]) == 0
    version = postgres.SCHEMA_VERSION
    assert json.loads(capsys.readouterr().out) == {"kb": url, "from": version, "to": version}
    with psycopg.connect(url, autocommit=True) as conn:
        conn.execute("UPDATE apprentice.meta SET value = 99 WHERE key = 'schema_version'")
    assert main(["kb", "show", url]) == 2
    assert "newer" in capsys.readouterr().err


def test_cli_accepts_urls_everywhere(url: str, tmp_path: Path) -> None:
    log = tmp_path / "run.jsonl"
    examples = Path(__file__).resolve().parents[1] / "examples"
    site, teacher = str(examples / "sheathing.yaml"), str(examples / "teacher-case-studies.yaml")
    assert main(["simulate", site, "--teacher", teacher, "--kb", url, "--log", str(log)]) == 0
    assert main(["replay", str(log), site, "--kb", url]) == 0
    out = tmp_path / "kb.json"
    assert main(["kb", "export", url, "--out", str(out)]) == 0
    assert main(["kb", "import", str(out), "--kb", url]) == 0
    assert main(["kb", "merge", str(tmp_path / "copy.sqlite"), url]) == 0
    copy = open_kb(str(tmp_path / "copy.sqlite"))
    fleet = open_kb(url)
    assert sorted((r.session, r.sda, r.action, r.count) for r in copy.store.rows()) == sorted(
        (r.session, r.sda, r.action, r.count) for r in fleet.store.rows()
    )
    copy.close()
    fleet.close()


# -- many writers ------------------------------------------------------------------
WRITER = """
import sys
from apprentice.knowledge import open_kb, postgres
url, robot, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
kb = open_kb(url)
for i in range(n):
    key = "MT=1" if i % 2 else f"RR={robot}"
    kb.record("M", key, "Grasp", robot=robot, decision_id=f"{robot}:{i}")
    print(f"{robot}:{i}", flush=True)
kb.close()
"""


def _writer(url: str, robot: str, n: int) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": SRC}
    return subprocess.Popen(
        [sys.executable, "-c", WRITER, url, robot, str(n)],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )


def test_eight_writers_lose_no_update(url: str) -> None:
    open_kb(url).close()  # schema first, so the writers do not race to create it
    n = 60
    writers = [_writer(url, f"r{i}", n) for i in range(8)]
    for w in writers:
        w.communicate(timeout=120)
        assert w.returncode == 0
    kb = open_kb(url)
    rows = list(kb.store.rows())
    assert sum(r.count for r in rows) == 8 * n
    assert kb.count("M", "MT=1", "Grasp") == 8 * n // 2
    assert len(list(kb.store.provenance())) == 8 * n
    kb.close()


def test_kill_9_mid_burst_loses_no_acknowledged_decision(url: str) -> None:
    open_kb(url).close()
    writer = _writer(url, "victim", 100_000)
    acknowledged: list[str] = []
    assert writer.stdout is not None
    while len(acknowledged) < 300:
        line = writer.stdout.readline()
        assert line, "the writer ended early"
        acknowledged.append(line.strip())
    os.kill(writer.pid, signal.SIGKILL)
    writer.wait()
    kb = open_kb(url)
    lines = list(kb.store.provenance())
    assert all(kb.has_decision(d) for d in acknowledged)
    # Nothing half-written either: every provenance line was counted, and only those.
    assert sum(r.count for r in kb.store.rows()) == len(lines) >= len(acknowledged)
    kb.close()


# -- offline -------------------------------------------------------------------------
class Proxy:
    """A TCP forwarder to the database that the test can cut and restore."""

    def __init__(self, target: tuple[str, int]) -> None:
        self.target = target
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.sock.listen(16)
        self.up = True
        self.links: list[socket.socket] = []
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self.sock.accept()
            except OSError:
                return
            if not self.up:
                client.close()
                continue
            upstream = socket.create_connection(self.target)
            self.links += [client, upstream]
            for a, b in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pipe, args=(a, b), daemon=True).start()

    @staticmethod
    def _pipe(a: socket.socket, b: socket.socket) -> None:
        try:
            while data := a.recv(65536):
                b.sendall(data)
        except OSError:
            pass
        for s in (a, b):
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass

    def cut(self) -> None:
        self.up = False
        for s in self.links:
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        self.links = []

    def restore(self) -> None:
        self.up = True

    def close(self) -> None:
        self.cut()
        self.sock.close()


def _via(url: str, port: int) -> str:
    name = url.rsplit("/", 1)[1]
    return f"postgresql://postgres@127.0.0.1:{port}/{name}"


def test_offline_robot_keeps_working_and_syncs_exactly_once(url: str, tmp_path: Path) -> None:
    proxy = Proxy(("127.0.0.1", 5432))
    cache = tmp_path / "cache.sqlite"
    try:
        kb = KnowledgeBase(
            __import__("apprentice.knowledge.cache", fromlist=["CachedStore"]).CachedStore(
                _via(url, proxy.port), cache, retry_s=0.0, timeout=1.0, warn=False
            )
        )
        kb.record("M", "MT=1", "Grasp", decision_id="d1")
        proxy.cut()
        # The database is away: decisions are counted locally and queued.
        assert kb.record("M", "MT=1", "Grasp", decision_id="d2").count == 2
        assert kb.record("M", "RR=1", "Withdraw").count == 1  # gets an id for the outbox
        assert kb.store.online is False and kb.store.pending() == 2
        assert kb.entries("M", "MT=1")[0].count == 2  # reads keep working
        fleet = open_kb(url)
        assert fleet.count("M", "MT=1", "Grasp") == 1
        proxy.restore()
        # The next decision is queued at once while a background thread reaches for the
        # database (the decision loop never waits for it) ...
        kb.record("M", "MT=1", "Grasp", decision_id="d3")
        relay = kb.store._trying
        assert relay is not None
        relay.join(10)
        # ... and the one after pushes the outbox first.
        kb.record("M", "MT=1", "Grasp", decision_id="d4")
        assert kb.store.online and kb.store.pending() == 0
        assert fleet.count("M", "MT=1", "Grasp") == 4
        assert fleet.count("M", "RR=1", "Withdraw") == 1
        kb.close()
        # A crash after the push but before the outbox was emptied re-sends: no effect.
        db = sqlite3.connect(cache)
        db.execute(
            "INSERT INTO outbox (session, sda, methods, action, robot, coworker, decided_by, "
            "outcome, time, source, decision_id) VALUES "
            "('M', 'MT=1', '', 'Grasp', 'robot', 'co-worker', 'demonstrated', 'ok', '', "
            "'local', 'd2')"
        )
        db.commit()
        db.close()
        assert main(["kb", "sync", url, "--cache", str(cache), "--json"]) == 0
        assert fleet.count("M", "MT=1", "Grasp") == 4
        assert len(list(fleet.store.provenance())) == 5
        fleet.close()
    finally:
        proxy.close()


def test_offline_cli_run_then_sync(
    url: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    examples = Path(__file__).resolve().parents[1] / "examples"
    site, teacher = str(examples / "sheathing.yaml"), str(examples / "teacher-case-studies.yaml")
    cache = str(tmp_path / "cache.sqlite")
    name = url.rsplit("/", 1)[1]
    dead = f"postgresql://postgres@127.0.0.1:1/{name}"  # nothing listens on port 1
    assert main(["simulate", site, "--teacher", teacher, "--kb", dead, "--cache", cache]) == 0
    assert "working offline" in capsys.readouterr().err
    assert main(["kb", "sync", dead, "--cache", cache]) == 1
    capsys.readouterr()
    assert main(["kb", "sync", url, "--cache", cache, "--json"]) == 0
    pushed = json.loads(capsys.readouterr().out)["pushed"]
    assert pushed == 18  # 29 steps, 11 of them default transitions (not recorded)
    assert main(["kb", "sync", url, "--cache", cache, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["pushed"] == 0
    fleet = open_kb(url)
    assert sum(r.count for r in fleet.store.rows()) == 18
    fleet.close()
    _ = time
