"""``apprentice serve`` and ``apprentice users``: the operator app and who may use it.

``serve`` builds the job's :class:`~apprentice.jobs.options.JobOptions` and calls
:func:`apprentice.server.run.serve`; ``users add | list | remove`` edit the users file.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from apprentice.cli.common import add_policy_flags, add_robot_flag, policy_fields
from apprentice.errors import ApprenticeError
from apprentice.jobs.options import JobOptions

DEFAULT_USERS = "apprentice-users.json"


def _users_path(args: argparse.Namespace) -> Path:
    return Path(args.users or os.environ.get("APPRENTICE_USERS") or DEFAULT_USERS)


def _add_users_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--users",
        metavar="FILE",
        default=None,
        help=f"users file (default: $APPRENTICE_USERS or ./{DEFAULT_USERS})",
    )


def register(subparsers: Any) -> None:
    """Register ``serve`` and ``users`` on an ``argparse`` subparsers object."""
    serve = subparsers.add_parser(
        "serve",
        help="serve the operator web app (digital twin, teaching, approvals)",
        description="Run the sites one after another on one knowledge base, with people "
        "teaching and approving in the browser.",
    )
    serve.add_argument("sites", nargs="+", metavar="SITE", help="site files (YAML)")
    serve.add_argument(
        "--kb", required=True, metavar="KB", help="knowledge base (SQLite file, created if missing)"
    )
    serve.add_argument("--cache", help="local SQLite cache and outbox for a postgresql:// KB")
    serve.add_argument(
        "--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)"
    )
    serve.add_argument("--port", type=int, default=8000)
    serve.add_argument(
        "--twin",
        choices=("kinematic", "mujoco"),
        default=None,
        help="digital-twin backend (default: $APPRENTICE_TWIN or kinematic)",
    )
    serve.add_argument(
        "--allow-origin",
        action="append",
        default=None,
        metavar="ORIGIN",
        help="origin a browser may connect from, e.g. https://site-pc:8443 "
        "(repeatable; default: the server's own origin)",
    )
    serve.add_argument(
        "--forwarded-allow-ips",
        default=None,
        metavar="IPS",
        help="comma-separated addresses of the reverse proxies whose X-Forwarded-For is "
        "believed (default: none; the TCP peer's address counts, even from loopback)",
    )
    serve.add_argument(
        "--record",
        metavar="FILE",
        help="write what the robot did (decisions, motions, joint states) to this MCAP file "
        "when the server stops (also at GET /api/playback.mcap while it runs)",
    )
    serve.add_argument(
        "--journal",
        metavar="FILE",
        help="job journal (SQLite): every step durable; started again, the job resumes",
    )
    serve.add_argument(
        "--no-confirm-targets",
        action="store_true",
        help="take the BIM's target order without asking",
    )
    _add_users_option(serve)
    add_robot_flag(serve)
    add_policy_flags(serve)
    serve.set_defaults(func=serve_command)

    users = subparsers.add_parser("users", help="manage the operator app's users and tokens")
    verbs = users.add_subparsers(dest="users_command", metavar="{add,list,remove}")
    verbs.required = True
    add = verbs.add_parser("add", help="add a user and print its token (shown once)")
    add.add_argument("name")
    add.add_argument("--role", choices=("supervisor", "operator", "viewer"), required=True)
    _add_users_option(add)
    add.set_defaults(func=users_add_command)
    listing = verbs.add_parser("list", help="list users and roles")
    _add_users_option(listing)
    listing.set_defaults(func=users_list_command)
    remove = verbs.add_parser("remove", help="remove a user (its token stops working)")
    remove.add_argument("name")
    _add_users_option(remove)
    remove.set_defaults(func=users_remove_command)


def _error(message: object) -> int:
    print(f"apprentice: error: {message}", file=sys.stderr)
    return 2


def users_add_command(args: argparse.Namespace) -> int:
    from apprentice.server.users import UserStore

    path = _users_path(args)
    try:
        token = UserStore(path).add(args.name, args.role)
    except ApprenticeError as exc:
        return _error(exc)
    print(token)
    print(
        f"added {args.name} ({args.role}) to {path}. The token is shown only this once: "
        "paste it on the app's sign-in screen.",
        file=sys.stderr,
    )
    return 0


def users_list_command(args: argparse.Namespace) -> int:
    from apprentice.server.users import UserStore

    try:
        entries = UserStore(_users_path(args)).users()
    except ApprenticeError as exc:
        return _error(exc)
    for entry in entries:
        print(f"{entry['name']}\t{entry['role']}\t{entry['created']}")
    return 0


def users_remove_command(args: argparse.Namespace) -> int:
    from apprentice.server.users import UserStore

    try:
        removed = UserStore(_users_path(args)).remove(args.name)
    except ApprenticeError as exc:
        return _error(exc)
    if not removed:
        return _error(f"no user {args.name!r}")
    print(f"removed {args.name}", file=sys.stderr)
    return 0


def serve_command(args: argparse.Namespace) -> int:
    from apprentice.server.run import serve

    try:
        options = JobOptions(
            sites=tuple(args.sites),
            twin=args.twin,
            kb=args.kb,
            cache=args.cache,
            journal=args.journal,
            robot=args.robot,
            **policy_fields(args),
        )
    except ApprenticeError as exc:
        return _error(exc)
    return serve(
        options,
        users_path=_users_path(args),
        host=args.host,
        port=args.port,
        allowed_origins=args.allow_origin,
        confirm_targets=not args.no_confirm_targets,
        forwarded_allow_ips=args.forwarded_allow_ips,
        record=args.record,
    )
