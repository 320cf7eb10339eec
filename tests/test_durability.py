"""Durability's last holes: journal creation, disk full, resume --retry, true causes.

* the journal is written beside its path, fsynced and renamed: a kill -9 while it is
  made leaves no journal (never a 0-byte one `resume` refuses);
* a full disk (a real one: a small tmpfs) stops the job with "disk is full (ENOSPC)",
  and once space is freed `resume` ends where an uninterrupted run ends;
* a job stopped by a fault resumes as the same job (the failure watch counts on) and
  goes on with `resume --retry` once the cause is fixed;
* another process holding the KB, or creating it at the same moment, is named as such.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from apprentice.cli import main
from apprentice.inputs.storage import cause_of
from apprentice.jobs.journal import Journal
from apprentice.knowledge.kb import read_knowledge
from apprentice.knowledge.sqlite import SQLiteStore

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "src" / "apprentice" / "data" / "examples"
TEACHER = str(EXAMPLES / "teacher-case-studies.yaml")
SITES = [str(EXAMPLES / "sheathing.yaml"), str(EXAMPLES / "drywall.yaml")]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "apprentice.cli", *args],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


def _kb_state(path: Path) -> dict[str, Any]:
    kb = read_knowledge(path)
    data = kb.to_json()
    kb.close()
    for line in data["provenance"]:
        line.pop("time", None)
        line.pop("decision_id", None)
    return data


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], dict[str, Any]]:
    """The uninterrupted two-site job: its report and its KB."""
    folder = tmp_path_factory.mktemp("reference")
    kb = folder / "kb.sqlite"
    done = _cli("simulate", *SITES, "--teacher", TEACHER, "--kb", str(kb), "--json")
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout), _kb_state(kb)


# -- journal creation ---------------------------------------------------------------
_CREATE_AND_DIE = """
import os, signal, sys
from apprentice.jobs import journal as J
real = os.fsync
def die(fd):
    real(fd)
    os.kill(os.getpid(), signal.SIGKILL)  # after the file's fsync, before its rename
J.os.fsync = die
J.Journal.create(sys.argv[1], command="simulate", sites=sys.argv[2:], kb=None, twin=None)
"""


def test_a_kill_while_the_journal_is_made_leaves_no_journal(tmp_path: Path) -> None:
    journal = tmp_path / "job.journal"
    done = subprocess.run(
        [sys.executable, "-c", _CREATE_AND_DIE, str(journal), *SITES],
        env=_env(),
        capture_output=True,
        timeout=120,
    )
    assert done.returncode == -signal.SIGKILL
    assert not journal.exists()  # never a 0-byte or half-made journal at its path
    # the job never started: `resume` says so, and simulate starts it
    resumed = _cli("resume", str(journal))
    assert resumed.returncode == 2 and resumed.stderr.count("\n") == 1
    kb = tmp_path / "kb.sqlite"
    ran = _cli("simulate", *SITES, "--teacher", TEACHER, "--kb", str(kb), "--journal", str(journal))
    assert ran.returncode == 0, ran.stderr
    assert not list(tmp_path.glob(".job.journal.creating-*"))  # the stray copy is not kept


def test_a_journal_is_whole_at_any_moment_of_a_real_kill(tmp_path: Path) -> None:
    """kill -9 simulate at moments spread over its start; each time the journal is
    missing or opens, and the job then finishes."""
    for number, delay in enumerate((0.3, 0.6, 0.9, 1.2, 1.5)):
        folder = tmp_path / f"k{number}"
        folder.mkdir()
        journal, kb = folder / "job.journal", folder / "kb.sqlite"
        args = [*SITES, "--teacher", TEACHER, "--kb", str(kb), "--journal", str(journal)]
        process = subprocess.Popen(
            [sys.executable, "-m", "apprentice.cli", "simulate", *args],
            env=_env(),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            cwd=ROOT,
        )
        time.sleep(delay)
        process.send_signal(signal.SIGKILL)
        process.wait()
        if journal.exists():
            Journal.open(journal).close()  # never "not a job journal"
            finish = _cli("resume", str(journal))
        else:
            finish = _cli("simulate", *args)
        assert finish.returncode == 0, (delay, finish.stderr)


def test_an_empty_journal_file_is_explained(tmp_path: Path) -> None:
    journal = tmp_path / "job.journal"
    journal.write_bytes(b"")
    done = _cli("resume", str(journal))
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "empty file" in done.stderr
    assert "simulate" in done.stderr
    # simulate may start a job in it (nothing is lost: it held nothing)
    ran = _cli("simulate", SITES[0], "--teacher", TEACHER, "--journal", str(journal))
    assert ran.returncode == 0, ran.stderr


def test_journal_creation_on_a_full_disk_names_the_disk(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from apprentice.jobs import journal as module
    from apprentice.jobs.journal import Journal

    def full(*_args: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(module.os, "replace", full)
    path = tmp_path / "job.journal"
    with pytest.raises(Exception, match=r"disk is full \(No space left on device \(ENOSPC\)\)"):
        Journal.create(path, command="simulate", sites=SITES[:1], kb=None, twin=None)
    assert not path.exists() and list(tmp_path.iterdir()) == []


# -- a real full disk -----------------------------------------------------------------
@pytest.fixture
def small_disk(tmp_path: Path) -> Any:
    mount = tmp_path / "disk"
    mount.mkdir()
    if os.geteuid() != 0 or not shutil.which("mount"):
        pytest.skip("mounting a small tmpfs needs root")
    made = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mount)], capture_output=True
    )
    if made.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {made.stderr.decode().strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def _fill(mount: Path, leave_kib: int) -> Path:
    stats = os.statvfs(mount)
    free = stats.f_bavail * stats.f_frsize
    filler = mount / "filler"
    with filler.open("wb") as handle:
        handle.write(b"\0" * max(0, free - leave_kib * 1024))
    return filler


@pytest.mark.parametrize("leave_kib", [100, 300])
def test_disk_full_stops_the_job_and_resume_ends_where_an_uninterrupted_run_ends(
    small_disk: Path, leave_kib: int, reference: tuple[dict[str, Any], dict[str, Any]]
) -> None:
    kb, journal, log = small_disk / "kb.sqlite", small_disk / "job.journal", small_disk / "log"
    filler = _fill(small_disk, leave_kib)
    args = ["--teacher", TEACHER, "--kb", str(kb), "--journal", str(journal), "--log", str(log)]
    stopped = _cli("simulate", *SITES, *args, "--json")
    assert stopped.returncode == 1, stopped.stdout
    error = json.loads(stopped.stdout)["error"]
    assert "disk is full" in error["message"] and "ENOSPC" in error["message"]
    assert "not a SQLite" not in error["message"] and "cannot rollback" not in error["message"]
    filler.unlink()  # the cause fixed
    if journal.exists():
        done = _cli("resume", str(journal), "--json")
    else:  # it stopped while making the journal: the job never started
        done = _cli("simulate", *SITES, *args, "--json")
    assert done.returncode == 0, done.stderr
    report, state = reference
    assert json.loads(done.stdout) == report
    assert _kb_state(kb) == state


# -- a fault, then the cause fixed ------------------------------------------------------
def _slipping_site(folder: Path) -> Path:
    data = yaml.safe_load((EXAMPLES / "sheathing.yaml").read_text(encoding="utf-8"))
    data["simulation"] = {"faults": [{"primitive": "Grasp", "times": 10**6}]}  # never holds
    site = folder / "slipping.yaml"
    site.write_text(yaml.safe_dump(data), encoding="utf-8")
    return site


def test_resume_retry_goes_on_once_the_cause_is_fixed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    site, journal, kb = _slipping_site(tmp_path), tmp_path / "job.journal", tmp_path / "kb.sqlite"
    args = [str(site), "--teacher", TEACHER, "--kb", str(kb), "--journal", str(journal)]
    assert main(["simulate", *args]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "failed 5 times in a row" in err
    assert f"apprentice resume {journal} --retry" in err
    before = kb.read_bytes()
    steps = Journal.open(journal)
    stopped_at = steps.last_step()
    steps.close()
    # resume without --retry is the same job: it stops again, recording nothing new
    assert main(["resume", str(journal)]) == 1
    assert "--retry" in capsys.readouterr().err
    assert kb.read_bytes() == before
    again = Journal.open(journal)
    assert again.last_step() == stopped_at
    again.close()
    # the cell repaired: --retry goes on and finishes the wall
    assert main(["resume", str(journal), "--retry", "--json"]) == 0
    total = json.loads(capsys.readouterr().out)["total"]
    assert total["steps"] == 29 + 5  # the five slips, then the sheathing's 29 steps
    # the job is over: nothing to retry
    assert main(["resume", str(journal), "--retry"]) == 1
    assert "not stopped by a fault" in capsys.readouterr().err


def test_a_retried_job_restores_to_the_same_job(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Without a KB file every resume re-executes the whole journal: the retry point
    must repair the cell at the same step each time, or the restore diverges."""
    site, journal = _slipping_site(tmp_path), tmp_path / "job.journal"
    args = [str(site), "--teacher", TEACHER, "--journal", str(journal), "--json"]
    assert main(["simulate", *args]) == 1
    capsys.readouterr()
    assert main(["resume", str(journal), "--retry", "--json"]) == 0
    first = json.loads(capsys.readouterr().out)
    assert main(["resume", str(journal), "--json"]) == 0  # restores through the retry
    assert json.loads(capsys.readouterr().out) == first


# -- another process --------------------------------------------------------------------
def test_two_processes_creating_one_kb_both_succeed(tmp_path: Path) -> None:
    """The second creator waits for the first's lock, then finds the schema made."""
    path = tmp_path / "kb.sqlite"
    first = sqlite3.connect(str(path), isolation_level=None, check_same_thread=False)
    first.execute("PRAGMA journal_mode=WAL")
    first.execute("BEGIN IMMEDIATE")  # the first creator is between its check and commit
    opened: list[object] = []

    def second() -> None:
        try:
            opened.append(SQLiteStore(path))
        except Exception as exc:  # collected for the assertion below
            opened.append(exc)

    thread = threading.Thread(target=second)
    thread.start()
    time.sleep(0.5)  # the second has seen no tables and waits for the write lock
    from apprentice.knowledge import sqlite as module

    for statement in module._statements(module._SCHEMA):
        first.execute(statement)
    first.execute(f"PRAGMA user_version={module.SCHEMA_VERSION}")
    first.execute("COMMIT")
    thread.join(30)
    assert len(opened) == 1 and isinstance(opened[0], SQLiteStore), opened
    opened[0].close()
    first.close()


def test_a_locked_kb_is_blamed_on_the_other_process(tmp_path: Path) -> None:
    path = tmp_path / "kb.sqlite"
    SQLiteStore(path).close()
    holder = sqlite3.connect(str(path), isolation_level=None)
    holder.execute("BEGIN EXCLUSIVE")
    other = sqlite3.connect(str(path), timeout=0)
    with pytest.raises(sqlite3.OperationalError) as locked:
        other.execute("CREATE TABLE t (x)")
    cause = cause_of(locked.value, path, "the knowledge base")
    assert cause is not None and "another process holds the knowledge base" in cause
    holder.close()
    other.close()


def test_a_full_sqlite_file_is_not_called_a_bad_file(tmp_path: Path) -> None:
    """SQLITE_FULL (the message SQLite gives for a full disk) names the disk."""
    path = tmp_path / "kb.sqlite"
    db = sqlite3.connect(str(path))
    db.execute("CREATE TABLE t (x)")
    (pages,) = db.execute("PRAGMA page_count").fetchone()
    db.execute(f"PRAGMA max_page_count={pages}")
    with pytest.raises(sqlite3.OperationalError) as full:
        db.executemany("INSERT INTO t VALUES (?)", [(b"x" * 4000,)] * 10)
        db.commit()
    cause = cause_of(full.value, path, "the knowledge base")
    assert cause is not None and "disk is full (ENOSPC)" in cause
    db.close()


def test_enospc_anywhere_is_a_full_disk_not_bad_input() -> None:
    import errno

    from apprentice.errors.rendering import report_of

    full = report_of(OSError(errno.ENOSPC, "No space left on device", "log.jsonl"))
    assert full.exit == 1 and full.kind == "fault"
    assert "disk is full" in full.message and "ENOSPC" in full.message
    denied = report_of(OSError(errno.EACCES, "Permission denied", "log.jsonl"))
    assert denied.exit == 2  # a path the user can fix is still bad input
    sqlite_full = report_of(sqlite3.OperationalError("database or disk is full"))
    assert sqlite_full.exit == 1 and "disk is full" in sqlite_full.message
    assert "knowledge base" not in sqlite_full.message
    twice = report_of(sqlite3.IntegrityError("UNIQUE constraint failed: meta.key"))
    assert twice.exit == 1 and "another process" in twice.message
    assert "not a valid SQLite" not in twice.message
