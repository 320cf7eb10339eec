"""What the routes that act on the job share: running an action off the event loop,
publishing its snapshot to every page, and answering with it (or with the refusal)."""

from __future__ import annotations

from collections.abc import Callable

from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, Response

from apprentice.server.hub import Hub
from apprentice.server.job_types import ActionError, Snapshot


def snapshot_response(snapshot: Snapshot) -> Response:
    return Response(snapshot.text, media_type="application/json")


async def run_action(hub: Hub, fn: Callable[[], Snapshot]) -> Response:
    try:
        snapshot = await run_in_threadpool(fn)
    except ActionError as error:
        if error.snapshot is not None:
            hub.publish(error.snapshot)
        return JSONResponse(error.body(), status_code=error.status)
    hub.publish(snapshot)
    return snapshot_response(snapshot)
