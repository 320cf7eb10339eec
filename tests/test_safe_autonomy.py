"""Safe autonomy: no step runs unless the sensed scene allows it (issue 18).

Preconditions and effects are data on each primitive; the session checks them
against the scene it senses, just before anything executes, whoever decided the
step; a refusal hands the decision to a person; evidence knows the cell it was
earned in; one failure watch sees every step, asked or not.
"""

from __future__ import annotations

import dataclasses
import json
import random
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pytest
import yaml

from apprentice.cli import main
from apprentice.errors import ExecutionFault, InvalidChoiceError
from apprentice.jobs.run import JobResult, run_site
from apprentice.knowledge.improved import proposal_policy
from apprentice.knowledge.kb import knowledge_from_json, open_kb
from apprentice.primitives.base import Method, Primitive
from apprentice.primitives.conditions import Condition
from apprentice.primitives.registry import Registry, builtin_registry
from apprentice.reproduce import load_inputs
from apprentice.sequencing.approval import SupervisorAutoApproval
from apprentice.sequencing.confidence import ConfidentApproval
from apprentice.sequencing.events import (
    DecisionRequested,
    PlanProposed,
    StepRecorded,
    StepRefused,
)
from apprentice.sequencing.jobs import random_job
from apprentice.sequencing.session import Session
from apprentice.sequencing.teacher import SimulatedCoworker
from apprentice.site.model import Fault, Simulation, Site
from apprentice.twin import make_twin
from apprentice.twin.base import Outcome, Plan
from apprentice.twin.kinematic import KinematicTwin

EXAMPLES = Path(__file__).resolve().parents[1] / "src" / "apprentice" / "data" / "examples"
TOOLS = frozenset({"Nail", "Screw", "Cut", "Drill", "Caulk", "Paint"})


class HoldingOracle:
    """Counts tool motions executed while their device holds a board: asked of the twin
    itself (not of the session's conditions) when each plan is proposed."""

    def __init__(self) -> None:
        self.session: Session | None = None
        self.tool_plans = 0
        self.on_holding_device = 0

    def __call__(self, event: object) -> None:
        if isinstance(event, PlanProposed) and event.plan.request.primitive in TOOLS:
            assert self.session is not None
            self.tool_plans += 1
            if self.session.twin.sense().held_by(event.plan.request.device) is not None:
                self.on_holding_device += 1


def _steps(path: Path) -> list[tuple[Any, ...]]:
    lines = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines()]
    return [(r["workpiece"], r["layer"], r["primitive"], r["success"], r["sda"]) for r in lines]


# -- the data ------------------------------------------------------------------------
def test_builtin_primitives_carry_preconditions_and_effects_as_data() -> None:
    registry = builtin_registry()
    nail = registry.primitive("Nail")
    assert {c.kind for c in nail.requires} == {
        "holds_nothing",
        "material_at_target",
        "end_effector",
    }
    assert [c.kind for c in nail.effects] == ["completed"]
    assert {c.kind for c in registry.primitive("Drill").requires} >= {"material_secured"}
    assert registry.primitive("Grasp").requires[0].kind == "holds_nothing"
    assert {c.kind for c in registry.primitive("Release").requires} == {
        "holds_material",
        "material_at_target",
    }
    assert {c.kind for c in registry.primitive("start_connection").requires} == {
        "material_at_target",
        "tools_free",
    }
    assert (
        registry.primitive("start_nailing").requires
        == registry.primitive("start_connection").requires
    )
    reach = registry.primitive("Reach").requires
    assert reach and all(c.roles == ("indicator",) for c in reach)


def test_condition_data_is_validated() -> None:
    with pytest.raises(ValueError, match="is not one of"):
        Condition("holds_everything")
    with pytest.raises(ValueError, match="names the end effector"):
        Condition("end_effector")
    with pytest.raises(ValueError, match="is an effect, not a precondition"):
        Primitive("Tap", "motion", requires=(Condition("completed"),))
    with pytest.raises(ValueError, match="is not a Condition"):
        Primitive("Tap", "motion", requires=("holds_nothing",))  # type: ignore[arg-type]


def test_a_plugin_tool_motion_gets_its_operations_preconditions() -> None:
    registry = Registry(builtin_registry().primitives())
    registry.register(Primitive("Staple", "motion", irreversible=True))
    registry.register_method(Method("stapling", "connection", 4, "Staple"))
    staple = registry.primitive("Staple")
    assert {c.kind for c in staple.requires} == {"holds_nothing", "material_at_target"}
    assert {c.kind for c in registry.primitive("start_stapling").requires} == {
        "material_at_target",
        "tools_free",
    }


# -- the check against the sensed scene -------------------------------------------------
def _frame_session(**kwargs: Any) -> Session:
    _, frame, _, _ = load_inputs()
    return Session(frame, open_kb(None), make_twin("kinematic"), **kwargs).setup()


def _do(session: Session, *choices: str) -> None:
    for choice in choices:
        session.demonstrate(choice, by="ana")
        pending = session.pending
        if pending is not None and pending.kind == "plan":
            session.approve(by="ana")


def test_a_tool_step_on_the_arm_that_holds_the_board_is_refused_in_plain_words() -> None:
    session = _frame_session()
    while session.workpiece is not None and session.workpiece.name != "top-1":
        _do(session, "Reach(material)", "Grasp", "Reach(target)", "Release", "Withdraw")
    _do(session, "Reach(material)", "Grasp", "Reach(target)")
    pending = session.pending
    assert pending is not None and pending.kind == "choose"
    reason = pending.blocked["start_connection"]
    assert "kr120 to hold no material, but kr120 holds" in reason
    assert "Release" not in pending.blocked and "Grasp" in pending.blocked
    steps = session.steps
    with pytest.raises(InvalidChoiceError, match="start_connection refused") as refused:
        session.demonstrate("start_connection", by="ana")
    assert "Release" in refused.value.valid and "start_connection" not in refused.value.valid
    assert session.steps == steps and session.pending is pending  # nothing ran
    assert pending.to_json()["blocked"]["start_connection"] == reason
    _do(session, "Release", "start_connection")  # released first: now it runs
    assert session.layer == "bottom"


def test_a_blocked_proposal_is_never_auto_approved_and_says_why() -> None:
    kb = open_kb(None)
    kb.record("M", "MR=-1,RM=-1,RT=-1,RR=1,CC=1", "start_connection")
    kb.record("M", "MR=-1,RM=-1,RT=-1,RR=1,CC=1", "start_connection")
    _, frame, _, _ = load_inputs()
    policy = ConfidentApproval("sam", 0.0, standing=("Nail",))
    session = Session(frame, kb, make_twin("kinematic"), approval_policy=policy)
    policy.attach(session)
    session.setup()
    while session.workpiece is not None and session.workpiece.name != "top-1":
        _do(session, "Reach(material)", "Grasp", "Reach(target)", "Release", "Withdraw")
    _do(session, "Reach(material)", "Grasp", "Reach(target)")
    pending = session.pending
    assert pending is not None and pending.proposal is not None
    assert pending.proposal.action == "start_connection"
    assert pending.refusal is not None and pending.refusal.startswith("start_connection refused:")
    assert "kr120 holds" in pending.refusal
    assert not [a for a in policy.approvals if a[2] == "start_connection"]


class MovingTwin(KinematicTwin):
    """Moves the handling arm (and the board it holds) away once a plan is shown: the
    scene changes between the approval of a plan and its execution."""

    def __init__(self, primitive: str, device: str) -> None:
        super().__init__()
        self.primitive = primitive
        self.device = device
        self.moved = False

    def plan(self, request: Any, *, rejected: Sequence[Plan] = ()) -> Plan:
        plan = super().plan(request, rejected=rejected)
        if request.primitive == self.primitive and not self.moved:
            self.moved = True
            self.world.move_tcp(
                self.device, self.world.tcp[self.device].translated_local(0.3, 0, 0)
            )
        return plan


def test_an_execution_is_refused_when_the_scene_changed_after_its_plan() -> None:
    _, frame, _, _ = load_inputs()
    twin = MovingTwin("Release", "kr120")
    session = Session(frame, open_kb(None), twin).setup()
    refused: list[StepRefused] = []
    session.subscribe(lambda e: refused.append(e) if isinstance(e, StepRefused) else None)
    _do(session, "Reach(material)", "Grasp", "Reach(target)")
    steps = session.steps
    session.demonstrate("Release", by="ana")  # allowed when chosen ...
    assert session.pending is not None and session.pending.kind == "plan"
    session.approve(by="ana")  # ... refused when it was to run: the board moved
    assert session.steps == steps  # nothing executed, nothing recorded
    assert len(refused) == 1 and refused[0].primitive == "Release"
    assert "At its target base-1" in refused[0].reason
    pending = session.pending
    assert pending is not None and pending.kind == "choose"
    assert pending.refusal is not None and "refused just before it ran" in pending.refusal
    assert twin.world.holding["kr120"] is not None  # the board was not let go


def test_a_refused_default_transition_hands_the_decision_to_a_person() -> None:
    session = _frame_session()
    while session.workpiece is not None and session.workpiece.name != "top-1":
        _do(session, "Reach(material)", "Grasp", "Reach(target)", "Release", "Withdraw")
    _do(session, "Reach(material)", "Grasp", "Reach(target)", "Release")
    twin = session.twin
    assert isinstance(twin, KinematicTwin)

    def knock_the_stud_off(event: object) -> None:
        if isinstance(event, StepRecorded) and event.record.primitive == "start_connection":
            stud = session._upper.material  # type: ignore[union-attr]
            twin.world.poses[stud] = twin.world.poses[stud].translated_local(0.2, 0, 0)

    session.subscribe(knock_the_stud_off)
    _do(session, "start_connection")
    pending = session.pending
    assert pending is not None and pending.layer == "transit"  # not started by default
    assert pending.refusal is not None
    assert pending.refusal.startswith("default transition start_nailing refused")
    assert "return_upper_layer" in pending.options and "start_nailing" in pending.blocked
    _do(session, "return_upper_layer")
    assert session.layer == "upper"


class NoHoldTwin(KinematicTwin):
    """Reports every Grasp as a success without holding anything (a lying gripper)."""

    def execute(self, plan: Plan) -> Outcome:
        if plan.request.primitive == "Grasp":
            return Outcome(True)
        return super().execute(plan)


def test_a_success_whose_effect_is_not_sensed_counts_as_failed() -> None:
    _, frame, _, _ = load_inputs()
    session = Session(frame, open_kb(None), NoHoldTwin()).setup()
    records: list[Any] = []
    session.subscribe(lambda e: records.append(e.record) if isinstance(e, StepRecorded) else None)
    _do(session, "Reach(material)", "Grasp")
    grasp = records[-1]
    assert grasp.primitive == "Grasp" and not grasp.success
    assert grasp.outcome == "effect_not_sensed" and "to hold" in grasp.message


# -- the failure watch ----------------------------------------------------------------------
def _learned_sheathing(times: int) -> tuple[Any, Any, Any]:
    scenarios, _, teacher, _ = load_inputs()
    sheathing = next(iter(scenarios.values()))
    kb = open_kb(None)
    for _ in range(times):
        run_site(sheathing, teacher, kb)
    return sheathing, teacher, kb


def test_auto_approved_failures_are_bounded_by_the_failure_watch() -> None:
    sheathing, teacher, kb = _learned_sheathing(4)
    slipping = dataclasses.replace(
        sheathing, simulation=Simulation(faults=(Fault("Grasp", times=10**6),))
    )
    result = JobResult()
    policy = ConfidentApproval("sam", 0.5)
    with pytest.raises(ExecutionFault, match="failed 5 times in a row") as stuck:
        run_site(slipping, teacher, kb, approval_policy=policy, result=result)
    assert stuck.value.kind == "stuck"
    assert result.steps - 4 * 29 < 12  # five Grasps and the steps before them, not 42,096
    assert any(a[2] == "Grasp" for a in policy.approvals)  # they were auto-approved


def test_a_job_stopped_by_its_failure_budget_resumes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = yaml.safe_load((EXAMPLES / "sheathing.yaml").read_text(encoding="utf-8"))
    data["simulation"] = {"faults": [{"primitive": "Grasp", "times": 7}]}
    site = tmp_path / "site.yaml"
    site.write_text(yaml.safe_dump(data), encoding="utf-8")
    teacher = str(EXAMPLES / "teacher-case-studies.yaml")
    journal = tmp_path / "job.journal"
    args = ["simulate", str(site), "--teacher", teacher, "--kb", str(tmp_path / "kb.sqlite")]
    assert main([*args, "--journal", str(journal)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "stuck" in err and "failed 5 times in a row" in err
    # Resuming is the same job: the watch still sees five slips in a row and stops again.
    assert main(["resume", str(journal), "--json"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "failed 5 times in a row" in err and "--retry" in err
    # The cause fixed (the cell's remaining two slips repaired): --retry goes on.
    assert main(["resume", str(journal), "--retry", "--json"]) == 0
    total = json.loads(capsys.readouterr().out)["total"]
    assert total["steps"] == 29 + 5


# -- the cross-cell job ---------------------------------------------------------------------
def _cross_cell_run(tmp_path: Path, label: str, *extra: str) -> tuple[Path, dict[str, Any]]:
    kb = tmp_path / f"{label}.sqlite"
    studies = [str(EXAMPLES / f"{n}.yaml") for n in ("sheathing", "drywall", "timber")]
    teacher = str(EXAMPLES / "teacher-case-studies.yaml")
    assert (
        main(
            ["simulate", *studies, "--teacher", teacher, "--kb", str(kb), "--learning", "improved"]
        )
        == 0
    )
    log = tmp_path / f"{label}.jsonl"
    out = tmp_path / f"{label}.json"
    frame = str(EXAMPLES / "wooden_frame.yaml")
    frame_teacher = str(EXAMPLES / "teacher-wooden-frame.yaml")
    code = main(
        [
            "simulate",
            frame,
            "--teacher",
            frame_teacher,
            "--kb",
            str(kb),
            "--learning",
            "improved",
            "--log",
            str(log),
            "--json",
            *extra,
        ]
    )
    assert code == 0
    return log, out


def test_the_cross_cell_job_runs_the_same_steps_asked_or_confident(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    asked, _ = _cross_cell_run(tmp_path, "ask")
    capsys.readouterr()
    confident, _ = _cross_cell_run(
        tmp_path, "confident", "--approval", "confident", "--standing", "Nail"
    )
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert _steps(asked) == _steps(confident)
    assert report["total"]["auto_irreversible"] > 0  # nails did run under the standing approval
    lines = [json.loads(x) for x in confident.read_text(encoding="utf-8").splitlines()]
    # The stud is released before anything nails it, on every top stud.
    for stud in ("top-1", "top-2", "top-3"):
        upper = [r["primitive"] for r in lines if r["workpiece"] == stud and r["layer"] == "upper"]
        assert upper.index("Release") < upper.index("start_connection")


@pytest.mark.parametrize("approval", ["ask", "confident"])
def test_no_tool_primitive_runs_on_a_device_that_holds_material(
    approval: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    scenarios, frame, teacher, frame_teacher = load_inputs()
    kb = open_kb(None)
    policy = proposal_policy("improved")
    for site in scenarios.values():
        run_site(site, teacher, kb, proposal_policy=policy)
    oracle = HoldingOracle()
    approver = None if approval == "ask" else ConfidentApproval("sam", standing=("Nail",))

    original = SimulatedCoworker.attach

    def attach(self: SimulatedCoworker, session: Session) -> SimulatedCoworker:
        oracle.session = session
        return original(self, session)

    monkeypatch.setattr(SimulatedCoworker, "attach", attach)
    run_site(
        frame,
        frame_teacher,
        kb,
        proposal_policy=policy,
        approval_policy=approver,
        observers=[oracle],
    )
    assert oracle.tool_plans == 24 and oracle.on_holding_device == 0


def test_the_case_study_teacher_releases_first_on_a_one_arm_cell() -> None:
    _, frame, teacher, _ = load_inputs()  # the two-arm method statement on the one-arm cell
    log: list[Any] = []
    run_site(frame, teacher, open_kb(None), observers=[lambda e: log.append(e)])
    records = [e.record for e in log if isinstance(e, StepRecorded)]
    top = [r.primitive for r in records if r.workpiece == "top-1" and r.layer == "upper"]
    assert top.index("Release") < top.index("start_connection")
    assert sum(r.primitive == "Nail" and r.success for r in records) == 24


# -- random multi-task jobs over three cells ---------------------------------------------------
class Shadow:
    """What the co-worker would have chosen at each auto-approved decision."""

    def __init__(self) -> None:
        self.coworker: SimulatedCoworker | None = None
        self.expected: str | None = None
        self.auto = 0
        self.wrong: list[tuple[str, str, str, str]] = []

    def __call__(self, event: object) -> None:
        if isinstance(event, DecisionRequested) and event.decision.kind == "choose":
            assert self.coworker is not None
            self.expected = self.coworker.next_step(event.decision)
        elif isinstance(event, StepRecorded):
            r = event.record
            if r.decided_by == "learned" and r.by.startswith("policy:"):
                self.auto += 1
                if r.primitive != self.expected:
                    self.wrong.append((r.workpiece, r.sda, r.primitive, str(self.expected)))


def test_random_mixed_cell_jobs_auto_approve_only_what_the_coworker_would_choose(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    shadow = Shadow()
    oracle = HoldingOracle()
    original = SimulatedCoworker.attach

    def attach(self: SimulatedCoworker, session: Session) -> SimulatedCoworker:
        shadow.coworker = self
        oracle.session = session
        return original(self, session)

    monkeypatch.setattr(SimulatedCoworker, "attach", attach)
    auto_irreversible = 0
    for job in range(12):
        sites, teacher = random_job(random.Random(500 + job), 4, mixed_cells=True)
        kb = open_kb(None)
        policy = proposal_policy("improved")
        approver = ConfidentApproval("sam", standing=("Nail", "Screw", "Caulk", "Cut", "Drill"))
        for site in sites:
            result = run_site(
                site,
                teacher,
                kb,
                proposal_policy=policy,
                approval_policy=approver,
                observers=[shadow, oracle],
            )
            auto_irreversible += result.supervision.auto_irreversible
    assert shadow.auto > 500 and auto_irreversible > 50
    assert shadow.wrong == []
    assert oracle.tool_plans > 100 and oracle.on_holding_device == 0


# -- evidence per cell context --------------------------------------------------------------
def test_knowledge_from_another_cell_is_proposed_but_asked_until_confirmed_here() -> None:
    scenarios, frame, teacher, frame_teacher = load_inputs()
    kb = open_kb(None)
    for site in scenarios.values():
        run_site(site, teacher, kb)  # two arms
    lines = list(kb.store.provenance())
    assert lines and all(
        line.cell.startswith("handler:Grasp+Reach+Release+Withdraw|") for line in lines
    )
    policy = ConfidentApproval("sam", 0.6, standing=("Nail",))
    records: list[Any] = []
    run_site(
        frame,
        frame_teacher,
        kb,
        approval_policy=policy,
        observers=[lambda e: records.append(e.record) if isinstance(e, StepRecorded) else None],
    )
    reach = {r.workpiece: r for r in records if r.primitive == "Reach(material)"}
    # Under MT=1,RR=1,CC=1 it was learned twice in the two-arm cell: confidence 2/3, over
    # the threshold 0.6. On the one-arm cell top-1 is proposed it and asks all the same;
    # once confirmed here, top-2 takes it by itself.
    assert reach["top-1"].sda == reach["top-2"].sda == "MT=1,RR=1,CC=1"
    assert reach["top-1"].decided_by == "learned" and reach["top-1"].by == "co-worker"
    assert (reach["top-1"].explanation or {}).get("counts") == {"Reach(material)": 2}
    assert reach["top-2"].by.startswith("policy:")
    frame_cells = {line.cell for line in kb.store.provenance()} - {line.cell for line in lines}
    assert frame_cells and all(c.startswith("handler:Grasp+Nail+") for c in frame_cells)


def test_the_cell_context_survives_sqlite_and_the_json_export(tmp_path: Path) -> None:
    scenarios, _, teacher, _ = load_inputs()
    path = tmp_path / "kb.sqlite"
    kb = open_kb(path)
    run_site(next(iter(scenarios.values())), teacher, kb)
    cells = [line.cell for line in kb.store.provenance()]
    kb.close()
    again = open_kb(path)
    assert [line.cell for line in again.store.provenance()] == cells and all(cells)
    exported = again.to_json()
    assert {p["cell"] for p in exported["provenance"]} == set(cells)
    assert [
        line.cell for line in knowledge_from_json(exported, file="x").store.provenance()
    ] == cells


# -- improved learning and a failed first try --------------------------------------------------
def test_improved_learning_never_needs_more_demonstrations_when_a_first_try_fails() -> None:
    for job in range(6):
        sites, teacher = random_job(random.Random(900 + job), 4, mixed_cells=True)
        faulty = [
            dataclasses.replace(
                s, simulation=Simulation(faults=(Fault("Grasp"),), seed=s.simulation.seed)
            )
            for s in sites
        ]
        demos: dict[str, list[int]] = {}
        for mode in ("paper", "improved"):
            kb = open_kb(None)
            policy = proposal_policy(mode)
            demos[mode] = [
                run_site(s, teacher, kb, proposal_policy=policy).report()["total"]["demonstrated"]
                for s in faulty
            ]
        assert all(b <= a for a, b in zip(demos["paper"], demos["improved"], strict=True)), demos


# -- the supervisor's auto-approval rules ---------------------------------------------------------
def test_supervisor_auto_approval_asks_for_demonstrated_plans_fuzzy_matches_and_few_counts() -> (
    None
):
    site: Site = next(iter(load_inputs()[0].values()))  # sheathing
    kb = open_kb(None)
    policy = SupervisorAutoApproval("sam", min_count=2)
    session = Session(site, kb, make_twin("kinematic"), approval_policy=policy).setup()
    pending = session.pending
    assert pending is not None and pending.proposal is None
    assert policy.needs_person(pending)  # nothing to approve: a demonstration
    session.demonstrate("Reach(material)", by="ana")
    plan = session.pending
    assert plan is not None and plan.kind == "plan" and plan.decided_by == "demonstrated"
    assert policy.needs_person(plan)  # a demonstrated step's plan waits for the person
    session.approve(by="ana")
    kb.record("M", "MT=1,RM=-1,RR=1,CC=1", "Grasp")
    second = Session(site, kb, make_twin("kinematic"), approval_policy=policy)
    first = second.setup().pending
    assert first is not None and first.proposal is not None
    assert first.proposal.evidence.counts[first.proposal.action] == 1
    assert policy.needs_person(first)  # one count < min_count 2
    fuzzy = dataclasses.replace(
        first,
        proposal=dataclasses.replace(
            first.proposal,
            evidence=first.proposal.evidence._replace(match="fuzzy", counts={"Reach(material)": 9}),
        ),
    )
    assert policy.needs_person(fuzzy)
    exact = dataclasses.replace(
        fuzzy,
        proposal=dataclasses.replace(
            fuzzy.proposal,  # type: ignore[arg-type]
            evidence=fuzzy.proposal.evidence._replace(match="exact"),  # type: ignore[union-attr]
        ),
    )
    assert not policy.needs_person(exact)
