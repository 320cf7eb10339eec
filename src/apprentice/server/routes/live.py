"""The live state: the ``/ws`` WebSocket that every page is sent each new state
snapshot on (Origin checked).

The token travels in the ``Sec-WebSocket-Protocol`` header, never in the URL (where
console errors and proxy logs would show it): the page offers the subprotocols
``apprentice.v1`` and ``apprentice.token.<token>``, the server accepts with
``apprentice.v1``. A ``?token=`` in the URL is refused (1008)."""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
from urllib.parse import urlsplit

from fastapi import FastAPI, HTTPException, WebSocket
from fastapi.concurrency import run_in_threadpool
from starlette.websockets import WebSocketDisconnect

from apprentice.server import security
from apprentice.server.access import _sign_in
from apprentice.server.hub import Hub, _Client
from apprentice.server.job import Job
from apprentice.server.users import UserStore

log = logging.getLogger("apprentice.server")


#: The subprotocol the server accepts; the token is offered as ``apprentice.token.<token>``.
PROTOCOL = "apprentice.v1"
TOKEN_PROTOCOL = "apprentice.token."
URL_TOKEN_REFUSED = "token in the URL: offer it as subprotocol apprentice.token.<token>"


def token_of(header: str | None) -> str | None:
    """The token offered in ``Sec-WebSocket-Protocol`` (``apprentice.token.<token>``)."""
    for item in (header or "").split(","):
        item = item.strip()
        if item.startswith(TOKEN_PROTOCOL):
            return item[len(TOKEN_PROTOCOL) :] or None
    return None


def _default_origin_ok(origin: str, host: str | None) -> bool:
    return bool(host) and urlsplit(origin).netloc.lower() == (host or "").lower()


def register_live_routes(
    app: FastAPI, job: Job, hub: Hub, users: UserStore, origins: set[str] | None
) -> None:
    # -- live state ---------------------------------------------------------------------
    @app.websocket("/ws")
    async def live(websocket: WebSocket) -> None:
        if "token" in websocket.query_params:
            log.warning("websocket refused: token in the URL")
            await websocket.close(code=1008, reason=URL_TOKEN_REFUSED)
            return
        token = token_of(websocket.headers.get("sec-websocket-protocol"))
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
            user = await _sign_in(app, token, websocket)
        except HTTPException:  # rate limited
            await websocket.close(code=1013, reason="too many failed sign-ins")
            return
        if user is None:
            log.warning("websocket refused: %s token", "missing" if not token else "invalid")
            await websocket.close(code=1008, reason="missing or invalid token")
            return
        await websocket.accept(subprotocol=PROTOCOL)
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
