"""The WebSocket hub: every connected page is offered each new state snapshot and
sent the newest one (older ones are skipped)."""

from __future__ import annotations

import asyncio

from fastapi import WebSocket

from apprentice.server.job_types import Snapshot
from apprentice.server.users import User


class _Client:
    """One WebSocket; it is always sent the newest state (older ones are skipped)."""

    def __init__(self, websocket: WebSocket, user: User) -> None:
        self.websocket = websocket
        self.user = user
        self.latest: Snapshot | None = None
        self.sent = -1
        self.wake = asyncio.Event()

    def offer(self, snapshot: Snapshot) -> None:
        if self.latest is None or snapshot.version > self.latest.version:
            self.latest = snapshot
            self.wake.set()

    async def pump(self) -> None:
        while True:
            await self.wake.wait()
            self.wake.clear()
            snapshot = self.latest
            if snapshot is not None and snapshot.version > self.sent:
                self.sent = snapshot.version
                await self.websocket.send_text(snapshot.text)


class Hub:
    def __init__(self) -> None:
        self.clients: set[_Client] = set()

    def publish(self, snapshot: Snapshot) -> None:
        for client in list(self.clients):
            client.offer(snapshot)
