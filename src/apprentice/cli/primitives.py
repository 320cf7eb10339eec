"""``apprentice primitives``: the registered primitives and methods."""

from __future__ import annotations

import argparse
from typing import Any

from apprentice.cli.common import print_json


def register(sub: Any) -> None:
    p = sub.add_parser("primitives", help="list registered primitives and methods")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_primitives)


def cmd_primitives(args: argparse.Namespace) -> int:
    from apprentice.primitives.registry import default_registry

    registry = default_registry()
    rows: list[dict[str, Any]] = [
        {
            "name": p.name,
            "kind": p.kind,
            "roles": list(p.roles),
            "irreversible": p.irreversible,
            "description": p.description,
        }
        for p in registry.primitives()
    ]
    methods: list[dict[str, Any]] = [
        {
            "name": m.name,
            "operation": m.operation,
            "motion_id": m.motion_id,
            "cells": [c.name for c in m.cells],
            "motions": list(m.motions),
        }
        for m in registry.methods()
    ]
    if args.json:
        print_json({"primitives": rows, "methods": methods})
        return 0
    for r in rows:
        roles = f"({'|'.join(r['roles'])})" if r["roles"] else ""
        flag = "  irreversible" if r["irreversible"] else ""
        print(f"{r['kind']:<10}{r['name'] + roles:<34}{r['description']}{flag}")
    print()
    for m in methods:
        print(
            f"method {m['name']:<10} {m['operation']:<20} id {m['motion_id']}  "
            f"bottom cells {' '.join(m['cells'])}"
        )
    return 0
