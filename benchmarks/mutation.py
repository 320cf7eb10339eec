"""Mutation testing of the safety logic: do the tests notice when a rule is broken?

    python benchmarks/mutation.py [--json] [--keep DIR] [--max-children N]

Runs mutmut (https://pypi.org/project/mutmut/, the ``test`` extra) over the code
that decides what may run without a person - the approval policies, confident
supervision, the preconditions and the failure watch - against the tests written
for it. mutmut changes one thing at a time (``<`` to ``<=``, ``and`` to ``or``, a
constant, a returned value) and runs the tests that cover the changed function;
a mutant the tests do not notice *survives*: a broken rule nothing would catch.

The run happens in a scratch copy of the repository (the worktree is never
touched). Prints, per file, mutants killed / survived / other (timeouts, suspicious
or skipped), then every survivor with its diff; exits 1 when any mutant in the
approval or precondition rules survives. Counts are exact for a given source; the
seconds are those of a shared 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]

#: The rules under test, and the group each belongs to.
TARGETS: dict[str, str] = {
    "src/apprentice/sequencing/approval.py": "approval",
    "src/apprentice/sequencing/confidence.py": "approval",
    "src/apprentice/sequencing/preconditions.py": "precondition",
    "src/apprentice/primitives/conditions.py": "precondition",
    "src/apprentice/sequencing/watch.py": "failure watch",
}
#: The tests that guard them (fast: the whole selection runs in seconds).
TESTS = ("tests/test_safety_rules.py",)
#: What each mutmut exit status means (mutmut's own table).
STATUS = {1: "killed", 3: "killed", -24: "timeout", 152: "timeout", 0: "survived", 5: "no tests"}


def _setup(work: Path) -> None:
    for name in ("src", "tests"):
        shutil.copytree(
            ROOT / name,
            work / name,
            ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info"),
        )
    # pytest's settings without the packaging (mutmut reads [mutmut] from setup.cfg then).
    (work / "pytest.ini").write_text(
        "[pytest]\ntestpaths = tests\naddopts = -p no:cacheprovider\n", encoding="utf-8"
    )
    lines = ["[mutmut]", "source_paths = src", "only_mutate ="]
    lines += [f"    {target}" for target in TARGETS]
    lines += ["pytest_add_cli_args_test_selection ="]
    lines += [f"    {test}" for test in TESTS]
    lines += ["also_copy =", "    pytest.ini", "mutate_only_covered_lines = false"]
    (work / "setup.cfg").write_text("\n".join(lines) + "\n", encoding="utf-8")


def _results(work: Path) -> dict[str, dict[str, Any]]:
    """Per source file: the mutants and their status, from mutmut's meta files."""
    out: dict[str, dict[str, Any]] = {}
    for target in TARGETS:
        meta = work / "mutants" / (target + ".meta")
        counts = {"killed": 0, "survived": 0, "other": 0}
        survivors: list[str] = []
        if meta.is_file():
            data = json.loads(meta.read_text(encoding="utf-8"))
            for name, code in sorted(data.get("exit_code_by_key", {}).items()):
                status = STATUS.get(code, "other") if code is not None else "other"
                if status == "killed":
                    counts["killed"] += 1
                elif status == "survived":
                    counts["survived"] += 1
                    survivors.append(name)
                else:
                    counts["other"] += 1
        out[target] = {"group": TARGETS[target], **counts, "survivors": survivors}
    return out


def _diff(work: Path, mutant: str, env: dict[str, str]) -> str:
    shown = subprocess.run(
        [sys.executable, "-m", "mutmut", "show", mutant],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    lines = [line for line in shown.stdout.splitlines() if line.startswith(("-", "+"))]
    return "\n".join(line for line in lines if not line.startswith(("---", "+++")))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--keep", help="run in this directory and keep it (default: a temp dir)")
    parser.add_argument("--max-children", type=int, default=2, help="parallel mutants (2 cores)")
    args = parser.parse_args(argv)
    scratch = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="apprentice-mut-"))
    if scratch.exists() and any(scratch.iterdir()):
        shutil.rmtree(scratch)
    scratch.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONPATH": str(scratch / "mutants" / "src"), "MUJOCO_GL": "egl"}
    env.pop("PYTEST_ADDOPTS", None)
    try:
        _setup(scratch)
        # On sys.path before mutmut writes it: a directory missing when Python starts is
        # cached as "nothing here", and the tests would import another apprentice.
        (scratch / "mutants" / "src").mkdir(parents=True)
        started = time.perf_counter()
        cpu = time.process_time()
        run = subprocess.run(
            [sys.executable, "-m", "mutmut", "run", "--max-children", str(args.max_children)],
            cwd=scratch,
            env=env,
            capture_output=True,
            text=True,
            check=False,
        )
        seconds = time.perf_counter() - started
        (scratch / "mutmut-run.log").write_text(run.stdout + run.stderr, encoding="utf-8")
        children = os.times()
        child_cpu = children.children_user + children.children_system
        results = _results(scratch)
        if not any(r["killed"] + r["survived"] + r["other"] for r in results.values()):
            sys.stderr.write(run.stdout[-3000:] + run.stderr[-3000:])
            sys.stderr.write("mutation.py: mutmut produced no results (see above)\n")
            return 2
        diffs = {
            name: _diff(scratch, name, env) for r in results.values() for name in r["survivors"]
        }
    finally:
        if not args.keep:
            shutil.rmtree(scratch, ignore_errors=True)
    rules = [r for r in results.values() if r["group"] in ("approval", "precondition")]
    surviving_rules = sum(r["survived"] for r in rules)
    report = {
        "files": results,
        "killed": sum(r["killed"] for r in results.values()),
        "survived": sum(r["survived"] for r in results.values()),
        "other": sum(r["other"] for r in results.values()),
        "survived_in_approval_and_precondition_rules": surviving_rules,
        "seconds": round(seconds, 1),
        "cpu_seconds": round(child_cpu + time.process_time() - cpu, 1),
    }
    if args.json:
        sys.stdout.write(json.dumps({**report, "diffs": diffs}) + "\n")
        return 1 if surviving_rules else 0
    print(f"mutmut over the safety logic, tests: {', '.join(TESTS)}")
    print(f"  {'file':<46}{'group':<15}{'killed':>8}{'survived':>10}{'other':>7}")
    for target, r in results.items():
        print(
            f"  {target.removeprefix('src/apprentice/'):<46}{r['group']:<15}"
            f"{r['killed']:>8}{r['survived']:>10}{r['other']:>7}"
        )
    print(
        f"  total: {report['killed']} killed, {report['survived']} survived, "
        f"{report['other']} other; survived in the approval and precondition rules: "
        f"{surviving_rules}"
    )
    for name, diff in diffs.items():
        print(f"\nsurvivor {name}\n{diff}")
    print(
        f"\n{seconds:.0f} s wall, {report['cpu_seconds']:.0f} s CPU "
        "(2 cores shared with other work: timings are noisy)"
    )
    return 1 if surviving_rules else 0


if __name__ == "__main__":
    sys.exit(main())
