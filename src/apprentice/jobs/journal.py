"""The job journal: a SQLite file (WAL) that makes a job survive any stop.

It holds what the job is (sites with their SHA-256, the teacher's text, the twin,
the KB location, the log path) and every committed step with its decision id.
The order per step is journal row, then KB count, then acknowledgement (events,
log line, screens): a stop after the journal row is repaired on resume by
recording the step again under the same decision id, which the KB counts at
most once. Commits are ``synchronous=FULL``: a committed step survives a power
cut, not only ``kill -9``.

Restoring a job re-executes its committed steps in a fresh twin (the world is
rebuilt, never stored) while :meth:`SiteJournal.commit` hands the session the
journaled record of each step instead of the one it just made, so observers
(metrics, the co-worker, a server's state) see exactly the original job.
"""

from __future__ import annotations

import datetime as _dt
import errno
import hashlib
import json
import os
import sqlite3
import uuid
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

from apprentice.errors import ApprenticeError, InputError
from apprentice.errors.secrets import is_url, without_password
from apprentice.inputs.files import check_regular_file, read_input_text
from apprentice.inputs.storage import (
    StorageError,
    describe_os_error,
    fsync_folder,
    raise_storage_error,
)
from apprentice.sequencing.events import DecisionCancelled, PlanProposed
from apprentice.sequencing.session import Session, StepRecord

JOURNAL_FORMAT = "apprentice-journal"
JOURNAL_VERSION = 1

_SCHEMA = (
    "CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)",
    "CREATE TABLE IF NOT EXISTS sites (idx INTEGER PRIMARY KEY, path TEXT NOT NULL, "
    "sha256 TEXT NOT NULL, finished_steps INTEGER)",
    "CREATE TABLE IF NOT EXISTS steps (step INTEGER PRIMARY KEY, site INTEGER NOT NULL, "
    "decision_id TEXT NOT NULL, alternative INTEGER NOT NULL DEFAULT 0, line TEXT NOT NULL)",
    # Answers that did not (yet) make a step: a chosen motion waiting for its plan's
    # approval, another plan asked for. A later step makes them history.
    "CREATE TABLE IF NOT EXISTS answers (seq INTEGER PRIMARY KEY, site INTEGER NOT NULL, "
    "after_step INTEGER NOT NULL, answer TEXT NOT NULL)",
)


class JournalError(ApprenticeError):
    """The journal and the job it restores disagree (exit 1: nothing was written)."""


def sha256_of(path: str | Path) -> str:
    digest = hashlib.sha256()
    with Path(path).open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds")


def kb_location(kb: str | Path) -> str:
    """How a journal keeps a KB location: a ``postgresql://`` URL as given but for its
    password (libpq finds it again in ``PGPASSWORD``, ``~/.pgpass`` or a service file),
    a file as an absolute path."""
    if is_url(kb):
        return without_password(str(kb))
    return str(Path(kb).resolve())


def record_from_line(line: Mapping[str, Any]) -> StepRecord:
    """The StepRecord a log line / journal row was made from."""
    return StepRecord(
        step=int(line["step"]),
        site=str(line["site"]),
        workpiece=str(line["workpiece"]),
        layer=str(line["layer"]),
        session=str(line["session"]),
        sda=str(line["sda"]),
        sda_cells=line.get("sda_cells"),
        decided_by=line["decided_by"],
        proposal=line.get("proposal"),
        primitive=str(line["primitive"]),
        parameters=MappingProxyType(dict(line.get("parameters") or {})),
        outcome=str(line.get("outcome", "ok")),
        success=bool(line.get("success", True)),
        rejected=bool(line.get("rejected", False)),
        by=str(line.get("by", "")),
        time=str(line.get("time", "")),
        message=str(line.get("message", "")),
        decision_id=str(line.get("decision_id", "")),
        explanation=line.get("explanation"),
    )


def _is_kb(path: Path) -> bool:
    """Does this SQLite file hold a knowledge base (read-only look at its tables)?"""
    try:
        db = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=1.0)
        try:
            names = {row[0] for row in db.execute("SELECT name FROM sqlite_master")}
        finally:
            db.close()
    except sqlite3.Error:
        return False
    return "knowledge" in names and "steps" not in names


def _remove_stale_copies(path: Path) -> None:
    """Remove the half-made journals of creators that died (kill -9) before renaming
    (and any of this process's own: it is about to write a new one)."""
    for stray in path.parent.glob(f".{path.name}.creating-*"):
        tail = stray.name.rsplit("creating-", 1)[1]
        digits = tail[: len(tail) - len(tail.lstrip("0123456789"))]
        alive = False
        if digits and int(digits) != os.getpid():
            try:
                os.kill(int(digits), 0)
                alive = True
            except ProcessLookupError:
                alive = False
            except OSError:  # another user's live process
                alive = True
        if not alive:
            stray.unlink(missing_ok=True)


def _write_atomically(
    path: Path, meta: Mapping[str, Any], sites: Sequence[tuple[Any, ...]]
) -> None:
    """Write a whole new journal beside ``path``, fsync it, then rename it into place.

    A stop at any moment (``kill -9``, disk full, a power cut) leaves either no journal
    or a complete one, never a 0-byte or half-made file at ``path``.
    """
    tmp = path.with_name(f".{path.name}.creating-{os.getpid()}")
    _remove_stale_copies(path)
    try:
        db = sqlite3.connect(str(tmp), isolation_level=None)
        try:
            db.execute("PRAGMA journal_mode=DELETE")
            db.execute("PRAGMA synchronous=FULL")
            db.execute("BEGIN IMMEDIATE")
            for statement in _SCHEMA:
                db.execute(statement)
            db.executemany(
                "INSERT INTO meta VALUES (?, ?)", [(k, json.dumps(v)) for k, v in meta.items()]
            )
            db.executemany("INSERT INTO sites (idx, path, sha256) VALUES (?, ?, ?)", sites)
            db.execute("COMMIT")
            # WAL from here on (a header flag in the file itself: every opening uses it).
            db.execute("PRAGMA journal_mode=WAL")
        finally:
            db.close()
        with tmp.open("rb+") as handle:
            os.fsync(handle.fileno())
        os.replace(tmp, path)
        fsync_folder(path.parent)
    except sqlite3.OperationalError as exc:
        raise_storage_error(exc, path, "the job journal")
        raise
    except OSError as exc:
        if exc.errno in (errno.ENOSPC, errno.EDQUOT):
            raise StorageError(
                f"{path}: the disk is full ({describe_os_error(exc)}) while writing the job "
                "journal; free some space and run the command again (no journal was left)"
            ) from None
        raise InputError(
            f"cannot write the job journal ({describe_os_error(exc)})", file=str(path)
        ) from None
    finally:
        for suffix in ("", "-wal", "-shm", "-journal"):
            Path(str(tmp) + suffix).unlink(missing_ok=True)


@dataclass(frozen=True)
class JobSpec:
    """What a journal says the job is."""

    job_id: str
    command: str
    sites: tuple[str, ...]
    site_hashes: tuple[str, ...]
    kb: str | None
    twin: str | None
    log: str | None
    teacher: str | None
    teacher_text: str | None
    created: str
    #: The local cache and outbox of a postgresql:// KB (``--cache``), absolute.
    cache: str | None = None
    #: The robot's name in provenance (``--robot``; None: the default, host/device).
    robot: str | None = None


class Journal:
    """One job's journal file."""

    def __init__(self, path: str | Path, db: sqlite3.Connection) -> None:
        self.path = Path(path)
        self._db = db
        self._meta: dict[str, Any] = {
            k: json.loads(v) for k, v in db.execute("SELECT key, value FROM meta")
        }
        self._lock: int | None = None

    def lock(self) -> Journal:
        """Hold the job: a second `resume` or `serve` of the same journal is refused while
        this process runs it (an advisory lock, released when the process ends)."""
        import fcntl
        import os

        if self._lock is not None:
            return self
        fd = os.open(self.path, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            self.close()
            raise JournalError(
                f"{self.path}: the job is running in another process; stop it first"
            ) from None
        self._lock = fd
        return self

    # -- opening ------------------------------------------------------------
    @staticmethod
    def _connect(path: Path) -> sqlite3.Connection:
        try:
            db = sqlite3.connect(str(path), isolation_level=None, check_same_thread=False)
            db.execute("PRAGMA journal_mode=WAL")
            db.execute("PRAGMA synchronous=FULL")
            db.execute("PRAGMA busy_timeout=5000")
        except sqlite3.DatabaseError as exc:
            raise_storage_error(exc, path, "the job journal")
            raise InputError(f"not a job journal ({exc})", file=str(path)) from None
        return db

    @classmethod
    def create(
        cls,
        path: str | Path,
        *,
        command: str,
        sites: Sequence[str | Path],
        kb: str | None,
        twin: str | None,
        log: str | None = None,
        teacher: str | None = None,
        job_id: str | None = None,
        cache: str | None = None,
        robot: str | None = None,
    ) -> Journal:
        """A new journal for a job. Refuses a file that already holds one."""
        p = Path(path)
        if p.is_dir():
            raise InputError("is a folder, not a journal file", file=str(p))
        if p.exists() and p.stat().st_size > 0:
            existing = cls.open(p)
            steps, job = existing.last_step(), existing.spec.job_id
            existing.close()
            raise InputError(
                f"already holds job {job} ({steps} steps); continue it with "
                f"`apprentice resume {p}` or choose a new journal file",
                file=str(p),
            )
        if not p.parent.exists():
            raise InputError("directory does not exist", file=str(p))
        teacher_text = None
        if teacher is not None:
            teacher_text = read_input_text(teacher, "teacher")
        meta = {
            "format": JOURNAL_FORMAT,
            "version": JOURNAL_VERSION,
            "job_id": job_id or uuid.uuid4().hex[:16],
            "command": command,
            "kb": None if kb is None else kb_location(kb),
            "cache": None if cache is None else str(Path(cache).resolve()),
            "robot": robot,
            "twin": twin,
            "log": None if log is None else str(Path(log).resolve()),
            # The job's lines start here: what the log held before is never rewritten.
            "log_offset": Path(log).stat().st_size if log and Path(log).is_file() else 0,
            "teacher": None if teacher is None else str(Path(teacher).resolve()),
            "teacher_text": teacher_text,
            "created": _now(),
        }
        rows = [(i, str(Path(s).resolve()), sha256_of(s)) for i, s in enumerate(sites)]
        _write_atomically(p, meta, rows)
        return cls(p, cls._connect(p))

    @classmethod
    def open(cls, path: str | Path) -> Journal:
        p = Path(path)
        if not p.is_file():
            raise InputError("no such journal", file=str(p))
        check_regular_file(p, "job journal")
        with p.open("rb") as handle:
            head = handle.read(100)
        if not head:
            raise InputError(
                "an empty file, not a job journal: the job stopped before its journal was "
                "written; run the simulate command again",
                file=str(p),
            )
        if not head.startswith(b"SQLite format 3"):
            raise InputError("not a job journal (not a SQLite file)", file=str(p))
        if _is_kb(p):
            raise InputError(
                "a knowledge base, not a job journal: give the --journal file of `simulate`",
                file=str(p),
            )
        db = cls._connect(p)
        try:
            journal = cls(p, db)
        except sqlite3.DatabaseError as exc:
            db.close()
            raise_storage_error(exc, p, "the job journal")
            raise InputError(f"not a job journal ({exc})", file=str(p)) from None
        if journal._meta.get("format") != JOURNAL_FORMAT:
            db.close()
            raise InputError("not a job journal", file=str(p), field="format")
        if journal._meta.get("version") != JOURNAL_VERSION:
            db.close()
            raise InputError(
                f"unsupported journal version {journal._meta.get('version')!r}",
                file=str(p),
                field="version",
                valid=[str(JOURNAL_VERSION)],
            )
        return journal

    def close(self) -> None:
        self._db.close()
        if self._lock is not None:
            import os

            os.close(self._lock)  # closing the descriptor releases the lock
            self._lock = None

    # -- what the job is -------------------------------------------------------
    @property
    def spec(self) -> JobSpec:
        m = self._meta
        rows = self._db.execute("SELECT path, sha256 FROM sites ORDER BY idx").fetchall()
        return JobSpec(
            job_id=str(m["job_id"]),
            command=str(m["command"]),
            sites=tuple(r[0] for r in rows),
            site_hashes=tuple(r[1] for r in rows),
            kb=m.get("kb"),
            twin=m.get("twin"),
            log=m.get("log"),
            teacher=m.get("teacher"),
            teacher_text=m.get("teacher_text"),
            created=str(m.get("created", "")),
            cache=m.get("cache"),
            robot=m.get("robot"),
        )

    def check_sites(self, paths: Sequence[str | Path] | None = None) -> tuple[str, ...]:
        """The job's site files, checked unchanged since the journal began (exit 2 if not)."""
        spec = self.spec
        if paths is not None:
            given = tuple(str(Path(p).resolve()) for p in paths)
            if given != spec.sites:
                raise InputError(
                    f"this journal is the job of {', '.join(spec.sites)}; got {', '.join(given)}",
                    file=str(self.path),
                    field="sites",
                )
        for path, digest in zip(spec.sites, spec.site_hashes, strict=True):
            if not Path(path).is_file():
                raise InputError("the job's site file is gone", file=path)
            if sha256_of(path) != digest:
                raise InputError(
                    f"changed since the job began (journal {self.path}); "
                    "a resumed job needs the same sites",
                    file=path,
                )
        return spec.sites

    def set_meta(self, key: str, value: Any) -> None:
        self._db.execute(
            "INSERT INTO meta VALUES (?, ?) ON CONFLICT (key) DO UPDATE SET value=excluded.value",
            (key, json.dumps(value)),
        )
        self._meta[key] = value

    def meta(self, key: str, default: Any = None) -> Any:
        return self._meta.get(key, default)

    # -- steps ---------------------------------------------------------------
    def decision_id(self, step: int) -> str:
        return f"{self._meta['job_id']}:{step}"

    def last_step(self) -> int:
        (top,) = self._db.execute("SELECT coalesce(max(step), 0) FROM steps").fetchone()
        return int(top)

    def steps(self, site: int | None = None) -> list[dict[str, Any]]:
        """Journaled steps (log lines plus ``alternative``), in step order."""
        query = "SELECT line, alternative FROM steps"
        args: tuple[Any, ...] = ()
        if site is not None:
            query += " WHERE site = ?"
            args = (site,)
        rows = []
        for text, alternative in self._db.execute(query + " ORDER BY step", args):
            line = json.loads(text)
            line["alternative"] = alternative
            rows.append(line)
        return rows

    def add_step(self, site: int, record: StepRecord, alternative: int) -> None:
        line = json.dumps(record.to_log(), separators=(",", ":"))
        self._db.execute(
            "INSERT INTO steps (step, site, decision_id, alternative, line) VALUES (?,?,?,?,?)",
            (record.step, site, record.decision_id, alternative, line),
        )

    def finish_site(self, site: int, steps: int) -> None:
        self._db.execute("UPDATE sites SET finished_steps=? WHERE idx=?", (steps, site))

    def finished_steps(self, site: int) -> int | None:
        row = self._db.execute("SELECT finished_steps FROM sites WHERE idx=?", (site,)).fetchone()
        return None if row is None or row[0] is None else int(row[0])

    # -- answers without a step yet (the server's open choice) ---------------
    def add_answer(self, site: int, answer: Mapping[str, Any]) -> None:
        self._db.execute(
            "INSERT INTO answers (site, after_step, answer) VALUES (?, ?, ?)",
            (site, self.last_step(), json.dumps(dict(answer))),
        )

    def open_answers(self, site: int) -> list[dict[str, Any]]:
        """Answers given after the last committed step (they made no step)."""
        last = self.last_step()
        return [
            json.loads(text)
            for (text,) in self._db.execute(
                "SELECT answer FROM answers WHERE site=? AND after_step=? ORDER BY seq",
                (site, last),
            )
        ]

    def site_journal(self, site: int, *, restore: bool = True) -> SiteJournal:
        return SiteJournal(self, site, self.steps(site) if restore else [])


class SiteJournal:
    """The journal as one site's session sees it (implements ``StepJournal``)."""

    def __init__(self, journal: Journal, site: int, restore: Sequence[dict[str, Any]]) -> None:
        self.journal = journal
        self.site = site
        self._restore: deque[dict[str, Any]] = deque(restore)
        self._alternative = 0

    def pending_lines(self) -> list[dict[str, Any]]:
        """The journaled steps still to restore."""
        return list(self._restore)

    @property
    def restoring(self) -> bool:
        return bool(self._restore)

    def peek(self) -> dict[str, Any]:
        return self._restore[0]

    def decision_id(self, step: int) -> str:
        return self.journal.decision_id(step)

    def observe(self, event: object) -> None:
        """Subscribe this: it keeps which alternative plan was approved."""
        if isinstance(event, PlanProposed):
            self._alternative = event.plan.alternative
        elif isinstance(event, DecisionCancelled):
            self._alternative = 0

    def commit(self, record: StepRecord) -> StepRecord:
        if self._restore:
            line = self._restore.popleft()
            if (
                int(line["step"]) != record.step
                or line["primitive"] != record.primitive
                or line["sda"] != record.sda
                or line["workpiece"] != record.workpiece
            ):
                raise JournalError(
                    f"{self.journal.path}: the restored job diverged from the journal at step "
                    f"{line['step']}: journal {line['workpiece']} {line['sda']} -> "
                    f"{line['primitive']}, twin {record.workpiece} {record.sda} -> "
                    f"{record.primitive} (was the twin backend changed?)"
                )
            return record_from_line(line)
        alternative = self._alternative if record.parameters.get("device") else 0
        self.journal.add_step(self.site, record, alternative)
        self._alternative = 0
        return record


def restore(session: Session, journal: SiteJournal) -> int:
    """Re-execute the journaled steps of ``journal`` in ``session`` (already set up).

    Each pending decision is answered as the journal says; the KB sees every
    step again under its decision id (counted once, repairing a step whose KB
    write a stop interrupted), observers see the journaled records. Returns how many
    decisions were answered (a report's ``asked``, as the uninterrupted run counted them).
    """
    answered = 0
    while journal.restoring:
        answered += 1
        decision = session.pending
        line = journal.peek()
        if decision is None:
            raise JournalError(
                f"{journal.journal.path}: the journal has steps after the end of site "
                f"{session.site.name} (from step {line['step']})"
            )
        by = str(line.get("by") or "journal")
        try:
            if decision.kind == "target":
                target = (line.get("parameters") or {}).get("target")
                if target == decision.workpiece or not isinstance(target, str):
                    session.approve(by=by, decision=decision.id)
                else:
                    session.reselect_target(target, by=by, decision=decision.id)
            elif decision.kind == "choose":
                params = line.get("parameters") or {}
                chosen = (
                    {"component": params["component"]}
                    if params.get("role") == "material" and "component" in params
                    else None
                )
                session.demonstrate(
                    str(line["primitive"]), by=by, decision=decision.id, parameters=chosen
                )
            else:
                pending = decision
                assert pending.plan is not None
                for _ in range(int(line.get("alternative", 0)) - pending.plan.alternative):
                    session.another_plan(by=by, decision=pending.id)
                    answered += 1
                    assert session.pending is not None
                    pending = session.pending
                session.approve(by=by, decision=pending.id)
        except ApprenticeError as error:
            if isinstance(error, JournalError):
                raise
            raise JournalError(
                f"{journal.journal.path}: cannot restore step {line['step']} "
                f"({line['workpiece']} {line['primitive']}): {error}"
            ) from None
    return answered


def apply_open_answers(session: Session, answers: Sequence[Mapping[str, Any]]) -> None:
    """Bring back an open choice (a chosen motion whose plan awaits approval)."""
    for answer in answers:
        decision = session.pending
        if decision is None:
            return
        verb = answer.get("verb")
        by = str(answer.get("by") or "journal")
        try:
            if verb == "choose" and decision.kind == "choose":
                session.demonstrate(
                    str(answer["choice"]),
                    by=by,
                    decision=decision.id,
                    parameters=answer.get("parameters") or None,
                )
            elif verb == "another_plan" and decision.kind == "plan":
                session.another_plan(by=by, decision=decision.id)
            elif verb == "cancel" and decision.kind == "plan":
                session.cancel(by=by, decision=decision.id)
            elif verb == "use_plan" and decision.kind == "plan":
                session.use_plan(int(answer["alternative"]), by=by, decision=decision.id)
        except ApprenticeError:
            return  # an open choice that no longer applies is simply asked again
