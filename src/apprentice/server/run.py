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
from typing import Any

from apprentice.errors import ApprenticeError, InputError
from apprentice.jobs.options import JobOptions

__all__ = ["is_loopback", "parse_proxies", "serve", "uvicorn_config"]


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_record_path(record: str) -> None:
    """``--record FILE``: its folder must exist (the file is written when the job stops)."""
    folder = Path(record).expanduser().resolve().parent
    if not folder.is_dir():
        raise InputError(f"{record}: folder {folder} does not exist", field="--record")
    if Path(record).is_dir():
        raise InputError(f"{record} is a folder, not a file", field="--record")


def parse_proxies(forwarded_allow_ips: str | None) -> list[str]:
    """The proxy addresses (or networks) of ``--forwarded-allow-ips``, checked."""
    proxies = [ip.strip() for ip in (forwarded_allow_ips or "").split(",") if ip.strip()]
    for ip in proxies:
        try:
            ipaddress.ip_network(ip, strict=False)
        except ValueError:
            raise InputError(
                f"{ip!r} is not an IP address or network", field="--forwarded-allow-ips"
            ) from None
    return proxies


def uvicorn_config(
    app: Any, host: str, port: int, forwarded_allow_ips: str | None = None, **extra: Any
) -> Any:
    """uvicorn's config for the app: ``X-Forwarded-For`` is believed only from the
    proxies of ``forwarded_allow_ips`` (uvicorn's own default believes loopback, so a
    local process could lock out, or dodge the sign-in limit of, any address)."""
    import uvicorn

    proxies = parse_proxies(forwarded_allow_ips)
    return uvicorn.Config(
        app,
        host=host,
        port=port,
        proxy_headers=bool(proxies),
        forwarded_allow_ips=",".join(proxies) if proxies else "",
        **extra,
    )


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
    forwarded_allow_ips: str | None = None,
    record: str | None = None,
) -> int:
    """Serve the operator app for ``options`` until stopped; the exit status."""
    try:
        import uvicorn

        from apprentice.server.app import create_app
    except ImportError as exc:  # pragma: no cover - depends on the install
        return _error(
            f"the operator app needs the server extra: pip install 'apprentice[server]' ({exc})"
        )
    from apprentice.errors.secrets import redact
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
        from apprentice.jobs.commands import check_storable

        check_storable(sites, options.kb)
        users = UserStore(users_path)
        parse_proxies(forwarded_allow_ips)
        if record is not None:
            check_record_path(record)
        twin = options.twin or os.environ.get("APPRENTICE_TWIN") or "kinematic"
        journal = None
        if options.journal:
            from apprentice.jobs.serving import open_served_journal

            journal = open_served_journal(
                options.journal,
                list(options.sites),
                options.kb,
                twin,
                cache=options.cache,
                robot=options.robot,
            )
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
            robot=options.robot or (journal.journal.spec.robot if journal is not None else None),
            record=record,
        )
        config = uvicorn_config(app, host, port, forwarded_allow_ips, log_level="info")
    except ApprenticeError as exc:
        return _error(exc)
    print(
        f"apprentice: operator app on http://{host}:{port}/ "
        f"({len(sites)} site(s), knowledge base {redact(options.kb or '')})",
        file=sys.stderr,
    )
    try:
        uvicorn.Server(config).run()
    finally:
        kb.close()
        if journal is not None:
            journal.journal.close()
    return 0
