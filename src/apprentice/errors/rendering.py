"""How the command line reports failure: one line, an exit status, a JSON error object.

Every CLI entry point runs through :func:`run_command`, so no exception reaches the
user as a traceback:

* :class:`~apprentice.errors.InputError` (and input problems Python itself raises
  while decoding a file: too deep nesting, integers too long, bad encodings, paths
  that cannot be opened) -> exit status **2**, one line naming file, component, field;
* another :class:`~apprentice.errors.ApprenticeError` (a fault the run could not
  recover from, a reproduction that differs) -> **1**;
* anything else is a bug in apprentice -> **70** (``EX_SOFTWARE``), one line and the
  hint to set ``APPRENTICE_DEBUG=1``, which prints the traceback as well.

With ``--json`` the same failure is also printed on stdout as one JSON object::

    {"error": {"message": "...", "file": "...", "component": "...", "field": "...",
               "kind": "input" | "fault" | "internal", "exit": 2}}

(``file``, ``component`` and ``field`` are null when not known.) Messages are kept to
one line: newlines are folded, quoted values longer than :data:`MAX_VALUE` characters
are cut, and the whole line is capped at :data:`MAX_LINE` characters.
"""

from __future__ import annotations

import argparse
import errno
import json
import os
import re
import sqlite3
import sys
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NoReturn

from apprentice.errors import ApprenticeError, InputError
from apprentice.errors.secrets import redact

__all__ = [
    "DEBUG_ENV",
    "EXIT_FAULT",
    "EXIT_INPUT",
    "EXIT_INTERNAL",
    "ErrorReport",
    "JsonErrorParser",
    "report_of",
    "run_command",
    "shorten",
]

EXIT_FAULT = 1
EXIT_INPUT = 2
EXIT_INTERNAL = 70
DEBUG_ENV = "APPRENTICE_DEBUG"
MAX_LINE = 400
MAX_VALUE = 60

_QUOTED = re.compile(rf"'[^'\n]{{{MAX_VALUE},}}'|\"[^\"\n]{{{MAX_VALUE},}}\"")
_LONG_TOKEN = re.compile(rf"\S{{{4 * MAX_VALUE},}}")


def _cut_quoted(match: re.Match[str]) -> str:
    text = match.group(0)
    quote = text[0]
    return f"{quote}{text[1 : MAX_VALUE - 20]}...{text[-12:-1]}{quote} ({len(text) - 2} chars)"


def _cut_token(match: re.Match[str]) -> str:
    text = match.group(0)
    return f"{text[: MAX_VALUE - 20]}...{text[-12:]} ({len(text)} chars)"


def shorten(text: str, limit: int = MAX_LINE) -> str:
    """One line of at most ``limit`` characters, long quoted values cut in the middle,
    database passwords hidden (:func:`apprentice.errors.secrets.redact`)."""
    line = " ".join(part.strip() for part in redact(str(text)).splitlines() if part.strip())
    line = _QUOTED.sub(_cut_quoted, line)
    line = _LONG_TOKEN.sub(_cut_token, line)
    if len(line) > limit:
        line = line[: limit - 3].rstrip() + "..."
    return line


@dataclass(frozen=True)
class ErrorReport:
    """What a failure says: the line on stderr, the JSON object, the exit status."""

    message: str
    exit: int
    kind: str
    file: str | None = None
    component: str | None = None
    field: str | None = None

    def to_json(self) -> dict[str, Any]:
        return {
            "error": {
                "message": self.message,
                "file": self.file,
                "component": self.component,
                "field": self.field,
                "kind": self.kind,
                "exit": self.exit,
            }
        }


def _short(value: str | None) -> str | None:
    return None if value is None else shorten(value, MAX_VALUE * 2)


def report_of(error: BaseException) -> ErrorReport:
    """Classify an exception the way the CLI reports it."""
    if isinstance(error, InputError):
        return ErrorReport(
            shorten(str(error)),
            EXIT_INPUT,
            "input",
            _short(error.file),
            _short(error.component),
            _short(error.field),
        )
    if isinstance(error, ApprenticeError):
        return ErrorReport(shorten(str(error)), EXIT_FAULT, "fault")
    if isinstance(error, sqlite3.OperationalError):  # locked, disk full: the run's fault
        text = str(error).lower()
        if "disk is full" in text:
            message = (
                f"the disk is full (ENOSPC: {error}); free some space and run the command "
                "again (a journaled job: `apprentice resume JOURNAL` goes on)"
            )
        elif "locked" in text or "busy" in text:
            message = f"another process holds the database ({error}); wait for it or stop it"
        else:
            message = f"knowledge base: {error}"
        return ErrorReport(shorten(message), EXIT_FAULT, "fault")
    if isinstance(error, sqlite3.IntegrityError):  # two writers at once, not a bad file
        return ErrorReport(
            shorten(
                f"another process changed the database at the same moment ({error}); "
                "the file is not damaged: run the command again"
            ),
            EXIT_FAULT,
            "fault",
        )
    if isinstance(error, sqlite3.DatabaseError):  # "file is not a database", malformed image
        return ErrorReport(
            shorten(f"knowledge base is not a valid SQLite file ({error})"), EXIT_INPUT, "input"
        )
    if isinstance(error, RecursionError):
        return ErrorReport(
            "input nested too deeply to read (lists or mappings inside each other)",
            EXIT_INPUT,
            "input",
        )
    if isinstance(error, UnicodeDecodeError):
        return ErrorReport(
            shorten(
                f"not UTF-8 text: byte 0x{error.object[error.start]:02x} at offset "
                f"{error.start}; save the file as UTF-8"
            ),
            EXIT_INPUT,
            "input",
        )
    if isinstance(error, OSError) and error.errno in (errno.ENOSPC, errno.EDQUOT):
        where = "" if error.filename is None else f"{error.filename}: "
        return ErrorReport(
            shorten(
                f"{where}the disk is full ({error.strerror or 'ENOSPC'}, ENOSPC); free some space "
                "and run the command again (a journaled job: `apprentice resume JOURNAL`)"
            ),
            EXIT_FAULT,
            "fault",
        )
    if isinstance(error, OSError) and (error.filename is not None or error.strerror):
        name = None if error.filename is None else str(error.filename)
        reason = error.strerror or type(error).__name__
        message = f"{name}: {reason}" if name else reason
        return ErrorReport(shorten(message), EXIT_INPUT, "input", _short(name))
    detail = shorten(f"{type(error).__name__}: {error}", MAX_LINE - 80)
    return ErrorReport(
        f"internal error ({detail}); set {DEBUG_ENV}=1 for the traceback",
        EXIT_INTERNAL,
        "internal",
    )


def _debug() -> bool:
    return os.environ.get(DEBUG_ENV, "").strip() not in ("", "0", "false", "no")


def _emit(report: ErrorReport, json_mode: bool) -> int:
    prefix = "apprentice: error: " if report.exit == EXIT_INPUT else "apprentice: "
    print(prefix + report.message, file=sys.stderr)
    if json_mode:
        sys.stdout.write(json.dumps(report.to_json(), separators=(",", ":")) + "\n")
        sys.stdout.flush()
    return report.exit


def run_command(function: Callable[[], int], *, json_mode: bool) -> int:
    """Run one CLI command; turn every exception into a line (and a JSON object)."""
    try:
        return function()
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # The reader went away (`apprentice kb show KB | head`): stop quietly.
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):  # stdout is not a real file (tests capture it)
            pass
        return 0
    except SystemExit:
        raise
    except BaseException as error:  # the last line of defence: no traceback reaches a user
        report = report_of(error)
        if report.exit == EXIT_INTERNAL and _debug():
            traceback.print_exc(file=sys.stderr)
        return _emit(report, json_mode)


class JsonErrorParser(argparse.ArgumentParser):
    """argparse that also prints the JSON error object for usage errors under ``--json``."""

    #: set by main() from the raw argv: whether --json was asked for
    json_mode = False

    def error(self, message: str) -> NoReturn:
        if JsonErrorParser.json_mode:
            report = ErrorReport(shorten(f"{self.prog}: {message}"), EXIT_INPUT, "usage")
            sys.stdout.write(json.dumps(report.to_json(), separators=(",", ":")) + "\n")
        self.print_usage(sys.stderr)
        self.exit(EXIT_INPUT, f"{self.prog}: error: {shorten(message)}\n")
