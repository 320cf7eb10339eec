"""``apprentice snapshot SITE --out FILE.png``: the site's cell rendered offscreen (MuJoCo).

The renderer (:mod:`apprentice.twin.mujoco.snapshot`) loads MuJoCo when it is imported, so it
is imported when the command runs, not when the parser is built.
"""

from __future__ import annotations

import argparse
from typing import Any


def register(sub: Any) -> None:
    p = sub.add_parser("snapshot", help="render the site's cell offscreen to a PNG (MuJoCo)")
    p.add_argument("site", help="site file (YAML, JSON or IFC)")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument("--width", type=int, default=800)
    p.add_argument("--height", type=int, default=600)
    p.add_argument("--camera", default="overview")
    p.set_defaults(func=cmd_snapshot)


def cmd_snapshot(args: argparse.Namespace) -> int:
    from apprentice.site.file import load_site
    from apprentice.twin.mujoco.snapshot import render_snapshot

    site = load_site(args.site)
    print(render_snapshot(site, args.out, args.width, args.height, camera=args.camera))
    return 0
