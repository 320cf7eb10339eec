"""Secrets in knowledge-base locations: never printed, never stored.

A fleet KB is named by a libpq URL (``postgresql://user:password@host/db?...``) or a
keyword string (``host=... password=...``). :func:`redact` hides every password in a
text (any message: errors, reports, warnings); :func:`without_password` removes it
from a location before it is kept anywhere (a job journal), so that the password is
found again where libpq looks for it: ``PGPASSWORD``, ``~/.pgpass`` (``PGPASSFILE``)
or a service file (``PGSERVICE`` / ``?service=NAME``, ``~/.pg_service.conf``).
"""

from __future__ import annotations

import re
from urllib.parse import parse_qsl, urlencode, urlsplit, urlunsplit

__all__ = ["URL_PREFIXES", "is_url", "redact", "without_password"]

URL_PREFIXES = ("postgresql://", "postgres://")

#: user:password@ in a postgresql:// URL (the password runs to the last @ of the authority)
_USERINFO = re.compile(r"(postgres(?:ql)?://[^:/@\s]*):[^\s/?#]*@")
#: password=... in a query string or a keyword/value connection string
_KEYWORD = re.compile(r"(\bpassword\s*=\s*)('(?:[^'\\]|\\.)*'|[^&\s]*)", re.IGNORECASE)


def is_url(location: object) -> bool:
    """Whether a KB location names a fleet database (``postgresql://...``)."""
    return isinstance(location, str) and location.startswith(URL_PREFIXES)


def redact(text: str) -> str:
    """``text`` with every database password replaced by ``***``."""
    if "@" not in text and "password" not in text.lower():
        return text
    return _KEYWORD.sub(r"\1***", _USERINFO.sub(r"\1:***@", text))


def without_password(location: str) -> str:
    """A ``postgresql://`` URL without its password (user:pass@ and ?password=);
    anything else unchanged."""
    if not is_url(location):
        return location
    parts = urlsplit(location)
    netloc = parts.netloc
    if "@" in netloc:
        userinfo, _, hostport = netloc.rpartition("@")
        user = userinfo.split(":", 1)[0]
        netloc = f"{user}@{hostport}" if user else hostport
    query = parts.query
    if query:
        kept = [(k, v) for k, v in parse_qsl(query, keep_blank_values=True) if k != "password"]
        query = urlencode(kept)
    return urlunsplit((parts.scheme, netloc, parts.path, query, parts.fragment))
