"""The operator web app: a FastAPI front end over one sequencing job.

The co-workers of the paper teach through a digital-twin GUI. Here every browser
connected to ``/ws`` sees the same live state (scene, pending decision, step
log, metrics); people answer decisions with REST calls that name the decision
they answer, so each decision is taken exactly once: one lock serialises the
session, and an answer to a decision that is no longer pending gets HTTP 409
saying who took it.

Every route except the page, its static files, ``/api/health`` and the OpenAPI
schema needs a bearer token (``users.py``); the WebSocket takes the token as a
subprotocol (``apprentice.token.<token>``, never in the URL) and checks ``Origin``.
Every answer to a decision names the version it answers (If-Match or ``?version=``),
and an approval of a motion the plan's content hash. Viewers read, operators act,
supervisors also switch the auto-approval policy.

The app is put together here (:func:`create_app`: middleware, log redaction,
the routes of ``routes/`` one resource at a time); the served job's state
machine is ``job.py`` (its JSON views ``job_views.py``), the WebSocket hub
``hub.py``, the request bodies ``bodies.py`` and the token checks ``access.py``.
"""

from __future__ import annotations

import contextlib
import logging
import re
from collections.abc import AsyncIterator, Callable, Sequence
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.responses import Response

from apprentice.jobs.serving import ServedJournal
from apprentice.knowledge.kb import KnowledgeBase
from apprentice.primitives.registry import Registry
from apprentice.sequencing.approval import ApprovalPolicy
from apprentice.server import security
from apprentice.server.hub import Hub
from apprentice.server.job import Job
from apprentice.server.routes.auth import register_auth_routes
from apprentice.server.routes.cell import register_cell_routes
from apprentice.server.routes.decisions import register_decision_routes
from apprentice.server.routes.job import register_job_routes
from apprentice.server.routes.knowledge import register_knowledge_routes
from apprentice.server.routes.live import register_live_routes
from apprentice.server.routes.plans import register_plan_routes
from apprentice.server.routes.playback import register_playback_routes
from apprentice.server.routes.static import STATIC, register_static_routes
from apprentice.server.users import UserStore
from apprentice.site.model import Site
from apprentice.twin.base import Twin

#: ``Job`` and ``STATIC`` are imported from here by the benchmarks.
__all__ = ["STATIC", "Job", "RedactTokens", "create_app"]


class RedactTokens(logging.Filter):
    """Keep tokens sent in a URL (``/ws?token=...``, refused) out of the server's logs."""

    _TOKEN = re.compile(r"(token=)[^&\s\"']+")

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.msg, str) and "token=" in record.msg:
            record.msg = self._TOKEN.sub(r"\1***", record.msg)
        if isinstance(record.args, tuple):
            record.args = tuple(
                self._TOKEN.sub(r"\1***", a) if isinstance(a, str) else a for a in record.args
            )
        return True


def create_app(
    sites: Sequence[Site],
    kb: KnowledgeBase,
    users: UserStore,
    *,
    twin: str | Callable[[], Twin] = "kinematic",
    allowed_origins: Sequence[str] | None = None,
    confirm_targets: bool = True,
    registry: Registry | None = None,
    journal: ServedJournal | None = None,
    proposal_policy: Any = None,
    approval_policy: ApprovalPolicy | None = None,
    robot: str | None = None,
    record: str | Path | None = None,
) -> FastAPI:
    """The operator app for ``sites`` (run one after another) on ``kb``.

    ``allowed_origins`` lists the origins a WebSocket may come from (e.g.
    ``http://127.0.0.1:8000``); None allows only the server's own origin (the
    Origin's host:port must equal the Host header). ``record`` names the MCAP file the
    job's recording (decisions, motions, joint states) is written to when it stops.
    """
    job = Job(
        sites,
        kb,
        twin=twin,
        registry=registry,
        confirm_targets=confirm_targets,
        journal=journal,
        proposal_policy=proposal_policy,
        approval_policy=approval_policy,
        robot=robot,
    )
    hub = Hub()
    origins = None if allowed_origins is None else {o.rstrip("/").lower() for o in allowed_origins}

    @contextlib.asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        for name in ("uvicorn.error", "uvicorn.access"):  # set up by uvicorn by now
            server_log = logging.getLogger(name)
            if not any(isinstance(f, RedactTokens) for f in server_log.filters):
                server_log.addFilter(RedactTokens())
        yield
        if record is not None:
            with open(record, "wb") as out:
                written = job.recording.write_mcap(out)
            logging.getLogger("apprentice.server").info(
                "recording: %d messages written to %s", written, record
            )
        job.close()

    app = FastAPI(
        title="apprentice operator app",
        version="1",
        description="Teach and approve a construction robot's motion sequences "
        "(Wang et al. 2023) from a digital twin in the browser.",
        lifespan=lifespan,
    )
    app.state.job = job
    app.state.hub = hub
    app.state.users = users
    app.state.sign_in_limiter = security.SignInLimiter()
    app.add_middleware(security.BodyLimit)  # 413 before routing and authentication

    @app.middleware("http")
    async def security_headers(request: Request, call_next: Any) -> Response:
        response: Response = await call_next(request)
        response.headers.setdefault("X-Content-Type-Options", "nosniff")
        response.headers.setdefault("Referrer-Policy", "no-referrer")
        response.headers.setdefault("X-Frame-Options", "DENY")
        if request.url.path in ("/", "/index.html"):
            response.headers["Content-Security-Policy"] = (
                "default-src 'self'; script-src 'self'; style-src 'self'; "
                "img-src 'self' data: blob:; connect-src 'self' ws: wss:; "
                "frame-ancestors 'none'; base-uri 'none'; form-action 'none'"
            )
            response.headers["Cache-Control"] = "no-cache"
        return response

    register_static_routes(app)
    register_auth_routes(app)
    register_job_routes(app, job, hub)
    register_cell_routes(app, job, hub)
    register_knowledge_routes(app, job, hub)
    register_decision_routes(app, job, hub)
    register_plan_routes(app, job, hub)
    register_playback_routes(app, job)
    register_live_routes(app, job, hub, users, origins)
    return app
