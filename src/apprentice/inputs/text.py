"""Reading text input: UTF-8 with a clear message, and short descriptions of parse errors.

Every file apprentice reads (site, teacher, log, knowledge export) is UTF-8. A file
saved as latin-1 or cp1252 is refused naming the line and column of the first byte
that is not UTF-8, not with a UnicodeDecodeError.
"""

from __future__ import annotations

import re

from apprentice.errors import InputError

__all__ = ["decode_utf8", "yaml_problem"]


def decode_utf8(raw: bytes, source: str) -> str:
    """``raw`` as text (a UTF-8 byte-order mark is dropped); InputError if not UTF-8."""
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        start = exc.start
        line = raw.count(b"\n", 0, start) + 1
        column = start - (raw.rfind(b"\n", 0, start) + 1) + 1
        raise InputError(
            f"not UTF-8 text: byte 0x{raw[start]:02x} at line {line}, column {column} "
            "(saved as latin-1 or cp1252? save the file as UTF-8)",
            file=source,
        ) from None


def yaml_problem(exc: BaseException, text: str | None = None) -> str:
    """What went wrong reading YAML or JSON, in one short phrase with the line."""
    if isinstance(exc, RecursionError):
        return "nested too deeply"
    if isinstance(exc, ValueError) and "digits" in str(exc):
        found = re.search(r"[0-9]{4000,}", text) if text is not None else None
        if found is None:
            return "an integer with too many digits"
        line = text.count("\n", 0, found.start()) + 1 if text is not None else 0
        column = found.start() - (text.rfind("\n", 0, found.start()) + 1) + 1 if text else 0
        return f"an integer of {len(found.group(0))} digits (line {line}, column {column})"
    lines = str(exc).splitlines()
    problem = getattr(exc, "problem", None) or (lines[0] if lines else "")
    mark = getattr(exc, "problem_mark", None)
    where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
    return f"{problem or type(exc).__name__}{where}"
