"""Undo a refused run: the knowledge base and the log exactly as they were before it.

Some bad input can only be found while running (a teacher that runs out of steps on
a scene nobody could foresee from the files). The run is then refused with exit 2,
and the files it wrote must be as before: :func:`restore_on_refusal` keeps the KB's
bytes (and the log's length) when the run starts and puts them back if the run
raises :class:`~apprentice.errors.InputError`; a KB or log the run created is
removed. This is the in-process half of rollback; a job journal (``--journal``)
covers a process that is killed.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

from apprentice.errors import InputError
from apprentice.errors.secrets import is_url

__all__ = ["restore_on_refusal"]

_SQLITE_SIDE_FILES = ("-wal", "-shm", "-journal")


def _side(path: Path, suffix: str) -> Path:
    return path.with_name(path.name + suffix)


@contextlib.contextmanager
def restore_on_refusal(kb: str | None, log: str | None = None) -> Iterator[None]:
    """Run the body; if it raises InputError, restore ``kb`` and ``log`` byte for byte.

    The caller closes the KB before leaving the body (``finally``), so that SQLite's
    side files are folded back before the bytes are restored.
    """
    kb_path = Path(kb) if kb is not None and kb != ":memory:" and not is_url(kb) else None
    saved: dict[Path, bytes | None] = {}
    if kb_path is not None:
        for path in (kb_path, *(_side(kb_path, s) for s in _SQLITE_SIDE_FILES)):
            saved[path] = path.read_bytes() if path.is_file() else None
    log_path = Path(log) if log else None
    log_size = log_path.stat().st_size if log_path is not None and log_path.is_file() else None
    try:
        yield
    except InputError:
        for path, content in saved.items():
            if content is None:
                path.unlink(missing_ok=True)
            else:
                path.write_bytes(content)
        if log_path is not None:
            if log_size is None:
                log_path.unlink(missing_ok=True)
            elif log_path.is_file():
                with log_path.open("r+b") as handle:
                    handle.truncate(log_size)
        raise
