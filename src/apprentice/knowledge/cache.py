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
* **Sync**: while offline, a background thread tries to reach the database at most
  every ``retry_s`` seconds (the decision loop never waits for a dead or black-holed
  database); once it answers, the next write pushes the outbox.
  ``apprentice kb sync URL --cache FILE`` pushes at once. A push sends the outbox in
  order in one PostgreSQL transaction, then deletes what was sent: a crash between
  the two re-sends decisions the database already has, and their decision ids make
  it count them nothing (exactly once).
* **Incremental refresh**: a refresh pulls only the mappings changed (or removed)
  since the snapshot of the cache's last pull (:meth:`PostgresStore.changes_since`;
  the cache keeps the database's instance number and that snapshot's xmin in its
  ``meta`` table). An online robot refreshes after a write at most every
  ``refresh_s`` seconds, so it sees other robots' new knowledge within about that.
"""

from __future__ import annotations

import threading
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
        refresh_s: float = 1.0,
    ) -> None:
        self.url = url
        self.refresh_s = refresh_s
        self._last_pull = 0.0
        #: a database the background thread reached while we were offline
        self._reached: PostgresStore | None = None
        self._trying: threading.Thread | None = None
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
            self.pull()
        except KnowledgeUnavailable as exc:
            self._offline(str(exc))
            raise
        self.last_error = ""
        return len(queued)

    def pull(self) -> int:
        """Refresh the cache from the database: only what changed since the last pull
        (everything the first time, or from another database). Returns rows pulled."""
        assert self.remote is not None
        local = self.local
        instance, xmin = local.meta_value("fleet_instance"), local.meta_value("fleet_xmin")
        since = xmin if instance is not None and xmin is not None else None
        got, top, rows, removed = self.remote.changes_since(since)
        if since is not None and got != instance:  # another database: start again
            got, top, rows, removed = self.remote.changes_since(None)
            since = None
        if since is None:
            local.replace_all(rows)
        elif rows or removed:
            local.apply_changes(rows, removed)
        local.set_meta_values({"fleet_instance": got, "fleet_xmin": top})
        self._last_pull = _time.monotonic()
        return len(rows)

    def _try_in_background(self) -> None:
        """While offline: reach for the database off the decision loop."""

        def attempt() -> None:
            try:
                self._reached = PostgresStore(self.url, timeout=self.timeout, pool_size=2)
            except Exception:  # unreachable, or refused (e.g. a schema to migrate): later
                self._next_try = _time.monotonic() + self.retry_s

        if self._trying is None or not self._trying.is_alive():
            self._next_try = float("inf")  # until this attempt has answered
            self._trying = threading.Thread(target=attempt, name="kb-relay", daemon=True)
            self._trying.start()

    def _remote(self) -> PostgresStore | None:
        """The database if reachable (reached for in the background while offline)."""
        if self.remote is None:
            if self._reached is not None:
                self.remote, self._reached = self._reached, None
                try:
                    self.sync()
                except KnowledgeUnavailable:
                    return None
            elif _time.monotonic() >= self._next_try:
                self._try_in_background()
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
                shown = self.local._cache.set_entry(
                    session, sda, methods, action, entry.count, entry.last_seq
                )
                if _time.monotonic() - self._last_pull >= self.refresh_s:
                    try:
                        self.pull()
                    except KnowledgeUnavailable as exc:
                        self._offline(str(exc))
                return shown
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
        self.pull()
        return merged

    def close(self) -> None:
        if self.remote is None and self._reached is not None:
            self.remote, self._reached = self._reached, None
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
