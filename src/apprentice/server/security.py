"""Hardening of the operator app: sign-in rate limits, body caps, removed users.

* **Failed sign-ins are rate-limited without locking a valid user out**: failures
  are counted per (user id, client address) (the ``<id>`` of a token
  ``ap_<id>_<secret>``) and per address; past a limit a wrong token gets HTTP 429
  with ``Retry-After`` (the WebSocket closes with 1013 "try again later"), and the
  tokens from there are checked one at a time (so guessing burns at most one scrypt
  at a time), but a token that verifies is always served. The address is the TCP
  peer's, or ``X-Forwarded-For``'s only from ``serve --forwarded-allow-ips``.
* **Unknown ids cost the same time as known ones**: ``UserStore.authenticate`` runs
  scrypt against a dummy salt and compares with a dummy hash (constant time) when
  the id is unknown, so response times do not tell which ids exist.
* **Request bodies are capped before authentication** (:class:`BodyLimit`, an ASGI
  middleware): a declared ``Content-Length`` over the cap, or a streamed body that
  grows past it, is answered 413 before any route or dependency runs.
* **A removed user's open WebSocket is closed at once**
  (:func:`close_when_removed`): every connection re-checks its token a few times a
  second (a cached HMAC lookup; the users file is re-read when it changes), and
  closes with 1008 "user removed" when the token no longer signs anyone in.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import re
import threading
import time
import weakref
from collections import deque
from collections.abc import Awaitable, Callable, MutableMapping
from dataclasses import dataclass
from typing import Any

from apprentice.server.users import User, UserStore

__all__ = [
    "MAX_BODY_BYTES",
    "BodyLimit",
    "SignInLimiter",
    "SignInRefused",
    "close_when_removed",
    "sign_in",
    "token_id",
]

#: The app's request bodies are a few hundred bytes of JSON (a choice, a target).
MAX_BODY_BYTES = 64 * 1024
#: How often an open WebSocket re-checks that its user still exists (seconds).
RECHECK_SECONDS = 0.2


_TOKEN_ID = re.compile(r"ap_([0-9a-f]{16})_")


def token_id(token: str | None) -> str | None:
    """The user-id part of ``ap_<id>_<secret>``, or None for anything else."""
    if not token or len(token) > 256:
        return None
    match = _TOKEN_ID.match(token)
    return match.group(1) if match else None


@dataclass(frozen=True)
class SignInRefused(Exception):
    """A failed sign-in while its (user id, address) or its address is rate-limited."""

    retry_after: int
    reason: str


#: The token id failures of tokens without one (``nope``) are counted under.
NO_ID = "-"


class SignInLimiter:
    """Sliding-window counts of failed sign-ins per (user id, address) and per address.

    A limit never refuses a token that verifies: while ``(id, address)`` has more than
    ``per_key`` failures, or ``address`` more than ``per_address`` (made-up ids), within
    ``window`` seconds, tokens from there are still checked, but one at a time (the
    *slow lane*, so guessing cannot burn more than one scrypt's worth of CPU), and a
    wrong one is answered 429 with ``Retry-After``. A right one is served at once
    (a token verified before: an HMAC lookup, no scrypt), so junk from an operators'
    tablet gateway never locks a supervisor out of Stop.

    ``clock`` is injectable (tests); thread-safe.
    """

    def __init__(
        self,
        *,
        per_key: int = 20,
        per_address: int = 60,
        window: float = 60.0,
        scrypt_slots: int = 4,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if per_key < 1 or per_address < 1 or window <= 0 or scrypt_slots < 1:
            raise ValueError("limits and slots must be >= 1 and the window > 0 s")
        self.per_key = per_key
        self.per_address = per_address
        self.window = window
        self.scrypt_slots = scrypt_slots
        self.clock = clock
        self._failures: dict[tuple[str, str], deque[float]] = {}
        self._lock = threading.Lock()
        self._lanes: weakref.WeakKeyDictionary[
            asyncio.AbstractEventLoop, tuple[asyncio.Lock, asyncio.Semaphore]
        ] = weakref.WeakKeyDictionary()

    def _recent(self, key: tuple[str, str], now: float) -> deque[float]:
        times = self._failures.get(key)
        if times is None:
            return deque()
        while times and times[0] <= now - self.window:
            times.popleft()
        if not times:
            del self._failures[key]
        return times

    def _keys(self, user_id: str | None, address: str) -> tuple[tuple[str, str], ...]:
        return ((user_id or NO_ID, address), ("*", address))

    def wait(self, user_id: str | None, address: str) -> int:
        """Seconds until (``user_id``, ``address``) and ``address`` are below their
        limits; 0 when they are (the token is checked in the normal lane)."""
        now = self.clock()
        with self._lock:
            waits: list[float] = []
            limits = (self.per_key, self.per_address)
            for key, limit in zip(self._keys(user_id, address), limits, strict=True):
                times = self._recent(key, now)
                if len(times) >= limit:
                    waits.append(times[len(times) - limit] + self.window - now)
            return max(1, math.ceil(max(waits))) if waits else 0

    def failed(self, user_id: str | None, address: str) -> None:
        now = self.clock()
        with self._lock:
            for key in self._keys(user_id, address):
                self._failures.setdefault(key, deque()).append(now)
            if len(self._failures) > 100_000:  # many addresses: forget the stalest
                for stale in list(self._failures)[:50_000]:
                    del self._failures[stale]

    def succeeded(self, user_id: str | None, address: str) -> None:
        """A correct token clears its (id, address) failures (not the address's)."""
        if user_id is None:
            return
        with self._lock:
            self._failures.pop((user_id, address), None)

    def lanes(self) -> tuple[asyncio.Lock, asyncio.Semaphore]:
        """The running loop's slow lane (one check at a time) and scrypt slots."""
        loop = asyncio.get_running_loop()
        with self._lock:
            lanes = self._lanes.get(loop)
            if lanes is None:
                lanes = self._lanes[loop] = (asyncio.Lock(), asyncio.Semaphore(self.scrypt_slots))
            return lanes


async def sign_in(
    users: UserStore, limiter: SignInLimiter, token: str | None, address: str
) -> User | None:
    """The token's user, or None; raises :class:`SignInRefused` for a wrong token while
    its (id, address) or address is rate-limited. A token that verifies is served."""
    from starlette.concurrency import run_in_threadpool

    known = users.cached(token)
    if known is not None:
        return known  # verified before: no scrypt, no limit, no waiting for a slot
    user_id = token_id(token)
    wait = limiter.wait(user_id, address)
    slow, slots = limiter.lanes()
    if wait:
        async with slow:  # limited: checked one at a time, never refused unchecked
            user = await run_in_threadpool(users.authenticate, token)
    else:
        async with slots:  # scrypt in a few threads: the pool stays free for the routes
            user = await run_in_threadpool(users.authenticate, token)
    if user is None:
        limiter.failed(user_id, address)
        if wait:
            raise SignInRefused(wait, "too many failed sign-ins; try again later")
        return None
    limiter.succeeded(user_id, address)
    return user


# -- request bodies --------------------------------------------------------------
Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]


class BodyLimit:
    """ASGI middleware: bodies over ``max_bytes`` get 413 before the app sees them.

    The body is read (at most ``max_bytes + 1`` bytes) before the app is called and
    then handed to it unchanged, so no route or authentication runs for a body that
    is too large, declared or streamed.
    """

    def __init__(self, app: ASGIApp, max_bytes: int = MAX_BODY_BYTES) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def _too_large(self, send: Send) -> None:
        body = b'{"detail":"request body too large (at most %d bytes)"}' % self.max_bytes
        await send(
            {
                "type": "http.response.start",
                "status": 413,
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(body)).encode()),
                    (b"connection", b"close"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body})

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = self.max_bytes + 1
                if declared > self.max_bytes:
                    await self._too_large(send)
                    return
        messages: list[Message] = []
        size = 0
        while True:
            message = await receive()
            messages.append(message)
            if message["type"] != "http.request":
                break
            size += len(message.get("body", b""))
            if size > self.max_bytes:
                await self._too_large(send)
                return
            if not message.get("more_body", False):
                break

        async def replay() -> Message:
            if messages:
                return messages.pop(0)
            return await receive()

        await self.app(scope, replay, send)


# -- removed users ---------------------------------------------------------------
async def close_when_removed(
    websocket: Any, users: UserStore, token: str | None, interval: float = RECHECK_SECONDS
) -> None:
    """Close ``websocket`` (1008 "user removed") as soon as ``token`` stops signing in."""
    from starlette.concurrency import run_in_threadpool

    while True:
        await asyncio.sleep(interval)
        user = await run_in_threadpool(users.authenticate, token)
        if user is None:
            with contextlib.suppress(Exception):  # the socket may be gone already
                await websocket.close(code=1008, reason="user removed")
            return
