"""``apprentice serve``: load a job's inputs, build the operator app and run it (uvicorn).

Every input is checked before the knowledge base is opened: the sites (and their
reach), the KB path, the users file and the journal; the learning and approval
policies come from the job's :class:`~apprentice.jobs.options.JobOptions`.
"""

from __future__ import annotations

import ipaddress
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from apprentice.errors import ApprenticeError, InputError
from apprentice.jobs.options import JobOptions

__all__ = ["is_loopback", "serve"]


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _error(message: object) -> int:
    print(f"apprentice: error: {message}", file=sys.stderr)
    return 2


def serve(
    options: JobOptions,
    *,
    users_path: Path,
    host: str = "127.0.0.1",
    port: int = 8000,
    allowed_origins: Sequence[str] | None = None,
    confirm_targets: bool = True,
) -> int:
    """Serve the operator app for ``options`` until stopped; the exit status."""
    try:
        import uvicorn

        from apprentice.server.app import create_app
    except ImportError as exc:  # pragma: no cover - depends on the install
        return _error(
            f"the operator app needs the server extra: pip install 'apprentice[server]' ({exc})"
        )
    from apprentice.inputs.checks import check_distinct, check_kb_path
    from apprentice.knowledge.kb import open_kb
    from apprentice.server.users import UserStore
    from apprentice.site.file import load_site
    from apprentice.site.reach import check_sites_runnable

    try:
        if options.kb is None:
            raise InputError("the operator app needs a knowledge base", field="--kb")
        if not 0 <= port <= 65535:
            raise InputError(f"{port} is not a TCP port (0 to 65535)", field="--port")
        check_distinct(
            {"--journal": options.journal, "--kb": options.kb, "--cache": options.cache},
            {f"SITE {n}": path for n, path in enumerate(options.sites, start=1)},
        )
        sites = [load_site(path) for path in options.sites]
        check_sites_runnable(sites)  # poses within reach, KB path usable: before opening it
        check_kb_path(options.kb)
        users = UserStore(users_path)
        twin = options.twin or os.environ.get("APPRENTICE_TWIN") or "kinematic"
        journal = None
        if options.journal:
            from apprentice.jobs.serving import open_served_journal

            journal = open_served_journal(options.journal, list(options.sites), options.kb, twin)
        learning, approval = options.proposal_policy(), options.approval_policy()
        kb = open_kb(options.kb, cache=options.cache)
    except ApprenticeError as exc:
        return _error(exc)
    if not users.users():
        print(
            f"apprentice: warning: {users_path} has no users; nobody can sign in. "
            "Add one with: apprentice users add NAME --role operator",
            file=sys.stderr,
        )
    if not is_loopback(host):
        print(
            f"apprentice: warning: binding {host} exposes the app to the network; "
            "put it behind TLS and pass --allow-origin",
            file=sys.stderr,
        )
    try:
        app = create_app(
            sites,
            kb,
            users,
            twin=twin,
            allowed_origins=allowed_origins,
            confirm_targets=confirm_targets,
            journal=journal,
            proposal_policy=learning,
            approval_policy=approval,
        )
    except ApprenticeError as exc:
        return _error(exc)
    print(
        f"apprentice: operator app on http://{host}:{port}/ "
        f"({len(sites)} site(s), knowledge base {options.kb})",
        file=sys.stderr,
    )
    try:
        uvicorn.run(app, host=host, port=port, log_level="info")
    finally:
        kb.close()
        if journal is not None:
            journal.journal.close()
    return 0
