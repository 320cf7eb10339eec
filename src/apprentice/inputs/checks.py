"""Checks of the paths a command will write, made before anything is written.

A knowledge base, log or output file that cannot be written is bad input like any
other (exit 2): it is found before a KB is created or opened, so a refused command
leaves every file as it was.
"""

from __future__ import annotations

import os
from pathlib import Path

from apprentice.errors import InputError

__all__ = [
    "check_distinct",
    "check_kb_path",
    "check_log_path",
    "check_output_path",
    "same_file",
]


def _parent(path: Path) -> Path:
    return path.parent if str(path.parent) else Path(".")


def check_output_path(path: str | Path | None, what: str) -> None:
    """``path`` can be created or overwritten as a file (``what`` names it in messages)."""
    if path is None or str(path) in ("", "-"):
        return
    p = Path(path)
    if p.is_dir():
        raise InputError(f"the {what} names a folder, not a file", file=str(p))
    parent = _parent(p)
    if not parent.exists():
        raise InputError(f"the folder of the {what} does not exist: {parent}", file=str(p))
    if not parent.is_dir():
        raise InputError(f"the {what}'s folder is not a folder: {parent}", file=str(p))
    if p.exists():
        if not os.access(p, os.W_OK):
            raise InputError(f"the {what} is not writable (permission denied)", file=str(p))
    elif not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(
            f"cannot create the {what}: its folder {parent} is not writable", file=str(p)
        )


def check_kb_path(path: str | Path | None) -> None:
    """A SQLite knowledge base that exists and is writable, or can be created; a
    ``postgresql://`` URL is checked when it is opened."""
    if path is None or str(path) == ":memory:":
        return
    if str(path).startswith(("postgresql://", "postgres://")):
        return
    p = Path(path)
    if p.is_dir():
        raise InputError("the knowledge base names a folder, not a file", file=str(p))
    if p.exists():
        try:
            with p.open("rb") as handle:
                head = handle.read(16)
        except OSError as exc:
            raise InputError(
                f"cannot read the knowledge base: {exc.strerror or exc}", file=str(p)
            ) from None
        if head and not head.startswith(b"SQLite format 3"):
            raise InputError("not a SQLite knowledge base", file=str(p))
        if not os.access(p, os.W_OK):
            raise InputError("the knowledge base is not writable (permission denied)", file=str(p))
        # SQLite writes a journal (-wal, -shm) beside the file.
        if not os.access(_parent(p), os.W_OK | os.X_OK):
            raise InputError(
                f"the knowledge base's folder {_parent(p)} is not writable "
                "(SQLite keeps its journal beside the file)",
                file=str(p),
            )
        return
    check_output_path(p, "knowledge base")


def same_file(a: str | Path, b: str | Path) -> bool:
    """Do ``a`` and ``b`` name one file (the same path, a link, or one resolved path)?"""
    if str(a).startswith(("postgresql://", "postgres://")) or str(a) in ("", "-", ":memory:"):
        return str(a) == str(b)
    pa, pb = Path(a), Path(b)
    try:
        if pa.exists() and pb.exists():
            return os.path.samefile(pa, pb)
    except OSError:
        pass
    return pa.resolve() == pb.resolve()


def check_distinct(
    outputs: dict[str, str | Path | None],
    inputs: dict[str, str | Path | None] | None = None,
    *,
    why: str = "a command never overwrites its own input",
) -> None:
    """No command overwrites its own input: each of ``outputs`` (flag -> path) is a file
    of its own, different from every other output and every input (InputError naming
    both flags). Inputs may repeat one another."""

    def given(named: dict[str, str | Path | None]) -> list[tuple[str, str | Path]]:
        return [
            (flag, path)
            for flag, path in named.items()
            if path is not None and str(path) not in ("", "-")
        ]

    outs, ins = given(outputs), given(inputs or {})
    for i, (flag_a, a) in enumerate(outs):
        for flag_b, b in outs[i + 1 :] + ins:
            if same_file(a, b):
                raise InputError(
                    f"{flag_a} and {flag_b} name the same file: {why}; give a different file",
                    file=str(a),
                    field=flag_a,
                )


def check_log_path(path: str | Path | None) -> None:
    """A JSON Lines log is appended to: it may not exist yet, or hold a log, but never be
    a SQLite file (a knowledge base or a journal named by mistake) or a non-regular file."""
    check_output_path(path, "log")
    if path is None or str(path) in ("", "-"):
        return
    p = Path(path)
    if not p.exists():
        return
    if not p.is_file():
        raise InputError("the log is not a regular file", file=str(p))
    with p.open("rb") as handle:
        head = handle.read(16)
    if head.startswith(b"SQLite format 3"):
        raise InputError(
            "a SQLite file (a knowledge base or a journal?), not a log: appending to it "
            "would damage it; give a new file",
            file=str(p),
            field="--log",
        )
