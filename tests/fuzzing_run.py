"""Running fuzz cases (tests/fuzzing.py makes them): in-process through
``apprentice.cli.main`` with an alarm as the time limit, and the classification of
what happened (accepted, refused, fault, crashed, hang, kb_changed, data_lost; see
:mod:`fuzzing`). :mod:`fuzzing_cli` runs the slow cases as the real CLI instead.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import signal
import tempfile
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from fuzzing import Case, Seeds


@dataclass
class Result:
    case: Case
    outcome: str  # accepted | refused | fault | crashed | hang | kb_changed
    exit: int | None
    stderr: str
    stdout: str
    seconds: float
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.outcome in ("accepted", "refused", "fault")


def materialize(case: Case, folder: Path, kb: Path) -> dict[str, str]:
    """Put the case's input in ``folder`` (beside the copied ``kb``); the argv values."""
    import fuzzing

    source = folder / f"input{case.suffix}"
    if case.special == "fifo":
        os.mkfifo(source)
    elif case.special == "kb":
        source = kb
    elif case.special == "kb-copy":
        shutil.copyfile(kb, source)
    elif case.special.startswith("/dev/"):
        source = Path(case.special)
    else:
        source.write_bytes(case.content)
    return {
        "input": str(source),
        "kb": str(kb),
        "log": str(folder / "log.jsonl"),
        "out": str(folder / "out.yaml"),
        "teacher": str(fuzzing.TEACHER),
        "site": str(fuzzing.SITES[0]),
        "dir": str(folder),
    }


def kb_summary(path: Path) -> tuple[dict[tuple[str, str, str], int], int] | None:
    """A SQLite KB's counts and provenance lines (None: no readable KB there)."""
    import sqlite3

    if not path.is_file():
        return None
    try:
        db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            counts = {
                (s, k, a): int(n)
                for s, k, a, n in db.execute("SELECT session, sda, action, count FROM knowledge")
            }
            (lines,) = db.execute("SELECT count(*) FROM provenance").fetchone()
        finally:
            db.close()
    except sqlite3.Error:
        return None
    return counts, int(lines)


def data_lost(case: Case, argv: list[str], before: Any, after: Any, folder: Path) -> str:
    """Why an accepted run lost data ("": it did not)."""
    if before is not None:
        if after is None:
            return "the KB is gone or unreadable"
        (old, old_lines), (new, new_lines) = before, after
        fewer = [k for k, n in old.items() if new.get(k, 0) < n]
        if fewer:
            return f"{len(fewer)} mappings lost counts, e.g. {fewer[0]}"
        if new_lines < old_lines:
            return f"provenance went from {old_lines} to {new_lines} lines"
        own_copy = case.special in ("kb", "kb-copy")
        merging = argv[:2] in (["kb", "merge"], ["kb", "import"])
        if own_copy and merging and (new, new_lines) != (old, old_lines):
            return "merging the KB's own copy changed its counts"
    if argv[:2] == ["bim", "import"]:
        from apprentice.site.file import load_site

        try:
            load_site(folder / "out.yaml")
        except Exception as exc:
            return f"bim import wrote a site that does not load ({type(exc).__name__}: {exc})"
    return ""


def classify(
    case: Case,
    argv: list[str],
    code: int | None,
    stdout: str,
    stderr: str,
    seconds: float,
    *,
    hung: bool,
    escaped: str,
    changed: list[str],
    lost: Callable[[], str],
) -> Result:
    """The outcome of one run (see the module docstring)."""

    def result(outcome: str, reason: str = "") -> Result:
        return Result(case, outcome, code, stderr, stdout, seconds, reason)

    if hung:
        return result("hang", "over the time limit")
    if escaped:
        return result("crashed", escaped.strip().splitlines()[-1])
    if "Traceback" in stderr or "Traceback" in stdout:
        return result("crashed", "traceback printed")
    if code not in (0, 1, 2):
        return result("crashed", f"exit status {code}: {stderr.strip()[:300]}")
    if code != 0:
        lines = [line for line in stderr.splitlines() if line.strip()]
        # bim validate lists every problem it found, one line each
        most = 1 if argv[:2] != ["bim", "validate"] else 50
        if not 1 <= len(lines) <= most or any(len(line) > 600 for line in lines):
            return result("crashed", f"{len(lines)} lines on stderr: {stderr[:300]!r}")
        if "--json" in argv and not _json_error(stdout, argv):
            return result("crashed", f"no JSON error object on stdout: {stdout[:200]!r}")
    if code == 2:
        if changed:
            return result("kb_changed", f"changed on refusal: {', '.join(changed)}")
        return result("refused")
    if code == 1:
        return result("fault")
    why = lost()
    if why:
        return result("data_lost", why)
    return result("accepted")


def changed_files(before: dict[str, bytes], after: dict[str, bytes]) -> list[str]:
    return sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))


class _Timeout(KeyboardInterrupt):
    """Raised by the alarm: a KeyboardInterrupt, so nothing in apprentice swallows it."""


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): (
            p.read_bytes() if p.is_file() else b"<dir>" if p.is_dir() else b"<special>"
        )
        for p in sorted(folder.rglob("*"))
    }


def _json_error(stdout: str, argv: list[str]) -> bool:
    """Whether stdout ends with the JSON error object (bim validate: its report)."""
    lines = stdout.strip().splitlines()
    if not lines:
        return False
    try:
        data = json.loads(lines[-1])
    except ValueError:
        return False
    if not isinstance(data, dict):
        return False
    if argv[:2] == ["bim", "validate"] and data.get("valid") is False:
        return True  # its report names the problems
    return isinstance(data.get("error"), dict)


def run_case(case: Case, seeds: Seeds, *, timeout: float = 120.0) -> Result:
    """Run one case in a fresh folder; classify what happened. A ``slow`` case runs as
    the real CLI in a subprocess (:func:`fuzzing_cli.run_cli`)."""
    if case.slow:
        import fuzzing_cli

        return fuzzing_cli.run_cli(case, seeds, timeout=timeout)
    from apprentice.cli import main

    folder = Path(tempfile.mkdtemp(prefix="fuzz-", dir=seeds.root))
    try:
        kb = folder / "kb.sqlite"
        assert seeds.kb is not None
        shutil.copyfile(seeds.kb, kb)
        values = materialize(case, folder, kb)
        argv = [part.format(**values) for part in case.argv_template]
        kb_before = kb_summary(kb)  # (reading may leave -wal/-shm files: before the snapshot)
        before = _snapshot(folder)
        out, err = io.StringIO(), io.StringIO()
        fired = False

        def alarm(_signum: int, _frame: Any) -> None:
            nonlocal fired
            fired = True
            raise _Timeout()

        previous = signal.signal(signal.SIGALRM, alarm)
        signal.setitimer(signal.ITIMER_REAL, timeout)
        started = time.perf_counter()
        code: int | None = None
        escaped = ""
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                code = main(argv)
        except SystemExit as exc:  # argparse
            code = exc.code if isinstance(exc.code, int) else 2
        except _Timeout:
            fired = True
        except BaseException:
            escaped = traceback.format_exc()
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)
        seconds = time.perf_counter() - started
        return classify(
            case,
            argv,
            code,
            out.getvalue(),
            err.getvalue(),
            seconds,
            hung=fired or code == 130,
            escaped=escaped,
            changed=changed_files(before, _snapshot(folder)) if code == 2 else [],
            lost=lambda: data_lost(case, argv, kb_before, kb_summary(kb), folder),
        )
    finally:
        shutil.rmtree(folder, ignore_errors=True)
