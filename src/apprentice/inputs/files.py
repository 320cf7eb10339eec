"""Only regular files are read as inputs, and only up to a size: checked before reading.

``/dev/zero``, ``/dev/urandom``, a FIFO or a socket given as a teacher, site, log or
knowledge export would block for ever or fill the memory; a folder would give a
confusing error. :func:`read_input_bytes` looks at the file's type and size first
(``stat``), opens it without blocking, checks the type again on the open descriptor
(the path may have been swapped in between) and reads at most the limit.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from apprentice.errors import InputError

__all__ = ["MAX_INPUT_BYTES", "check_regular_file", "read_input_bytes", "read_input_text"]

#: The largest input file read (a whole house's IFC is a few tens of MB).
MAX_INPUT_BYTES = 512 * 1024 * 1024


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _check(mode: int, size: int, path: Path, what: str, limit: int) -> None:
    if not stat.S_ISREG(mode):
        raise InputError(
            f"{_kind(mode)}, not a {what} file (only regular files are read)", file=str(path)
        )
    if size > limit:
        raise InputError(
            f"{size} bytes: larger than any {what} file ({limit} bytes at most)", file=str(path)
        )


def check_regular_file(path: str | Path, what: str, limit: int = MAX_INPUT_BYTES) -> int:
    """``path`` is a regular file of at most ``limit`` bytes; returns its size."""
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise InputError(
            f"cannot read the {what} file: no such file or directory", file=str(p)
        ) from None
    except OSError as exc:
        raise InputError(
            f"cannot read the {what} file ({exc.strerror or exc})", file=str(p)
        ) from None
    _check(st.st_mode, st.st_size, p, what, limit)
    return st.st_size


def read_input_bytes(path: str | Path, what: str, limit: int = MAX_INPUT_BYTES) -> bytes:
    """The bytes of the regular file ``path`` (InputError for anything else)."""
    p = Path(path)
    check_regular_file(p, what, limit)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise InputError(
            f"cannot read the {what} file ({exc.strerror or exc})", file=str(p)
        ) from None
    with os.fdopen(fd, "rb") as handle:
        st = os.fstat(handle.fileno())
        _check(st.st_mode, st.st_size, p, what, limit)
        data = handle.read(limit + 1)
    if len(data) > limit:
        raise InputError(f"larger than any {what} file ({limit} bytes at most)", file=str(p))
    return data


def read_input_text(path: str | Path, what: str, limit: int = MAX_INPUT_BYTES) -> str:
    """The UTF-8 text of the regular file ``path``."""
    from apprentice.inputs.text import decode_utf8

    return decode_utf8(read_input_bytes(path, what, limit), str(path))
