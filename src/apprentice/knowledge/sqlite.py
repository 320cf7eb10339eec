"""A knowledge store in a SQLite file (WAL; one transaction per recorded decision).

The file is the durable copy; reads are answered from a read cache in memory (a
:class:`MemoryStore` mirror: exact keys in a dict, Table 6 in a fuzzy index), loaded
when the file is opened. The cache stays correct when other processes write the same
file: before every read the store asks SQLite's ``PRAGMA data_version`` (which changes
exactly when another connection committed) and then reads only the mappings whose
``last_seq`` is above the highest one it has seen (an index; every write raises the
KB-wide sequence). Writes that lower counts (forget) or load rows without new
sequence numbers (bulk load) raise ``meta.epoch``, which makes the others reload.

Transit keys also store their remaining counts as columns ``n1..n8`` (in method-id
order), so SQL can compute Eq. 2 when the cache cannot (``nearest_sql``).
"""

from __future__ import annotations

import gc
import mmap
import sqlite3
import sys
from collections.abc import Collection, Iterable, Iterator, Sequence
from pathlib import Path

from apprentice.errors import InputError
from apprentice.knowledge.base import (
    Entry,
    KnowledgeStore,
    Nearest,
    Provenance,
    Row,
    correction_line,
    forget_plan,
    taught_by,
)
from apprentice.knowledge.memory import MemoryStore
from apprentice.scene.sda import MAX_INDEXED_METHODS, pending_numbers

_N_COLUMNS = ", ".join(f"n{i}" for i in range(1, MAX_INDEXED_METHODS + 1))


def _numbers(methods: str, sda: str) -> tuple[int | None, ...]:
    if not methods:
        return (None,) * MAX_INDEXED_METHODS
    numbers = pending_numbers(sda)
    if len(numbers) > MAX_INDEXED_METHODS:
        return (None,) * MAX_INDEXED_METHODS
    return tuple(numbers) + (None,) * (MAX_INDEXED_METHODS - len(numbers))


SCHEMA_VERSION = 4
#: Page size of new KB files (see SQLiteStore.__init__).
PAGE_SIZE = 2048
#: Statements that bring a KB of the given version to the next one (the schema's
#: CREATE ... IF NOT EXISTS statements then add new tables and indexes).
_MIGRATIONS: dict[int, tuple[str, ...]] = {
    1: (
        "ALTER TABLE provenance ADD COLUMN decision_id TEXT NOT NULL DEFAULT ''",
        "DROP TRIGGER IF EXISTS decision_recorded",
        "DROP VIEW IF EXISTS decision",
    ),
    # v3: provenance.site, the read cache's change index (knowledge_by_seq, meta.epoch)
    # and the outbox.
    2: (
        "ALTER TABLE provenance ADD COLUMN site TEXT NOT NULL DEFAULT ''",
        "DROP TRIGGER IF EXISTS decision_recorded",
        "DROP VIEW IF EXISTS decision",
    ),
    # v4: provenance.cell (and the outbox's), the cell context a decision was taken in.
    3: (
        "ALTER TABLE provenance ADD COLUMN cell TEXT NOT NULL DEFAULT ''",
        "ALTER TABLE outbox ADD COLUMN cell TEXT NOT NULL DEFAULT ''",
        "DROP TRIGGER IF EXISTS decision_recorded",
        "DROP VIEW IF EXISTS decision",
    ),
}

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS knowledge (
    session TEXT NOT NULL,
    sda TEXT NOT NULL,
    action TEXT NOT NULL,
    methods TEXT NOT NULL DEFAULT '',
    n1 INTEGER, n2 INTEGER, n3 INTEGER, n4 INTEGER,
    n5 INTEGER, n6 INTEGER, n7 INTEGER, n8 INTEGER,
    count INTEGER NOT NULL,
    last_seq INTEGER NOT NULL,
    PRIMARY KEY (session, sda, action)
) WITHOUT ROWID;
CREATE INDEX IF NOT EXISTS knowledge_by_methods ON knowledge (methods, session, sda);
-- What changed since a reader last looked (its read cache asks for last_seq > seen).
CREATE INDEX IF NOT EXISTS knowledge_by_seq ON knowledge (last_seq);
INSERT OR IGNORE INTO meta VALUES ('seq', 0);
INSERT OR IGNORE INTO meta VALUES ('epoch', 0);
CREATE TABLE IF NOT EXISTS provenance (
    id INTEGER PRIMARY KEY,
    session TEXT NOT NULL, sda TEXT NOT NULL, action TEXT NOT NULL,
    robot TEXT NOT NULL, coworker TEXT NOT NULL, decided_by TEXT NOT NULL,
    outcome TEXT NOT NULL, time TEXT NOT NULL, source TEXT NOT NULL,
    decision_id TEXT NOT NULL DEFAULT '',
    site TEXT NOT NULL DEFAULT '',
    cell TEXT NOT NULL DEFAULT ''
);
-- A decision id is counted once: a replay or resume of a recorded decision is refused
-- by this index, which rolls back the whole INSERT into ``decision`` below.
CREATE UNIQUE INDEX IF NOT EXISTS provenance_by_decision ON provenance (decision_id)
    WHERE decision_id != '';
-- Recording a decision is one INSERT into this view: the trigger bumps the
-- sequence, counts the mapping and keeps the provenance line inside that one
-- statement (atomic, and a third of the round trips of doing it from Python).
CREATE VIEW IF NOT EXISTS decision AS SELECT session, sda, action, '' AS methods,
    NULL AS n1, NULL AS n2, NULL AS n3, NULL AS n4, NULL AS n5, NULL AS n6, NULL AS n7,
    NULL AS n8, robot, coworker, decided_by, outcome, time, source, decision_id, site, cell
    FROM provenance;
CREATE TRIGGER IF NOT EXISTS decision_recorded INSTEAD OF INSERT ON decision BEGIN
    UPDATE meta SET value = value + 1 WHERE key = 'seq';
    INSERT INTO knowledge (session, sda, action, methods, n1, n2, n3, n4, n5, n6, n7, n8,
                           count, last_seq)
        VALUES (NEW.session, NEW.sda, NEW.action, NEW.methods, NEW.n1, NEW.n2, NEW.n3,
                NEW.n4, NEW.n5, NEW.n6, NEW.n7, NEW.n8, 1,
                (SELECT value FROM meta WHERE key = 'seq'))
        ON CONFLICT (session, sda, action) DO UPDATE SET
            count = count + 1, last_seq = excluded.last_seq;
    INSERT INTO provenance (session, sda, action, robot, coworker, decided_by, outcome,
                            time, source, decision_id, site, cell)
        VALUES (NEW.session, NEW.sda, NEW.action, NEW.robot, NEW.coworker, NEW.decided_by,
                NEW.outcome, NEW.time, NEW.source, NEW.decision_id, NEW.site, NEW.cell);
END;
-- Decisions taken while a fleet database was unreachable, in order, until pushed.
CREATE TABLE IF NOT EXISTS outbox (
    id INTEGER PRIMARY KEY,
    session TEXT NOT NULL, sda TEXT NOT NULL, methods TEXT NOT NULL, action TEXT NOT NULL,
    robot TEXT NOT NULL, coworker TEXT NOT NULL, decided_by TEXT NOT NULL,
    outcome TEXT NOT NULL, time TEXT NOT NULL, source TEXT NOT NULL,
    decision_id TEXT NOT NULL UNIQUE,
    site TEXT NOT NULL DEFAULT '',
    cell TEXT NOT NULL DEFAULT ''
);
"""


_INSERT_PROVENANCE = (
    "INSERT OR IGNORE INTO provenance (session, sda, action, robot, coworker, decided_by, "
    "outcome, time, source, decision_id, site, cell) VALUES (?,?,?,?,?,?,?,?,?,?,?,?)"
)
#: Adds ``count`` to a mapping (creating it), keeping the newer sequence number.
_UPSERT_ADD = (
    f"INSERT INTO knowledge (session, sda, action, methods, {_N_COLUMNS}, count, last_seq) "
    "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?) ON CONFLICT (session, sda, action) "
    "DO UPDATE SET count = count + excluded.count, last_seq = max(last_seq, excluded.last_seq)"
)


#: Sets a mapping's count and sequence (absolute: what the fleet database holds).
_UPSERT_SET = (
    f"INSERT INTO knowledge (session, sda, action, methods, {_N_COLUMNS}, count, last_seq) "
    "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?) ON CONFLICT (session, sda, action) "
    "DO UPDATE SET count = excluded.count, last_seq = excluded.last_seq"
)


def _change_counter(header: bytes) -> int:
    """iChange of a WAL-index header: a u32 at offset 8, in native byte order."""
    return int.from_bytes(header[8:12], sys.byteorder)


def _statements(script: str) -> list[str]:
    """Split a schema into statements (a trigger body holds semicolons of its own).

    ``executescript`` would do this but commits the open transaction first.
    """
    statements: list[str] = []
    buffer = ""
    for line in script.splitlines(keepends=True):
        if line.lstrip().startswith("--"):
            continue
        buffer += line
        if sqlite3.complete_statement(buffer):
            statements.append(buffer.strip())
            buffer = ""
    if buffer.strip():
        raise ValueError(f"incomplete SQL statement in the schema: {buffer.strip()[:60]}")
    return statements


def _provenance_values(p: Provenance) -> tuple[str, ...]:
    return (
        p.session,
        p.sda,
        p.action,
        p.robot,
        p.coworker,
        p.decided_by,
        p.outcome,
        p.time,
        p.source,
        p.decision_id,
        p.site,
        p.cell,
    )


def _row_values(row: Row, seq: int) -> tuple[object, ...]:
    return (
        row.session,
        row.sda,
        row.action,
        row.methods,
        *_numbers(row.methods, row.sda),
        row.count,
        seq,
    )


_SELECT_ROWS = "SELECT session, sda, methods, action, count, last_seq FROM knowledge"


class SQLiteStore(KnowledgeStore):
    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self._db = sqlite3.connect(
                str(self.path), isolation_level=None, check_same_thread=False
            )
            # Every recorded decision is its own transaction, which appends the pages it
            # changed (the sequence, the mapping, its index entry, the provenance line:
            # about four) to the WAL. Rows are ~100 bytes, so 2 KiB pages halve the bytes
            # written and checksummed per decision against the default 4 KiB. Only a new
            # file takes it (before WAL mode is set); an existing KB keeps its page size.
            self._db.execute(f"PRAGMA page_size={PAGE_SIZE}")
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.execute("PRAGMA busy_timeout=5000")
            version = self._db.execute("PRAGMA user_version").fetchone()[0]
            tables = self._db.execute(
                "SELECT count(*) FROM sqlite_master WHERE type='table'"
            ).fetchone()[0]
            if tables and version in _MIGRATIONS and version < SCHEMA_VERSION:
                self._migrate(version)
                version = SCHEMA_VERSION
            if tables and version != SCHEMA_VERSION:
                raise InputError(
                    f"not an apprentice knowledge base (schema version {version}, "
                    f"expected {SCHEMA_VERSION})",
                    file=str(self.path),
                    field="user_version",
                )
            if not tables:
                self._create()
            self._cache = MemoryStore()
            self._shm: mmap.mmap | None = None
            self._shm_header = b""
            self._seen_seq = 0
            self._epoch = -1
            self._data_version = -1
            self._reload()
        except sqlite3.DatabaseError as exc:
            from apprentice.inputs.storage import raise_storage_error

            raise_storage_error(exc, self.path, "the knowledge base")
            raise InputError(f"not a SQLite knowledge base ({exc})", file=str(self.path)) from exc

    def _create(self) -> None:
        """Give a new file the schema. Two processes creating one KB at the same moment
        both get here: the second waits for the first's write lock and then finds the
        schema made (and creates nothing) instead of failing on the first's rows."""
        db = self._db
        db.execute("BEGIN IMMEDIATE")
        try:
            (tables,) = db.execute(
                "SELECT count(*) FROM sqlite_master WHERE type='table'"
            ).fetchone()
            if not tables:
                for statement in _statements(_SCHEMA):
                    db.execute(statement)
                db.execute(f"PRAGMA user_version={SCHEMA_VERSION}")
            db.execute("COMMIT")
        except BaseException:
            if db.in_transaction:
                db.execute("ROLLBACK")
            raise

    def _migrate(self, version: int) -> None:
        """Upgrade an older KB in one transaction (all or nothing)."""
        db = self._db
        db.execute("BEGIN IMMEDIATE")
        try:
            while version < SCHEMA_VERSION:
                for statement in _MIGRATIONS[version]:
                    if (
                        statement.startswith("ALTER TABLE outbox")
                        and not db.execute(
                            "SELECT 1 FROM sqlite_master WHERE type='table' AND name='outbox'"
                        ).fetchone()
                    ):
                        continue  # older than the outbox: the schema below creates it whole
                    db.execute(statement)
                version += 1
            for statement in _statements(_SCHEMA):
                db.execute(statement)
            db.execute(f"PRAGMA user_version={SCHEMA_VERSION}")
            db.execute("COMMIT")
        except BaseException:
            if db.in_transaction:  # a full disk rolled it back already
                db.execute("ROLLBACK")
            raise

    # -- the read cache -------------------------------------------------------
    def _reload(self) -> None:
        """Fill the cache from the file (one read transaction: a consistent snapshot)."""
        db = self._db
        db.execute("BEGIN")
        # Hundreds of thousands of new objects and no cycles among them: the cyclic GC
        # would otherwise rescan the growing heap over and over (most of the load time).
        collecting = gc.isenabled()
        gc.disable()
        try:
            (self._data_version,) = db.execute("PRAGMA data_version").fetchone()
            (self._epoch,) = db.execute("SELECT value FROM meta WHERE key='epoch'").fetchone()
            cache = self._cache
            cache.clear()
            top = 0
            key: tuple[str, str] | None = None
            methods = ""
            group: list[Entry] = []
            for session, sda, m, action, count, seq in db.execute(
                _SELECT_ROWS + " ORDER BY session, sda"
            ):
                if (session, sda) != key:
                    if key is not None:
                        cache.put(key[0], key[1], methods, tuple(group))
                    key, methods, group = (session, sda), m, []
                # A KB has a handful of actions over up to millions of keys: one string
                # object per action (not per row) keeps the cache small and an exact
                # lookup's reads of it in the CPU cache.
                group.append(Entry(sys.intern(action), count, seq))
                if seq > top:
                    top = seq
            if key is not None:
                cache.put(key[0], key[1], methods, tuple(group))
            self._seen_seq = top
            cache._seq = top
        finally:
            if collecting:
                gc.enable()
            db.execute("COMMIT")

    def _fresh(self) -> MemoryStore:
        """The cache, brought up to date if another connection committed since we looked."""
        shm = self._shm
        if shm is None or shm[:48] != self._shm_header:
            self._check_version()
        return self._cache

    def _check_version(self) -> None:
        # The WAL-index header (first 48 bytes of the -shm file; sqlite.org/walformat.html)
        # holds iChange, which every commit increments, and mxFrame/salts: while it is
        # unchanged nobody committed and PRAGMA data_version need not be asked. Any change
        # (or a torn read) just falls through to the authoritative data_version.
        shm = self._shm
        if shm is None:
            shm = self._map_shm()
        if shm is not None:
            self._shm_header = shm[:48]
        (version,) = self._db.execute("PRAGMA data_version").fetchone()
        if version != self._data_version:
            self._catch_up()

    def _map_shm(self) -> mmap.mmap | None:
        try:
            with open(f"{self.path}-shm", "rb") as handle:
                self._shm = mmap.mmap(handle.fileno(), 48, access=mmap.ACCESS_READ)
        except (OSError, ValueError):
            self._shm = None
        return self._shm

    def _catch_up(self) -> None:
        db = self._db
        db.execute("BEGIN")
        try:
            (self._data_version,) = db.execute("PRAGMA data_version").fetchone()
            (epoch,) = db.execute("SELECT value FROM meta WHERE key='epoch'").fetchone()
            if epoch != self._epoch:
                db.execute("COMMIT")
                self._reload()
                return
            # Sequence numbers are taken inside the write lock, so they follow commit
            # order: after this snapshot nothing at or below the top can still appear.
            top = self._seen_seq
            cache = self._cache
            for session, sda, methods, action, count, seq in db.execute(
                _SELECT_ROWS + " INDEXED BY knowledge_by_seq WHERE last_seq > ?",
                (self._seen_seq,),
            ):
                cache.set_entry(session, sda, methods, action, count, seq)
                if seq > top:
                    top = seq
            self._seen_seq = top
        finally:
            if db.in_transaction:
                db.execute("COMMIT")

    def _bump_epoch(self) -> None:
        """Tell other readers to reload (called inside a write transaction)."""
        self._db.execute("UPDATE meta SET value = value + 1 WHERE key='epoch'")

    # -- reads ----------------------------------------------------------------
    def has_decision(self, decision_id: str) -> bool:
        if not decision_id:
            return False
        row = self._db.execute(
            "SELECT 1 FROM provenance WHERE decision_id = ? LIMIT 1", (decision_id,)
        ).fetchone()
        return row is not None

    def entries(self, session: str, sda: str) -> Sequence[Entry]:
        shm = self._shm
        if shm is None or shm[:48] != self._shm_header:
            self._check_version()
        return self._cache._data.get((session, sda), ())

    def candidates(self, session: str, methods: str) -> Sequence[tuple[str, Sequence[Entry]]]:
        return self._fresh().candidates(session, methods)

    def nearest(
        self,
        session: str,
        methods: str,
        exclude: str,
        wanted: Sequence[int],
        options: Collection[str],
    ) -> Nearest | None:
        return self._fresh().nearest(session, methods, exclude, wanted, options)

    def nearest_sql(
        self,
        session: str,
        methods: str,
        exclude: str,
        wanted: Sequence[int],
        options: Collection[str],
    ) -> Nearest | None:
        """Table 6 computed by SQLite itself (the cache-free path; used to cross-check)."""
        if not options:
            return None
        if len(wanted) > MAX_INDEXED_METHODS:
            return super().nearest(session, methods, exclude, wanted, options)
        distance = " + ".join(f"abs(n{i + 1} - ?)" for i in range(len(wanted))) or "0"
        marks = ", ".join("?" for _ in options)
        where = (
            f"FROM knowledge INDEXED BY knowledge_by_methods WHERE methods = ? "
            f"AND session = ? AND sda != ? AND action IN ({marks})"
        )
        arguments = (methods, session, exclude, *options)
        # One row per (key, action): ordering by (D, -count, -recency, key) puts the
        # best action of the nearest key first, which is Table 6's answer.
        row = self._db.execute(
            f"SELECT sda, action, count, last_seq, {distance} AS d {where} "
            "ORDER BY d, count DESC, last_seq DESC, sda LIMIT 1",
            (*wanted, *arguments),
        ).fetchone()
        if row is None:
            return None
        (keys,) = self._db.execute(f"SELECT count(DISTINCT sda) {where}", arguments).fetchone()
        return Nearest(row[0], Entry(row[1], row[2], row[3]), int(row[4]), int(keys))

    # -- writes -----------------------------------------------------------------
    def record(
        self, session: str, sda: str, methods: str, action: str, provenance: Provenance
    ) -> Entry:
        return self.record_local(session, sda, methods, action, provenance)

    def record_local(
        self,
        session: str,
        sda: str,
        methods: str,
        action: str,
        provenance: Provenance,
        *,
        outbox: bool = False,
    ) -> Entry:
        """Count one decision; with ``outbox`` also queue it for a fleet database
        (both in one transaction, so a crash keeps both or neither)."""
        p = provenance
        db = self._db
        values = (
            session,
            sda,
            action,
            methods,
            *_numbers(methods, sda),
            p.robot,
            p.coworker,
            p.decided_by,
            p.outcome,
            p.time,
            p.source,
            p.decision_id,
            p.site,
            p.cell,
        )
        # The WAL-index header before our commit, if the cache is fresh as of it (see
        # _own_commit); None when a transaction is already open (the commit comes later).
        shm = self._shm
        before = None
        if shm is not None and not db.in_transaction:
            before = shm[:48]
            if before != self._shm_header:
                before = None
        if outbox:
            db.execute("BEGIN IMMEDIATE")
        try:
            db.execute(
                "INSERT INTO decision VALUES "
                "(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                values,
            )
            if outbox:
                db.execute(
                    "INSERT INTO outbox (session, sda, methods, action, robot, coworker, "
                    "decided_by, outcome, time, source, decision_id, site, cell) "
                    "VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?)",
                    (session, sda, methods, action, *_provenance_values(p)[3:]),
                )
                db.execute("COMMIT")
        except sqlite3.IntegrityError:
            if outbox:
                db.execute("ROLLBACK")
            # This decision id was counted before (a replay or a resume): count nothing.
            if not (p.decision_id and self.has_decision(p.decision_id)):
                raise
        except BaseException:
            if outbox and db.in_transaction:
                db.execute("ROLLBACK")
            raise
        row = db.execute(
            "SELECT count, last_seq FROM knowledge WHERE session=? AND sda=? AND action=?",
            (session, sda, action),
        ).fetchone()
        if row is None:
            return Entry(action, 0, 0)
        entry = self._cache.set_entry(session, sda, methods, action, int(row[0]), int(row[1]))
        if before is not None:
            self._own_commit(before)
        return entry

    def _own_commit(self, before: bytes) -> None:
        """After our own commit: keep the cache marked fresh if that was the only one.

        Our commit changes the WAL-index header, so the next read would ask SQLite
        whether another connection committed (PRAGMA data_version, a statement per
        recorded decision). The header's iChange counts commits (sqlite.org/
        walformat.html): one more than ``before``, when the cache was fresh as of
        ``before``, means the only commit in between was ours, which the cache holds.
        Anything else (another commit, a torn read) leaves the header unmatched, and
        the next read asks as before.
        """
        shm = self._shm
        if shm is None:
            return
        after = shm[:48]
        if (_change_counter(after) - _change_counter(before)) & 0xFFFFFFFF == 1:
            self._shm_header = after

    def rows(self) -> Iterator[Row]:
        cursor = self._db.execute(_SELECT_ROWS + " ORDER BY last_seq")
        for session, sda, methods, action, count, seq in cursor:
            yield Row(session, sda, methods, action, count, seq)

    def provenance(self) -> Iterator[Provenance]:
        cursor = self._db.execute(
            "SELECT session, sda, action, robot, coworker, decided_by, outcome, time, source, "
            "decision_id, site, cell FROM provenance ORDER BY id"
        )
        for row in cursor:
            yield Provenance(*row)

    def merge(self, rows: Iterable[Row], provenance: Iterable[Provenance]) -> int:
        db = self._db
        incoming = list(rows)
        lines = list(provenance)
        db.execute("BEGIN IMMEDIATE")
        try:
            (base,) = db.execute("SELECT value FROM meta WHERE key='seq'").fetchone()
            top = base
            for row in incoming:
                seq = base + row.last_seq
                top = max(top, seq)
                db.execute(_UPSERT_ADD, _row_values(row, seq))
            db.execute("UPDATE meta SET value=? WHERE key='seq'", (top,))
            db.executemany(_INSERT_PROVENANCE, [_provenance_values(p) for p in lines])
            db.execute("COMMIT")
        except BaseException:
            if db.in_transaction:  # a full disk rolled it back already
                db.execute("ROLLBACK")
            raise
        self._catch_up_own(base)
        return len(incoming)

    def _catch_up_own(self, since: int) -> None:
        """Bring our own cache up to date after a write of many rows above ``since``."""
        for session, sda, methods, action, count, seq in self._db.execute(
            _SELECT_ROWS + " INDEXED BY knowledge_by_seq WHERE last_seq > ?", (since,)
        ):
            self._cache.set_entry(session, sda, methods, action, count, seq)

    def replace_all(self, rows: Iterable[Row]) -> None:
        """Make the knowledge table exactly ``rows`` (a fleet cache refreshed from its
        database); provenance and the outbox are kept."""
        db = self._db
        incoming = list(rows)
        batch = [_row_values(r, r.last_seq) for r in incoming]
        top = max((r.last_seq for r in incoming), default=0)
        db.execute("BEGIN IMMEDIATE")
        try:
            db.execute("DELETE FROM knowledge")
            db.executemany(_UPSERT_ADD, batch)
            db.execute("UPDATE meta SET value=max(value, ?) WHERE key='seq'", (top,))
            self._bump_epoch()
            db.execute("COMMIT")
        except BaseException:
            if db.in_transaction:  # a full disk rolled it back already
                db.execute("ROLLBACK")
            raise
        self._reload()

    def apply_changes(self, rows: Iterable[Row], removed: Iterable[tuple[str, str, str]]) -> None:
        """Set these mappings (absolute counts, a fleet cache's incremental pull) and drop
        the ``removed`` (session, sda, action) ones; provenance and the outbox are kept."""
        db = self._db
        incoming = list(rows)
        gone = list(removed)
        top = max((r.last_seq for r in incoming), default=0)
        db.execute("BEGIN IMMEDIATE")
        try:
            db.executemany(
                "DELETE FROM knowledge WHERE session = ? AND sda = ? AND action = ?", gone
            )
            db.executemany(
                _UPSERT_SET,
                [_row_values(r, r.last_seq) for r in incoming],
            )
            db.execute("UPDATE meta SET value=max(value, ?) WHERE key='seq'", (top,))
            self._bump_epoch()
            (epoch,) = db.execute("SELECT value FROM meta WHERE key='epoch'").fetchone()
            db.execute("COMMIT")
        except BaseException:
            db.execute("ROLLBACK")
            raise
        # Our own cache takes the same changes (no reload of a million keys).
        cache = self._fresh()
        for session, sda, action in gone:
            methods = cache._methods.get((session, sda), "")
            cache.set_entry(session, sda, methods, action, 0, 0)
        for r in incoming:
            cache.set_entry(r.session, r.sda, r.methods, r.action, r.count, r.last_seq)
        self._epoch = epoch

    def meta_value(self, key: str) -> int | None:
        row = self._db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else int(row[0])

    def set_meta_values(self, values: dict[str, int]) -> None:
        self._db.executemany(
            "INSERT INTO meta VALUES (?, ?) ON CONFLICT (key) DO UPDATE SET value=excluded.value",
            list(values.items()),
        )

    def bulk_load(self, rows: Iterable[Row]) -> None:
        """Fast load for benchmarks and generators: one transaction, no provenance."""
        db = self._db
        incoming = list(rows)
        batch = [_row_values(r, r.last_seq) for r in incoming]
        top = max((r.last_seq for r in incoming), default=0)
        db.execute("BEGIN IMMEDIATE")
        db.executemany(_UPSERT_ADD, batch)
        db.execute("UPDATE meta SET value=max(value, ?) WHERE key='seq'", (top,))
        self._bump_epoch()
        db.execute("COMMIT")
        self._reload()

    def size(self) -> int:
        return self._fresh().size()

    def close(self) -> None:
        if self._shm is not None:
            self._shm.close()
            self._shm = None
        try:
            self._db.close()
        except sqlite3.Error:  # pragma: no cover - closing twice
            pass

    def forget(
        self,
        session: str,
        sda: str,
        action: str | None = None,
        coworker: str | None = None,
        *,
        by: str,
        time: str,
    ) -> int:
        db = self._db
        db.execute("BEGIN IMMEDIATE")
        try:
            entries = [
                Entry(a, c, s)
                for a, c, s in db.execute(
                    "SELECT action, count, last_seq FROM knowledge WHERE session=? AND sda=?",
                    (session, sda),
                )
            ]
            taught: dict[str, int] | None = None
            if coworker is not None:
                taught = taught_by(
                    db.execute(
                        "SELECT action, outcome, source FROM provenance WHERE session=? "
                        "AND sda=? AND coworker=?",
                        (session, sda, coworker),
                    ).fetchall()
                )
            plan = forget_plan(entries, taught, action)
            for name, n in plan.items():
                db.execute(
                    "UPDATE knowledge SET count = count - ? WHERE session=? AND sda=? AND action=?",
                    (n, session, sda, name),
                )
            db.execute(
                "DELETE FROM knowledge WHERE session=? AND sda=? AND count <= 0", (session, sda)
            )
            for name, n in plan.items():
                db.execute(
                    _INSERT_PROVENANCE,
                    _provenance_values(correction_line(session, sda, name, coworker, n, by, time)),
                )
            self._bump_epoch()
            db.execute("COMMIT")
        except BaseException:
            if db.in_transaction:  # a full disk rolled it back already
                db.execute("ROLLBACK")
            raise
        self._reload()
        return sum(plan.values())

    # -- one run as one transaction (apprentice.jobs.runner.atomic_kb) ----------
    def begin(self) -> None:
        """Start a transaction that spans many records (until commit or rollback)."""
        self._db.execute("BEGIN IMMEDIATE")

    def commit(self) -> None:
        self._db.execute("COMMIT")

    def rollback(self) -> None:
        if self._db.in_transaction:
            self._db.execute("ROLLBACK")
        # What the read cache learnt inside the transaction is gone with it.
        self._reload()
