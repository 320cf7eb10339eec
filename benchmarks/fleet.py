"""A fleet of robots recording into one PostgreSQL knowledge base at once.

Run:  .venv/bin/python benchmarks/fleet.py [--json] [--url postgresql://postgres@127.0.0.1:5432/postgres]
      [--robots 8] [--decisions 3000]

The URL names the server (its database is only used to create a scratch database
``apprentice_fleet_bench_<pid>`` next to it, which is dropped afterwards). First the
three case studies of Table 10 are run once with the simulated co-worker and logged:
those are the recorded jobs. Then ``--robots`` processes replay them against the one
database, each decision as a real robot takes it: the exact lookup of its SDA (one
query), then the recording (one statement: provenance + UPSERT, exactly once by
decision id ``robot:job:step``), acknowledged only when PostgreSQL committed it.
Every robot starts together and repeats the jobs until it has made ``--decisions``.

Printed: robots, decisions (acknowledged, all robots), decisions_per_s (wall clock
from the common start to the last robot's end), lost (acknowledged decisions whose
id is not in the database, plus any difference between the summed counts and the
provenance lines), p99_ms (one decision: lookup + record), killed (``--kill`` robots
are sent SIGKILL mid-run; their acknowledged decisions, written to a file as each is
acknowledged, count in ``lost``). Then ``fuzzy``: ``--fuzzy-keys`` transit keys are
bulk-loaded (COPY, the key-set tables filled set-based) and Table 6's nearest-key
query (the cube GiST index) is timed on random keys, p50/p99; and ``sync``: a cache
of that database pulls 1,000 new mappings incrementally (``incremental_s``), against
its first, full pull in the same run (``full_s``). The machine is shared (2 cores,
other jobs): the load average is printed on stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def recorded_jobs() -> list[list[dict[str, Any]]]:
    """The three case studies, run once and logged: (session, sda, primitive, by) lines."""
    from apprentice.jobs.run import run_site
    from apprentice.knowledge import open_kb
    from apprentice.sequencing.log import JsonlLog, read_log

    from builders import case_teacher, panel_site, timber_site

    jobs = []
    kb = open_kb(None)
    with tempfile.TemporaryDirectory() as tmp:
        for i, site in enumerate((panel_site("nailing"), panel_site("screwing"), timber_site())):
            path = Path(tmp) / f"job{i}.jsonl"
            recorder = JsonlLog(str(path))
            run_site(site, case_teacher(), kb, observers=[recorder])
            recorder.close()
            lines = [line for line in read_log(str(path)) if line["decided_by"] != "default"]
            jobs.append(
                [
                    {k: line[k] for k in ("session", "sda", "primitive", "decided_by", "by")}
                    for line in lines
                ]
            )
    return jobs


def worker(url: str, robot: str, decisions: int, jobs_file: str, cache: bool) -> None:
    acks = open(f"{jobs_file}.{robot}.acks", "w")  # noqa: SIM115 - survives a SIGKILL
    from apprentice.knowledge.cache import CachedStore
    from apprentice.knowledge.kb import KnowledgeBase
    from apprentice.knowledge.postgres import PostgresStore
    from apprentice.scene.sda import methods_key, parse_transit_key

    jobs = json.loads(Path(jobs_file).read_text())
    if cache:  # lookups from the robot's local cache, decisions to the database
        tmp = tempfile.mkdtemp()
        cached = CachedStore(url, Path(tmp) / "cache.sqlite", warn=False)
        kb = KnowledgeBase(cached, location=url)
    else:
        kb = KnowledgeBase(PostgresStore(url, pool_size=1), location=url)
    steps = []
    for j, job in enumerate(jobs):
        for s, line in enumerate(job):
            methods = ""
            if line["session"] in ("TM", "TC", "TF"):
                methods = methods_key(parse_transit_key(line["sda"]))
            steps.append((j, s, line, methods))
    print("ready", flush=True)
    sys.stdin.readline()  # the common start
    latencies = []
    acknowledged = []
    clock = time.perf_counter
    cpu_start = os.times()
    start = clock()
    n = 0
    round_ = 0
    while n < decisions:
        for j, s, line, methods in steps:
            if n >= decisions:
                break
            decision_id = f"{robot}:{round_}.{j}:{s}"
            t0 = clock()
            kb.entries(line["session"], line["sda"])
            kb.record(
                line["session"],
                line["sda"],
                line["primitive"],
                methods=methods,
                robot=robot,
                coworker=line["by"],
                decided_by=line["decided_by"],
                decision_id=decision_id,
            )
            latencies.append(clock() - t0)
            acknowledged.append(decision_id)
            acks.write(decision_id + "\n")
            acks.flush()
            n += 1
        round_ += 1
    elapsed = clock() - start
    # CPU spent on this robot's decisions: the robot process and its database backend
    # (same machine), to tell CPU starvation from the database's own limits.
    store = kb.store.remote if isinstance(kb.store, CachedStore) else kb.store
    assert isinstance(store, PostgresStore)
    backend = store._run("SELECT pg_backend_pid()", fetch="one")[0]
    ticks = os.sysconf("SC_CLK_TCK")
    with open(f"/proc/{backend}/stat") as handle:
        fields = handle.read().rsplit(")", 1)[1].split()
    server_cpu = (int(fields[11]) + int(fields[12])) / ticks
    times = os.times()
    kb.close()
    print(
        json.dumps(
            {
                "latencies": latencies,
                "acknowledged": acknowledged,
                "elapsed": elapsed,
                "client_cpu": times.user + times.system - cpu_start.user - cpu_start.system,
                "server_cpu": server_cpu,
            }
        )
    )


def fuzzy(url: str, keys: int) -> dict[str, Any]:
    """Bulk-load ``keys`` transit keys of one method group; time Table 6's query."""
    import psycopg

    from apprentice.knowledge.pg_schema import group_of
    from apprentice.knowledge.postgres import PostgresStore

    group = group_of("TF", "1+2+3")
    rng = random.Random(22)
    side = max(2, round(keys ** (1 / 3)) + 1)
    actions = ("start_cutting", "start_drilling")
    t0 = time.perf_counter()
    with psycopg.connect(url, autocommit=True) as conn:
        conn.execute("ALTER TABLE apprentice.knowledge DISABLE TRIGGER USER")
        seen: set[tuple[int, int, int]] = set()
        with (
            conn.cursor() as cur,
            cur.copy(
                "COPY apprentice.knowledge (session, sda, action, methods, n1, n2, n3, point, "
                "count, last_seq) FROM STDIN"
            ) as copy,
        ):
            while len(seen) < keys:
                v = (rng.randrange(side), rng.randrange(side), rng.randrange(side))
                if v in seen:
                    continue
                seen.add(v)
                copy.write_row(
                    (
                        "TF",
                        f"1:{v[0]},2:{v[1]},3:{v[2]}",
                        rng.choice(actions),
                        "1+2+3",
                        *v,
                        f"({group}, {v[0]}, {v[1]}, {v[2]}),"
                        f"({group + 0.25}, {v[0] + 0.25}, {v[1] + 0.25}, {v[2] + 0.25})",
                        rng.randint(1, 3),
                        len(seen),
                    )
                )
        conn.execute("ALTER TABLE apprentice.knowledge ENABLE TRIGGER USER")
        conn.execute(
            "INSERT INTO apprentice.keys SELECT session, sda, min(methods), "
            "array_agg(action ORDER BY action) FROM apprentice.knowledge "
            "WHERE methods <> '' GROUP BY session, sda ON CONFLICT DO NOTHING"
        )
        conn.execute(
            "INSERT INTO apprentice.keysets SELECT session, methods, actions, count(*) "
            "FROM apprentice.keys GROUP BY 1, 2, 3 ON CONFLICT (session, methods, actions) "
            "DO UPDATE SET keys = excluded.keys"
        )
        conn.execute("SELECT setval('apprentice.kb_seq', %s)", (len(seen) + 1,))
        conn.execute("ANALYZE apprentice.knowledge")
    log(f"fuzzy: {keys:,} keys loaded in {time.perf_counter() - t0:.1f} s")
    store = PostgresStore(url, pool_size=1)
    times = []
    for _ in range(300):
        wanted = [rng.randrange(side + 4), rng.randrange(side + 4), rng.randrange(side + 4)]
        exclude = ",".join(f"{i + 1}:{v}" for i, v in enumerate(wanted))
        t = time.perf_counter()
        store.nearest("TF", "1+2+3", exclude, wanted, actions)
        times.append(time.perf_counter() - t)
    store.close()
    times.sort()
    return {
        "keys": keys,
        "p50_ms": round(times[len(times) // 2] * 1e3, 3),
        "p99_ms": round(times[int(0.99 * len(times))] * 1e3, 3),
    }


def sync(url: str) -> dict[str, Any]:
    """A cache's first (full) pull, then 1,000 new mappings pulled incrementally."""
    from apprentice.knowledge.base import Provenance
    from apprentice.knowledge.cache import CachedStore
    from apprentice.knowledge.postgres import PostgresStore

    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        cache = CachedStore(url, Path(tmp) / "cache.sqlite", warn=False)
        full = time.perf_counter() - t
        keys = cache.size()
        writer = PostgresStore(url, pool_size=1)
        for i in range(1000):
            sda = f"MT={i},RR=9"
            writer.record(
                "M", sda, "", "Grasp", Provenance("M", sda, "Grasp", "other", "x", "d", "ok", "")
            )
        writer.close()
        t = time.perf_counter()
        pulled = cache.pull()
        incremental = time.perf_counter() - t
        assert pulled == 1000, pulled
        cache.close()
    log(f"sync: full pull of {keys:,} keys {full:.2f} s, incremental 1,000 {incremental:.3f} s")
    return {"keys": keys, "incremental_s": round(incremental, 3), "full_s": round(full, 2)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--url", default="postgresql://postgres@127.0.0.1:5432/postgres")
    parser.add_argument("--robots", type=int, default=8)
    parser.add_argument("--decisions", type=int, default=3000, help="per robot")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--kill", type=int, default=2, help="robots sent SIGKILL mid-run")
    parser.add_argument("--fuzzy-keys", type=int, default=100_000)
    parser.add_argument(
        "--cache", action="store_true", help="robots read from a local cache (--cache FILE)"
    )
    parser.add_argument("--worker", nargs=3, metavar=("ROBOT", "N", "JOBS"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args.url, args.worker[0], int(args.worker[1]), args.worker[2], args.cache)
        return

    import psycopg

    from apprentice.knowledge.postgres import PostgresStore

    log(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    from urllib.parse import urlsplit, urlunsplit

    name = f"apprentice_fleet_bench_{os.getpid()}"
    parts = urlsplit(args.url)  # keep any ?options=... (e.g. commit_delay) for the robots
    with psycopg.connect(args.url, autocommit=True) as admin:
        admin.execute(f'CREATE DATABASE "{name}"')
    url = urlunsplit(parts._replace(path=f"/{name}"))
    try:
        PostgresStore(url).close()  # the schema, before the robots race
        jobs = recorded_jobs()
        with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as handle:
            json.dump(jobs, handle)
            jobs_file = handle.name
        log(
            f"recorded jobs: {len(jobs)} case studies, "
            f"{sum(len(j) for j in jobs)} recorded decisions per round"
        )
        robots = [
            subprocess.Popen(
                [
                    sys.executable,
                    __file__,
                    "--url",
                    url,
                    "--worker",
                    f"robot-{i + 1}",
                    str(args.decisions),
                    jobs_file,
                    *(["--cache"] if args.cache else []),
                ],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                text=True,
            )
            for i in range(args.robots)
        ]
        for r in robots:
            assert r.stdout is not None and r.stdout.readline().strip() == "ready"
        start = time.perf_counter()
        for r in robots:
            assert r.stdin is not None
            r.stdin.write("go\n")
            r.stdin.flush()
        victims = robots[: args.kill]
        time.sleep(1.0)
        for r in victims:
            r.send_signal(signal.SIGKILL)
        results = []
        acknowledged = []
        for i, r in enumerate(robots):
            out, _ = r.communicate()
            if r in victims:
                acks = Path(f"{jobs_file}.robot-{i + 1}.acks").read_text().split()
                acknowledged += acks
                continue
            if r.returncode != 0:
                raise SystemExit(f"a robot failed (exit {r.returncode})")
            results.append(json.loads(out))
            acknowledged += results[-1]["acknowledged"]
        wall = time.perf_counter() - start
        for leftover in Path(jobs_file).parent.glob(Path(jobs_file).name + ".*.acks"):
            leftover.unlink()
        os.unlink(jobs_file)
        latencies = sorted(t for res in results for t in res["latencies"])
        with psycopg.connect(url, autocommit=True) as conn:
            stored = {
                row[0]
                for row in conn.execute("SELECT decision_id FROM apprentice.provenance").fetchall()
            }
            (counted,) = conn.execute(
                "SELECT coalesce(sum(count), 0) FROM apprentice.knowledge"
            ).fetchone()
        lost = sum(1 for d in acknowledged if d not in stored) + abs(int(counted) - len(stored))
        p99 = latencies[min(len(latencies) - 1, int(0.99 * len(latencies)))]
        result = {
            "robots": args.robots,
            "decisions": len(acknowledged),
            "decisions_per_s": round(len(acknowledged) / wall, 1),
            "lost": lost,
            "p99_ms": round(p99 * 1e3, 2),
            "killed": len(victims),
        }
        cpu = sum(r["client_cpu"] + r["server_cpu"] for r in results)
        log(
            f"CPU: robots {sum(r['client_cpu'] for r in results):.1f} s + their database "
            f"backends {sum(r['server_cpu'] for r in results):.1f} s = "
            f"{cpu / len(acknowledged) * 1e3:.2f} ms per decision, i.e. "
            f"{len(acknowledged) / cpu * (os.cpu_count() or 1):,.0f} decisions/s if all "
            f"{os.cpu_count()} cores were ours"
        )
        log(
            f"{args.robots} robots, {len(acknowledged):,} decisions in {wall:.1f} s: "
            f"{result['decisions_per_s']:,} decisions/s (goal >= 2,000), lost {lost}, "
            f"p50 {latencies[len(latencies) // 2] * 1e3:.2f} ms, p99 {result['p99_ms']} ms; "
            f"load average {os.getloadavg()[0]:.1f}"
        )
        result["fuzzy"] = fuzzy(url, args.fuzzy_keys)
        result["sync"] = sync(url)
    finally:
        with psycopg.connect(args.url, autocommit=True) as admin:
            admin.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
    if args.json:
        print(json.dumps(result))
    else:
        print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
