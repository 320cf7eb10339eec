"""A fleet's knowledge base in PostgreSQL (psycopg 3 with a connection pool).

Many robots write one database at once. A recorded decision is **one statement**
(a data-modifying CTE): the provenance line is inserted unless its decision id is
already there, and only then is the mapping counted with an UPSERT
(``count = count + 1`` under the row lock: no lost updates). A replayed or resumed
decision id counts nothing and returns the current entry, as in every store.

Everything lives in the PostgreSQL schema ``apprentice`` (:mod:`.pg_schema`), versioned
in ``apprentice.meta``; :func:`migrate` brings a database to :data:`SCHEMA_VERSION`
under an advisory lock (``apprentice kb migrate URL``). An empty database gets the
schema on first open; an older one must be migrated explicitly, a newer one is refused.

Exact lookups use the primary key; Table 6's nearest key is a GiST index scan over the
key's ``cube`` point ordered by ``<#>`` (taxicab: Eq. 2), ties broken as in every store;
keys of more than 100 pending methods (cube's limit) fall back to the generic scan.
:meth:`PostgresStore.changes_since` gives a cache what changed since its last pull.

Passwords: a location's password is never printed (:mod:`apprentice.errors.secrets`);
instead of putting it in the URL, use libpq's ``PGPASSWORD``, ``~/.pgpass`` or a
service file (``postgresql:///?service=fleet`` with ``~/.pg_service.conf``).
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Iterator, Sequence
from typing import Any

from apprentice.errors import ApprenticeError, InputError
from apprentice.errors.secrets import redact as redact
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
from apprentice.knowledge.pg_schema import (
    CUBE_DIMENSIONS,
    SCHEMA_VERSION,
    group_of,
    instance_of,
    point_of,
    schema_version,
)
from apprentice.knowledge.pg_schema import migrate as migrate
from apprentice.scene.sda import MAX_INDEXED_METHODS, pending_numbers

_N = [f"n{i}" for i in range(1, MAX_INDEXED_METHODS + 1)]
_N_COLUMNS = ", ".join(_N)

_RECORD = f"""
WITH p AS (
    INSERT INTO apprentice.provenance (session, sda, action, robot, coworker, decided_by, outcome,
                            time, source, decision_id, site, cell)
    VALUES (%(session)s, %(sda)s, %(action)s, %(robot)s, %(coworker)s, %(decided_by)s,
            %(outcome)s, %(time)s, %(source)s, %(decision_id)s, %(site)s, %(cell)s)
    ON CONFLICT (decision_id) WHERE decision_id <> '' DO NOTHING
    RETURNING 1
), k AS (
    INSERT INTO apprentice.knowledge (session, sda, action, methods, {_N_COLUMNS}, point,
                                      count, last_seq)
    SELECT %(session)s, %(sda)s, %(action)s, %(methods)s,
           {", ".join(f"%({n})s::integer" for n in _N)},
           cube(%(lo)s::float8[], %(hi)s::float8[]), 1, nextval('apprentice.kb_seq') FROM p
    ON CONFLICT (session, sda, action) DO UPDATE
        SET count = knowledge.count + 1,
            last_seq = GREATEST(knowledge.last_seq, excluded.last_seq)
    RETURNING count, last_seq
)
SELECT count, last_seq FROM k
UNION ALL
SELECT count, last_seq FROM apprentice.knowledge
    WHERE session = %(session)s AND sda = %(sda)s AND action = %(action)s
      AND NOT EXISTS (SELECT 1 FROM p)
"""

_UPSERT_ADD = (
    f"INSERT INTO apprentice.knowledge (session, sda, action, methods, {_N_COLUMNS}, point, "
    "count, last_seq) "
    f"VALUES (%s, %s, %s, %s, {', '.join('%s' for _ in _N)}, "
    "cube(%s::float8[], %s::float8[]), %s, %s) "
    "ON CONFLICT (session, sda, action) DO UPDATE SET count = knowledge.count + excluded.count, "
    "last_seq = GREATEST(knowledge.last_seq, excluded.last_seq)"
)
_INSERT_PROVENANCE = (
    "INSERT INTO apprentice.provenance (session, sda, action, robot, coworker, decided_by, "
    "outcome, time, source, decision_id, site, cell) "
    "VALUES (%s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s, %s) "
    "ON CONFLICT (decision_id) WHERE decision_id <> '' DO NOTHING"
)


def _record_params(
    session: str, sda: str, methods: str, action: str, p: Provenance
) -> dict[str, Any]:
    """The parameters of one ``_RECORD`` statement (a decision and its provenance)."""
    params: dict[str, Any] = {
        "session": session,
        "sda": sda,
        "action": action,
        "methods": methods,
        "robot": p.robot,
        "coworker": p.coworker,
        "decided_by": p.decided_by,
        "outcome": p.outcome,
        "time": p.time,
        "source": p.source,
        "decision_id": p.decision_id,
        "site": p.site,
        "cell": p.cell,
    }
    params.update(zip(_N, numbers(methods, sda), strict=True))
    params["lo"], params["hi"] = point_of(session, methods, sda)
    for name, value in params.items():
        if isinstance(value, str) and "\x00" in value:
            raise InputError(
                "PostgreSQL cannot store text with a NUL character (\\x00)",
                component=f"{session} {sda[:40]}",
                field=name,
            )
    return params


class KnowledgeUnavailable(ApprenticeError):
    """The fleet database cannot be reached (or answered with a connection error)."""


def numbers(methods: str, sda: str) -> tuple[int | None, ...]:
    if not methods:
        return (None,) * MAX_INDEXED_METHODS
    values = pending_numbers(sda)
    if len(values) > MAX_INDEXED_METHODS:
        return (None,) * MAX_INDEXED_METHODS
    return tuple(values) + (None,) * (MAX_INDEXED_METHODS - len(values))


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


def _psycopg() -> Any:
    try:
        import psycopg
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ApprenticeError(
            f"a postgresql:// knowledge base needs the fleet extra: "
            f"pip install 'apprentice[fleet]' ({exc})"
        ) from None
    return psycopg


def connect(url: str, *, timeout: float = 5.0) -> Any:
    """One autocommit connection (migrations, admin commands, tests)."""
    psycopg = _psycopg()
    try:
        return psycopg.connect(url, autocommit=True, **_link(timeout))
    except psycopg.OperationalError as exc:
        raise KnowledgeUnavailable(f"cannot reach {redact(url)}: {_first_line(exc)}") from None


def _link(timeout: float) -> dict[str, int]:
    """Connection settings that bound how long a dead or black-holed database can hold
    a robot: the connect, and data the server never acknowledges (TCP_USER_TIMEOUT)."""
    return {
        "connect_timeout": max(1, round(timeout)),
        "tcp_user_timeout": max(1000, round(timeout * 1000)),
        "keepalives": 1,
        "keepalives_idle": max(1, round(timeout)),
        "keepalives_interval": 1,
        "keepalives_count": 3,
    }


def _first_line(exc: BaseException) -> str:
    text = redact(str(exc)).strip()
    return text.splitlines()[0] if text else type(exc).__name__


class PostgresStore(KnowledgeStore):
    """The :class:`KnowledgeStore` interface over one PostgreSQL database."""

    def __init__(
        self, url: str, *, pool_size: int = 4, timeout: float = 5.0, robot: str = ""
    ) -> None:
        psycopg = _psycopg()
        from psycopg_pool import ConnectionPool

        self.url = url
        self._psycopg = psycopg
        from psycopg_pool import PoolTimeout as _PoolTimeout

        #: what a lost or unreachable database raises (reported as KnowledgeUnavailable)
        self._errors: tuple[type[BaseException], ...] = (psycopg.OperationalError, _PoolTimeout)
        with connect(url, timeout=timeout) as conn:
            version = schema_version(conn)
            if version == 0:
                migrate(conn)
            elif version < SCHEMA_VERSION:
                raise InputError(
                    f"database schema version {version} is older than {SCHEMA_VERSION}: "
                    f"run `apprentice kb migrate {redact(url)}`",
                    file=redact(url),
                    field="schema_version",
                )
            elif version > SCHEMA_VERSION:
                raise InputError(
                    f"database schema version {version} is newer than this apprentice "
                    f"({SCHEMA_VERSION})",
                    file=redact(url),
                    field="schema_version",
                )
        self._pool = ConnectionPool(
            url,
            min_size=1,
            max_size=pool_size,
            kwargs={"autocommit": True, **_link(timeout)},
            timeout=timeout,
            open=False,
            name="apprentice-kb",
        )
        try:
            self._pool.open(wait=True, timeout=timeout)
        except Exception as exc:
            self._pool.close()
            raise KnowledgeUnavailable(f"cannot reach {redact(url)}: {_first_line(exc)}") from None

    # -- plumbing ---------------------------------------------------------------
    def _run(self, query: str, params: Any = None, *, fetch: str = "all") -> Any:
        """One statement on a pooled connection; a connection error is reported as
        :class:`KnowledgeUnavailable` (the pool replaces the broken connection)."""
        try:
            with self._pool.connection() as conn:
                cursor = conn.execute(query, params, prepare=True)
                if fetch == "one":
                    return cursor.fetchone()
                if fetch == "none":
                    return None
                return cursor.fetchall()
        except self._errors as exc:
            raise KnowledgeUnavailable(
                f"lost the connection to {redact(self.url)}: {_first_line(exc)}"
            ) from None

    # -- reads ------------------------------------------------------------------
    def entries(self, session: str, sda: str) -> Sequence[Entry]:
        rows = self._run(
            "SELECT action, count, last_seq FROM apprentice.knowledge "
            "WHERE session = %s AND sda = %s",
            (session, sda),
        )
        return [Entry(a, int(c), int(s)) for a, c, s in rows]

    def candidates(self, session: str, methods: str) -> Sequence[tuple[str, Sequence[Entry]]]:
        grouped: dict[str, list[Entry]] = {}
        for sda, action, count, seq in self._run(
            "SELECT sda, action, count, last_seq FROM apprentice.knowledge "
            "WHERE session = %s AND methods = %s AND methods <> '' ORDER BY sda",
            (session, methods),
        ):
            grouped.setdefault(sda, []).append(Entry(action, int(count), int(seq)))
        return list(grouped.items())

    def nearest(
        self,
        session: str,
        methods: str,
        exclude: str,
        wanted: Sequence[int],
        options: Collection[str],
    ) -> Nearest | None:
        if not options or not methods:
            return None
        if not wanted or len(wanted) >= CUBE_DIMENSIONS:
            # No cube point (cube holds at most 100 dimensions): the generic scan.
            return super().nearest(session, methods, exclude, wanted, options)
        wanted_point = [group_of(session, methods), *(float(v) for v in wanted)]
        actions = sorted(set(options))
        # The GiST index on the keys' boxes (point_of) yields rows by <#> (taxicab), a
        # lower bound d' of Eq. 2's D within a quarter per dimension. Rows come in d'
        # order; once the last row's d' exceeds the least exact D seen, no row still
        # to come can be nearer, nor as near: the ties at that D (higher count, more
        # recent, smaller key: Table 6) are all here. Otherwise ask for 4x as many.
        # Beside each row: how many keys were candidates (keys with one of the options
        # learned, from the trigger-kept key sets, less the excluded key).
        limit = 32
        while True:
            rows = self._run(
                "SELECT n.*, (SELECT coalesce(sum(keys), 0) FROM apprentice.keysets "
                "  WHERE session = %(s)s AND methods = %(m)s AND actions && %(a)s) "
                "- (SELECT count(*) FROM (SELECT 1 FROM apprentice.knowledge "
                "  WHERE session = %(s)s AND sda = %(x)s AND methods = %(m)s "
                "  AND action = ANY(%(a)s) LIMIT 1) AS e) "
                "FROM (SELECT sda, action, count, last_seq, point <#> cube(%(p)s::float8[]) "
                "  FROM apprentice.knowledge "
                "  WHERE session = %(s)s AND methods = %(m)s AND point IS NOT NULL "
                "  AND sda <> %(x)s AND action = ANY(%(a)s) "
                "  ORDER BY point <#> cube(%(p)s::float8[]) LIMIT %(n)s) AS n",
                {
                    "p": wanted_point,
                    "s": session,
                    "m": methods,
                    "x": exclude,
                    "a": actions,
                    "n": limit,
                },
            )
            if not rows:
                return None
            exact = [
                (sum(abs(a - b) for a, b in zip(pending_numbers(r[0]), wanted, strict=True)), r)
                for r in rows
            ]
            least = min(e[0] for e in exact)
            if len(rows) < limit or rows[-1][4] > least:
                break
            limit *= 4
        d, (sda, action, count, seq, _, keys) = min(
            (e for e in exact if e[0] == least),
            key=lambda e: (-e[1][2], -e[1][3], e[1][0].encode()),
        )
        return Nearest(sda, Entry(action, int(count), int(seq)), int(d), int(keys))

    def changes_since(
        self, xmin: int | None
    ) -> tuple[int, int, list[Row], list[tuple[str, str, str]]]:
        """What changed since a cache's last pull: (instance, snapshot xmin, rows changed,
        mappings removed). ``xmin`` None: everything (rows only).

        One repeatable-read transaction: every transaction not committed as of its
        snapshot has an id at or above the returned xmin, so the next pull from it
        misses nothing (it may see a row twice, which is harmless: rows are absolute).
        """
        try:
            with self._pool.connection() as conn:
                conn.isolation_level = self._psycopg.IsolationLevel.REPEATABLE_READ
                try:
                    with conn.transaction():
                        snapshot = conn.execute(
                            "SELECT pg_snapshot_xmin(pg_current_snapshot())::text::bigint"
                        ).fetchone()
                        assert snapshot is not None
                        top = snapshot[0]
                        instance = instance_of(conn)
                        where = "" if xmin is None else " WHERE tx >= %s::text::xid8"
                        args = () if xmin is None else (str(xmin),)
                        rows = [
                            Row(a, b, c, d, int(e), int(f))
                            for a, b, c, d, e, f in conn.execute(
                                "SELECT session, sda, methods, action, count, last_seq "
                                "FROM apprentice.knowledge" + where,
                                args,
                            )
                        ]
                        removed: list[tuple[str, str, str]] = []
                        if xmin is not None:
                            removed = [
                                (str(a), str(b), str(c))
                                for a, b, c in conn.execute(
                                    "SELECT session, sda, action FROM apprentice.removed" + where,
                                    args,
                                )
                            ]
                finally:
                    conn.isolation_level = None
        except self._errors as exc:
            raise KnowledgeUnavailable(
                f"lost the connection to {redact(self.url)}: {_first_line(exc)}"
            ) from None
        return int(instance), int(top), rows, removed

    def has_decision(self, decision_id: str) -> bool:
        if not decision_id:
            return False
        row = self._run(
            "SELECT 1 FROM apprentice.provenance WHERE decision_id = %s LIMIT 1",
            (decision_id,),
            fetch="one",
        )
        return row is not None

    def rows(self) -> Iterator[Row]:
        for session, sda, methods, action, count, seq in self._run(
            "SELECT session, sda, methods, action, count, last_seq FROM apprentice.knowledge "
            "ORDER BY last_seq"
        ):
            yield Row(session, sda, methods, action, int(count), int(seq))

    def provenance(self) -> Iterator[Provenance]:
        for row in self._run(
            "SELECT session, sda, action, robot, coworker, decided_by, outcome, time, source, "
            "decision_id, site, cell FROM apprentice.provenance ORDER BY id"
        ):
            yield Provenance(*row)

    def tallies(self, by: str) -> list[tuple[str, str, str, str, int, int]]:
        """(session, sda, robot-or-coworker, action, decisions, newest id) from provenance."""
        column = {"robot": "robot", "coworker": "coworker", "site": "site"}[by]
        return [
            (s, k, w, a, int(n), int(last))
            for s, k, w, a, n, last in self._run(
                f"SELECT session, sda, {column}, action, count(*), max(id) "
                "FROM apprentice.provenance WHERE outcome <> 'correction' "
                "GROUP BY session, sda, 3, action"
            )
        ]

    def size(self) -> int:
        row = self._run(
            "SELECT count(*) FROM (SELECT 1 FROM apprentice.knowledge GROUP BY session, sda) AS k",
            fetch="one",
        )
        return int(row[0])

    # -- writes -----------------------------------------------------------------
    def record(
        self, session: str, sda: str, methods: str, action: str, provenance: Provenance
    ) -> Entry:
        params = _record_params(session, sda, methods, action, provenance)
        row = self._run(_RECORD, params, fetch="one")
        if row is None:
            return Entry(action, 0, 0)
        return Entry(action, int(row[0]), int(row[1]))

    def record_many(
        self, decisions: Sequence[tuple[str, str, str, str, Provenance]]
    ) -> list[Entry]:
        """Several decisions in one transaction (an outbox push); each exactly once."""
        out: list[Entry] = []
        try:
            with self._pool.connection() as conn, conn.transaction():
                for session, sda, methods, action, p in decisions:
                    params = _record_params(session, sda, methods, action, p)
                    row = conn.execute(_RECORD, params, prepare=True).fetchone()
                    out.append(
                        Entry(action, int(row[0]), int(row[1])) if row else Entry(action, 0, 0)
                    )
        except self._errors as exc:
            raise KnowledgeUnavailable(
                f"lost the connection to {redact(self.url)}: {_first_line(exc)}"
            ) from None
        return out

    def merge(self, rows: Iterable[Row], provenance: Iterable[Provenance]) -> int:
        incoming = list(rows)
        lines = list(provenance)
        span = max((r.last_seq for r in incoming), default=0)
        try:
            with self._pool.connection() as conn, conn.transaction():
                # Reserve a block of sequence numbers: imported knowledge is newer.
                row = conn.execute("SELECT nextval('apprentice.kb_seq')").fetchone()
                assert row is not None
                base = int(row[0])
                if span:
                    conn.execute("SELECT setval('apprentice.kb_seq', %s)", (int(base) + span,))
                with conn.cursor() as cur:
                    cur.executemany(
                        _UPSERT_ADD,
                        [
                            (
                                r.session,
                                r.sda,
                                r.action,
                                r.methods,
                                *numbers(r.methods, r.sda),
                                *point_of(r.session, r.methods, r.sda),
                                r.count,
                                int(base) + r.last_seq,
                            )
                            for r in incoming
                        ],
                    )
                    cur.executemany(_INSERT_PROVENANCE, [_provenance_values(p) for p in lines])
        except self._errors as exc:
            raise KnowledgeUnavailable(
                f"lost the connection to {redact(self.url)}: {_first_line(exc)}"
            ) from None
        return len(incoming)

    def close(self) -> None:
        self._pool.close()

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
        with self._pool.connection() as conn, conn.transaction():
            entries = [
                Entry(a, int(c), int(s))
                for a, c, s in conn.execute(
                    "SELECT action, count, last_seq FROM apprentice.knowledge "
                    "WHERE session = %s AND sda = %s FOR UPDATE",
                    (session, sda),
                )
            ]
            taught: dict[str, int] | None = None
            if coworker is not None:
                taught = taught_by(
                    (str(a), str(o), str(src))
                    for a, o, src in conn.execute(
                        "SELECT action, outcome, source FROM apprentice.provenance "
                        "WHERE session = %s AND sda = %s AND coworker = %s",
                        (session, sda, coworker),
                    )
                )
            plan = forget_plan(entries, taught, action)
            for name, n in plan.items():
                conn.execute(
                    "DELETE FROM apprentice.knowledge "
                    "WHERE session = %s AND sda = %s AND action = %s "
                    "AND count <= %s",
                    (session, sda, name, n),
                )
                conn.execute(
                    "UPDATE apprentice.knowledge SET count = count - %s "
                    "WHERE session = %s AND sda = %s AND action = %s",
                    (n, session, sda, name),
                )
            for name, n in plan.items():
                conn.execute(
                    _INSERT_PROVENANCE,
                    _provenance_values(correction_line(session, sda, name, coworker, n, by, time)),
                )
        return sum(plan.values())
