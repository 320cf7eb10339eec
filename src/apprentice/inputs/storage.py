"""The real cause of a failed write: disk full, another process, a bad file.

SQLite reports a full disk as ``database or disk is full`` (``SQLITE_FULL``) or as a
``disk I/O error``, another process as ``database is locked``, and a second process
creating the same file at the same moment as a constraint failure; none of these says
the file is bad, so none may be reported as if it were ("not a SQLite knowledge base"
invites deleting a good one). These helpers turn them into one sentence naming the
cause and what to do.
"""

from __future__ import annotations

import errno
import os
import sqlite3
from pathlib import Path
from typing import NoReturn

from apprentice.errors import ApprenticeError

__all__ = [
    "StorageError",
    "cause_of",
    "describe_os_error",
    "fsync_folder",
    "raise_storage_error",
]


class StorageError(ApprenticeError):
    """A write failed for a reason outside the file's content (exit 1: run again)."""


def describe_os_error(exc: OSError) -> str:
    """``strerror`` with its errno name: ``No space left on device (ENOSPC)``."""
    name = errno.errorcode.get(exc.errno or 0, "")
    reason = exc.strerror or str(exc) or type(exc).__name__
    return f"{reason} ({name})" if name else reason


def _disk_full(path: Path) -> bool:
    """Is the file system holding ``path`` (nearly) full?"""
    folder = path if path.is_dir() else path.parent
    try:
        stats = os.statvfs(folder if str(folder) else ".")
    except OSError:
        return False
    return stats.f_bavail * stats.f_frsize < 1 << 20  # under one MiB free


def cause_of(exc: sqlite3.Error, path: str | Path, what: str) -> str | None:
    """One sentence naming why SQLite failed on ``path`` (None: the file's own fault)."""
    text = str(exc).lower()
    p = Path(path)
    if "disk is full" in text or (
        isinstance(exc, sqlite3.OperationalError) and "disk i/o" in text and _disk_full(p)
    ):
        return (
            f"{p}: the disk is full (ENOSPC) while writing {what}; free some space and "
            "run the command again (a journaled job: `apprentice resume JOURNAL` goes on)"
        )
    if "locked" in text or "busy" in text:
        return (
            f"{p}: another process holds {what} ({exc}); wait until it finishes "
            "or stop it, then run the command again"
        )
    if isinstance(exc, sqlite3.IntegrityError) and "unique constraint" in text:
        return (
            f"{p}: another process created or changed {what} at the same moment ({exc}); "
            "the file is not damaged: run the command again"
        )
    if "unable to open" in text or "readonly" in text or "read-only" in text:
        return f"{p}: cannot write {what} ({exc}): check the folder's permissions and space"
    return None


def raise_storage_error(exc: sqlite3.Error, path: str | Path, what: str) -> None:
    """Raise :class:`StorageError` if ``exc`` has a cause outside the file; else return."""
    cause = cause_of(exc, path, what)
    if cause is not None:
        raise StorageError(cause) from None


def storage_error(exc: sqlite3.Error, path: str | Path, what: str) -> NoReturn:
    """Raise :class:`StorageError` naming the cause (or the SQLite message)."""
    raise StorageError(cause_of(exc, path, what) or f"{path}: {what}: {exc}") from None


def fsync_folder(folder: str | Path) -> None:
    """Make a rename in ``folder`` durable (best effort where folders cannot be opened)."""
    try:
        fd = os.open(str(folder) if str(folder) else ".", os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
