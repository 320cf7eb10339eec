"""Fleet knowledge at scale (issue 22) on a real PostgreSQL (127.0.0.1:5432, trust).

Locations kept as given and passwords never shown nor journaled; resume on a
``postgresql://`` KB after kill -9; ``--robot``; the ``apprentice`` schema; the cube
index's answers against the memory store; incremental cache refresh.
"""

from __future__ import annotations

import json
import os
import random
import signal
import sqlite3
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from apprentice.cli import main
from apprentice.knowledge import open_kb
from apprentice.knowledge.base import Provenance
from apprentice.knowledge.cache import CachedStore
from apprentice.knowledge.kb import KnowledgeBase

psycopg = pytest.importorskip("psycopg")

SERVER = os.environ.get("APPRENTICE_TEST_PG", "postgresql://postgres@127.0.0.1:5432")
ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
SITE = str(EXAMPLES / "sheathing.yaml")
TEACHER = str(EXAMPLES / "teacher-case-studies.yaml")
SECRET = "Sup3r-s3cret-" + uuid.uuid4().hex[:6]


def _admin() -> object:
    try:
        return psycopg.connect(f"{SERVER}/postgres", autocommit=True, connect_timeout=3)
    except psycopg.OperationalError as exc:
        if os.environ.get("CI"):
            pytest.fail(f"PostgreSQL is not answering at {SERVER}: {exc}")
        pytest.skip(f"PostgreSQL is not answering at {SERVER}")


@pytest.fixture
def db() -> Iterator[str]:
    """A fresh database per test: its URL (no password)."""
    name = f"apprentice_test22_{os.getpid()}_{uuid.uuid4().hex[:8]}"
    with _admin() as conn:  # type: ignore[attr-defined]
        conn.execute(f'CREATE DATABASE "{name}"')
    try:
        yield f"{SERVER}/{name}"
    finally:
        with _admin() as conn:  # type: ignore[attr-defined]
            conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


def _with_password(url: str) -> str:
    """The URL with a password in both places libpq takes one (trust auth ignores it)."""
    head, tail = url.split("://", 1)
    user, rest = tail.split("@", 1)
    return f"{head}://{user}:{SECRET}@{rest}?connect_timeout=5&password={SECRET}"


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    env.pop("PGPASSWORD", None)
    return subprocess.run(
        [sys.executable, "-m", "apprentice.cli", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )


def _journal_steps(path: Path) -> int:
    try:
        db = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=1)
        try:
            return int(db.execute("SELECT count(*) FROM steps").fetchone()[0])
        finally:
            db.close()
    except sqlite3.Error:
        return 0


def _totals(url: str) -> list[tuple[str, str, str, int]]:
    kb = open_kb(url)
    try:
        return sorted((r.session, r.sda, r.action, r.count) for r in kb.store.rows())
    finally:
        kb.close()


def test_kill_9_and_resume_on_a_password_url_gives_the_uninterrupted_totals(
    db: str, tmp_path: Path
) -> None:
    # The uninterrupted run, in its own schema-fresh database (the same server).
    reference = _cli("simulate", SITE, "--teacher", TEACHER, "--kb", db, "--json")
    assert reference.returncode == 0, reference.stderr
    expected_report = json.loads(reference.stdout)["total"]
    expected = _totals(db)
    with psycopg.connect(db, autocommit=True) as conn:
        conn.execute("DROP SCHEMA apprentice CASCADE")

    url = _with_password(db)
    journal = tmp_path / "job.journal"
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    process = subprocess.Popen(
        [sys.executable, "-m", "apprentice.cli", "simulate", SITE, "--teacher", TEACHER,
         "--kb", url, "--journal", str(journal), "--robot", "arm-7", "--json"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while _journal_steps(journal) < 6 and process.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    process.send_signal(signal.SIGKILL)
    out, err = process.communicate()
    assert process.returncode == -signal.SIGKILL, "the job ended before it was killed"
    assert SECRET not in out + err

    # The stop after the journal row, before the KB count: undo the last step's count.
    steps = sqlite3.connect(journal)
    (last,) = steps.execute(
        "SELECT decision_id FROM steps WHERE decision_id <> '' "
        "AND json_extract(line, '$.decided_by') <> 'default' ORDER BY step DESC LIMIT 1"
    ).fetchone()
    steps.close()
    with psycopg.connect(db, autocommit=True) as conn:
        row = conn.execute(
            "DELETE FROM apprentice.provenance WHERE decision_id = %s "
            "RETURNING session, sda, action",
            (last,),
        ).fetchone()
        if row is not None:  # (None: the kill itself fell between journal row and count)
            conn.execute(
                "UPDATE apprentice.knowledge SET count = count - 1 "
                "WHERE session = %s AND sda = %s AND action = %s AND count > 1",
                row,
            )
            conn.execute(
                "DELETE FROM apprentice.knowledge WHERE session = %s AND sda = %s "
                "AND action = %s AND count = 1 AND NOT EXISTS (SELECT 1 FROM "
                "apprentice.provenance p WHERE p.session = %s AND p.sda = %s AND p.action = %s)",
                (*row, *row),
            )
    with psycopg.connect(db, autocommit=True) as conn:
        assert not conn.execute(
            "SELECT 1 FROM apprentice.provenance WHERE decision_id = %s", (last,)
        ).fetchone()

    # The journal keeps the URL as given but for its password.
    raw = journal.read_bytes() + b"".join(p.read_bytes() for p in tmp_path.glob("job.journal-*"))
    assert SECRET.encode() not in raw
    meta = dict(sqlite3.connect(journal).execute("SELECT key, value FROM meta").fetchall())
    assert json.loads(meta["kb"]).startswith("postgresql://postgres@127.0.0.1")
    assert json.loads(meta["robot"]) == "arm-7"

    resumed = _cli("resume", str(journal), "--json")
    assert resumed.returncode == 0, resumed.stderr
    assert SECRET not in resumed.stdout + resumed.stderr
    report = json.loads(resumed.stdout)["total"]
    assert {k: report[k] for k in ("steps", "demonstrated", "learned", "default")} == {
        k: expected_report[k] for k in ("steps", "demonstrated", "learned", "default")
    }
    assert _totals(db) == expected
    robots = {p.robot for p in open_kb(db).store.provenance()}
    assert robots == {"arm-7"}

    # resume --kb must name the same database; a password may come with it.
    other = _cli("resume", str(journal), "--kb", db.rsplit("/", 1)[0] + "/elsewhere")
    assert other.returncode == 2 and "knowledge base" in other.stderr
    for args in (["kb", "show", url], ["kb", "conflicts", url], ["kb", "migrate", url]):
        shown = _cli(*args)
        assert shown.returncode == 0, shown.stderr
        assert SECRET not in shown.stdout + shown.stderr
    gone = _cli("kb", "show", url.replace("127.0.0.1:5432", "127.0.0.1:1"))
    assert gone.returncode == 1 and SECRET not in gone.stdout + gone.stderr
    assert "***" in gone.stderr


def test_robot_names_keep_provenance_and_conflicts_apart(
    db: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["simulate", SITE, "--teacher", TEACHER, "--kb", db, "--robot", "north"]) == 0
    assert main(["simulate", SITE, "--teacher", TEACHER, "--kb", db]) == 0
    capsys.readouterr()
    kb = open_kb(db)
    robots = {p.robot for p in kb.store.provenance()}
    cells = {p.cell for p in kb.store.provenance()}
    kb.close()
    import socket

    assert robots == {"north", f"{socket.gethostname()}/handling-arm"}
    assert all(cells)  # the cell context (issue 18) is kept
    assert main(["kb", "conflicts", db, "--by", "robot", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["by"] == "robot"
    assert main(["simulate", SITE, "--teacher", TEACHER, "--robot", "bad\nname"]) == 2


def test_own_schema_ignores_a_public_knowledge_table_and_migrates_old_ones(db: str) -> None:
    with psycopg.connect(db, autocommit=True) as conn:
        conn.execute("CREATE TABLE public.knowledge (id int, note text)")
        conn.execute("INSERT INTO public.knowledge VALUES (1, 'not apprentice')")
    kb = open_kb(db)
    kb.record("M", "MT=1", "Grasp")
    kb.close()
    with psycopg.connect(db, autocommit=True) as conn:
        assert conn.execute("SELECT count(*) FROM public.knowledge").fetchone()[0] == 1
        assert conn.execute("SELECT count(*) FROM apprentice.knowledge").fetchone()[0] == 1
        # An apprentice database of version 2 (tables in public) is moved and migrated.
        conn.execute("DROP TABLE public.knowledge")
        conn.execute("ALTER TABLE apprentice.knowledge SET SCHEMA public")
        conn.execute("ALTER TABLE apprentice.provenance SET SCHEMA public")
        conn.execute("ALTER SEQUENCE apprentice.kb_seq SET SCHEMA public")
        conn.execute("DROP SCHEMA apprentice CASCADE")
        conn.execute("DROP TRIGGER IF EXISTS knowledge_keyset ON public.knowledge")
        conn.execute("DROP TRIGGER IF EXISTS knowledge_removed ON public.knowledge")
        conn.execute("DROP TRIGGER IF EXISTS knowledge_touch ON public.knowledge")
        conn.execute("ALTER TABLE public.knowledge DROP COLUMN point, DROP COLUMN tx")
        conn.execute("CREATE TABLE public.apprentice_meta (key text PRIMARY KEY, value bigint)")
        conn.execute("INSERT INTO public.apprentice_meta VALUES ('schema_version', 2)")
    assert main(["kb", "show", db]) == 2  # older: migrate first
    assert main(["kb", "migrate", db]) == 0
    kb = open_kb(db)
    assert kb.count("M", "MT=1", "Grasp") == 1
    kb.close()


def test_a_nul_in_a_site_name_is_bad_input(db: str, tmp_path: Path) -> None:
    text = Path(SITE).read_text(encoding="utf-8")
    site = tmp_path / "nul.yaml"
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith("name:"):
            lines[i] = 'name: "bad\\0name"'
            break
    else:
        pytest.skip("the example site has no top-level name")
    site.write_text("\n".join(lines) + "\n", encoding="utf-8")
    result = _cli("simulate", str(site), "--teacher", TEACHER, "--kb", db)
    assert result.returncode == 2, result.stderr
    # refused when the file is read (issue 24's control-character check) or, should a
    # NUL get that far, before the store is touched: either way one line naming it
    assert len(result.stderr.strip().splitlines()) == 1
    assert "NUL" in result.stderr or "U+0000" in result.stderr


def test_the_cube_index_answers_as_the_memory_store(db: str) -> None:
    rng = random.Random(22)
    pg, mem = open_kb(db), KnowledgeBase()
    actions = ("start_cutting", "start_drilling", "start_nailing")
    groups = {2: "1+2", 3: "1+2+3", 12: "+".join(str(i) for i in range(1, 13))}
    for _ in range(900):
        dims = rng.choice(list(groups))
        values = [rng.randint(0, 4) for _ in range(dims)]  # small range: many ties
        key = ",".join(f"{i + 1}:{v}" for i, v in enumerate(values))
        action = rng.choice(actions)
        for kb in (pg, mem):
            kb.record("TM", key, action, methods=groups[dims])
    pg.store.forget("TM", "1:0,2:0", by="t", time="t")
    mem.store.forget("TM", "1:0,2:0", by="t", time="t")
    for _ in range(150):
        dims = rng.choice(list(groups))
        wanted = [rng.randint(0, 6) for _ in range(dims)]
        exclude = ",".join(f"{i + 1}:{v}" for i, v in enumerate(wanted))
        options = rng.sample(actions, rng.randint(1, 3))
        got = pg.nearest("TM", groups[dims], exclude, wanted, options)
        want = mem.nearest("TM", groups[dims], exclude, wanted, options)
        assert (got is None) == (want is None)
        if got is not None and want is not None:
            assert (got.key, got.entry.action, got.entry.count, got.distance, got.candidates) == (
                want.key,
                want.entry.action,
                want.entry.count,
                want.distance,
                want.candidates,
            )
    # A ring of 101 keys at one D from the probe (more than one batch of the scan), a
    # constant coordinate, counts and recency deciding.
    for i in range(101):
        key = f"1:{i},2:{100 - i},3:7"
        for _ in range(1 + (i * 37) % 5):
            for kb in (pg, mem):
                kb.record("TC", key, "start_cutting", methods="1+2+3")
    got = pg.nearest("TC", "1+2+3", "1:0,2:0,3:7", [0, 0, 7], ["start_cutting"])
    want = mem.nearest("TC", "1+2+3", "1:0,2:0,3:7", [0, 0, 7], ["start_cutting"])
    assert got is not None and want is not None
    assert (got.key, got.entry.count, got.distance, got.candidates) == (
        want.key,
        want.entry.count,
        want.distance,
        want.candidates,
    )
    assert got.distance == 100
    pg.close()


def test_a_cache_pulls_only_what_changed(db: str, tmp_path: Path) -> None:
    fleet = open_kb(db)
    for i in range(50):
        fleet.record("M", f"MT={i}", "Grasp")
    cache = CachedStore(db, tmp_path / "cache.sqlite", warn=False, refresh_s=0.0)
    assert cache.size() == 50
    fleet.record("M", "MT=7", "Grasp")
    fleet.record("M", "RR=1", "Withdraw")
    fleet.store.forget("M", "MT=3", by="sup", time="t")
    assert cache.pull() == 2  # the two changed mappings, not the 50
    assert cache.size() == 50
    assert [e.count for e in cache.entries("M", "MT=7")] == [2]
    assert list(cache.entries("M", "MT=3")) == []
    # An online robot sees another robot's new mapping after its next write.
    fleet.record("M", "CC=9", "Grasp", robot="other")
    cache.record(
        "M", "MT=1", "", "Grasp", Provenance("M", "MT=1", "Grasp", "me", "ana", "d", "ok", "t")
    )
    assert [e.action for e in cache.entries("M", "CC=9")] == ["Grasp"]
    cache.close()
    fleet.close()


def test_passwords_are_hidden_and_never_kept() -> None:
    from apprentice.errors.rendering import shorten
    from apprentice.errors.secrets import redact, without_password
    from apprentice.jobs.journal import kb_location

    url = "postgresql://ana:p@ss:w0rd@db:5432/fleet?sslmode=require&password=x%20y&a=b"
    assert redact(url) == "postgresql://ana:***@db:5432/fleet?sslmode=require&password=***&a=b"
    assert without_password(url) == "postgresql://ana@db:5432/fleet?sslmode=require&a=b"
    assert kb_location(url) == without_password(url)
    assert redact("host=db password='a b' dbname=fleet") == "host=db password=*** dbname=fleet"
    assert "w0rd" not in shorten(f"cannot reach {url}: timeout")
    assert without_password("postgresql://db/fleet") == "postgresql://db/fleet"


def test_robot_names_default_to_host_and_device() -> None:
    import socket

    from apprentice.errors import InputError
    from apprentice.jobs.options import JobOptions, default_robot
    from apprentice.site.file import load_site

    site = load_site(SITE)
    assert default_robot(site) == f"{socket.gethostname()}/handling-arm"
    assert default_robot(site, "arm-7") == "arm-7"
    assert JobOptions(robot="arm-7").robot == "arm-7"
    for bad in ("", "  ", "a\x00b", "two\nlines", "x" * 201):
        with pytest.raises(InputError):
            JobOptions(robot=bad)


def test_serve_records_under_its_robot_name(tmp_path: Path) -> None:
    import socket

    pytest.importorskip("fastapi")
    from fastapi.testclient import TestClient

    from apprentice.server.app import create_app
    from apprentice.server.users import UserStore

    from builders import two_panel_sheathing

    users = UserStore(tmp_path / "users.json")
    token = users.add("alice", "operator")
    for robot, expected in (("yard-3", "yard-3"), (None, f"{socket.gethostname()}/handling-arm")):
        app = create_app([two_panel_sheathing()], open_kb(None), users, robot=robot)
        with TestClient(app) as client:
            r = client.get("/api/state", headers={"Authorization": f"Bearer {token}"})
            assert r.status_code == 200, r.text
            assert app.state.job.session.robot == expected
