"""Playback of what the robot did: the recorded decisions, executed motions and joint
states, as JSON for the page's timeline and as an MCAP file (Foxglove opens it)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import FastAPI, Query
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, Response

from apprentice.server.access import AnyUser
from apprentice.server.job import Job


def register_playback_routes(app: FastAPI, job: Job) -> None:
    @app.get("/api/playback", tags=["read"], summary="Recorded decisions, motions, joint states")
    def playback(
        user: AnyUser,
        after: Annotated[int, Query(ge=0)] = 0,
        limit: Annotated[int, Query(ge=1, le=20000)] = 5000,
    ) -> dict[str, Any]:
        return job.recording.to_json(after, limit)

    @app.get(
        "/api/playback.mcap",
        tags=["read"],
        summary="The recording as an MCAP file (JSON messages, one topic per kind)",
    )
    async def playback_mcap(user: AnyUser) -> Response:
        try:
            data = await run_in_threadpool(job.recording.mcap_bytes)
        except ImportError as error:
            detail = f"MCAP needs the mcap package ({error}): pip install 'apprentice[playback]'"
            return JSONResponse({"detail": detail}, status_code=503)
        return Response(
            data,
            media_type="application/octet-stream",
            headers={"Content-Disposition": 'attachment; filename="apprentice-job.mcap"'},
        )
