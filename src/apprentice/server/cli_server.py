"""``apprentice serve`` and ``apprentice users``: the operator app's commands.

``add_server_commands(subparsers)`` registers both on the main parser's
subparsers; each sets ``func`` (``args -> exit code``) as its default.
"""

from __future__ import annotations

import argparse
import ipaddress
import os
import sys
from pathlib import Path
from typing import Any

from apprentice.errors import ApprenticeError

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


def add_server_commands(subparsers: Any) -> None:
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
    from apprentice import learning_cli

    learning_cli.add_flags(serve)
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


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def serve_command(args: argparse.Namespace) -> int:
    try:
        import uvicorn

        from apprentice.server.app import create_app
    except ImportError as exc:  # pragma: no cover - depends on the install
        return _error(
            f"the operator app needs the server extra: pip install 'apprentice[server]' ({exc})"
        )
    from apprentice.inputs.checks import check_kb_path, check_sites_runnable
    from apprentice.knowledge.kb import open_kb
    from apprentice.learning_cli import approval_factory, proposal_policy_of
    from apprentice.server.users import UserStore
    from apprentice.site.file import load_site

    try:
        sites = [load_site(path) for path in args.sites]
        check_sites_runnable(sites)  # poses within reach, KB path usable: before opening it
        check_kb_path(args.kb)
        users = UserStore(_users_path(args))
        twin = args.twin or os.environ.get("APPRENTICE_TWIN") or "kinematic"
        journal = None
        if args.journal:
            from apprentice.jobs.serving import open_served_journal

            journal = open_served_journal(args.journal, args.sites, args.kb, twin)
        learning, approval = proposal_policy_of(args), approval_factory(args)()
        kb = open_kb(args.kb, cache=args.cache)
    except ApprenticeError as exc:
        return _error(exc)
    if not users.users():
        print(
            f"apprentice: warning: {_users_path(args)} has no users; nobody can sign in. "
            "Add one with: apprentice users add NAME --role operator",
            file=sys.stderr,
        )
    if not _is_loopback(args.host):
        print(
            f"apprentice: warning: binding {args.host} exposes the app to the network; "
            "put it behind TLS and pass --allow-origin",
            file=sys.stderr,
        )
    try:
        app = create_app(
            sites,
            kb,
            users,
            twin=twin,
            allowed_origins=args.allow_origin,
            confirm_targets=not args.no_confirm_targets,
            journal=journal,
            proposal_policy=learning,
            approval_policy=approval,
        )
    except ApprenticeError as exc:
        return _error(exc)
    print(
        f"apprentice: operator app on http://{args.host}:{args.port}/ "
        f"({len(sites)} site(s), knowledge base {args.kb})",
        file=sys.stderr,
    )
    try:
        uvicorn.run(app, host=args.host, port=args.port, log_level="info")
    finally:
        kb.close()
        if journal is not None:
            journal.journal.close()
    return 0
