"""``apprentice kb ...``: inspect and share knowledge, and a fleet's knowledge base.

``show``, ``export``, ``import`` and ``merge`` work on SQLite KBs and JSON exports;
``migrate``, ``sync`` and ``conflicts`` on a fleet's PostgreSQL KB as well.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from apprentice.cli.common import SESSION_CHOICES, print_json
from apprentice.errors import InputError
from apprentice.errors.secrets import is_url, redact, without_password
from apprentice.inputs.checks import check_distinct, check_kb_path


def register(sub: Any) -> None:
    kb = sub.add_parser("kb", help="inspect and share knowledge")
    kb_sub = kb.add_subparsers(dest="kb_command", required=True, metavar="ACTION")
    p = kb_sub.add_parser("show", help="list what a knowledge base holds and who taught it")
    p.add_argument("kb", help="SQLite KB or JSON export")
    p.add_argument("--session", choices=SESSION_CHOICES)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_kb_show)
    p = kb_sub.add_parser("export", help="write a knowledge base as JSON")
    p.add_argument("kb")
    p.add_argument("--out", help="file (default: stdout)")
    p.set_defaults(func=cmd_kb_export)
    p = kb_sub.add_parser("import", help="add a JSON export (or another KB) into a KB")
    p.add_argument("file")
    p.add_argument("--kb", required=True)
    p.set_defaults(func=cmd_kb_import)
    p = kb_sub.add_parser("merge", help="sum other robots' knowledge into a KB, with provenance")
    p.add_argument("kb", help="target SQLite KB (created if missing)")
    p.add_argument("sources", nargs="+", help="SQLite KBs or JSON exports")
    p.set_defaults(func=cmd_kb_merge)

    p = kb_sub.add_parser(
        "migrate", help="create or upgrade a knowledge base's schema (postgresql:// or SQLite)"
    )
    p.add_argument("kb", help="postgresql://user@host:port/database, or a SQLite file")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_kb_migrate)

    p = kb_sub.add_parser("sync", help="push a robot's offline outbox to the fleet database")
    p.add_argument("kb", help="postgresql://... (the fleet database)")
    p.add_argument("--cache", required=True, help="the robot's local cache (SQLite)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_kb_sync)

    p = kb_sub.add_parser(
        "conflicts", help="SDAs where robots or co-workers taught different primitives"
    )
    p.add_argument("kb", help="postgresql://..., a SQLite KB or a JSON export")
    p.add_argument("--by", choices=("robot", "coworker", "site"), default="robot")
    p.add_argument("--session", choices=SESSION_CHOICES)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_kb_conflicts)


def cmd_kb_show(args: argparse.Namespace) -> int:
    from apprentice.knowledge.base import SESSIONS
    from apprentice.knowledge.kb import read_knowledge

    kb = read_knowledge(args.kb)
    data = kb.to_json()
    kb.close()
    entries = [e for e in data["entries"] if args.session in (None, e["session"])]
    if args.json:
        print_json({"entries": entries, "provenance": data["provenance"]})
        return 0
    teachers: dict[tuple[str, str, str], set[str]] = {}
    for p in data["provenance"]:
        teachers.setdefault((p["session"], p["sda"], p["primitive"]), set()).add(
            f"{p['coworker']}@{p['robot']}"
        )
    print(
        f"{redact(args.kb)}: {len({(e['session'], e['sda']) for e in data['entries']})} SDA keys, "
        f"{len(data['entries'])} mappings, {len(data['provenance'])} recorded decisions"
    )
    for session in SESSIONS:
        rows = [e for e in entries if e["session"] == session]
        if not rows:
            continue
        print(f"\nsession {session}")
        for e in sorted(rows, key=lambda e: (e["sda"], -e["count"])):
            who = ", ".join(sorted(teachers.get((session, e["sda"], e["primitive"]), ())))
            print(f"  {e['sda']:<40} -> {e['primitive']:<22} x{e['count']:<5} {who}")
    return 0


def cmd_kb_export(args: argparse.Namespace) -> int:
    from apprentice.inputs.checks import check_output_path
    from apprentice.knowledge.kb import read_knowledge

    check_output_path(args.out, "export file")
    check_distinct({"--out": args.out}, {"KB": args.kb})  # never replace the KB with its JSON
    kb = read_knowledge(args.kb)
    text = json.dumps(kb.to_json(), indent=1)
    kb.close()
    if args.out and args.out != "-":
        Path(args.out).write_text(text + "\n", encoding="utf-8")
    else:
        sys.stdout.write(text + "\n")
    return 0


def cmd_kb_import(args: argparse.Namespace) -> int:
    from apprentice.knowledge.kb import open_kb, read_knowledge

    check_distinct(
        {"--kb": args.kb}, {"FILE": args.file}, why="a knowledge base is never imported into itself"
    )
    incoming = read_knowledge(args.file)  # validated in memory first
    check_kb_path(args.kb)
    kb = open_kb(args.kb)
    try:
        merged = kb.merge_from(incoming, source=_source_name(args.file))
    finally:
        kb.close()
    print(f"imported {merged} mappings from {redact(args.file)} into {redact(args.kb)}")
    return 0


def cmd_kb_merge(args: argparse.Namespace) -> int:
    from apprentice.knowledge.kb import open_kb, read_knowledge

    check_distinct(
        {"KB": args.kb},
        {f"SOURCE {n}": s for n, s in enumerate(args.sources, 1)},
        why="a knowledge base is never merged into itself",
    )
    sources = [(_source_name(s), read_knowledge(s)) for s in args.sources]
    check_kb_path(args.kb)
    kb = open_kb(args.kb)
    try:
        merged = sum(kb.merge_from(other, source=name) for name, other in sources)
    finally:
        kb.close()
    print(f"merged {merged} mappings from {len(sources)} knowledge bases into {redact(args.kb)}")
    return 0


def _source_name(location: str) -> str:
    """What provenance names a merged source by: a file's name, a URL without password."""
    return without_password(location) if is_url(location) else Path(location).name


def cmd_kb_migrate(args: argparse.Namespace) -> int:
    if is_url(args.kb):
        from apprentice.knowledge.postgres import connect, migrate

        with connect(args.kb) as conn:
            before, after = migrate(conn)
        where = redact(args.kb)
    else:
        from pathlib import Path

        from apprentice.knowledge.sqlite import SCHEMA_VERSION, SQLiteStore

        path = Path(args.kb)
        if not path.exists():
            raise InputError("file does not exist", file=str(path))
        import sqlite3

        (before,) = sqlite3.connect(path).execute("PRAGMA user_version").fetchone()
        SQLiteStore(path).close()  # opening migrates in place
        after = SCHEMA_VERSION
        where = str(path)
    if args.json:
        print_json({"kb": where, "from": before, "to": after})
    elif before == after:
        print(f"{where}: schema version {after}, up to date")
    else:
        print(f"{where}: schema version {before} -> {after}")
    return 0


def cmd_kb_sync(args: argparse.Namespace) -> int:
    from apprentice.knowledge.cache import CachedStore

    if not is_url(args.kb):
        raise InputError("expected a postgresql:// URL", field="kb")
    store = CachedStore(args.kb, args.cache, warn=False, connect=False)
    try:
        waiting = store.pending()
        pushed = store.sync()  # raises KnowledgeUnavailable (exit 1) when unreachable
        keys = store.size()
    finally:
        store.close()
    if args.json:
        print_json({"pushed": pushed, "waiting": waiting - pushed, "keys": keys})
    else:
        print(
            f"pushed {pushed} decision(s) from {args.cache} to {redact(args.kb)}; "
            f"cache refreshed ({keys} SDA keys)"
        )
    return 0


def cmd_kb_conflicts(args: argparse.Namespace) -> int:
    from apprentice.knowledge.conflicts import find_conflicts, tallies
    from apprentice.knowledge.kb import read_knowledge

    kb = read_knowledge(args.kb)
    try:
        conflicts = find_conflicts(tallies(kb.store, args.by))
    finally:
        kb.close()
    if args.session:
        conflicts = [c for c in conflicts if c.session == args.session]
    if args.json:
        print_json({"by": args.by, "conflicts": [c.to_json() for c in conflicts]})
        return 0
    if not conflicts:
        print(f"no conflicts: every {args.by} taught the same best primitive for each SDA")
        return 0
    print(f"{len(conflicts)} SDA(s) where {args.by}s disagree:")
    for c in conflicts:
        totals = ", ".join(f"{a} x{n}" for a, n in sorted(c.counts.items(), key=lambda i: -i[1]))
        print(f"\nsession {c.session}  {c.sda}   (all: {totals})")
        for who, (action, n) in c.best.items():
            print(f"  {who:<24} -> {action:<22} x{n}")
    return 0
