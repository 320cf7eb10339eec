"""What durability costs: the five-site job with and without a job journal.

Runs the kill -9 harness's five-site job (172 steps) in-process, several times each:

* memory KB, no journal (the baseline: no I/O at all);
* SQLite KB as one transaction (what `simulate --kb` does without a journal);
* SQLite KB with a job journal (`synchronous=FULL`: one fsync'd commit per step, the
  KB one commit per decision) and the log flushed per step;
* resuming that job from its journal when it stopped at the last step (re-executing
  every committed step in the twin, the worst case of `apprentice resume`).

Prints the median wall time per run and per step, and each ratio to the baseline.
Timings are noisy on a shared machine; the medians of --repeat runs are shown.

    .venv/bin/python benchmarks/journal.py --repeat 5
"""

from __future__ import annotations

import argparse
import sqlite3
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))
sys.path.insert(0, str(ROOT / "src"))

import kill9

from apprentice.jobs.journal import Journal
from apprentice.jobs.run import JobResult, run_site
from apprentice.jobs.runner import DecisionIds, atomic_kb, run_journaled_job
from apprentice.knowledge.kb import open_kb
from apprentice.sequencing.log import JsonlLog
from apprentice.sequencing.teacher import load_teacher
from apprentice.site.file import load_site


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    teacher = load_teacher(kill9.TEACHER)
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        paths = kill9.five_sites(base)
        sites = [load_site(p) for p in paths]
        counter = iter(range(1_000_000))

        def memory() -> int:
            result = JobResult()
            kb = open_kb(None)
            for site in sites:
                run_site(site, teacher, kb, result=result, journal=DecisionIds())
            return result.steps

        def transaction() -> int:
            n = next(counter)
            kb = open_kb(base / f"t{n}.sqlite")
            result = JobResult()
            with atomic_kb(kb, created=True):
                for site in sites:
                    run_site(site, teacher, kb, result=result, journal=DecisionIds())
            kb.close()
            return result.steps

        def journaled(n: int | None = None) -> int:
            n = next(counter) if n is None else n
            kb = open_kb(base / f"j{n}.sqlite")
            journal = Journal.create(
                base / f"j{n}.journal",
                command="simulate",
                sites=paths,
                kb=str(base / f"j{n}.sqlite"),
                twin=None,
                log=str(base / f"j{n}.jsonl"),
                teacher=kill9.TEACHER,
            )
            log = JsonlLog(base / f"j{n}.jsonl")
            result = run_journaled_job(sites, teacher, kb, journal, observers=[log])
            log.close()
            kb.close()
            journal.close()
            return result.steps

        def resume() -> int:
            n = next(counter)
            journaled(n)
            db = sqlite3.connect(base / f"j{n}.journal")  # as if stopped at the last step
            db.execute("UPDATE sites SET finished_steps = NULL")
            db.commit()
            db.close()
            kb = open_kb(base / f"j{n}.sqlite")
            journal = Journal.open(base / f"j{n}.journal")
            started = time.perf_counter()
            result = run_journaled_job(sites, teacher, kb, journal)
            elapsed = time.perf_counter() - started
            kb.close()
            journal.close()
            resume.elapsed = elapsed  # type: ignore[attr-defined]
            return result.steps

        def timed(fn: Callable[[], int]) -> tuple[float, int]:
            times, steps = [], 0
            for _ in range(args.repeat):
                started = time.perf_counter()
                steps = fn()
                elapsed = time.perf_counter() - started
                times.append(getattr(fn, "elapsed", elapsed))
            return statistics.median(times), steps

        rows = [
            ("memory KB, no journal (baseline)", timed(memory)),
            ("SQLite KB, one transaction", timed(transaction)),
            ("SQLite KB + journal + log", timed(journaled)),
            ("resume from the last step", timed(resume)),
        ]
    baseline = rows[0][1][0]
    print(f"five-site job, {rows[0][1][1]} steps, median of {args.repeat} runs")
    print(f"{'':<36}{'per run':>10}{'per step':>12}{'ratio':>8}")
    for name, (seconds, steps) in rows:
        print(
            f"{name:<36}{1000 * seconds:>8.1f} ms{1000 * seconds / steps:>9.3f} ms"
            f"{seconds / baseline:>8.2f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
