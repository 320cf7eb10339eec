"""Benchmark: the BIM commands as users run them, on a house-sized framing job.

The input is a generated framing IFC (tests/ifc_walls.py, ifcopenshell.api): 73 walls
of 12 ft, each in an IfcElementAssembly, with a framed window (kings, jacks, header,
sill, cripples), a double top plate and gypsum board on the back: 1,752 members and
panels, about 19,500 fasteners from the rules (more than the 13,824 of the issue's
house). The walls stand in one line, so the job fits a cell whose arms run on a 300 m
track (a rules copy with `cell.track_length: 300`; the shipped 12 m track refuses it).

Timed, each as a fresh process exactly as typed by a user (wall clock):

* ``apprentice bim frame house.ifc --rules R --out job.yaml``  (target <= 5 s)
* ``apprentice bim frame house.ifc --rules R --out job.ifc``   (the robot-ready export)
* ``apprentice bim import job.ifc --out back.yaml``           (target <= 3 s)
* ``apprentice bim validate job.ifc``                          (schema + express rules;
  the first run compiles IfcOpenShell's where-rules and caches them: timed apart as
  ``validate_cold_s``, the rest as ``validate_s``, goal <= ``import_s``)

Baselines in the same run, the strongest simple ones: a process that only imports
IfcOpenShell and parses the same file (``ifcopenshell.open``), and one that only loads
the YAML it wrote (``load_site``). Figures are medians of ``--repeat`` runs; the
machine may be shared, so read ratios to the baselines rather than absolute seconds.

    .venv/bin/python benchmarks/ifc.py [--walls 73] [--repeat 3] [--no-validate] [--json]

``--json`` prints one JSON object (``frame_s``, ``frame_ifc_s``, ``import_s``,
``validate_s``, ``validate_cold_s``, the baselines and the input's size) after the table.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

from ifc_walls import IN, Opening, author_wall

TARGETS: dict[str, float] = {"frame": 5.0, "import": 3.0}  # validate: <= import, set below


def _run(args: list[str], env: dict[str, str] | None = None) -> float:
    start = time.perf_counter()
    done = subprocess.run(args, capture_output=True, text=True, check=False, env=env)
    elapsed = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"failed ({done.returncode}): {' '.join(args)}\n{done.stderr}")
    return elapsed


def _median(args: list[str], repeat: int) -> float:
    return statistics.median(_run(args) for _ in range(repeat))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--walls", type=int, default=73)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--no-validate", action="store_true")
    parser.add_argument("--json", action="store_true", help="also print one JSON object")
    args = parser.parse_args()
    py = sys.executable
    cli = [py, "-m", "apprentice.cli", "bim"]
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        house = author_wall(
            work / "house.ifc",
            walls=args.walls,
            openings=[Opening(40 * IN, 76 * IN, 36 * IN, 84 * IN)],
            double_top=True,
            panels=("back",),
        )
        rules_text = (REPO / "src/apprentice/data/rules/wood-framing.yaml").read_text()
        rules = work / "rules.yaml"
        rules.write_text(rules_text.replace("track_length: 12.0", "track_length: 300.0"))
        from apprentice.bim.framing import frame_ifc

        result = frame_ifc(house, rules)
        members, fasteners = result.counts["targets"], result.counts["fasteners"]
        print(
            f"input: {house.stat().st_size / 1e6:.1f} MB IFC4, {args.walls} walls, "
            f"{members} members and panels -> {fasteners} fasteners, "
            f"{len(result.site.components)} components"
        )
        job_yaml, job_ifc, back = work / "job.yaml", work / "job.ifc", work / "back.yaml"
        rows: list[tuple[str, float, float | None, str]] = []
        parse_house = _median(
            [py, "-c", f"import ifcopenshell; ifcopenshell.open({str(house)!r})"], args.repeat
        )
        frame = _median(
            [*cli, "frame", str(house), "--rules", str(rules), "--out", str(job_yaml)], args.repeat
        )
        rows.append(("bim frame -> .yaml", frame, parse_house, "frame"))
        frame_ifc_s = _median(
            [*cli, "frame", str(house), "--rules", str(rules), "--out", str(job_ifc)], args.repeat
        )
        rows.append(("bim frame -> .ifc", frame_ifc_s, parse_house, ""))
        parse_job = _median(
            [py, "-c", f"import ifcopenshell; ifcopenshell.open({str(job_ifc)!r})"], args.repeat
        )
        imported = _median([*cli, "import", str(job_ifc), "--out", str(back)], args.repeat)
        rows.append(("bim import", imported, parse_job, "import"))
        load_yaml = _median(
            [py, "-c", f"from apprentice.site.file import load_site; load_site({str(back)!r})"],
            args.repeat,
        )
        rows.append(("load_site(back.yaml) (baseline)", load_yaml, None, ""))
        figures: dict[str, float | int] = {
            "walls": args.walls,
            "members": members,
            "fasteners": fasteners,
            "house_mb": round(house.stat().st_size / 1e6, 2),
            "job_mb": round(job_ifc.stat().st_size / 1e6, 2),
            "parse_house_s": round(parse_house, 3),
            "parse_job_s": round(parse_job, 3),
            "frame_s": round(frame, 3),
            "frame_ifc_s": round(frame_ifc_s, 3),
            "import_s": round(imported, 3),
            "load_yaml_s": round(load_yaml, 3),
        }
        if not args.no_validate:
            with tempfile.TemporaryDirectory() as cache:  # a cold where-rule cache first
                env = {**os.environ, "XDG_CACHE_HOME": cache}
                cold = _run([*cli, "validate", str(job_ifc)], env)
                validate = statistics.median(
                    _run([*cli, "validate", str(job_ifc)], env) for _ in range(args.repeat)
                )
            rows.append(("bim validate (cold rule cache)", cold, parse_job, ""))
            rows.append(("bim validate", validate, parse_job, "validate"))
            figures["validate_cold_s"] = round(cold, 3)
            figures["validate_s"] = round(validate, 3)
            TARGETS["validate"] = imported
        print(f"parse only (ifcopenshell.open): house {parse_house:.2f} s, job {parse_job:.2f} s")
        print(f"{'command':<34}{'seconds':>9}{'x parse':>9}  target")
        for name, seconds, base, target in rows:
            ratio = f"{seconds / base:>9.1f}" if base else f"{'':>9}"
            goal = TARGETS.get(target)
            verdict = f"<= {goal:g} s {'ok' if seconds <= goal else 'OVER'}" if goal else ""
            print(f"{name:<34}{seconds:>9.2f}{ratio}  {verdict}")
        if args.json:
            figures["frame_ok"] = int(frame <= TARGETS["frame"])
            figures["import_ok"] = int(imported <= TARGETS["import"])
            if "validate_s" in figures:
                figures["validate_ok"] = int(figures["validate_s"] <= imported)
            print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
