"""The job as a whole: its state, step log and metrics; pause, stop and resume; the
auto-approval policy."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import FastAPI, Query
from fastapi.responses import Response

from apprentice.server.access import AnyUser, Operator, Supervisor
from apprentice.server.bodies import PolicyBody
from apprentice.server.hub import Hub
from apprentice.server.job import Job
from apprentice.server.routes.common import run_action, snapshot_response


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
        return await run_action(hub, lambda: job.set_halt(user, "paused"))

    @app.post(
        "/api/stop",
        tags=["act"],
        summary="Stop: no approvals, the twin told to stop, until a supervisor resumes",
    )
    async def stop(user: Operator) -> Response:
        return await run_action(hub, lambda: job.set_halt(user, "stopped"))

    @app.post("/api/resume", tags=["act"], summary="Resume after a pause or stop (supervisors)")
    async def resume(user: Supervisor) -> Response:
        return await run_action(hub, lambda: job.set_halt(user, "running"))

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
