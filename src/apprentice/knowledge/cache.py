"""A fleet database with a local SQLite cache and outbox: robots keep working offline.

``open_kb("postgresql://...", cache="local.sqlite")`` gives a :class:`CachedStore`:

* **Reads** come from the local cache (a SQLite KB with its in-memory read cache),
  which holds the fleet's knowledge as of the last refresh (when the store is
  opened and after every push) plus everything this robot recorded since.
  Other robots' new knowledge arrives with the next refresh.
* **Writes** go to the database first (the decision is acknowledged when PostgreSQL
  committed it) and are then mirrored into the cache. When the database cannot be
  reached the decision is counted in the cache and queued in its ``outbox`` table,
  both in one SQLite transaction; a decision without an id gets one, so that the
  push is idempotent.
* **Sync**: while offline the store retries at most every ``retry_s`` seconds on the
  next write; ``apprentice kb sync URL --cache FILE`` pushes at once. A push sends
  the outbox in order in one PostgreSQL transaction, then deletes what was sent:
  a crash between the two re-sends decisions the database already has, and their
  decision ids make it count them nothing (exactly once).
"""

from __future__ import annotations

import time as _time
import uuid
from collections.abc import Collection, Iterable, Iterator, Sequence
from dataclasses import replace
from pathlib import Path

from apprentice.knowledge.base import Entry, KnowledgeStore, Nearest, Provenance, Row
from apprentice.knowledge.postgres import KnowledgeUnavailable, PostgresStore, redact
from apprentice.knowledge.sqlite import SQLiteStore


class CachedStore(KnowledgeStore):
    def __init__(
        self,
        url: str,
        cache: str | Path,
        *,
        timeout: float = 3.0,
        retry_s: float = 5.0,
        warn: bool = True,
        connect: bool = True,
    ) -> None:
        self.url = url
        self.local = SQLiteStore(cache)
        self.remote: PostgresStore | None = None
        self.timeout = timeout
        self.retry_s = retry_s
        self.warn = warn
        self._next_try = 0.0
        self.last_error = ""
        if connect:
            self._connect()

    # -- connection ---------------------------------------------------------
    @property
    def online(self) -> bool:
        return self.remote is not None

    def _connect(self) -> bool:
        try:
            self.remote = PostgresStore(self.url, timeout=self.timeout, pool_size=2)
        except KnowledgeUnavailable as exc:
            self._offline(str(exc))
            return False
        self.sync()
        return self.remote is not None

    def _offline(self, message: str) -> None:
        if self.remote is not None:
            try:
                self.remote.close()
            except Exception:  # the pool is broken anyway
                pass
        self.remote = None
        self._next_try = _time.monotonic() + self.retry_s
        if self.warn and message != self.last_error:
            import sys

            print(
                f"apprentice: warning: {message}; working offline from {self.local.path} "
                f"({self.pending()} decision(s) waiting to sync)",
                file=sys.stderr,
            )
        self.last_error = message

    def pending(self) -> int:
        (n,) = self.local._db.execute("SELECT count(*) FROM outbox").fetchone()
        return int(n)

    def sync(self) -> int:
        """Push the outbox (exactly once) and refresh the cache; returns decisions pushed.

        Raises :class:`KnowledgeUnavailable` if the database cannot be reached.
        """
        if self.remote is None:
            try:
                self.remote = PostgresStore(self.url, timeout=self.timeout, pool_size=2)
            except KnowledgeUnavailable as exc:
                self._offline(str(exc))
                raise
        db = self.local._db
        queued = db.execute(
            "SELECT id, session, sda, methods, action, robot, coworker, decided_by, outcome, "
            "time, source, decision_id, site, cell FROM outbox ORDER BY id"
        ).fetchall()
        try:
            if queued:
                self.remote.record_many(
                    [(s, k, m, a, Provenance(s, k, a, *rest)) for _, s, k, m, a, *rest in queued]
                )
            # Acknowledged by PostgreSQL: only now leave the outbox.
            if queued:
                db.execute("DELETE FROM outbox WHERE id <= ?", (queued[-1][0],))
            self.local.replace_all(self.remote.rows())
        except KnowledgeUnavailable as exc:
            self._offline(str(exc))
            raise
        self.last_error = ""
        return len(queued)

    def _remote(self) -> PostgresStore | None:
        """The database if reachable (retrying now and then while offline)."""
        if self.remote is None and _time.monotonic() >= self._next_try:
            try:
                self.sync()
            except KnowledgeUnavailable:
                return None
        return self.remote

    # -- reads: the local cache ----------------------------------------------
    def entries(self, session: str, sda: str) -> Sequence[Entry]:
        return self.local.entries(session, sda)

    def candidates(self, session: str, methods: str) -> Sequence[tuple[str, Sequence[Entry]]]:
        return self.local.candidates(session, methods)

    def nearest(
        self,
        session: str,
        methods: str,
        exclude: str,
        wanted: Sequence[int],
        options: Collection[str],
    ) -> Nearest | None:
        return self.local.nearest(session, methods, exclude, wanted, options)

    def has_decision(self, decision_id: str) -> bool:
        if self.local.has_decision(decision_id):
            return True
        remote = self._remote()
        if remote is None:
            return False
        try:
            return remote.has_decision(decision_id)
        except KnowledgeUnavailable as exc:
            self._offline(str(exc))
            return False

    def size(self) -> int:
        return self.local.size()

    def rows(self) -> Iterator[Row]:
        return self.local.rows()

    def provenance(self) -> Iterator[Provenance]:
        remote = self._remote()
        if remote is not None:
            try:
                return iter(list(remote.provenance()))
            except KnowledgeUnavailable as exc:
                self._offline(str(exc))
        return self.local.provenance()

    # -- writes: database first, outbox when it is away --------------------------
    def record(
        self, session: str, sda: str, methods: str, action: str, provenance: Provenance
    ) -> Entry:
        remote = self._remote()
        if remote is not None:
            try:
                entry = remote.record(session, sda, methods, action, provenance)
            except KnowledgeUnavailable as exc:
                self._offline(str(exc))
            else:
                self.local.record_local(session, sda, methods, action, provenance)
                # The fleet's count (other robots included) is the one to show.
                return self.local._cache.set_entry(
                    session, sda, methods, action, entry.count, entry.last_seq
                )
        if not provenance.decision_id:
            provenance = replace(provenance, decision_id=f"offline:{uuid.uuid4()}")
        return self.local.record_local(session, sda, methods, action, provenance, outbox=True)

    def merge(self, rows: Iterable[Row], provenance: Iterable[Provenance]) -> int:
        remote = self._remote()
        if remote is None:
            raise KnowledgeUnavailable(
                f"cannot merge into {redact(self.url)} while it is unreachable ({self.last_error})"
            )
        merged = remote.merge(rows, provenance)
        self.local.replace_all(remote.rows())
        return merged

    def close(self) -> None:
        if self.remote is not None:
            if self.pending():
                try:
                    self.sync()
                except KnowledgeUnavailable:
                    pass
            if self.remote is not None:
                self.remote.close()
        self.local.close()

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
        remote = self._remote()
        if remote is None:
            raise KnowledgeUnavailable(
                f"cannot forget in {redact(self.url)} while it is unreachable ({self.last_error})"
            )
        removed = remote.forget(session, sda, action, coworker, by=by, time=time)
        self.local.forget(session, sda, action, coworker, by=by, time=time)
        return removed
