"""Fuzz the command line with 10,000 mutated shipped files; count how each run ended.

Each case mutates a shipped site (YAML or JSON), teacher, IFC or knowledge export
(or asks for an impossible path) with the operations of ``tests/fuzzing.py``, runs
the command that reads it in-process (``apprentice.cli.main``) on a copy of a KB that
already holds knowledge, and sorts the outcome:

    refused cleanly  exit 2, one line, a JSON error object under --json, every file
                     in the case's folder byte-identical
    accepted         exit 0 (the mutation kept the input valid)
    fault            exit 1, one line (a run-time fault the run could not recover)
    crashed          a traceback, exit 70 or another status, a missing or multi-line
                     message, no JSON error object under --json
    hangs            over the time limit per case (default 120 s; bim validate runs
                     IfcOpenShell's EXPRESS rules, seconds of CPU per file)
    KB changed       refused, yet the KB (or another file) changed
    data lost        accepted, yet the KB lost counts or provenance, a merge of its own
                     copy changed it, or bim import wrote a site that does not load

A share of the cases (``--cli-share``, default 5 %) runs the real command line in a
subprocess, killed after the time limit (``tests/fuzzing_cli.py``): the slow paths
(``bim validate`` with EXPRESS rules, ``simulate --twin mujoco``) and hostile inputs
(FIFOs and devices as inputs, the KB as its own input or output, a KB as a journal,
``serve --port 99999``). Every failing case is kept in ``--corpus`` (default
``tests/fuzz_corpus/``), which ``tests/test_fuzz_corpus.py`` replays for ever after.

The goal is 0 crashed, 0 hangs, 0 KB changed and 0 data lost. Choices come from a
seeded ``random.Random`` (``--seed``), so a run is reproducible. Timings are wall-clock
on a shared machine.

    python benchmarks/fuzz.py                 # 10,000 cases
    python benchmarks/fuzz.py --cases 500 --seed 7 --json
"""

from __future__ import annotations

import argparse
import collections
import json
import random
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import fuzzing  # found through the path above
import fuzzing_cli

OUTCOMES = ("refused", "accepted", "fault", "crashed", "hang", "kb_changed", "data_lost")
LABELS = {
    "refused": "refused cleanly",
    "accepted": "accepted",
    "fault": "fault (exit 1)",
    "crashed": "crashed",
    "hang": "hangs",
    "kb_changed": "KB changed",
    "data_lost": "data lost",
}
ALL_KINDS = (*fuzzing.KINDS, *fuzzing_cli.CLI_KINDS)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=2023)
    parser.add_argument("--timeout", type=float, default=120.0, help="seconds per case")
    parser.add_argument("--keep", type=Path, help="also write failing cases here, readable")
    parser.add_argument(
        "--cli-share",
        type=float,
        default=0.05,
        help="share of cases run as the real CLI in a subprocess (slow paths, hostile inputs)",
    )
    parser.add_argument(
        "--corpus", type=Path, default=fuzzing_cli.CORPUS, help="keep every failing case here"
    )
    parser.add_argument("--no-corpus", action="store_true", help="do not add to the corpus")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)

    rng = random.Random(args.seed)
    chooser = fuzzing.RandomChooser(rng)
    totals: collections.Counter[str] = collections.Counter()
    by_kind: dict[str, collections.Counter[str]] = {k: collections.Counter() for k in ALL_KINDS}
    seconds: dict[str, list[float]] = {k: [] for k in ALL_KINDS}
    failures: list[fuzzing.Result] = []
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="apprentice-fuzz-") as root:
        seeds = fuzzing.make_seeds(Path(root))
        for index in range(args.cases):
            if rng.random() < args.cli_share:
                kind = fuzzing.pick(chooser, fuzzing_cli.CLI_KINDS)
                if kind == "special":
                    case = fuzzing_cli.special_case(chooser)
                else:
                    case = fuzzing_cli.slow_case(chooser, seeds, kind)
            else:
                case = fuzzing.make_case(chooser, seeds)
            result = fuzzing.run_case(case, seeds, timeout=args.timeout)
            totals[result.outcome] += 1
            by_kind[case.kind][result.outcome] += 1
            seconds[case.kind].append(result.seconds)
            if not result.ok:
                failures.append(result)
                if not args.no_corpus:
                    fuzzing_cli.save_case(case, result, args.corpus)
                if args.keep is not None:
                    folder = args.keep / f"case-{index:05d}-{result.outcome}"
                    folder.mkdir(parents=True, exist_ok=True)
                    (folder / f"input{case.suffix}").write_bytes(case.content)
                    (folder / "README.txt").write_text(
                        f"{case.description}\nargv {case.argv_template}\n{result.reason}\n"
                        f"stderr:\n{result.stderr}",
                        encoding="utf-8",
                    )
            if not args.json and (index + 1) % 1000 == 0:
                print(
                    f"  ... {index + 1} cases, {time.perf_counter() - started:.0f} s",
                    file=sys.stderr,
                )
    elapsed = time.perf_counter() - started
    report = {
        "tried": args.cases,
        "refused_cleanly": totals["refused"],
        "accepted": totals["accepted"],
        "fault": totals["fault"],
        "crashed": totals["crashed"],
        "hangs": totals["hang"],
        "kb_changed": totals["kb_changed"],
        "data_lost": totals["data_lost"],
        "real_cli_cases": sum(sum(by_kind[k].values()) for k in fuzzing_cli.CLI_KINDS),
        "seconds": round(elapsed, 1),
        "slowest_case_seconds": round(max((t for v in seconds.values() for t in v), default=0), 1),
        "seed": args.seed,
        "by_kind": {k: dict(v) for k, v in by_kind.items()},
        "failures": [
            {
                "outcome": f.outcome,
                "kind": f.case.kind,
                "case": f.case.description,
                "reason": f.reason[:300],
            }
            for f in failures[:20]
        ],
    }
    if args.json:
        print(json.dumps(report))
    else:
        print(f"fuzzed CLI inputs (seed {args.seed}, {elapsed:.0f} s, shared CPU)")
        print(f"  tried            {args.cases:>6}")
        for outcome in OUTCOMES:
            print(f"  {LABELS[outcome]:<16} {totals[outcome]:>6}")
        print()
        header = "".join(f"{LABELS[o]:>17}" for o in OUTCOMES)
        print(f"  {'input':<13}{'tried':>7}{header}{'median ms':>11}")
        for kind in ALL_KINDS:
            counts = by_kind[kind]
            times = sorted(seconds[kind])
            median = 1000 * times[len(times) // 2] if times else 0.0
            cells = "".join(f"{counts[o]:>17}" for o in OUTCOMES)
            print(f"  {kind:<13}{sum(counts.values()):>7}{cells}{median:>11.0f}")
        slowest = max((t for ts in seconds.values() for t in ts), default=0.0)
        print(f"\n  slowest case {slowest:.1f} s (limit {args.timeout:.0f} s)")
        for failure in failures[:20]:
            print(f"  FAILED {failure.outcome}: {failure.case.description}: {failure.reason[:200]}")
    bad = totals["crashed"] + totals["hang"] + totals["kb_changed"] + totals["data_lost"]
    return 0 if bad == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
