"""Authentication dependencies of the operator app's routes.

A bearer token names the user (``users.py``); viewers read, operators act,
supervisors also resume the job, forget teaching and switch the approval policy.
Refusals of a signed-in user are logged and noted in the job's activity list.
"""

from __future__ import annotations

import logging
from typing import Annotated

from fastapi import Depends, FastAPI, HTTPException, Request, WebSocket
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from apprentice.server import security
from apprentice.server.job import Job
from apprentice.server.users import User

log = logging.getLogger("apprentice.server")

_bearer = HTTPBearer(auto_error=False, description="a token from `apprentice users add`")


async def current_user(
    request: Request,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> User:
    """Any signed-in user (viewers included)."""
    if credentials is None:
        raise HTTPException(
            401,
            "missing token (Authorization: Bearer <token>)",
            headers={"WWW-Authenticate": "Bearer"},
        )
    user = await _sign_in(request.app, credentials.credentials, request)
    if user is None:
        raise HTTPException(401, "invalid token", headers={"WWW-Authenticate": "Bearer"})
    return user


async def _sign_in(app: FastAPI, token: str | None, request: Request | WebSocket) -> User | None:
    """The token's user (or None); 429 with Retry-After for a wrong token while sign-ins
    from there are rate-limited. The address is the TCP peer's (uvicorn replaces it by
    ``X-Forwarded-For``'s only for the proxies of ``--forwarded-allow-ips``)."""
    address = request.client.host if request.client is not None else "?"
    try:
        return await security.sign_in(app.state.users, app.state.sign_in_limiter, token, address)
    except security.SignInRefused as refused:
        log.warning("sign-in refused from %s: rate limited", address)
        raise HTTPException(
            429, refused.reason, headers={"Retry-After": str(refused.retry_after)}
        ) from None


AnyUser = Annotated[User, Depends(current_user)]


def require_operator(request: Request, user: AnyUser) -> User:
    """An operator or supervisor: viewers get 403 (logged with their name)."""
    if not user.can("operator"):
        log.warning(
            "%s (%s) refused: %s %s needs an operator",
            user.name,
            user.role,
            request.method,
            request.url.path,
        )
        detail = f"{user.name} is a {user.role}: viewers cannot act"
        job: Job = request.app.state.job
        job.refused(user, request.url.path.rsplit("/", 1)[-1], 403, detail)
        raise HTTPException(403, detail)
    return user


def require_supervisor(request: Request, user: AnyUser) -> User:
    if not user.can("supervisor"):
        log.warning(
            "%s (%s) refused: switching the approval policy needs a supervisor",
            user.name,
            user.role,
        )
        detail = f"{user.name} is a {user.role}: only a supervisor switches the approval policy"
        job: Job = request.app.state.job
        job.refused(user, "policy", 403, detail)
        raise HTTPException(403, detail)
    return user


Operator = Annotated[User, Depends(require_operator)]
Supervisor = Annotated[User, Depends(require_supervisor)]
