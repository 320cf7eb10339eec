"""The knowledge browser, and forgetting what the robot was taught (supervisors)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import FastAPI, Query
from fastapi.responses import JSONResponse, Response

from apprentice.server.access import AnyUser, Supervisor
from apprentice.server.bodies import ForgetBody
from apprentice.server.hub import Hub
from apprentice.server.job import Job
from apprentice.server.job_types import Snapshot
from apprentice.server.routes.common import run_action


def register_knowledge_routes(app: FastAPI, job: Job, hub: Hub) -> None:
    @app.get("/api/knowledge", tags=["read"], summary="The knowledge browser")
    def knowledge(
        user: AnyUser,
        session: str | None = None,
        q: str | None = None,
        limit: Annotated[int, Query(ge=1, le=2000)] = 200,
        offset: Annotated[int, Query(ge=0)] = 0,
    ) -> dict[str, Any]:
        return job.knowledge_json(session, q, limit, offset)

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
        response = await run_action(hub, run)
        if response.status_code == 200:
            return JSONResponse({"removed": forgotten[0], "keys": job.kb.size()})
        return response
