"""The site's static geometry and the MuJoCo cell model (with its joint angles)."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, Response

from apprentice.server.access import AnyUser
from apprentice.server.hub import Hub
from apprentice.server.job import Job
from apprentice.server.job_types import ActionError


def register_cell_routes(app: FastAPI, job: Job, hub: Hub) -> None:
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
