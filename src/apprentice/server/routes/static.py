"""The page, its static files and the health check: the routes that need no token."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.responses import FileResponse, Response

from apprentice.server.static_files import StaticFiles

STATIC = Path(__file__).parents[1] / "static"


def register_static_routes(app: FastAPI) -> None:
    # -- the page ---------------------------------------------------------------
    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC / "index.html", media_type="text/html")

    static_files = app.state.static_files = StaticFiles(STATIC)

    @app.get("/static/{path:path}", include_in_schema=False)
    def static(path: str, request: Request) -> Response:
        return static_files.response(request, path)

    @app.get("/api/health", tags=["meta"])
    def health() -> dict[str, Any]:
        return {"ok": True}
