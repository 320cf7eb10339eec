"""Decision latency, the indexed fuzzy search against the strongest simple baselines,
and a whole 10,000-workpiece job on SQLite.

Run:  .venv/bin/python benchmarks/decisions.py [--json] [--quick]

* exact: propose (exact key + proposal rule) on a SQLite KB of 10^6 keys, through
  its read cache, with a realistic key mix: 80 % the keys of the job at hand (1,000
  keys, revisited), 15 % any learned key, 5 % keys never seen (a demonstration
  follows); p99 is also reported per kind of key (job / any / unseen). Goal p99 <= 5 us.
  ``open_s``: opening that 10^6-key KB again, as every ``simulate`` does (goal <= 1 s).
* fuzzy: Table 6 / Eq. 2 at 10^5 transit keys, proposals through the SQLite store.
  realistic: every key on the one method set {cutting, drilling} (as on a real
  site, where the registry has a handful of method sets), probes near learned keys
  and anywhere in range. adversarial: 4 pending methods, sparse and clustered keys
  (the lattice probe never hits), a third of the probes far outside every key, and
  a tenth on the centre of a ring of 2,000 keys at equal D (ties all the way down).
  Baselines in the same run: a NumPy scan of pre-parsed keys (vectorised Eq. 2 with
  the full tie-break) and the plain linear scan that parses every key. Every
  proposal of >= 10,000 random probes is checked against the NumPy linear scan, and
  that scan against the pure-Python one on a sample. Goal median <= 50 us and at
  least as fast as the NumPy scan.
* job_10k: 10,000 panels x 4 nails with the simulated co-worker on a SQLite KB.
  Goal < 30 s.

The machine is shared (2 cores, other jobs running): figures are noisy; the load
average is printed with them.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from apprentice.knowledge import PaperProposalPolicy, open_kb
from apprentice.knowledge.base import Row
from apprentice.knowledge.kb import KnowledgeBase
from apprentice.knowledge.sqlite import SQLiteStore
from apprentice.scene.sda import UPPER_CELLS, CellSDA, TransitSDA, fuzzy_distance, parse_transit_key

ACTIONS = ("Reach(material)", "Grasp", "Reach(target)", "Release", "Withdraw", "start_connection")


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    index = min(len(ordered) - 1, max(0, math.ceil(q * len(ordered)) - 1))
    return ordered[index]


def log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


# -- exact ----------------------------------------------------------------------
def upper_keys(n: int, rng: random.Random) -> list[CellSDA]:
    """n distinct upper-layer SDAs (values -1..1 over the 8 cells plus a counter cell,
    so that 10^6 distinct keys exist)."""
    keys = []
    for i in range(n):
        cells = []
        for name in UPPER_CELLS:
            v = rng.choice((-1, 0, 0, 1))
            if v:
                cells.append((name, float(v)))
        cells.append(("ID", float(i + 1)))
        keys.append(CellSDA("upper", tuple(cells)))
    return keys


def bench_exact(n: int, queries: int) -> dict[str, Any]:
    rng = random.Random(1)
    keys = upper_keys(n, rng)
    unknown = upper_keys(1000, random.Random(99))
    unknown = [
        CellSDA("upper", ((*k.cells[:-1], ("ID", -float(i + 1))))) for i, k in enumerate(unknown)
    ]
    hot = keys[-1000:]
    policy = PaperProposalPolicy()
    with tempfile.TemporaryDirectory() as tmp:
        store = SQLiteStore(Path(tmp) / "kb.sqlite")
        t0 = time.perf_counter()
        store.bulk_load(
            Row("M", k.key, "", rng.choice(ACTIONS), rng.randint(1, 9), i + 1)
            for i, k in enumerate(keys)
        )
        load = time.perf_counter() - t0
        # Opening the KB again, as every `simulate` does (goal <= 1 s at 10^6 keys).
        store.close()
        t0 = time.perf_counter()
        store = SQLiteStore(Path(tmp) / "kb.sqlite")
        store.entries("M", keys[0].key)
        open_s = time.perf_counter() - t0
        kb = KnowledgeBase(store)
        mix = []
        kinds = []
        for _ in range(queries):
            r = rng.random()
            kind = "job" if r < 0.8 else "any" if r < 0.95 else "unseen"
            kinds.append(kind)
            mix.append(rng.choice(hot if kind == "job" else keys if kind == "any" else unknown))
        for sda in mix[:1000]:  # warm-up
            policy.propose(kb, "M", sda, ACTIONS)
        times = []
        clock = time.perf_counter
        for sda in mix:
            t0 = clock()
            policy.propose(kb, "M", sda, ACTIONS)
            times.append((clock() - t0) * 1e6)
        # And a write in between reads, so the cache's freshness check is measured too.
        record = []
        for sda in mix[:2000]:
            t0 = clock()
            kb.record("M", sda.key, "Grasp", coworker="bench")
            record.append((clock() - t0) * 1e6)
        kb.close()
    by_kind = {
        kind: round(
            percentile([t for t, k in zip(times, kinds, strict=True) if k == kind], 0.99), 2
        )
        for kind in ("job", "any", "unseen")
    }
    out = {
        "p50_us": round(percentile(times, 0.5), 2),
        "p99_us": round(percentile(times, 0.99), 2),
        # p99 apart: the job's own (hot) keys, any learned (cold) key, never-seen keys
        "p99_us_by_kind": by_kind,
        "keys": n,
        "open_s": round(open_s, 2),
    }
    log(
        f"exact: {n:,} keys (bulk load + cache fill {load:.1f} s), {queries:,} proposals: "
        f"p50 {out['p50_us']} us, p99 {out['p99_us']} us (goal p99 <= 5 us); record p50 "
        f"{percentile(record, 0.5):.1f} us, p99 {percentile(record, 0.99):.1f} us; p99 by kind "
        f"{by_kind}; open {open_s:.2f} s (goal <= 1 s)"
    )
    return out


# -- fuzzy ----------------------------------------------------------------------
STARTS2 = ("start_cutting", "start_drilling")
STARTS4 = ("start_m1", "start_m2", "start_m3", "start_m4")


def realistic_keys(n: int, rng: random.Random) -> tuple[list[TransitSDA], list[TransitSDA]]:
    """Every key on methods {1, 2}; a tenth of them with a finished method row."""
    side = int(math.sqrt(n / 0.6)) + 1
    points = rng.sample(range(side * side), n)
    keys = []
    for p in points:
        a, b = p // side + 1, p % side + 1
        rows = ((1, a), (2, b)) if rng.random() < 0.9 else ((0, 0), (1, a), (2, b))
        keys.append(TransitSDA(rows))
    probes = []
    for i in range(n // 4):
        if i % 2:
            base = rng.choice(keys).pending
            a, b = base[1] + rng.randint(-2, 2), base[2] + rng.randint(-2, 2)
        else:
            a, b = rng.randint(1, side + 5), rng.randint(1, side + 5)
        probes.append(TransitSDA(((1, max(1, a)), (2, max(1, b)))))
    return keys, probes


def adversarial_keys(n: int, rng: random.Random) -> tuple[list[TransitSDA], list[TransitSDA]]:
    """4 methods, sparse + clustered + a ring of equal-D ties; probes far away too."""
    seen: set[tuple[int, ...]] = set()
    keys: list[TransitSDA] = []

    def add(point: tuple[int, ...]) -> None:
        if min(point) >= 1 and point not in seen:
            seen.add(point)
            keys.append(TransitSDA(tuple(zip((1, 2, 3, 4), point, strict=True))))

    centre = (5000, 5000, 5000, 5000)
    while len(keys) < 2000:  # the ring: all at D = 60 from the centre
        cut = sorted(rng.sample(range(61), 3))
        parts = [cut[0], cut[1] - cut[0], cut[2] - cut[1], 60 - cut[2]]
        add(
            tuple(
                c + s * p
                for c, s, p in zip(
                    centre, [rng.choice((-1, 1)) for _ in range(4)], parts, strict=True
                )
            )
        )
    clusters = [tuple(rng.randint(100, 9000) for _ in range(4)) for _ in range(20)]
    while len(keys) < n // 2:
        c = rng.choice(clusters)
        add(tuple(int(v + rng.gauss(0, 25)) for v in c))
    while len(keys) < n:
        add(tuple(rng.randint(1, 10_000) for _ in range(4)))
    probes = []
    for i in range(n // 4):
        kind = i % 10
        if kind == 0:
            point = centre
        elif kind < 4:
            point = tuple(rng.randint(20_000, 40_000) for _ in range(4))
        elif kind < 7:
            point = tuple(rng.randint(1, 10_000) for _ in range(4))
        else:
            base = rng.choice(keys).pending
            point = tuple(base[m] + rng.randint(-30, 30) for m in (1, 2, 3, 4))
        probes.append(TransitSDA(tuple(zip((1, 2, 3, 4), (max(1, v) for v in point), strict=True))))
    return keys, probes


class NumpyScan:
    """The strongest simple baseline: every key pre-parsed into one integer matrix; Eq. 2
    for all of them in one vectorised expression, then the README's tie-break."""

    def __init__(self, rows: list[Row]) -> None:
        self.keys = [r.sda for r in rows]
        self.actions = [r.action for r in rows]
        matrix = np.array([list(parse_transit_key(r.sda).values()) for r in rows], dtype=np.int32)
        # One contiguous array per method: |a - w| summed column by column is the fastest
        # plain NumPy form of Eq. 2 (no temporary matrix, no reduction along a short axis).
        self.columns = [np.ascontiguousarray(matrix[:, j]) for j in range(matrix.shape[1])]
        self.count = np.array([r.count for r in rows])
        self.seq = np.array([r.last_seq for r in rows])
        self.index = {k: i for i, k in enumerate(self.keys)}

    def nearest(self, wanted: list[int], exclude: str) -> tuple[str, str, int]:
        d = np.abs(self.columns[0] - wanted[0])
        for column, w in zip(self.columns[1:], wanted[1:], strict=True):
            d += np.abs(column - w)
        skip = self.index.get(exclude)
        if skip is not None:
            d[skip] = np.iinfo(d.dtype).max
        least = d.min()
        tied = np.flatnonzero(d == least)
        if len(tied) > 1:
            best = max(
                tied, key=lambda i: (self.count[i], self.seq[i], [-ord(c) for c in self.keys[i]])
            )
        else:
            best = tied[0]
        return self.keys[best], self.actions[best], int(least)


def linear_scan(rows: list[Row], session: str, sda: TransitSDA) -> tuple[str, str, int] | None:
    """The plain baseline: read every mapping and apply Table 6, parsing each key."""
    wanted = sda.pending
    methods = sda.methods_key
    grouped: dict[str, list[Row]] = {}
    for row in rows:
        if row.session != session:
            continue
        pending = parse_transit_key(row.sda)
        if "+".join(str(m) for m in sorted(pending)) != methods or row.sda == sda.key:
            continue
        grouped.setdefault(row.sda, []).append(row)
    best = None
    for key, entries in grouped.items():
        top = max(entries, key=lambda r: (r.count, r.last_seq))
        d = fuzzy_distance(parse_transit_key(key), wanted)
        score = (d, -top.count, -top.last_seq, key, top.action)
        if best is None or score < best:
            best = score
    return None if best is None else (best[3], best[4], best[0])


def bench_fuzzy(kind: str, n: int, checks: int) -> dict[str, Any]:
    rng = random.Random(2 if kind == "realistic" else 3)
    keys, probes = (realistic_keys if kind == "realistic" else adversarial_keys)(n, rng)
    starts = STARTS2 if kind == "realistic" else STARTS4
    rows = [
        Row("TM", k.key, k.methods_key, rng.choice(starts), rng.randint(1, 5), i + 1)
        for i, k in enumerate(keys)
    ]
    policy = PaperProposalPolicy()
    scan = NumpyScan(rows)
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        store = SQLiteStore(Path(tmp) / "kb.sqlite")
        store.bulk_load(rows)
        kb = KnowledgeBase(store)
        queries = [probes[i % len(probes)] for i in range(max(checks, len(probes)))]
        # Correctness first: every answer against the linear Eq. 2 scan.
        wrong = 0
        for probe in queries[:checks]:
            proposal = policy.propose(kb, "TM", probe, starts)
            assert proposal is not None
            want = scan.nearest([probe.pending[m] for m in sorted(probe.pending)], probe.key)
            got = (proposal.evidence.matched, proposal.action, proposal.evidence.fuzzy_distance)
            if proposal.evidence.match == "exact":
                got = (probe.key, proposal.action, 0)
                want = (probe.key, proposal.action, 0)
            wrong += got != want
        sample = queries[:20]
        for probe in sample:
            numbers = [probe.pending[m] for m in sorted(probe.pending)]
            if policy.propose(kb, "TM", probe, starts).evidence.match == "fuzzy":  # type: ignore[union-attr]
                assert linear_scan(rows, "TM", probe) == scan.nearest(numbers, probe.key)
        timed = queries[:2000]
        clock = time.perf_counter
        index_t = []
        for probe in timed:
            t0 = clock()
            policy.propose(kb, "TM", probe, starts)
            index_t.append(clock() - t0)
        numpy_t = []
        for probe in timed:
            numbers = [probe.pending[m] for m in sorted(probe.pending)]
            t0 = clock()
            scan.nearest(numbers, probe.key)
            numpy_t.append(clock() - t0)
        linear_t = []
        for probe in timed[:15]:
            t0 = clock()
            linear_scan(rows, "TM", probe)
            linear_t.append(clock() - t0)
        kb.close()
    median = statistics.median(index_t)
    out = {
        "median_us": round(median * 1e6, 2),
        "vs_numpy_scan": round(statistics.median(numpy_t) / median, 2),
        "vs_linear_scan": round(statistics.median(linear_t) / median, 1),
    }
    log(
        f"fuzzy {kind}: {n:,} keys, {checks:,} answers checked against the linear Eq. 2 scan: "
        f"{wrong} wrong; index median {out['median_us']} us (p99 "
        f"{percentile(index_t, 0.99) * 1e6:.0f} us), NumPy scan "
        f"{statistics.median(numpy_t) * 1e6:.0f} us, linear scan "
        f"{statistics.median(linear_t) * 1e3:.0f} ms"
    )
    if wrong:
        raise SystemExit(f"fuzzy {kind}: {wrong} answers differ from the linear scan")
    return out


# -- a whole job -------------------------------------------------------------------
def bench_job(workpieces: int) -> dict[str, Any]:
    from apprentice.jobs.run import run_site

    from builders import case_teacher, panel_site

    site = panel_site("nailing", fasteners=4, panels=workpieces, name="generated", reach=None)
    with tempfile.TemporaryDirectory() as tmp:
        kb = open_kb(Path(tmp) / "kb.sqlite")
        t0 = time.perf_counter()
        c0 = time.process_time()
        report = run_site(site, case_teacher(), kb).report()
        elapsed = time.perf_counter() - t0
        cpu = time.process_time() - c0
        kb.close()
    steps = report["total"]["steps"]
    log(
        f"job: {workpieces:,} panels x 4 nails on SQLite: {elapsed:.1f} s, {steps:,} steps "
        f"({steps / elapsed:,.0f} steps/s; goal < 30 s); CPU time {cpu:.1f} s"
    )
    return {"seconds": round(elapsed, 2), "steps": steps}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--quick", action="store_true", help="smaller sizes (a smoke run)")
    parser.add_argument(
        "--only", choices=("exact", "fuzzy", "job"), help="run one part (no --json output)"
    )
    args = parser.parse_args()
    log(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    if args.quick:
        exact_n, fuzzy_n, checks, panels = 20_000, 8_000, 2_000, 100
    else:
        exact_n, fuzzy_n, checks, panels = 1_000_000, 100_000, 10_000, 10_000
    if args.only:
        parts = {
            "exact": lambda: bench_exact(exact_n, 20_000),
            "fuzzy": lambda: [
                bench_fuzzy(k, fuzzy_n, checks) for k in ("realistic", "adversarial")
            ],
            "job": lambda: bench_job(panels),
        }
        print(json.dumps(parts[args.only]()))
        return
    result = {
        "exact": bench_exact(exact_n, 20_000),
        "fuzzy": {
            "realistic": bench_fuzzy("realistic", fuzzy_n, checks),
            "adversarial": bench_fuzzy("adversarial", fuzzy_n, checks),
        },
        "job_10k": bench_job(panels),
    }
    result["open_s"] = result["exact"]["open_s"]
    log(f"load average {os.getloadavg()[0]:.1f}")
    if args.json:
        print(json.dumps(result))
    else:
        print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
