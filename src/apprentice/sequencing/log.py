"""The JSON Lines decision log: one line per step (interfaces.md)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import IO, Any

from apprentice.errors import InputError
from apprentice.sequencing.events import StepRecorded, WorkpieceFinished


class JsonlLog:
    """Writes every StepRecorded event as one JSON line, flushed per step (a ``kill -9``
    loses no acknowledged line) and synced to disk per workpiece."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._handle: IO[str] | None = self.path.open("a", encoding="utf-8")

    def __call__(self, event: object) -> None:
        if self._handle is None:
            return
        if isinstance(event, StepRecorded):
            self._handle.write(json.dumps(event.record.to_log(), separators=(",", ":")) + "\n")
            self._handle.flush()
        elif isinstance(event, WorkpieceFinished):
            os.fsync(self._handle.fileno())

    def close(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None


def read_log(path: str | Path) -> list[dict[str, Any]]:
    """A log's lines; a torn last line (a stop while writing it) is left out. A line that
    is not a JSON object elsewhere is bad input (InputError naming the line)."""
    lines: list[dict[str, Any]] = []
    from apprentice.inputs.files import read_input_bytes

    try:
        text = read_input_bytes(path, "log").decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read log ({exc})", file=str(path)) from None
    rows = text.split("\n")
    for number, row in enumerate(rows, start=1):
        if not row.strip():
            continue
        try:
            line = json.loads(row)
        except json.JSONDecodeError as exc:
            if number == len(rows):  # no newline after it: torn while written
                break
            raise InputError(
                f"not JSON ({exc.msg})", file=str(path), field=f"line {number}"
            ) from None
        if not isinstance(line, dict):
            raise InputError("expected a JSON object", file=str(path), field=f"line {number}")
        lines.append(line)
    return lines
