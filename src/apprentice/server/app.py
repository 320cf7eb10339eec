"""The operator web app: a FastAPI front end over one sequencing job.

The co-workers of the paper teach through a digital-twin GUI. Here every browser
connected to ``/ws`` sees the same live state (scene, pending decision, step
log, metrics); people answer decisions with REST calls that name the decision
they answer, so each decision is taken exactly once: one lock serialises the
session, and an answer to a decision that is no longer pending gets HTTP 409
saying who took it.

Every route except the page, its static files, ``/api/health`` and the OpenAPI
schema needs a bearer token (``users.py``); the WebSocket takes the token as a
``token`` query parameter and checks ``Origin``. Viewers read, operators act,
supervisors also switch the auto-approval policy.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import re
from collections.abc import AsyncIterator, Callable, Sequence
from pathlib import Path
from typing import Annotated, Any
from urllib.parse import urlsplit

from fastapi import FastAPI, HTTPException, Query, Request, WebSocket
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, JSONResponse, Response
from starlette.websockets import WebSocketDisconnect

from apprentice.jobs.serving import ServedJournal
from apprentice.knowledge.kb import KnowledgeBase
from apprentice.primitives.registry import Registry
from apprentice.sequencing.approval import ApprovalPolicy
from apprentice.server import security
from apprentice.server.access import AnyUser, Operator, Supervisor, _sign_in
from apprentice.server.bodies import (
    ChoiceBody,
    ForgetBody,
    PlanBody,
    PolicyBody,
    TargetBody,
    Version,
)
from apprentice.server.hub import Hub, _Client
from apprentice.server.job import Job
from apprentice.server.job_types import ActionError, Snapshot
from apprentice.server.static_files import StaticFiles
from apprentice.server.users import UserStore
from apprentice.site.model import Site
from apprentice.twin.base import Twin

log = logging.getLogger("apprentice.server")

STATIC = Path(__file__).with_name("static")


def _default_origin_ok(origin: str, host: str | None) -> bool:
    return bool(host) and urlsplit(origin).netloc.lower() == (host or "").lower()


class RedactTokens(logging.Filter):
    """Keep WebSocket tokens (``/ws?token=...``) out of the server's logs."""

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
) -> FastAPI:
    """The operator app for ``sites`` (run one after another) on ``kb``.

    ``allowed_origins`` lists the origins a WebSocket may come from (e.g.
    ``http://127.0.0.1:8000``); None allows only the server's own origin (the
    Origin's host:port must equal the Host header).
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

    def _json(snapshot: Snapshot) -> Response:
        return Response(snapshot.text, media_type="application/json")

    async def _run(fn: Callable[[], Snapshot]) -> Response:
        try:
            snapshot = await run_in_threadpool(fn)
        except ActionError as error:
            if error.snapshot is not None:
                hub.publish(error.snapshot)
            return JSONResponse(error.body(), status_code=error.status)
        hub.publish(snapshot)
        return _json(snapshot)

    # -- the page ---------------------------------------------------------------
    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC / "index.html", media_type="text/html")

    static_files = StaticFiles(STATIC)

    @app.get("/static/{path:path}", include_in_schema=False)
    def static(path: str, request: Request) -> Response:
        return static_files.response(request, path)

    @app.get("/api/health", tags=["meta"])
    def health() -> dict[str, Any]:
        return {"ok": True}

    # -- reading --------------------------------------------------------------------
    @app.get("/api/me", tags=["read"])
    def me(user: AnyUser) -> dict[str, Any]:
        return user.to_json()

    @app.get("/api/state", tags=["read"], summary="Everything a screen shows")
    def state(user: AnyUser) -> Response:
        return _json(job.snapshot())

    @app.get("/api/site", tags=["read"], summary="Static geometry of a site (design poses)")
    def site(user: AnyUser, index: int | None = None) -> Any:
        try:
            return job.site_json(index)
        except ActionError as error:
            return JSONResponse(error.body(), status_code=error.status)

    @app.get(
        "/api/cell",
        tags=["read"],
        summary="The MuJoCo cell model (bodies, geoms, joints per device) and joint angles",
    )
    async def cell(user: AnyUser) -> Response:
        try:
            data = await run_in_threadpool(job.cell_json)
        except ActionError as error:
            return JSONResponse(error.body(), status_code=error.status)
        hub.publish(await run_in_threadpool(job.refresh))
        return JSONResponse(data)

    @app.get("/api/log", tags=["read"], summary="Step log lines after a step number")
    def step_log(
        user: AnyUser, after: int = 0, limit: Annotated[int, Query(ge=1, le=5000)] = 500
    ) -> dict[str, Any]:
        return job.log_json(after, limit)

    @app.get("/api/metrics", tags=["read"], summary="Counts and Eq. 4-7 metrics")
    def metrics(user: AnyUser) -> dict[str, Any]:
        return job.metrics_json()

    @app.get("/api/knowledge", tags=["read"], summary="The knowledge browser")
    def knowledge(
        user: AnyUser,
        session: str | None = None,
        q: str | None = None,
        limit: Annotated[int, Query(ge=1, le=2000)] = 200,
        offset: Annotated[int, Query(ge=0)] = 0,
    ) -> dict[str, Any]:
        return job.knowledge_json(session, q, limit, offset)

    # -- acting -----------------------------------------------------------------------
    @app.post(
        "/api/decisions/{decision}/approve",
        tags=["act"],
        summary="Approve the proposal or plan, or confirm the suggested target",
    )
    async def approve(decision: int, user: Operator, version: Version = None) -> Response:
        return await _run(lambda: job.act(user, "approve", decision, version=version))

    @app.post(
        "/api/decisions/{decision}/approve-with-plan",
        tags=["act"],
        summary="Approve the proposal and the plan shown with it (one confirmation)",
    )
    async def approve_with_plan(decision: int, user: Operator, version: Version = None) -> Response:
        return await _run(lambda: job.act(user, "approve_with_plan", decision, version=version))

    @app.post(
        "/api/decisions/{decision}/confirm-target",
        tags=["act"],
        summary="Confirm the BIM's suggested target (approve a target decision)",
    )
    async def confirm_target(decision: int, user: Operator, version: Version = None) -> Response:
        return await _run(lambda: job.act(user, "approve", decision, version=version))

    @app.post("/api/decisions/{decision}/reselect-target", tags=["act"])
    async def reselect_target(
        decision: int, body: TargetBody, user: Operator, version: Version = None
    ) -> Response:
        return await _run(
            lambda: job.act(user, "reselect_target", decision, target=body.target, version=version)
        )

    @app.post(
        "/api/decisions/{decision}/reject",
        tags=["act"],
        summary="Reject the proposal and choose another primitive",
    )
    async def reject(
        decision: int, body: ChoiceBody, user: Operator, version: Version = None
    ) -> Response:
        return await _run(
            lambda: job.act(
                user,
                "reject",
                decision,
                choice=body.choice,
                parameters=body.parameters,
                version=version,
            )
        )

    @app.post(
        "/api/decisions/{decision}/demonstrate",
        tags=["act"],
        summary="Choose a primitive (a demonstration, or the proposal itself)",
    )
    async def demonstrate(
        decision: int, body: ChoiceBody, user: Operator, version: Version = None
    ) -> Response:
        return await _run(
            lambda: job.act(
                user,
                "demonstrate",
                decision,
                choice=body.choice,
                parameters=body.parameters,
                version=version,
            )
        )

    @app.post("/api/decisions/{decision}/another-plan", tags=["act"])
    async def another_plan(decision: int, user: Operator, version: Version = None) -> Response:
        return await _run(lambda: job.act(user, "another_plan", decision, version=version))

    @app.post(
        "/api/decisions/{decision}/use-plan",
        tags=["act"],
        summary="Go back to a plan shown before for this choice (it is offered again)",
    )
    async def use_plan(
        decision: int, body: PlanBody, user: Operator, version: Version = None
    ) -> Response:
        return await _run(
            lambda: job.act(
                user, "use_plan", decision, version=version, alternative=body.alternative
            )
        )

    @app.post(
        "/api/decisions/{decision}/cancel",
        tags=["act"],
        summary="Cancel the chosen primitive before it executes",
    )
    async def cancel(decision: int, user: Operator, version: Version = None) -> Response:
        return await _run(lambda: job.act(user, "cancel", decision, version=version))

    @app.post("/api/pause", tags=["act"], summary="Pause: no approvals until a supervisor resumes")
    async def pause(user: Operator) -> Response:
        return await _run(lambda: job.set_halt(user, "paused"))

    @app.post(
        "/api/stop",
        tags=["act"],
        summary="Stop: no approvals, the twin told to stop, until a supervisor resumes",
    )
    async def stop(user: Operator) -> Response:
        return await _run(lambda: job.set_halt(user, "stopped"))

    @app.post("/api/resume", tags=["act"], summary="Resume after a pause or stop (supervisors)")
    async def resume(user: Supervisor) -> Response:
        return await _run(lambda: job.set_halt(user, "running"))

    @app.post(
        "/api/knowledge/forget",
        tags=["act"],
        summary="Forget one mapping or one co-worker's teaching under a key (supervisors)",
    )
    async def forget(body: ForgetBody, user: Supervisor) -> Response:
        def run() -> Snapshot:
            removed, snapshot = job.forget(
                user, body.session, body.sda, body.primitive, body.coworker
            )
            forgotten[0] = removed
            return snapshot

        forgotten = [0]
        response = await _run(run)
        if response.status_code == 200:
            return JSONResponse({"removed": forgotten[0], "keys": job.kb.size()})
        return response

    @app.put("/api/policy", tags=["act"], summary="Switch auto-approval (supervisors)")
    async def policy(body: PolicyBody, user: Supervisor) -> Response:
        return await _run(
            lambda: job.set_policy(
                user,
                body.mode,
                include_irreversible=body.include_irreversible,
                min_count=body.min_count,
            )
        )

    # -- live state ---------------------------------------------------------------------
    @app.websocket("/ws")
    async def live(websocket: WebSocket, token: str | None = None) -> None:
        origin = websocket.headers.get("origin")
        if origin is not None:
            allowed = (
                _default_origin_ok(origin, websocket.headers.get("host"))
                if origins is None
                else origin.rstrip("/").lower() in origins
            )
            if not allowed:
                log.warning("websocket refused: origin %s not allowed", origin)
                await websocket.close(code=1008, reason="origin not allowed")
                return
        try:
            user = await run_in_threadpool(_sign_in, app, token, websocket)
        except HTTPException:  # rate limited
            await websocket.close(code=1013, reason="too many failed sign-ins")
            return
        if user is None:
            log.warning("websocket refused: %s token", "missing" if not token else "invalid")
            await websocket.close(code=1008, reason="missing or invalid token")
            return
        await websocket.accept()
        removed = asyncio.create_task(security.close_when_removed(websocket, users, token))
        client = _Client(websocket, user)
        await websocket.send_text(json.dumps({"type": "hello", "user": user.to_json()}))
        hub.clients.add(client)
        client.offer(await run_in_threadpool(job.snapshot))
        pump = asyncio.create_task(client.pump())
        try:
            while True:
                message = await websocket.receive_text()
                if message == "ping":
                    await websocket.send_text('{"type":"pong"}')
        except WebSocketDisconnect:
            pass
        finally:
            hub.clients.discard(client)
            removed.cancel()
            pump.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await pump

    return app
