"""Who is signed in: the bearer token's user."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI

from apprentice.server.access import AnyUser


def register_auth_routes(app: FastAPI) -> None:
    @app.get("/api/me", tags=["read"])
    def me(user: AnyUser) -> dict[str, Any]:
        return user.to_json()
