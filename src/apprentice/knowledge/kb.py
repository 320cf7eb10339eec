"""The knowledge base facade: sessions, recording with provenance, JSON exchange."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Collection, Iterable, Sequence
from pathlib import Path
from typing import Any

from apprentice.errors import InputError
from apprentice.errors.secrets import is_url
from apprentice.knowledge.base import SESSIONS, Entry, KnowledgeStore, Nearest, Provenance, Row
from apprentice.knowledge.export_check import EXPORT_FORMAT, EXPORT_VERSION, check_export
from apprentice.knowledge.memory import MemoryStore


class KnowledgeBase:
    """SDA -> primitive -> count, per session, over a replaceable store."""

    def __init__(self, store: KnowledgeStore | None = None, *, location: str = ":memory:") -> None:
        self.store = store if store is not None else MemoryStore()
        self.location = location

    # -- lookups ----------------------------------------------------------
    def entries(self, session: str, sda: str) -> Sequence[Entry]:
        return self.store.entries(session, sda)

    def candidates(self, session: str, methods: str) -> Sequence[tuple[str, Sequence[Entry]]]:
        return self.store.candidates(session, methods)

    def nearest(
        self,
        session: str,
        methods: str,
        exclude: str,
        wanted: Sequence[int],
        options: Collection[str],
    ) -> Nearest | None:
        return self.store.nearest(session, methods, exclude, wanted, options)

    def count(self, session: str, sda: str, action: str) -> int:
        for entry in self.entries(session, sda):
            if entry.action == action:
                return entry.count
        return 0

    def size(self) -> int:
        return self.store.size()

    # -- learning ---------------------------------------------------------
    def record(
        self,
        session: str,
        sda: str,
        action: str,
        *,
        methods: str = "",
        robot: str = "robot",
        coworker: str = "co-worker",
        decided_by: str = "demonstrated",
        outcome: str = "ok",
        time: str = "",
        decision_id: str = "",
        site: str = "",
        cell: str = "",
    ) -> Entry:
        """Count one execution. A non-empty ``decision_id`` is counted at most once."""
        if session not in SESSIONS:
            raise InputError(f"unknown session {session!r}", field="session", valid=SESSIONS)
        provenance = Provenance(
            session,
            sda,
            action,
            robot,
            coworker,
            decided_by,
            outcome,
            time,
            "local",
            decision_id,
            site,
            cell,
        )
        return self.store.record(session, sda, methods, action, provenance)

    def has_decision(self, decision_id: str) -> bool:
        """Whether the decision with this id is already counted."""
        return self.store.has_decision(decision_id)

    # -- exchange ---------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        return {
            "format": EXPORT_FORMAT,
            "version": EXPORT_VERSION,
            "entries": [
                {
                    "session": r.session,
                    "sda": r.sda,
                    "methods": r.methods,
                    "primitive": r.action,
                    "count": r.count,
                    "last_seq": r.last_seq,
                }
                for r in sorted(self.store.rows(), key=lambda r: (r.last_seq, r.session, r.sda))
            ],
            "provenance": [
                {
                    "session": p.session,
                    "sda": p.sda,
                    "primitive": p.action,
                    "robot": p.robot,
                    "coworker": p.coworker,
                    "decided_by": p.decided_by,
                    "outcome": p.outcome,
                    "time": p.time,
                    "source": p.source,
                    **({"decision_id": p.decision_id} if p.decision_id else {}),
                    **({"site": p.site} if p.site else {}),
                    **({"cell": p.cell} if p.cell else {}),
                }
                for p in self.store.provenance()
            ],
        }

    def merge_from(self, other: KnowledgeBase, *, source: str | None = None) -> int:
        """Sum ``other``'s counts into this KB and keep its provenance.

        Idempotent by decision id: a decision this KB already counts (the same KB merged
        again, a byte copy of it, a KB that merged ours before) is counted once, so its
        line and its share of the mapping's count are left out. Returns how many
        mappings gained counts.
        """
        rows = list(other.store.rows())
        lines = list(other.store.provenance())
        held: dict[tuple[str, str, str], int] = {}
        fresh = []
        for p in lines:
            if p.decision_id and self.store.has_decision(p.decision_id):
                key = (p.session, p.sda, p.action)
                held[key] = held.get(key, 0) + 1
            else:
                fresh.append(p)
        if held:
            lines = fresh
            rows = [
                dataclasses.replace(r, count=r.count - held.get((r.session, r.sda, r.action), 0))
                for r in rows
            ]
            rows = [r for r in rows if r.count > 0]
        if source is not None:
            lines = [
                Provenance(
                    p.session,
                    p.sda,
                    p.action,
                    p.robot,
                    p.coworker,
                    p.decided_by,
                    p.outcome,
                    p.time,
                    source if p.source == "local" else p.source,
                    p.decision_id,
                    p.site,
                    p.cell,
                )
                for p in lines
            ]
        return self.store.merge(rows, lines)

    def close(self) -> None:
        self.store.close()

    def __enter__(self) -> KnowledgeBase:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _field(item: dict[str, Any], name: str, kind: type, file: str, index: int, where: str) -> Any:
    if name not in item:
        raise InputError(
            f"missing field {name!r}", file=file, component=f"{where}[{index}]", field=name
        )
    value = item[name]
    if kind is int and (isinstance(value, bool) or not isinstance(value, int)):
        raise InputError(
            f"expected an integer, got {value!r}",
            file=file,
            component=f"{where}[{index}]",
            field=name,
        )
    if kind is str and not isinstance(value, str):
        raise InputError(
            f"expected text, got {value!r}", file=file, component=f"{where}[{index}]", field=name
        )
    return value


def knowledge_from_json(data: Any, *, file: str) -> KnowledgeBase:
    """Parse and validate an export into an in-memory KB (nothing is written)."""
    check_export(data, file=file)  # the whole export, before anything is counted
    if not isinstance(data, dict) or data.get("format") != EXPORT_FORMAT:
        raise InputError(
            f"not an apprentice knowledge export (format {EXPORT_FORMAT!r})",
            file=file,
            field="format",
        )
    if data.get("version") != EXPORT_VERSION:
        raise InputError(
            f"unsupported version {data.get('version')!r}",
            file=file,
            field="version",
            valid=[str(EXPORT_VERSION)],
        )
    entries = data.get("entries", [])
    lines = data.get("provenance", [])
    if not isinstance(entries, list) or not isinstance(lines, list):
        raise InputError("entries and provenance must be lists", file=file, field="entries")
    rows: list[Row] = []
    for i, item in enumerate(entries):
        if not isinstance(item, dict):
            raise InputError("expected a mapping", file=file, component=f"entries[{i}]")
        session = _field(item, "session", str, file, i, "entries")
        if session not in SESSIONS:
            raise InputError(
                f"unknown session {session!r}",
                file=file,
                component=f"entries[{i}]",
                field="session",
                valid=SESSIONS,
            )
        count = _field(item, "count", int, file, i, "entries")
        if count < 1:
            raise InputError(
                "count must be >= 1", file=file, component=f"entries[{i}]", field="count"
            )
        rows.append(
            Row(
                session,
                _field(item, "sda", str, file, i, "entries"),
                str(item.get("methods", "")),
                _field(item, "primitive", str, file, i, "entries"),
                count,
                int(item.get("last_seq", i + 1)),
            )
        )
    provenance: list[Provenance] = []
    for i, item in enumerate(lines):
        if not isinstance(item, dict):
            raise InputError("expected a mapping", file=file, component=f"provenance[{i}]")
        provenance.append(
            Provenance(
                _field(item, "session", str, file, i, "provenance"),
                _field(item, "sda", str, file, i, "provenance"),
                _field(item, "primitive", str, file, i, "provenance"),
                str(item.get("robot", "")),
                str(item.get("coworker", "")),
                str(item.get("decided_by", "")),
                str(item.get("outcome", "")),
                str(item.get("time", "")),
                str(item.get("source", file)),
                str(item.get("decision_id", "")),
                str(item.get("site", "")),
                str(item.get("cell", "")),
            )
        )
    kb = KnowledgeBase()
    kb.store.merge(rows, provenance)
    return kb


def read_knowledge(path: str | Path) -> KnowledgeBase:
    """A KB from a JSON export or a SQLite file (opened read-only in effect: nothing written)."""
    if is_url(path):
        return open_kb(str(path))
    from apprentice.inputs.files import check_regular_file, read_input_bytes
    from apprentice.inputs.text import decode_utf8, yaml_problem

    p = Path(path)
    if not p.exists():
        raise InputError("file does not exist", file=str(p))
    check_regular_file(p, "knowledge")  # /dev/zero, a FIFO: refused before reading
    with p.open("rb") as handle:
        head = handle.read(16)
    if head.startswith(b"SQLite format 3"):
        return _read_sqlite(p)

    text = decode_utf8(read_input_bytes(p, "knowledge export"), str(p))
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(
            f"not JSON ({exc.msg}, line {exc.lineno}, column {exc.colno})", file=str(p)
        ) from None
    except (RecursionError, ValueError) as exc:  # deep nesting, 5,000-digit integers
        raise InputError(f"not JSON ({yaml_problem(exc, text)})", file=str(p)) from None
    return knowledge_from_json(data, file=str(p))


def _read_sqlite(path: Path) -> KnowledgeBase:
    """A SQLite KB as a source: a damaged file or junk inside it is bad input (exit 2)."""
    import sqlite3

    try:
        kb = open_kb(path)
        data = kb.to_json()
    except sqlite3.Error as exc:
        raise InputError(f"not a readable SQLite knowledge base ({exc})", file=str(path)) from None
    try:
        check_export(data, file=str(path))
    except InputError:
        kb.close()
        raise
    return kb


def open_kb(path: str | Path | None, *, cache: str | Path | None = None) -> KnowledgeBase:
    """A KB in a SQLite file (created if missing), in memory when ``path`` is None, or in
    a fleet's PostgreSQL database for a ``postgresql://`` URL (with ``cache``: a local
    SQLite cache and outbox, so the robot keeps working when the database is away)."""
    if is_url(path):
        from apprentice.knowledge.postgres import PostgresStore, redact

        url = str(path)
        if cache is not None:
            from apprentice.knowledge.cache import CachedStore

            return KnowledgeBase(CachedStore(url, cache), location=redact(url))
        return KnowledgeBase(PostgresStore(url), location=redact(url))
    if cache is not None:
        raise InputError("--cache is for a postgresql:// knowledge base", field="cache")
    if path is None or str(path) == ":memory:":
        return KnowledgeBase()
    from apprentice.knowledge.sqlite import SQLiteStore

    return KnowledgeBase(SQLiteStore(path), location=str(path))


def merge_all(target: KnowledgeBase, sources: Iterable[tuple[str, KnowledgeBase]]) -> int:
    total = 0
    for name, kb in sources:
        total += target.merge_from(kb, source=name)
    return total
