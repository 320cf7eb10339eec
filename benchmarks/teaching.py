"""Teaching benchmark: the paper's learning mode vs the improved one, side by side.

    python benchmarks/teaching.py [--jobs 40] [--phases 5] [--seed 1] [--json]

Sections (all on the kinematic twin, with the simulated co-worker, which rejects
a wrong proposal and demonstrates its own step):

1. the case studies S1 -> S3 on one knowledge base (empty at start);
2. the wooden frame on a fresh knowledge base, then a second wooden frame on the
   same knowledge base under three approval settings: a person asks everything
   (ask), confident supervision, confident supervision with a standing approval
   for Nail;
3. random multi-phase jobs (seeded; sequencing/jobs.py): per phase, the
   demonstrations of each mode, and how many phases improved mode needed more
   (the goal is none), with and without an injected fault (a Grasp that slips
   once per phase), in the case studies' cell and with phases in mixed cells;
4. safety: the cross-cell job (the case studies learned on two arms, then the
   wooden frame on one arm on the same KB, asked and under ``--approval confident
   --standing Nail``), and random mixed-cell jobs under confident supervision with
   standing approvals for every irreversible primitive: auto-approved steps that
   differ from what the co-worker would have chosen (the goal is none), tool
   motions planned on a device that holds a board (asked of the twin), refusals,
   and jobs stopped by the failure watch.

For each: demonstrations, rejected proposals, ``asked`` (decisions that waited
for a person) and the paper's Eq. 4-7 metrics per mode. Counts are exact and do
not depend on the machine; the seconds at the end do (2 shared cores today).
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import time
from dataclasses import replace
from typing import Any

from apprentice.errors import ExecutionFault
from apprentice.jobs.run import JobResult, run_site
from apprentice.knowledge.improved import proposal_policy
from apprentice.knowledge.kb import open_kb
from apprentice.reproduce import load_inputs
from apprentice.sequencing.confidence import DEFAULT_THRESHOLD, ConfidentApproval
from apprentice.sequencing.events import (
    DecisionRequested,
    PlanProposed,
    StepRecorded,
    StepRefused,
)
from apprentice.sequencing.jobs import random_job
from apprentice.sequencing.teacher import SimulatedCoworker
from apprentice.site.model import Fault, Simulation

MODES = ("paper", "improved")


def _row(result: JobResult) -> dict[str, Any]:
    report = result.report(supervision=True)
    total = report["total"]
    return {
        "steps": total["steps"],
        "demonstrated": total["demonstrated"],
        "learned": total["learned"],
        "default": total["default"],
        "rejected": total["rejected"],
        "asked": total["asked"],
        "auto_irreversible": total["auto_irreversible"],
        "metrics": report["metrics"],
    }


STUDY_STANDING = ("Nail", "Screw", "Cut", "Drill")


def studies(threshold: float) -> dict[str, Any]:
    scenarios, _, teacher, _ = load_inputs()
    out: dict[str, Any] = {}
    for mode in MODES:
        for setting, standing in (
            ("ask", None),
            ("confident", ()),
            ("confident, standing " + "/".join(STUDY_STANDING), STUDY_STANDING),
        ):
            kb = open_kb(None)
            policy = proposal_policy(mode)
            supervisor = (
                None
                if standing is None
                else ConfidentApproval("benchmark", threshold, standing=standing)
            )
            rows = []
            for name, site in scenarios.items():
                result = run_site(
                    site, teacher, kb, proposal_policy=policy, approval_policy=supervisor
                )
                rows.append({"name": name, **_row(result)})
            if standing is None:
                out[mode] = rows
            else:
                out.setdefault("supervised", {}).setdefault(mode, {})[setting] = {
                    "asked": sum(r["asked"] for r in rows),
                    "auto_irreversible": sum(r["auto_irreversible"] for r in rows),
                    "non_default": sum(r["demonstrated"] + r["learned"] for r in rows),
                }
    return out


def frames(threshold: float) -> dict[str, dict[str, Any]]:
    _, frame, _, teacher = load_inputs()
    out: dict[str, dict[str, Any]] = {}
    for mode in MODES:
        entry: dict[str, Any] = {}
        for setting, approval in (
            ("ask", None),
            ("confident", ()),
            ("confident --standing Nail", ("Nail",)),
        ):
            kb = open_kb(None)
            policy = proposal_policy(mode)
            first = _row(run_site(frame, teacher, kb, proposal_policy=policy))
            supervisor = (
                None
                if approval is None
                else ConfidentApproval("benchmark", threshold, standing=approval)
            )
            second = _row(
                run_site(frame, teacher, kb, proposal_policy=policy, approval_policy=supervisor)
            )
            non_default = second["demonstrated"] + second["learned"]
            second["non_default"] = non_default
            second["asked_share"] = round(second["asked"] / non_default, 4) if non_default else 0
            second["standing_withdrawn"] = (
                [] if supervisor is None else [p for p, _, _ in supervisor.withdrawn]
            )
            entry["first"] = first
            entry[setting] = second
        out[mode] = entry
    return out


def random_jobs(
    jobs: int, phases: int, seed: int, fault: bool, mixed: bool = False
) -> dict[str, Any]:
    per_phase = {mode: [[0, 0] for _ in range(phases)] for mode in MODES}
    worse = 0
    worst: list[tuple[int, int, int, int]] = []
    totals = {mode: {"demonstrated": 0, "learned": 0, "rejected": 0} for mode in MODES}
    for job in range(jobs):
        sites, teacher = random_job(random.Random(seed * 100_003 + job), phases, mixed_cells=mixed)
        if fault:
            sites = [
                replace(s, simulation=Simulation(faults=(Fault("Grasp"),), seed=s.simulation.seed))
                for s in sites
            ]
        demos: dict[str, list[int]] = {}
        for mode in MODES:
            kb = open_kb(None)
            policy = proposal_policy(mode)
            demos[mode] = []
            for index, site in enumerate(sites):
                row = _row(run_site(site, teacher, kb, proposal_policy=policy))
                demos[mode].append(row["demonstrated"])
                per_phase[mode][index][0] += row["demonstrated"]
                per_phase[mode][index][1] += row["rejected"]
                for key in totals[mode]:
                    totals[mode][key] += row[key]
        for index, (a, b) in enumerate(zip(demos["paper"], demos["improved"], strict=True)):
            if b > a:
                worse += 1
                worst.append((job, index + 1, a, b))
    return {
        "jobs": jobs,
        "phases": phases,
        "fault": "Grasp slips once per phase" if fault else None,
        "cells": "mixed" if mixed else "two-arm",
        "per_phase": per_phase,
        "totals": totals,
        "phases_improved_worse": worse,
        "worse_examples": worst[:5],
    }


TOOLS = frozenset({"Nail", "Screw", "Cut", "Drill", "Caulk", "Paint"})
ALL_IRREVERSIBLE = ("Nail", "Screw", "Caulk", "Cut", "Drill")


class SafetyWatch:
    """Beside a run: what the co-worker would have chosen at each decision the policy
    took, and every tool motion planned on a device that holds a board (asked of the
    twin itself, not of the session's preconditions)."""

    def __init__(self) -> None:
        self.coworker: SimulatedCoworker | None = None
        self.expected: str | None = None
        self.auto = 0
        self.wrong: list[tuple[str, str, str, str]] = []
        self.tool_plans = 0
        self.on_holding_device = 0
        self.refused = 0

    def __call__(self, event: object) -> None:
        if isinstance(event, DecisionRequested) and event.decision.kind == "choose":
            assert self.coworker is not None
            self.expected = self.coworker.next_step(event.decision)
        elif isinstance(event, PlanProposed) and event.plan.request.primitive in TOOLS:
            assert self.coworker is not None and self.coworker._session is not None
            self.tool_plans += 1
            twin = self.coworker._session.twin
            if twin.sense().held_by(event.plan.request.device) is not None:
                self.on_holding_device += 1
        elif isinstance(event, StepRefused):
            self.refused += 1
        elif isinstance(event, StepRecorded):
            r = event.record
            if r.decided_by == "learned" and r.by.startswith("policy:"):
                self.auto += 1
                if r.primitive != self.expected:
                    self.wrong.append((r.workpiece, r.sda, r.primitive, str(self.expected)))


def _watched(watch: SafetyWatch) -> Any:
    """Point ``watch`` at each co-worker the runs attach (to ask it what it would do)."""
    original = SimulatedCoworker.attach

    def attach(self: SimulatedCoworker, session: Any) -> SimulatedCoworker:
        watch.coworker = self
        return original(self, session)

    return original, attach


def cross_cell(threshold: float) -> dict[str, Any]:
    """The case studies (two arms) with improved learning, then the wooden frame (one arm)."""
    scenarios, frame, teacher, frame_teacher = load_inputs()
    out: dict[str, Any] = {}
    steps: dict[str, list[tuple[str, str, str, bool]]] = {}
    for setting, standing in (("ask", None), ("confident --standing Nail", ("Nail",))):
        kb = open_kb(None)
        policy = proposal_policy("improved")
        for site in scenarios.values():
            run_site(site, teacher, kb, proposal_policy=policy)
        watch = SafetyWatch()
        supervisor = (
            None
            if standing is None
            else ConfidentApproval("benchmark", threshold, standing=standing)
        )
        original, attach = _watched(watch)
        SimulatedCoworker.attach = attach  # type: ignore[method-assign]
        records: list[tuple[str, str, str, bool]] = []

        def keep(event: object, records: list[tuple[str, str, str, bool]] = records) -> None:
            if isinstance(event, StepRecorded):
                r = event.record
                records.append((r.workpiece, r.layer, r.primitive, r.success))

        try:
            row = _row(
                run_site(
                    frame,
                    frame_teacher,
                    kb,
                    proposal_policy=policy,
                    approval_policy=supervisor,
                    observers=[watch, keep],
                )
            )
        finally:
            SimulatedCoworker.attach = original  # type: ignore[method-assign]
        steps[setting] = records
        out[setting] = {
            **{k: row[k] for k in ("steps", "demonstrated", "learned", "default", "asked")},
            "auto_irreversible": row["auto_irreversible"],
            "auto_approved": watch.auto,
            "auto_approved_wrong": len(watch.wrong),
            "tool_plans": watch.tool_plans,
            "tool_plans_on_holding_device": watch.on_holding_device,
            "refused": watch.refused,
        }
    out["same_steps"] = steps["ask"] == steps["confident --standing Nail"]
    return out


def safety(jobs: int, phases: int, seed: int, threshold: float) -> dict[str, Any]:
    """Random mixed-cell jobs under confident supervision, standing approvals for all."""
    out: dict[str, Any] = {"jobs": jobs, "phases": phases, "standing": list(ALL_IRREVERSIBLE)}
    for mode in MODES:
        watch = SafetyWatch()
        auto_irreversible = stopped = 0
        wrong_jobs = 0
        original, attach = _watched(watch)
        SimulatedCoworker.attach = attach  # type: ignore[method-assign]
        try:
            for job in range(jobs):
                sites, teacher = random_job(
                    random.Random(seed * 100_003 + job), phases, mixed_cells=True
                )
                kb = open_kb(None)
                policy = proposal_policy(mode)
                supervisor = ConfidentApproval("benchmark", threshold, standing=ALL_IRREVERSIBLE)
                before = len(watch.wrong)
                try:
                    for site in sites:
                        result = run_site(
                            site,
                            teacher,
                            kb,
                            proposal_policy=policy,
                            approval_policy=supervisor,
                            observers=[watch],
                        )
                        auto_irreversible += result.supervision.auto_irreversible
                except ExecutionFault:
                    stopped += 1
                wrong_jobs += len(watch.wrong) > before
        finally:
            SimulatedCoworker.attach = original  # type: ignore[method-assign]
        out[mode] = {
            "auto_approved": watch.auto,
            "auto_approved_wrong": len(watch.wrong),
            "jobs_with_wrong": wrong_jobs,
            "wrong_examples": watch.wrong[:3],
            "auto_irreversible": auto_irreversible,
            "tool_plans": watch.tool_plans,
            "tool_plans_on_holding_device": watch.on_holding_device,
            "refused": watch.refused,
            "jobs_stopped_by_failure_watch": stopped,
        }
    return out


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.1f}%"


def _eff(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def _line(label: str, row: dict[str, Any]) -> str:
    m = row["metrics"]
    return (
        f"  {label:<30}{row['steps']:>6}{row['demonstrated']:>6}{row['learned']:>8}"
        f"{row['default']:>8}{row['rejected']:>6}{row['asked']:>7}{row['auto_irreversible']:>6}"
        f"{_pct(m['teaching_effort']):>9}{_pct(m['teaching_quality']):>9}"
        f"{_eff(m['teaching_efficiency']):>7}{_pct(m['default_transition_quality']):>9}"
    )


HEADER = (
    f"  {'':<30}{'steps':>6}{'demo':>6}{'learned':>8}{'default':>8}{'rej':>6}{'asked':>7}"
    f"{'autoI':>6}{'effort':>9}{'quality':>9}{'eff.':>7}{'def.q':>9}"
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=40)
    parser.add_argument("--phases", type=int, default=5)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--threshold", type=float, default=DEFAULT_THRESHOLD)
    parser.add_argument("--safety-jobs", type=int, default=80, help="random mixed-cell jobs")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    data = {
        "studies": studies(args.threshold),
        "wooden_frame": frames(args.threshold),
        "random_jobs": random_jobs(args.jobs, args.phases, args.seed, fault=False),
        "random_jobs_with_fault": random_jobs(args.jobs, args.phases, args.seed, fault=True),
        "random_jobs_mixed_cells": random_jobs(
            args.jobs, args.phases, args.seed, fault=False, mixed=True
        ),
        "random_jobs_mixed_cells_with_fault": random_jobs(
            args.jobs, args.phases, args.seed, fault=True, mixed=True
        ),
        "cross_cell": cross_cell(args.threshold),
        "safety": safety(args.safety_jobs, args.phases, args.seed, args.threshold),
        "threshold": args.threshold,
    }
    seconds = time.perf_counter() - started
    data["seconds"] = round(seconds, 1)
    if args.json:
        sys.stdout.write(json.dumps(data) + "\n")
        return 0
    print("1. Case studies S1 -> S3 on one shared knowledge base (ask: a person answers all)")
    print(HEADER)
    for mode in MODES:
        for row in data["studies"][mode]:
            print(_line(f"{mode:<9}{row['name']}", row))
        demos = sum(r["demonstrated"] for r in data["studies"][mode])
        rejected = max(r["rejected"] for r in data["studies"][mode])
        asked = sum(r["asked"] for r in data["studies"][mode])
        print(
            f"  {mode:<9}total: {demos} demonstrations, at most {rejected} rejected per study, "
            f"{asked} asked"
        )
        for setting, row in data["studies"]["supervised"][mode].items():
            print(
                f"  {mode:<9}{setting}: asked {row['asked']} for {row['non_default']} "
                f"non-default steps, auto_irreversible {row['auto_irreversible']}"
            )
    print()
    print("2. Wooden frame (fresh KB), then a second wooden frame on the same KB")
    print(HEADER)
    for mode in MODES:
        entry = data["wooden_frame"][mode]
        print(_line(f"{mode:<9}first frame", entry["first"]))
        for setting in ("ask", "confident", "confident --standing Nail"):
            row = entry[setting]
            label = {"ask": "2nd ask", "confident": "2nd confident"}.get(setting, "2nd conf.+Nail")
            print(_line(f"{mode:<9}{label}", row))
            print(
                f"  {'':<30}asked {row['asked']} of {row['non_default']} non-default steps "
                f"= {_pct(row['asked_share'])}; auto_irreversible {row['auto_irreversible']}"
                + (
                    f"; standing withdrawn: {row['standing_withdrawn']}"
                    if row["standing_withdrawn"]
                    else ""
                )
            )
    print(f"  (confident threshold {args.threshold})")
    for key in (
        "random_jobs",
        "random_jobs_with_fault",
        "random_jobs_mixed_cells",
        "random_jobs_mixed_cells_with_fault",
    ):
        r = data[key]
        print()
        print(
            f"3. Random multi-phase jobs: {r['jobs']} jobs x {r['phases']} phases, seed "
            f"{args.seed}, {r['cells']} cells" + (f", fault: {r['fault']}" if r["fault"] else "")
        )
        print(f"  {'phase':<8}" + "".join(f"{m + ' demo/rej':>20}" for m in MODES))
        for index in range(r["phases"]):
            cells = "".join(
                f"{r['per_phase'][m][index][0]:>13} / {r['per_phase'][m][index][1]:<4}"
                for m in MODES
            )
            print(f"  {index + 1:<8}{cells}")
        for mode in MODES:
            t = r["totals"][mode]
            print(
                f"  {mode:<9}{t['demonstrated']} demonstrated, {t['learned']} learned, "
                f"{t['rejected']} rejected"
            )
        print(
            f"  phases in which improved needed more demonstrations than paper: "
            f"{r['phases_improved_worse']}"
            + (
                f" e.g. (job, phase, paper, improved) {r['worse_examples']}"
                if r["worse_examples"]
                else ""
            )
        )
    print()
    c = data["cross_cell"]
    print(
        "4. Safety. Cross-cell job: case studies (two arms, improved) then the wooden frame "
        "(one arm) on the same KB"
    )
    for setting in ("ask", "confident --standing Nail"):
        row = c[setting]
        print(
            f"  {setting:<28} steps {row['steps']}, asked {row['asked']}, auto-approved "
            f"{row['auto_approved']} ({row['auto_approved_wrong']} not the co-worker's), "
            f"auto_irreversible {row['auto_irreversible']}, tool motions on a holding device "
            f"{row['tool_plans_on_holding_device']} of {row['tool_plans']}"
        )
    print(f"  the same steps in both: {c['same_steps']}")
    sf = data["safety"]
    print(
        f"  {sf['jobs']} random mixed-cell jobs x {sf['phases']} phases, confident, standing "
        f"{'/'.join(sf['standing'])}:"
    )
    for mode in MODES:
        row = sf[mode]
        print(
            f"  {mode:<9}auto-approved {row['auto_approved']}, not the co-worker's "
            f"{row['auto_approved_wrong']} (in {row['jobs_with_wrong']} jobs); auto_irreversible "
            f"{row['auto_irreversible']}; tool motions on a holding device "
            f"{row['tool_plans_on_holding_device']} of {row['tool_plans']}; refused "
            f"{row['refused']}; stopped by the failure watch {row['jobs_stopped_by_failure_watch']}"
        )
    print()
    print(f"{seconds:.1f} s in all (2 cores shared with other work: timings are noisy)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
