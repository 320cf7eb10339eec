"""The operator app's users: names, roles and hashed tokens in a JSON file.

``apprentice users add NAME --role operator`` prints a token once; the file keeps
only a random salt and the scrypt hash of the token's secret part. A token reads
``ap_<id>_<secret>``: the id finds the user, the secret is verified against the hash
(constant-time compare). Verified tokens are cached in memory under an HMAC of the
token with a per-process key, so only the first request of a token pays for scrypt.

Roles: ``viewer`` reads, ``operator`` also takes decisions, ``supervisor`` also
switches the auto-approval policy.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import hmac
import json
import os
import re
import secrets
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from apprentice.errors import InputError

Role = Literal["viewer", "operator", "supervisor"]
ROLES: tuple[str, ...] = ("viewer", "operator", "supervisor")
_RANK = {"viewer": 0, "operator": 1, "supervisor": 2}
FILE_FORMAT = "apprentice-users"
FILE_VERSION = 1
#: scrypt cost (RFC 7914 interactive parameters: ~16 MiB, tens of milliseconds).
SCRYPT_N, SCRYPT_R, SCRYPT_P = 2**14, 8, 1
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.@\-]{0,63}$")
_TOKEN = re.compile(r"^ap_([0-9a-f]{16})_([A-Za-z0-9_\-]{20,100})$")


_DUMMY_SALT = secrets.token_bytes(16)
_DUMMY: list[bytes] = []


def _dummy_hash() -> bytes:
    """The hash unknown ids are compared against (computed once, on first use)."""
    if not _DUMMY:
        _DUMMY.append(_hash(secrets.token_urlsafe(32), _DUMMY_SALT))
    return _DUMMY[0]


def _hash(secret: str, salt: bytes) -> bytes:
    return hashlib.scrypt(
        secret.encode(),
        salt=salt,
        n=SCRYPT_N,
        r=SCRYPT_R,
        p=SCRYPT_P,
        maxmem=64 * 1024 * 1024,
        dklen=32,
    )


@dataclass(frozen=True, slots=True)
class User:
    name: str
    role: Role

    def can(self, role: str) -> bool:
        """True when this user's role is ``role`` or above it."""
        return _RANK[self.role] >= _RANK[role]

    def to_json(self) -> dict[str, str]:
        return {"name": self.name, "role": self.role}


@dataclass(frozen=True, slots=True)
class _Record:
    id: str
    name: str
    role: Role
    salt: str
    hash: str
    created: str


def _check_role(role: str) -> Role:
    if role not in ROLES:
        raise InputError(f"unknown role {role!r}", field="role", valid=ROLES)
    return role  # type: ignore[return-value]


class UserStore:
    """Users in a JSON file (or in memory when ``path`` is None).

    The file is re-read when it changes on disk, so ``apprentice users add`` and
    ``remove`` take effect in a running server without a restart.
    """

    def __init__(self, path: str | Path | None = None) -> None:
        self.path = Path(path) if path is not None else None
        self._records: dict[str, _Record] = {}
        self._stamp: tuple[int, int] | None = None
        self._cache: dict[bytes, User] = {}
        self._cache_key = secrets.token_bytes(32)
        self._lock = threading.Lock()
        self._load()

    # -- persistence ------------------------------------------------------
    def _file_stamp(self) -> tuple[int, int] | None:
        if self.path is None:
            return None
        try:
            st = self.path.stat()
        except FileNotFoundError:
            return None
        return (st.st_mtime_ns, st.st_size)

    def _load(self) -> None:
        self._records = {}
        self._cache.clear()
        self._stamp = self._file_stamp()
        if self.path is None or self._stamp is None:
            return
        file = str(self.path)
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise InputError(f"cannot read users file ({exc})", file=file) from None
        if not isinstance(data, dict) or data.get("format") != FILE_FORMAT:
            raise InputError(
                f"not an apprentice users file (format {FILE_FORMAT!r})", file=file, field="format"
            )
        users = data.get("users")
        if not isinstance(users, list):
            raise InputError("expected a list", file=file, field="users")
        for i, item in enumerate(users):
            try:
                record = _Record(
                    str(item["id"]),
                    str(item["name"]),
                    _check_role(str(item["role"])),
                    str(item["salt"]),
                    str(item["hash"]),
                    str(item.get("created", "")),
                )
            except (KeyError, TypeError, InputError) as exc:
                raise InputError(
                    f"bad user entry ({exc})", file=file, component=f"users[{i}]"
                ) from None
            self._records[record.id] = record

    def _refresh(self) -> None:
        if self.path is not None and self._file_stamp() != self._stamp:
            self._load()

    def _save(self) -> None:
        if self.path is None:
            self._cache.clear()
            return
        data = {
            "format": FILE_FORMAT,
            "version": FILE_VERSION,
            "kdf": {"name": "scrypt", "n": SCRYPT_N, "r": SCRYPT_R, "p": SCRYPT_P},
            "users": [
                {
                    "id": r.id,
                    "name": r.name,
                    "role": r.role,
                    "salt": r.salt,
                    "hash": r.hash,
                    "created": r.created,
                }
                for r in self._records.values()
            ],
        }
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".users-", dir=str(self.path.parent))
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as handle:
                json.dump(data, handle, indent=2)
                handle.write("\n")
            os.chmod(tmp, 0o600)
            os.replace(tmp, self.path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        self._stamp = self._file_stamp()
        self._cache.clear()

    # -- administration ---------------------------------------------------
    def add(self, name: str, role: str) -> str:
        """Add a user; returns the token (shown once, never stored)."""
        if not _NAME.match(name):
            raise InputError(f"invalid user name {name!r} (letters, digits, _ . @ -)", field="name")
        checked = _check_role(role)
        with self._lock:
            self._refresh()
            if any(r.name == name for r in self._records.values()):
                raise InputError(f"user {name!r} exists (remove it first)", field="name")
            user_id = secrets.token_hex(8)
            secret = secrets.token_urlsafe(32)
            salt = secrets.token_bytes(16)
            self._records[user_id] = _Record(
                user_id,
                name,
                checked,
                salt.hex(),
                _hash(secret, salt).hex(),
                _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            )
            self._save()
        return f"ap_{user_id}_{secret}"

    def remove(self, name: str) -> bool:
        with self._lock:
            self._refresh()
            ids = [k for k, r in self._records.items() if r.name == name]
            for k in ids:
                del self._records[k]
            if ids:
                self._save()
        return bool(ids)

    def users(self) -> list[dict[str, Any]]:
        with self._lock:
            self._refresh()
            return [
                {"name": r.name, "role": r.role, "created": r.created}
                for r in self._records.values()
            ]

    # -- authentication ---------------------------------------------------
    def cached(self, token: str | None) -> User | None:
        """The user of a token verified before (an HMAC lookup, no scrypt), or None."""
        if not token or _TOKEN.match(token) is None:
            return None
        digest = hmac.new(self._cache_key, token.encode(), hashlib.sha256).digest()
        with self._lock:
            self._refresh()
            return self._cache.get(digest)

    def authenticate(self, token: str | None) -> User | None:
        """The user a token belongs to, or None."""
        if not token:
            return None
        match = _TOKEN.match(token)
        if match is None:
            return None
        digest = hmac.new(self._cache_key, token.encode(), hashlib.sha256).digest()
        with self._lock:
            self._refresh()
            cached = self._cache.get(digest)
            if cached is not None:
                return cached
            record = self._records.get(match.group(1))
        if record is None:
            # An unknown id costs a scrypt and a constant-time compare like a known one,
            # so response times do not tell which ids exist.
            hmac.compare_digest(_hash(match.group(2), _DUMMY_SALT), _dummy_hash())
            return None
        expected = bytes.fromhex(record.hash)
        if not hmac.compare_digest(_hash(match.group(2), bytes.fromhex(record.salt)), expected):
            return None
        user = User(record.name, record.role)
        with self._lock:
            if self._records.get(record.id) == record:
                self._cache[digest] = user
        return user
