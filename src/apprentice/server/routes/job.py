"""The job as a whole: its state, step log and metrics; pause, stop and resume; the
auto-approval policy."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Annotated, Any

from fastapi import FastAPI, Query
from fastapi.responses import JSONResponse, Response

from apprentice.server.access import AnyUser, Operator, Supervisor
from apprentice.server.bodies import PolicyBody, Version
from apprentice.server.hub import Hub
from apprentice.server.job import Job
from apprentice.server.job_types import ActionError, Snapshot
from apprentice.server.routes.common import run_action, snapshot_response

#: Pause and Stop run in threads of their own: a flood of requests (sign-ins, reads)
#: holding every thread of the shared pool never keeps them waiting.
HALT_THREADS = ThreadPoolExecutor(max_workers=2, thread_name_prefix="apprentice-halt")


async def run_halt(hub: Hub, fn: Callable[[], Snapshot]) -> Response:
    try:
        snapshot = await asyncio.get_running_loop().run_in_executor(HALT_THREADS, fn)
    except ActionError as error:
        return JSONResponse(error.body(), status_code=error.status)
    hub.publish(snapshot)
    return snapshot_response(snapshot)


def register_job_routes(app: FastAPI, job: Job, hub: Hub) -> None:
    @app.get("/api/state", tags=["read"], summary="Everything a screen shows")
    def state(user: AnyUser) -> Response:
        return snapshot_response(job.snapshot())

    @app.get("/api/log", tags=["read"], summary="Step log lines after a step number")
    def step_log(
        user: AnyUser, after: int = 0, limit: Annotated[int, Query(ge=1, le=5000)] = 500
    ) -> dict[str, Any]:
        return job.log_json(after, limit)

    @app.get("/api/metrics", tags=["read"], summary="Counts and Eq. 4-7 metrics")
    def metrics(user: AnyUser) -> dict[str, Any]:
        return job.metrics_json()

    @app.post("/api/pause", tags=["act"], summary="Pause: no approvals until a supervisor resumes")
    async def pause(user: Operator) -> Response:
        return await run_halt(hub, lambda: job.set_halt(user, "paused"))

    @app.post(
        "/api/stop",
        tags=["act"],
        summary="Stop: no approvals, the twin told to stop, until a supervisor resumes",
    )
    async def stop(user: Operator) -> Response:
        return await run_halt(hub, lambda: job.set_halt(user, "stopped"))

    @app.post("/api/resume", tags=["act"], summary="Resume after a pause or stop (supervisors)")
    async def resume(user: Supervisor, version: Version) -> Response:
        return await run_action(hub, lambda: job.set_halt(user, "running", version=version))

    @app.put("/api/policy", tags=["act"], summary="Switch auto-approval (supervisors)")
    async def policy(body: PolicyBody, user: Supervisor) -> Response:
        return await run_action(
            hub,
            lambda: job.set_policy(
                user,
                body.mode,
                include_irreversible=body.include_irreversible,
                min_count=body.min_count,
            ),
        )
