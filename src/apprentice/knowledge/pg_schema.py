"""The fleet database's schema: its own PostgreSQL schema ``apprentice``, versioned.

Every table, sequence, function and trigger lives in the schema ``apprentice``
(``apprentice.knowledge``, ``apprentice.provenance``, ...), so the application's
tables never meet another program's ``public.knowledge``. ``apprentice.meta`` holds
``schema_version``; :func:`migrate` brings a database to :data:`SCHEMA_VERSION` in
one transaction under an advisory lock, so robots starting together migrate once.

Version 3 adds what makes the fleet scale:

* ``point``: the key's pending counts as a ``cube`` (PostgreSQL's contrib extension)
  in a GiST index, so Table 6's nearest key is an index scan ordered by ``<#>``, the
  taxicab distance of Eq. 2. The first coordinate is the key's group (session and
  pending-method set, :func:`group_of`) times :data:`GROUP_SPACING`: within a group it
  cancels out of every distance, and other groups lie so far away that the scan meets
  them only after the group's own keys (they are filtered out by the query in any
  case: a collision of two groups' numbers costs time, never an answer). ``cube``
  holds at most 100 dimensions: keys of more than 99 pending methods get no point and
  their fuzzy search falls back to a scan (same answers, slower).
* ``keysets``: how many keys of a (session, methods) group have each set of learned
  actions (kept by a trigger with each key's set in ``keys``, whose row lock orders
  concurrent changes of one key), so the number of candidates a fuzzy answer reports is
  a lookup, not a count over the group.
* ``tx``: the transaction that last changed a row (``xid8``, set by a trigger), and
  ``removed``, the mappings deleted and by which transaction: a robot's cache pulls
  only what changed since the snapshot of its last pull. ``tx`` is not indexed, so
  that counting a decision stays a HOT update (no index touched); a pull scans the
  table's narrow columns (about 0.1 s per 10^6 mappings) and ships only the changes.

A database of schema version 2 or older (tables in ``public``, marked by
``public.apprentice_meta``) is moved into the schema and migrated; a ``public``
table of the same name without that mark is not ours and is left alone.
"""

from __future__ import annotations

import random
from typing import Any

from apprentice.errors import ApprenticeError, InputError
from apprentice.scene.sda import MAX_INDEXED_METHODS, pending_numbers

__all__ = [
    "CUBE_DIMENSIONS",
    "SCHEMA_VERSION",
    "group_of",
    "migrate",
    "point_of",
    "schema_version",
]

SCHEMA_VERSION = 3
#: The most dimensions PostgreSQL's cube holds (CUBE_MAX_DIM).
CUBE_DIMENSIONS = 100
#: How far apart groups lie on the first coordinate (float8 stays exact: < 2^53).
GROUP_SPACING = 1_000_000
_GROUPS = 1_000_003  # a prime: group numbers 0 .. _GROUPS - 1
#: How far a key's box reaches past its point in every dimension (exact in float8).
EXTENT = 0.25

_N = [f"n{i}" for i in range(1, MAX_INDEXED_METHODS + 1)]
_LOCK = 0x61707072  # advisory lock key for migrations ("appr")

_KEYSET_TRIGGER = """
CREATE OR REPLACE FUNCTION apprentice.track_keyset() RETURNS trigger
LANGUAGE plpgsql AS $$
DECLARE
    r record;
    before_set text[];
    now_set text[];
BEGIN
    IF TG_OP = 'INSERT' THEN r := NEW; ELSE r := OLD; END IF;
    IF r.methods = '' THEN RETURN NULL; END IF;
    -- The key's row lock: one transaction at a time changes a key's action set.
    INSERT INTO apprentice.keys VALUES (r.session, r.sda, r.methods, '{}')
        ON CONFLICT DO NOTHING;
    SELECT actions INTO before_set FROM apprentice.keys
        WHERE session = r.session AND sda = r.sda FOR UPDATE;
    IF TG_OP = 'INSERT' THEN
        SELECT array_agg(DISTINCT a ORDER BY a) INTO now_set
            FROM unnest(before_set || r.action) AS a;
    ELSE
        now_set := array_remove(before_set, r.action);
    END IF;
    IF now_set = before_set THEN RETURN NULL; END IF;
    IF cardinality(now_set) > 0 THEN
        UPDATE apprentice.keys SET actions = now_set
            WHERE session = r.session AND sda = r.sda;
    ELSE
        DELETE FROM apprentice.keys WHERE session = r.session AND sda = r.sda;
    END IF;
    IF cardinality(before_set) > 0 THEN
        UPDATE apprentice.keysets SET keys = keys - 1
            WHERE session = r.session AND methods = r.methods AND actions = before_set;
        DELETE FROM apprentice.keysets
            WHERE session = r.session AND methods = r.methods AND actions = before_set
              AND keys <= 0;
    END IF;
    IF cardinality(now_set) > 0 THEN
        INSERT INTO apprentice.keysets VALUES (r.session, r.methods, now_set, 1)
            ON CONFLICT (session, methods, actions) DO UPDATE SET keys = keysets.keys + 1;
    END IF;
    RETURN NULL;
END $$"""

#: version -> statements that bring a database from version - 1 to version.
MIGRATIONS: dict[int, tuple[str, ...]] = {
    1: (
        "CREATE SEQUENCE IF NOT EXISTS apprentice.kb_seq",
        f"""CREATE TABLE IF NOT EXISTS apprentice.knowledge (
            session text NOT NULL,
            sda text NOT NULL,
            action text NOT NULL,
            methods text NOT NULL DEFAULT '',
            {", ".join(f"{n} integer" for n in _N)},
            count bigint NOT NULL CHECK (count > 0),
            last_seq bigint NOT NULL,
            PRIMARY KEY (session, sda, action))""",
        "CREATE INDEX IF NOT EXISTS knowledge_by_methods ON apprentice.knowledge "
        "(session, methods) WHERE methods <> ''",
        """CREATE TABLE IF NOT EXISTS apprentice.provenance (
            id bigserial PRIMARY KEY,
            session text NOT NULL, sda text NOT NULL, action text NOT NULL,
            robot text NOT NULL, coworker text NOT NULL, decided_by text NOT NULL,
            outcome text NOT NULL, time text NOT NULL, source text NOT NULL,
            decision_id text NOT NULL DEFAULT '',
            site text NOT NULL DEFAULT '',
            recorded_at timestamptz NOT NULL DEFAULT now())""",
        # A decision id is counted once across the whole fleet.
        "CREATE UNIQUE INDEX IF NOT EXISTS provenance_by_decision ON apprentice.provenance "
        "(decision_id) WHERE decision_id <> ''",
        "CREATE INDEX IF NOT EXISTS provenance_by_key ON apprentice.provenance (session, sda)",
    ),
    # The cell context a decision was taken in (sequencing/cell_context.py).
    2: (
        "ALTER TABLE apprentice.provenance ADD COLUMN IF NOT EXISTS cell text NOT NULL DEFAULT ''",
    ),
    3: (
        "CREATE EXTENSION IF NOT EXISTS cube",
        "ALTER TABLE apprentice.knowledge ADD COLUMN IF NOT EXISTS point cube",
        "ALTER TABLE apprentice.knowledge ADD COLUMN IF NOT EXISTS tx xid8 NOT NULL "
        "DEFAULT pg_current_xact_id()",
        "CREATE INDEX IF NOT EXISTS knowledge_by_point ON apprentice.knowledge "
        "USING gist (point) WHERE point IS NOT NULL",
        # No index on tx: a count's update then changes no indexed column and stays a
        # HOT update (room for it kept in each page); a pull scans the table instead.
        "ALTER TABLE apprentice.knowledge SET (fillfactor = 85)",
        """CREATE TABLE IF NOT EXISTS apprentice.removed (
            session text NOT NULL, sda text NOT NULL, action text NOT NULL,
            tx xid8 NOT NULL DEFAULT pg_current_xact_id())""",
        "CREATE INDEX IF NOT EXISTS removed_by_tx ON apprentice.removed (tx)",
        """CREATE TABLE IF NOT EXISTS apprentice.keys (
            session text NOT NULL, sda text NOT NULL, methods text NOT NULL,
            actions text[] NOT NULL, PRIMARY KEY (session, sda))""",
        """CREATE TABLE IF NOT EXISTS apprentice.keysets (
            session text NOT NULL, methods text NOT NULL, actions text[] NOT NULL,
            keys bigint NOT NULL, PRIMARY KEY (session, methods, actions))""",
        """CREATE OR REPLACE FUNCTION apprentice.touch() RETURNS trigger
        LANGUAGE plpgsql AS $$ BEGIN NEW.tx := pg_current_xact_id(); RETURN NEW; END $$""",
        """CREATE OR REPLACE FUNCTION apprentice.note_removed() RETURNS trigger
        LANGUAGE plpgsql AS $$ BEGIN
            INSERT INTO apprentice.removed (session, sda, action)
                VALUES (OLD.session, OLD.sda, OLD.action);
            RETURN NULL; END $$""",
        _KEYSET_TRIGGER,
        "CREATE OR REPLACE TRIGGER knowledge_touch BEFORE UPDATE ON apprentice.knowledge "
        "FOR EACH ROW EXECUTE FUNCTION apprentice.touch()",
        "CREATE OR REPLACE TRIGGER knowledge_removed AFTER DELETE ON apprentice.knowledge "
        "FOR EACH ROW EXECUTE FUNCTION apprentice.note_removed()",
        "CREATE OR REPLACE TRIGGER knowledge_keyset AFTER INSERT OR DELETE "
        "ON apprentice.knowledge FOR EACH ROW EXECUTE FUNCTION apprentice.track_keyset()",
        # What an older database already knew: its keys and key sets.
        """INSERT INTO apprentice.keys
            SELECT session, sda, min(methods), array_agg(action ORDER BY action)
            FROM apprentice.knowledge WHERE methods <> '' GROUP BY session, sda
            ON CONFLICT DO NOTHING""",
        """INSERT INTO apprentice.keysets
            SELECT session, methods, actions, count(*) FROM apprentice.keys
            GROUP BY session, methods, actions
            ON CONFLICT DO NOTHING""",
    ),
}

#: The tables of a version-1/2 database (in ``public``) that move into the schema.
_LEGACY_TABLES = ("knowledge", "provenance")


def group_of(session: str, methods: str) -> float:
    """The first coordinate of a group's points: a stable number of (session, methods)."""
    import hashlib

    digest = hashlib.blake2b(f"{session}\x01{methods}".encode(), digest_size=8).digest()
    return float((int.from_bytes(digest, "big") % _GROUPS) * GROUP_SPACING)


def point_of(
    session: str, methods: str, sda: str
) -> tuple[list[float], list[float]] | tuple[None, None]:
    """A key's box for the cube index, (lower, upper): its group, then its pending
    counts, each widened by :data:`EXTENT` ((None, None): no fuzzy key, or more than
    ``CUBE_DIMENSIONS - 1`` pending methods).

    The width keeps every dimension of every GiST page's bounding box non-empty (cube's
    split and penalty work on volumes, which a constant coordinate, like the group,
    would make zero for every page); a query's ``<#>`` to a box is then Eq. 2's D less
    at most ``EXTENT`` per dimension, and ``PostgresStore.nearest`` computes D exactly.
    """
    if not methods:
        return None, None
    values = pending_numbers(sda)
    if not values or len(values) >= CUBE_DIMENSIONS:
        return None, None
    lower = [group_of(session, methods), *map(float, values)]
    return lower, [v + EXTENT for v in lower]


def schema_version(conn: Any) -> int:
    """The schema version of a database (0: no apprentice schema yet)."""
    row = conn.execute("SELECT to_regclass('apprentice.meta') IS NOT NULL").fetchone()
    if not row[0]:
        return _legacy_version(conn)
    row = conn.execute("SELECT value FROM apprentice.meta WHERE key = 'schema_version'").fetchone()
    return int(row[0]) if row else 0


def _legacy_version(conn: Any) -> int:
    """The version of a database from before the schema (``public.apprentice_meta``)."""
    row = conn.execute("SELECT to_regclass('public.apprentice_meta') IS NOT NULL").fetchone()
    if not row[0]:
        return 0
    row = conn.execute(
        "SELECT value FROM public.apprentice_meta WHERE key = 'schema_version'"
    ).fetchone()
    return int(row[0]) if row else 0


def instance_of(conn: Any) -> int:
    """A number that names this fleet database (a cache pulls increments only from it)."""
    row = conn.execute("SELECT value FROM apprentice.meta WHERE key = 'instance'").fetchone()
    return int(row[0]) if row else 0


def migrate(conn: Any, *, target: int = SCHEMA_VERSION) -> tuple[int, int]:
    """Bring the database to ``target`` in one transaction; returns (from, to)."""
    psycopg = __import__("psycopg")
    try:
        with conn.transaction():
            conn.execute("SELECT pg_advisory_xact_lock(%s)", (_LOCK,))
            before = schema_version(conn)
            if before > target:
                raise InputError(
                    f"database schema version {before} is newer than this apprentice ({target})",
                    field="schema_version",
                )
            legacy = (
                before > 0
                and conn.execute("SELECT to_regclass('apprentice.meta') IS NULL").fetchone()[0]
            )
            conn.execute("CREATE SCHEMA IF NOT EXISTS apprentice")
            conn.execute(
                "CREATE TABLE IF NOT EXISTS apprentice.meta (key text PRIMARY KEY, value bigint)"
            )
            if legacy:  # tables of version 1/2 in public: move them into the schema
                for table in _LEGACY_TABLES:
                    conn.execute(f"ALTER TABLE public.{table} SET SCHEMA apprentice")
                conn.execute("ALTER SEQUENCE public.kb_seq SET SCHEMA apprentice")
                conn.execute("DROP TABLE public.apprentice_meta")
            for version in range(before + 1, target + 1):
                for statement in MIGRATIONS[version]:
                    conn.execute(statement)
                if version == 3:
                    _fill_points(conn)
            conn.execute(
                "INSERT INTO apprentice.meta VALUES ('schema_version', %s) "
                "ON CONFLICT (key) DO UPDATE SET value = excluded.value",
                (target,),
            )
            conn.execute(
                "INSERT INTO apprentice.meta VALUES ('instance', %s) ON CONFLICT DO NOTHING",
                (random.randrange(1, 2**62),),
            )
    except (psycopg.errors.FeatureNotSupported, psycopg.errors.UndefinedFile) as exc:
        raise ApprenticeError(
            "the fleet knowledge base needs PostgreSQL's cube extension "
            f"(postgresql-contrib): {str(exc).strip().splitlines()[0]}"
        ) from None
    return before, target


def _fill_points(conn: Any) -> None:
    """Give the keys of an older database their cube points (computed from the key)."""
    rows = conn.execute(
        "SELECT DISTINCT session, sda, methods FROM apprentice.knowledge "
        "WHERE methods <> '' AND point IS NULL"
    ).fetchall()
    with conn.cursor() as cur:
        cur.executemany(
            "UPDATE apprentice.knowledge SET point = cube(%s::float8[], %s::float8[]) "
            "WHERE session = %s AND sda = %s",
            [
                (*box, session, sda)
                for session, sda, methods in rows
                if (box := point_of(session, methods, sda))[0] is not None
            ],
        )
