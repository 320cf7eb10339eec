"""The operator station's server side: what one answered decision costs.

Runs the two-panel sheathing job on a knowledge base that has seen it once (so
every step is proposed) through the server's Job, three ways:

* ``two clicks``: the old flow, approve the proposal then approve its plan;
* ``one click``: approve the proposal with the plan shown with it;
* ``one click + 3D``: the same, with a page that asked for the cell model (joint
  angles by IK and plan previews in every state).

It prints the time per request (the lock, the session, the snapshot JSON) and
the state size, and the gzip ratio of the page's static files. Timings on a
shared machine are noisy: compare the rows of one run, not runs.

``--json`` measures the page instead (``operator_paint.py``): Debian Chromium
approves every decision of the taught job while 19 more operators are connected
(``operators``: 20), with WebGL on (SwiftShader) and, as the baseline of the same
run, with WebGL off; it prints ``painted_ms`` (click to the next decision painted)
and ``http_ms`` (click to the HTTP answer), median and p95, as JSON.

    .venv/bin/python benchmarks/operator_station.py [--repeat 5]
    .venv/bin/python benchmarks/operator_station.py --json [--operators 20]
"""

from __future__ import annotations

import argparse
import gzip
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from apprentice.jobs.run import run_site
from apprentice.knowledge.kb import open_kb
from apprentice.server.app import STATIC, Job
from apprentice.server.users import User

from builders import sheathing_teacher, two_panel_sheathing


def one_job(flow: str) -> dict[str, Any]:
    kb = open_kb(None)
    run_site(two_panel_sheathing(), sheathing_teacher(), kb)
    job = Job([two_panel_sheathing()], kb)
    if flow == "one click + 3D":
        job.cell_json()
    user = User("ana", "operator")
    times: list[float] = []
    sizes: list[int] = []
    requests = 0
    while job.session is not None and job.session.pending is not None:
        decision = job.decision_id
        assert decision is not None
        verb = "approve"
        if flow != "two clicks" and job.preview_plan is not None:
            verb = "approve_with_plan"
        shown = job.snapshot()  # what the page shows: its version and plan hash
        d = json.loads(shown.text)["state"]["decision"]
        plan = d["plan"] if d["kind"] == "plan" else (d.get("proposal") or {}).get("plan")
        start = time.perf_counter()
        snapshot = job.act(
            user,
            verb,  # type: ignore[arg-type]
            decision,
            version=d["version"],
            plan_hash=plan["hash"] if plan else None,
        )
        times.append((time.perf_counter() - start) * 1000)
        sizes.append(len(snapshot.text))
        requests += 1
    return {"times": times, "sizes": sizes, "requests": requests, "steps": job.session.steps}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--json", action="store_true", help="measure the page in Chromium")
    parser.add_argument("--operators", type=int, default=20, help="connected operators (--json)")
    args = parser.parse_args()
    if args.json:
        from operator_paint import measure

        print(json.dumps(measure(operators=args.operators), indent=2))
        return
    print("flow              requests  steps  median ms  p90 ms  state KB (median)")
    base = None
    for flow in ("two clicks", "one click", "one click + 3D"):
        times: list[float] = []
        sizes: list[int] = []
        result: dict[str, Any] = {}
        for _ in range(args.repeat):
            result = one_job(flow)
            times += result["times"]
            sizes += result["sizes"]
        times.sort()
        median = statistics.median(times)
        p90 = times[int(0.9 * (len(times) - 1))]
        if base is None:
            base = median * result["requests"]
        total = median * result["requests"]
        print(
            f"{flow:<17} {result['requests']:>8} {result['steps']:>6} {median:>10.2f} "
            f"{p90:>7.2f} {statistics.median(sizes) / 1024:>10.1f}   "
            f"(job: {total:.0f} ms, x{total / base:.2f} of two clicks)"
        )
    print("\nstatic file                  bytes     gzip   ratio")
    for path in ("vendor/three/three.core.js", "vendor/three/three.module.js", "app.js"):
        body = (STATIC / path).read_bytes()
        packed = len(gzip.compress(body, compresslevel=6, mtime=0))
        print(f"{path:<28} {len(body):>8} {packed:>8} {packed / len(body):>6.2f}")


if __name__ == "__main__":
    main()
