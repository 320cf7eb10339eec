"""kill -9 harness: kill a journaled five-site job at random moments, resume, compare.

Each trial starts `apprentice simulate SITES --journal J --kb KB --log LOG`, waits
until the journal holds a random number of steps, sends SIGKILL, then runs
`apprentice resume J` (killing that too, up to ``--kills-per-trial`` times) until
it finishes. The final report, KB (counts, order, provenance) and log must equal an
uninterrupted run's (times and decision ids aside, which name the job). Prints
kills / ok / mismatch.

In ``--creation`` of the trials (default a third) the first kill lands while the journal
is being made (its temporary copy exists, before the rename): no journal may be left
half-made, and where none is left the job never started, so `simulate` runs again.

    .venv/bin/python scripts/kill9.py --trials 50 --seed 1
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "src" / "apprentice" / "data" / "examples"
TEACHER = EXAMPLES / "teacher-case-studies.yaml"
COMMAND = [sys.executable, "-m", "apprentice.cli"]
#: Extra arguments of every `simulate` (e.g. ``--twin mujoco``); set from the command line.
SIMULATE_EXTRA: list[str] = []


def five_sites(folder: Path) -> list[Path]:
    """Five site files: the three case studies and two renamed copies of the first two."""
    plan = [
        ("sheathing.yaml", None),
        ("drywall.yaml", None),
        ("timber.yaml", None),
        ("sheathing.yaml", "Exterior wall sheathing, second wall"),
        ("drywall.yaml", "Drywall installation, second wall"),
    ]
    paths = []
    for number, (name, rename) in enumerate(plan, start=1):
        data = yaml.safe_load((EXAMPLES / name).read_text(encoding="utf-8"))
        if rename is not None:
            data["name"] = rename
        path = folder / f"site-{number}.yaml"
        path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
        paths.append(path)
    return paths


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", "")
    return env


def journal_steps(path: Path) -> int:
    if not path.exists():
        return 0
    try:
        db = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=1.0)
        try:
            (top,) = db.execute("SELECT coalesce(max(step), 0) FROM steps").fetchone()
        finally:
            db.close()
        return int(top)
    except sqlite3.Error:
        return 0


def _run_until(args: list[str], journal: Path, kill_at: int | None, rng: random.Random) -> bool:
    """Run a command; SIGKILL it once the journal holds ``kill_at`` steps. True: killed."""
    process = subprocess.Popen(
        args, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT
    )
    if kill_at is not None:
        while process.poll() is None:
            if journal_steps(journal) >= kill_at:
                time.sleep(rng.uniform(0.0, 0.004))  # land anywhere in the next steps
                if process.poll() is None:
                    process.send_signal(signal.SIGKILL)
                    process.wait()
                    return True
                break
            time.sleep(0.0005)
    _out, err = process.communicate()
    if process.returncode != 0:
        raise RuntimeError(f"{' '.join(args[2:])} exited {process.returncode}: {err.decode()}")
    return False


def _kill_during_creation(args: list[str], journal: Path, rng: random.Random) -> str:
    """Start ``args`` and SIGKILL it while it makes ``journal``. Returns what was hit:
    ``creating`` (the temporary copy existed), ``before`` or ``after`` (the journal
    already stood), or ``finished`` (it ended first)."""
    process = subprocess.Popen(
        args, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT
    )
    pattern = f".{journal.name}.creating-*"
    hit = "before"
    started = time.perf_counter()
    while process.poll() is None:
        if any(journal.parent.glob(pattern)):
            hit = "creating"
            time.sleep(rng.uniform(0.0, 0.003))
            break
        if journal.exists():
            hit = "after"
            break
        if time.perf_counter() - started > 60:
            break
        time.sleep(0.0002)
    if process.poll() is not None:
        return "finished"
    process.send_signal(signal.SIGKILL)
    process.wait()
    if hit == "creating" and journal.exists():
        hit = "after"  # the rename won the race
    return hit


def kb_state(path: Path) -> dict[str, Any]:
    from apprentice.knowledge.kb import read_knowledge

    kb = read_knowledge(path)
    data = kb.to_json()
    kb.close()
    for line in data["provenance"]:
        line.pop("time", None)
        line.pop("decision_id", None)
    return data


def log_state(path: Path) -> list[dict[str, Any]]:
    lines = [json.loads(x) for x in path.read_text(encoding="utf-8").splitlines() if x.strip()]
    for line in lines:
        line.pop("time", None)
        line.pop("decision_id", None)
    return lines


def run_job(folder: Path, sites: list[Path]) -> tuple[dict[str, Any], Path, Path]:
    kb, log = folder / "kb.sqlite", folder / "log.jsonl"
    out = subprocess.run(
        [
            *COMMAND,
            "simulate",
            *map(str, sites),
            "--teacher",
            str(TEACHER),
            "--kb",
            str(kb),
            "--log",
            str(log),
            "--json",
            *SIMULATE_EXTRA,
        ],
        env=_env(),
        capture_output=True,
        check=True,
        cwd=ROOT,
    )
    return json.loads(out.stdout), kb, log


#: What the kills during journal creation hit (see _kill_during_creation).
CREATION_HITS: dict[str, int] = {}


def killed_job(
    folder: Path,
    sites: list[Path],
    total: int,
    rng: random.Random,
    kills: int,
    creation: bool = False,
) -> tuple[dict[str, Any], Path, Path, int]:
    """The same job, killed ``kills`` times at random steps (with ``creation``, first
    once while its journal is made); returns the final report."""
    kb, log, journal = folder / "kb.sqlite", folder / "log.jsonl", folder / "job.journal"
    points = sorted(rng.randint(1, total - 1) for _ in range(kills))
    done = 0
    simulate = [*COMMAND, "simulate", *map(str, sites), "--teacher", str(TEACHER)]
    simulate += ["--kb", str(kb), "--log", str(log), "--journal", str(journal), "--json"]
    simulate += SIMULATE_EXTRA
    start = simulate
    if creation:
        hit = _kill_during_creation(simulate, journal, rng)
        CREATION_HITS[hit] = CREATION_HITS.get(hit, 0) + 1
        done += hit != "finished"
        if journal.exists():
            journal_steps(journal)  # a whole journal (a half-made one fails resume below)
            start = [*COMMAND, "resume", str(journal), "--json"]
        elif any(folder.glob(f".{journal.name}.creating-*")) and hit != "creating":
            raise RuntimeError(f"a half-made journal was left in {folder}")
    first = points[0] if points else None
    if _run_until(start, journal, first, rng):
        done += 1
    for point in points[1:]:
        if _run_until([*COMMAND, "resume", str(journal), "--json"], journal, point, rng):
            done += 1
    out = subprocess.run(
        [*COMMAND, "resume", str(journal), "--json"],
        env=_env(),
        capture_output=True,
        check=True,
        cwd=ROOT,
    )
    return json.loads(out.stdout), kb, log, done


def trial(
    folder: Path,
    sites: list[Path],
    reference: tuple[Any, ...],
    rng: random.Random,
    kills: int,
    creation: bool = False,
) -> tuple[int, bool, str]:
    total = reference[0]["total"]["steps"]
    report, kb, log, done = killed_job(folder, sites, total, rng, kills, creation)
    problems = []
    if report != reference[0]:
        problems.append("report")
    if kb_state(kb) != reference[1]:
        problems.append("knowledge base")
    if log_state(log) != reference[2]:
        problems.append("log")
    return done, not problems, ", ".join(problems)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--kills-per-trial", type=int, default=2)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--dir", type=Path, default=None, help="work folder (default: a temp)")
    parser.add_argument("--twin", choices=("kinematic", "mujoco"), default="kinematic")
    parser.add_argument(
        "--creation",
        type=float,
        default=1 / 3,
        help="share of trials whose first kill lands while the journal is made",
    )
    args = parser.parse_args()
    SIMULATE_EXTRA[:] = ["--twin", args.twin]
    import tempfile

    sys.path.insert(0, str(ROOT / "src"))
    rng = random.Random(args.seed)
    with tempfile.TemporaryDirectory() as tmp:
        base = args.dir or Path(tmp)
        base.mkdir(parents=True, exist_ok=True)
        sites = five_sites(base)
        ref_dir = base / "reference"
        ref_dir.mkdir(exist_ok=True)
        report, kb, log = run_job(ref_dir, sites)
        reference = (report, kb_state(kb), log_state(log))
        kills = ok = mismatch = 0
        started = time.perf_counter()
        for number in range(args.trials):
            folder = base / f"trial-{number}"
            folder.mkdir(exist_ok=True)
            creation = rng.random() < args.creation
            try:
                done, same, why = trial(
                    folder, sites, reference, rng, args.kills_per_trial, creation
                )
            except (RuntimeError, subprocess.CalledProcessError) as exc:
                done, same, why = 0, False, f"a command failed: {exc}"
            kills += done
            if same:
                ok += 1
            else:
                mismatch += 1
                print(f"trial {number}: mismatch in {why} ({folder})", file=sys.stderr)
        elapsed = time.perf_counter() - started
    print(f"five-site job on the {args.twin} twin: {report['total']['steps']} steps per run")
    hits = ", ".join(f"{k} {v}" for k, v in sorted(CREATION_HITS.items()))
    print(f"kills aimed at journal creation: {sum(CREATION_HITS.values())} ({hits or 'none'})")
    print(f"trials {args.trials}  kills {kills}  ok {ok}  mismatch {mismatch}  ({elapsed:.1f} s)")
    return 0 if mismatch == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
