"""The page's static files, served compressed and cached.

three.js is 2.1 MB; gzip makes it about a quarter of that, and an ETag lets a
browser that has it ask "still the same?" and get an empty 304. The files are
read, hashed and compressed once per process (they do not change while it runs),
and cached once per file: a path is normalised before it is looked up, so
``/static/./app.js`` and ``/static/app.js`` are one entry, not two.
The vendored library is cached for a day; the app's own files are revalidated on
every load (``no-cache`` + ETag), so a new release shows at once.
"""

from __future__ import annotations

import gzip
import hashlib
import mimetypes
import posixpath
import threading
from dataclasses import dataclass
from pathlib import Path

from fastapi import HTTPException, Request
from fastapi.responses import Response

MEDIA_TYPES = {
    ".js": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".html": "text/html; charset=utf-8",
    ".json": "application/json",
    ".png": "image/png",
    ".svg": "image/svg+xml",
}
#: Already compressed or too small to be worth it.
NO_GZIP = {".png", ".jpg", ".jpeg", ".gif", ".webp", ".woff2"}
VENDOR_MAX_AGE = 86400


@dataclass(frozen=True)
class _File:
    body: bytes
    gzipped: bytes | None
    etag: str
    media_type: str
    cache_control: str


class StaticFiles:
    """GET handler for files under ``root`` (no directory listing, no escaping the root)."""

    def __init__(self, root: Path) -> None:
        self.root = root.resolve()
        self._cache: dict[str, _File] = {}
        self._lock = threading.Lock()

    def _load(self, path: str) -> _File:
        # Looked up by the normalised path, cached under the file's resolved path:
        # however a path is spelled (``./x``, ``a/../x``, ``//x``) one file is one entry.
        key = posixpath.normpath("/" + path.replace("\\", "/")).lstrip("/")
        cached = self._cache.get(key)
        if cached is not None:
            return cached
        if "\x00" in path or len(path) > 1024:  # no such file can exist (a NUL: ValueError)
            raise HTTPException(404, "Not Found")
        try:
            file = (self.root / key).resolve()
            found = file.is_relative_to(self.root) and file.is_file()
        except (OSError, ValueError):
            found = False
        if not found:
            raise HTTPException(404, "Not Found")
        key = file.relative_to(self.root).as_posix()
        with self._lock:
            cached = self._cache.get(key)
            if cached is not None:
                return cached
            entry = self._read(file, key)
            self._cache[key] = entry
        return entry

    @staticmethod
    def _read(file: Path, key: str) -> _File:
        body = file.read_bytes()
        suffix = file.suffix.lower()
        media = MEDIA_TYPES.get(suffix) or mimetypes.guess_type(file.name)[0] or "octet-stream"
        gzipped = None
        if suffix not in NO_GZIP and len(body) > 512:
            gzipped = gzip.compress(body, compresslevel=6, mtime=0)
        etag = '"' + hashlib.sha256(body).hexdigest()[:32] + '"'
        vendor = key.startswith("vendor/")
        cache = f"public, max-age={VENDOR_MAX_AGE}" if vendor else "no-cache"
        return _File(body, gzipped, etag, media, cache)

    def response(self, request: Request, path: str) -> Response:
        entry = self._load(path)
        headers = {
            "ETag": entry.etag,
            "Cache-Control": entry.cache_control,
            "Vary": "Accept-Encoding",
        }
        match = request.headers.get("if-none-match", "")
        if entry.etag in {tag.strip() for tag in match.split(",")}:
            return Response(status_code=304, headers=headers)
        accepts = request.headers.get("accept-encoding", "")
        if entry.gzipped is not None and "gzip" in accepts.lower():
            headers["Content-Encoding"] = "gzip"
            return Response(entry.gzipped, media_type=entry.media_type, headers=headers)
        return Response(entry.body, media_type=entry.media_type, headers=headers)
