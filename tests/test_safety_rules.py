"""The approval, precondition and failure-watch rules one by one.

Fast unit tests on hand-made decisions and scenes: ``benchmarks/mutation.py`` runs
mutmut over ``sequencing/approval.py``, ``sequencing/confidence.py``,
``sequencing/preconditions.py``, ``primitives/conditions.py`` and
``sequencing/watch.py`` against them, so each rule, and each message a person
reads, is pinned down here.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from typing import Any

import pytest

from apprentice.errors import UnknownNameError
from apprentice.knowledge.base import Provenance
from apprentice.knowledge.policy import Evidence, Proposal
from apprentice.primitives.base import Primitive
from apprentice.primitives.conditions import (
    CONDITION_KINDS,
    EFFECT_ONLY,
    OPERATION_START_REQUIRES,
    OPERATION_TOOL_REQUIRES,
    Condition,
    conditions,
)
from apprentice.primitives.registry import builtin_registry
from apprentice.scene.at import Tolerance
from apprentice.scene.pose import Pose
from apprentice.scene.sda import CellSDA
from apprentice.sequencing.approval import AskEveryStep, SupervisorAutoApproval
from apprentice.sequencing.cell_context import decision_context
from apprentice.sequencing.confidence import ConfidentApproval, SupervisionCounter
from apprentice.sequencing.decisions import PendingDecision, StepRecord
from apprentice.sequencing.events import (
    DecisionCancelled,
    DecisionRequested,
    PlanProposed,
    StepRecorded,
)
from apprentice.sequencing.preconditions import Situation, failed_condition, missing_effect
from apprentice.sequencing.watch import (
    MAX_CONSECUTIVE_FAILURES,
    MAX_STEPS_PER_INSTANCE,
    StepBudget,
)
from apprentice.site.model import Component, Device
from apprentice.twin.base import MotionRequest, Plan

PI = 3.141592653589793
TARGET = Pose(1.0, 0.0, 0.85, 0, PI, 0)


# -- a scene and a situation by hand ---------------------------------------------------
@dataclass
class Scene:
    poses: dict[str, Pose] = field(default_factory=dict)
    held: dict[str, str] = field(default_factory=dict)
    withdrawn: dict[str, str] = field(default_factory=dict)
    done: dict[str, frozenset[str]] = field(default_factory=dict)

    def pose(self, component: str) -> Pose:
        return self.poses.get(component, Pose())

    def tcp(self, device: str) -> Pose:
        return Pose()

    def held_by(self, device: str) -> str | None:
        return self.held.get(device)

    def withdrawn_from(self, device: str) -> str | None:
        return self.withdrawn.get(device)

    def completed(self, instance: str) -> frozenset[str]:
        return self.done.get(instance, frozenset())


ARM = Device("arm", "arm", ("Reach", "Grasp", "Release", "Withdraw", "Nail"))
TOOL = Device("tool", "arm", ("Reach", "Withdraw", "Drill"), end_effectors=("Drill-Motor",))
SAW = Device("saw", "machine", ("Cut",), end_effectors=("circular-saw",))
WORKPIECE = Component("stud", "workpiece", (TARGET,), layer="target", type="s")


def situation(
    scene: Scene,
    device: Device = ARM,
    material: str | None = "board",
    tools: tuple[Device, ...] = (),
    instance: str | None = None,
) -> Situation:
    return Situation(
        scene, device, WORKPIECE, material, Tolerance(), (ARM, TOOL, SAW), tools, instance
    )


def check(kind: str, s: Situation, value: str = "", name: str = "Nail") -> str | None:
    return failed_condition(Primitive(name, "motion"), None, s, (Condition(kind, value),))


def placed(**extra: Any) -> Scene:
    return Scene(poses={"board": TARGET}, **extra)


def away(**extra: Any) -> Scene:
    return Scene(poses={"board": Pose(1.3, 0.4, 0.85, 0, PI, 0)}, **extra)


# -- conditions as data -----------------------------------------------------------------
def test_a_condition_of_an_unknown_kind_lists_the_kinds() -> None:
    with pytest.raises(ValueError) as error:
        Condition("holds_everything")
    assert str(error.value) == (
        f"condition kind 'holds_everything' is not one of {tuple(CONDITION_KINDS)}"
    )


def test_an_end_effector_condition_names_its_end_effector() -> None:
    for value in ("", " | "):
        with pytest.raises(ValueError) as error:
            Condition("end_effector", value)
        assert str(error.value) == "an end_effector condition names the end effector (value)"
    assert Condition("end_effector", " Nail | gun ").words == ("nail", "gun")
    assert Condition("holds_nothing", "x").words == ("x",)  # not an end effector: no check


def test_a_condition_role_must_be_a_parameter_role() -> None:
    with pytest.raises(ValueError) as error:
        Condition("holds_nothing", roles=("tool",))
    assert str(error.value) == (
        "condition holds_nothing: role 'tool' is not one of ('material', 'target', 'indicator')"
    )
    Condition("holds_nothing", roles=("material", "target", "indicator"))  # all valid


def test_a_condition_applies_to_its_roles_or_to_all() -> None:
    assert Condition("holds_nothing").applies_to(None)
    assert Condition("holds_nothing").applies_to("target")
    only = Condition("holds_nothing", roles=("indicator",))
    assert only.applies_to("indicator")
    assert not only.applies_to("target") and not only.applies_to(None)


def test_a_condition_reads_as_a_sentence() -> None:
    assert str(Condition("holds_nothing")) == "the acting device holds no material"
    assert str(Condition("end_effector", "nail|screw")) == (
        "the acting device carries a nail or screw end effector"
    )
    assert str(Condition("tools_free", roles=("indicator", "target"))) == (
        "the tool devices of the operation hold no material (for indicator, target)"
    )
    assert {"completed", "withdrawn"} == EFFECT_ONLY


def test_conditions_are_made_from_short_texts() -> None:
    made = conditions(" holds_nothing ", "end_effector = nail", Condition("tools_free"))
    assert made == (
        Condition("holds_nothing"),
        Condition("end_effector", "nail"),
        Condition("tools_free"),
    )
    assert conditions(Condition("tools_free"), "holds_nothing") == (
        Condition("tools_free"),
        Condition("holds_nothing"),
    )
    assert conditions() == ()


def test_operations_name_what_their_tools_and_starts_need() -> None:
    assert OPERATION_TOOL_REQUIRES["connection"] == conditions(
        "holds_nothing", "material_at_target"
    )
    assert OPERATION_TOOL_REQUIRES["finishing"] == conditions("holds_nothing", "material_at_target")
    assert OPERATION_TOOL_REQUIRES["material_processing"] == conditions(
        "holds_nothing", "material_secured"
    )
    assert OPERATION_START_REQUIRES["connection"] == conditions("material_at_target", "tools_free")
    assert OPERATION_START_REQUIRES["finishing"] == conditions("material_at_target", "tools_free")
    assert OPERATION_START_REQUIRES["material_processing"] == conditions(
        "material_secured", "tools_free"
    )


def test_the_builtin_end_effectors() -> None:
    registry = builtin_registry()

    def words(name: str) -> tuple[str, ...]:
        return next(c.words for c in registry.primitive(name).requires if c.kind == "end_effector")

    assert words("Grasp") == ("grip", "vacuum", "suction")
    assert words("Nail") == ("nail",) and words("Screw") == ("screw",)
    assert words("Drill") == ("drill",) and words("Caulk") == ("caulk",)
    assert words("Cut") == ("saw", "spindle", "router", "cut")
    assert words("Paint") == ("paint", "spray")


# -- preconditions against a scene --------------------------------------------------------
def test_holds_nothing() -> None:
    assert check("holds_nothing", situation(Scene())) is None
    assert check("holds_nothing", situation(Scene(held={"arm": "board"}))) == (
        "Nail needs arm to hold no material, but arm holds board"
    )


def test_holds_material() -> None:
    assert check("holds_material", situation(Scene(held={"arm": "board"}))) is None
    assert check("holds_material", situation(Scene())) == (
        "Nail needs arm to hold board, but arm holds nothing"
    )
    assert check("holds_material", situation(Scene(held={"arm": "other"}))) == (
        "Nail needs arm to hold board, but arm holds other"
    )
    assert check("holds_material", situation(Scene(held={"arm": "x"}), material=None)) == (
        "Nail needs arm to hold a board for stud, but arm holds x"
    )


def test_material_at_target() -> None:
    assert check("material_at_target", situation(placed())) is None
    assert check("material_at_target", situation(away())) == (
        "Nail needs board At its target stud, but it is 0.500 m from it"
    )
    assert check("material_at_target", situation(placed(), material=None)) == (
        "Nail needs a board for stud, and none has been picked yet"
    )


def test_material_secured() -> None:
    assert check("material_secured", situation(placed(), device=SAW)) is None
    held_by_arm = situation(away(held={"arm": "board"}), device=SAW)
    assert check("material_secured", held_by_arm) is None  # another device holds it
    assert check("material_secured", situation(away(held={"arm": "board"}))) == (
        "Nail needs board At its target stud or held by another device than arm; "
        "it is 0.500 m from it and held by arm"
    )
    assert check("material_secured", situation(away(), device=SAW)) == (
        "Nail needs board At its target stud or held by another device than saw; "
        "it is 0.500 m from it and held by none"
    )
    # a start_* names the devices at work: the holder must be none of them
    start = situation(away(held={"arm": "board"}), tools=(ARM, SAW))
    assert check("material_secured", start) == (
        "Nail needs board At its target stud or held by another device than arm and saw; "
        "it is 0.500 m from it and held by arm"
    )
    assert check("material_secured", situation(away(held={"tool": "board"}), tools=(SAW,))) is None
    assert check("material_secured", situation(placed(), material=None)) == (
        "Nail needs a board for stud, and none has been picked yet"
    )


def test_tools_free() -> None:
    assert check("tools_free", situation(Scene(held={"arm": "board"}), tools=(TOOL, SAW))) is None
    assert check("tools_free", situation(Scene(held={"saw": "board"}), tools=(TOOL, SAW))) == (
        "Nail needs its tool device saw to hold no material, but saw holds board"
    )
    assert check("tools_free", situation(Scene(held={"arm": "b"}))) is None  # no tools


def test_at_uses_the_sites_tolerance() -> None:
    loose = replace(situation(away()), tolerance=Tolerance(position=1.0, orientation=1.0))
    assert check("material_at_target", loose) is None
    assert check("material_at_target", situation(away())) is not None


def test_end_effector() -> None:
    assert check("end_effector", situation(Scene(), device=ARM), "nail") is None  # lists none
    assert check("end_effector", situation(Scene(), device=TOOL), "drill") is None  # any case
    assert check("end_effector", situation(Scene(), device=TOOL), "saw|motor") is None
    assert check("end_effector", situation(Scene(), device=SAW), "nail|screw") == (
        "Nail needs saw to carry a nail or screw end effector, but it carries circular-saw"
    )
    two = Device("two", "arm", ("Reach",), end_effectors=("gripper", "brush"))
    assert check("end_effector", situation(Scene(), device=two), "nail") == (
        "Nail needs two to carry a nail end effector, but it carries gripper, brush"
    )


def test_completed_and_withdrawn_effects() -> None:
    nail = Primitive("Nail", "motion", effects=conditions("completed"))
    assert missing_effect(nail, None, situation(Scene(), instance=None)) is None
    assert (
        missing_effect(
            nail, None, situation(Scene(done={"n1": frozenset({"Nail"})}), instance="n1")
        )
        is None
    )
    assert missing_effect(
        nail, None, situation(Scene(done={"n1": frozenset({"Cut"})}), instance="n1")
    ) == ("Nail on n1 is not sensed complete")
    only_indicator = Primitive(
        "Nail", "motion", effects=(Condition("completed", roles=("indicator",)),)
    )
    unfinished = situation(Scene(), instance="n1")
    assert missing_effect(only_indicator, None, unfinished) is None
    assert missing_effect(only_indicator, "indicator", unfinished) == (
        "Nail on n1 is not sensed complete"
    )
    withdraw = Primitive("Withdraw", "motion", effects=conditions("withdrawn"))
    assert missing_effect(withdraw, None, situation(Scene(withdrawn={"arm": "stud"}))) is None
    assert missing_effect(withdraw, None, situation(Scene(withdrawn={"arm": "x"}))) == (
        "arm is not sensed withdrawn from stud after Withdraw"
    )


def test_a_primitive_is_checked_condition_by_condition_in_its_roles() -> None:
    reach = Primitive(
        "Reach",
        "motion",
        roles=("material", "indicator"),
        requires=(Condition("holds_nothing", roles=("indicator",)),),
    )
    holding = situation(Scene(held={"arm": "board"}))
    assert failed_condition(reach, "material", holding) is None
    assert failed_condition(reach, "indicator", holding) == (
        "Reach needs arm to hold no material, but arm holds board"
    )
    later = Primitive(
        "Nail",
        "motion",
        requires=(Condition("holds_material", roles=("target",)), Condition("holds_nothing")),
    )
    assert failed_condition(later, None, holding) == (
        "Nail needs arm to hold no material, but arm holds board"
    )
    release = Primitive(
        "Release", "motion", requires=conditions("holds_material", "material_at_target")
    )
    assert failed_condition(release, None, situation(away(held={"arm": "board"}))) == (
        "Release needs board At its target stud, but it is 0.500 m from it"
    )
    assert failed_condition(release, None, situation(placed(held={"arm": "board"}))) is None
    assert failed_condition(release, None, situation(placed())) == (
        "Release needs arm to hold board, but arm holds nothing"
    )


# -- approval policies ---------------------------------------------------------------------
SDA = CellSDA("upper", (("MT", 1.0), ("RR", 1.0)))


def proposal(action: str = "Grasp", match: str = "exact", **counts: int) -> Proposal:
    return Proposal(action, Evidence("M", SDA.key, SDA.key, match, counts or {action: 3}))


def choose(prop: Proposal | None = None, **extra: Any) -> PendingDecision:
    return PendingDecision(
        1, "choose", "site", "stud", "upper", "M", SDA, prop, ("Grasp",), **extra
    )


def plan_of(
    chosen: str = "Grasp", decided_by: Any = "learned", irreversible: bool = False, **extra: Any
) -> PendingDecision:
    return PendingDecision(
        2,
        "plan",
        "site",
        "stud",
        "upper",
        "M",
        SDA,
        None,
        ("approve",),
        chosen=chosen,
        decided_by=decided_by,
        irreversible=irreversible,
        **extra,
    )


def test_ask_every_step_asks_for_everything() -> None:
    assert AskEveryStep.name == "ask-every-step"
    assert AskEveryStep().needs_person(choose(proposal()))
    assert AskEveryStep().needs_person(plan_of())


def test_supervisor_auto_approval_needs_a_named_supervisor() -> None:
    with pytest.raises(ValueError) as error:
        SupervisorAutoApproval("")
    assert str(error.value) == "a supervisor must be named to switch auto-approval on"
    policy = SupervisorAutoApproval("sam")
    assert policy.name == "auto-approval by sam"
    assert policy.supervisor == "sam" and policy.min_count == 1
    assert policy.include_irreversible is False


def test_supervisor_auto_approval_rules() -> None:
    policy = SupervisorAutoApproval("sam", min_count=2)
    assert policy.needs_person(choose(None))  # nothing proposed: a demonstration
    assert policy.needs_person(choose(proposal("Grasp", Grasp=1)))  # 1 < min_count
    assert not policy.needs_person(choose(proposal("Grasp", Grasp=2)))  # exactly min_count
    assert policy.needs_person(choose(proposal("Grasp", Release=5)))  # no count for it
    assert SupervisorAutoApproval("sam").needs_person(choose(proposal("Grasp", Release=5)))
    assert policy.needs_person(choose(proposal("Grasp", "fuzzy", Grasp=9)))  # fuzzy: a person
    assert not policy.needs_person(plan_of(decided_by="learned"))
    assert policy.needs_person(plan_of(decided_by="demonstrated"))  # a person's own step
    assert policy.needs_person(plan_of(decided_by=None))
    assert policy.needs_person(plan_of("Nail", irreversible=True))
    assert policy.needs_person(choose(proposal("Nail", Nail=9), irreversible=True))
    everything = SupervisorAutoApproval("sam", include_irreversible=True)
    assert not everything.needs_person(plan_of("Nail", irreversible=True))
    assert not everything.needs_person(choose(proposal("Grasp", Grasp=1)))


# -- confident approval ------------------------------------------------------------------------
CELL = "handler:Grasp|others:Nail"


@dataclass
class FakeSession:
    cell_context: str = CELL
    lines: list[Provenance] = field(default_factory=list)
    handlers: list[Callable[[object], None]] = field(default_factory=list)

    @property
    def kb(self) -> Any:
        session = self

        class KB:
            class store:
                @staticmethod
                def provenance() -> Iterator[Provenance]:
                    return iter(session.lines)

        return KB

    def subscribe(self, handler: Callable[[object], None]) -> Callable[[], None]:
        self.handlers.append(handler)
        return lambda: None


def line(action: str, cell: str, outcome: str = "ok", sda: str = SDA.key) -> Provenance:
    return Provenance("M", sda, action, "r", "ana", "demonstrated", outcome, "", cell=cell)


def confident(*confirmed: str, threshold: float = 0.75, **kwargs: Any) -> ConfidentApproval:
    policy = ConfidentApproval("sam", threshold, **kwargs)
    here = decision_context(CELL, ())
    policy.attach(FakeSession(lines=[line(a, here) for a in confirmed]))  # type: ignore[arg-type]
    return policy


def record(primitive: str = "Grasp", success: bool = True, **extra: Any) -> StepRecord:
    values: dict[str, Any] = {
        "step": 7,
        "site": "site",
        "workpiece": "stud",
        "layer": "upper",
        "session": "M",
        "sda": SDA.key,
        "sda_cells": {},
        "decided_by": "learned",
        "proposal": None,
        "primitive": primitive,
        "parameters": {},
        "outcome": "ok" if success else "slip",
        "success": success,
        "rejected": False,
        "by": "ana",
        "time": "",
        "message": "" if success else "it slipped",
    }
    values.update(extra)
    return StepRecord(**values)


def test_confident_approval_validates_what_the_supervisor_set() -> None:
    with pytest.raises(ValueError) as error:
        ConfidentApproval("")
    assert str(error.value) == "a supervisor must be named to switch confident approval on"
    for bad in (-0.01, 1.01):
        with pytest.raises(ValueError) as error:
            ConfidentApproval("sam", bad)
        assert str(error.value) == f"threshold {bad} is not in [0, 1]"
    ConfidentApproval("sam", 0.0)
    ConfidentApproval("sam", 1.0)
    with pytest.raises(UnknownNameError):
        ConfidentApproval("sam", standing=("Hammer",))
    with pytest.raises(ValueError) as error:
        ConfidentApproval("sam", standing=("Grasp",))
    assert str(error.value) == (
        "Grasp is not irreversible: a standing approval is only for irreversible primitives "
        "(the others follow the threshold)"
    )
    policy = ConfidentApproval("sam", 0.5, standing=("Screw", "Nail", "Nail"))
    assert policy.standing == ("Nail", "Screw")
    assert policy.active_standing == frozenset({"Nail", "Screw"})
    assert policy.name == "confident>=0.5 by sam"
    assert ConfidentApproval("sam").threshold == 0.75


def test_confident_approval_takes_confident_proposals_confirmed_here() -> None:
    policy = confident("Grasp")
    assert policy.needs_person(choose(None))
    assert policy.needs_person(choose(proposal("Grasp", Grasp=2)))  # 2/3 < 0.75
    assert not policy.needs_person(choose(proposal("Grasp", Grasp=3)))  # 3/4 = 0.75
    assert policy.approvals == [(1, "choose", "Grasp", 0.75)]
    assert policy.needs_person(choose(proposal("Release", Release=9)))  # never confirmed here
    low = confident("Grasp", threshold=0.0)
    assert not low.needs_person(choose(proposal("Grasp", Grasp=1)))
    assert low.needs_person(choose(proposal("Grasp", Grasp=1), blocked={"Release": "no"}))


def test_confirmation_counts_only_this_cell_and_successes() -> None:
    elsewhere = ConfidentApproval("sam", 0.0)
    session = FakeSession(
        lines=[
            line("Grasp", decision_context("handler:Grasp+Nail|others:-", ())),
            line("Grasp", decision_context(CELL, ()), outcome="slip"),
            line("Grasp", CELL + "x|blocked:-"),
        ]
    )
    elsewhere.attach(session)  # type: ignore[arg-type]
    assert elsewhere.cell == CELL and session.handlers == [elsewhere]
    assert elsewhere.needs_person(choose(proposal("Grasp", Grasp=5)))
    here = ConfidentApproval("sam", 0.0)
    here.attach(
        FakeSession(
            lines=[
                line("Grasp", decision_context(CELL, ())),
                line("Grasp", decision_context(CELL, ())),
            ]
        )
    )  # type: ignore[arg-type]
    assert here.confirmed == {(decision_context(CELL, ()), "M", SDA.key, "Grasp"): 2}
    assert here.confirmed_here(decision_context(CELL, ()), "M", SDA.key, "Grasp")
    assert not here.confirmed_here(decision_context(CELL, ()), "M", SDA.key, "Release")
    here.attach(FakeSession(lines=[]))  # type: ignore[arg-type]  # same cell: kept
    assert here.confirmed_here(decision_context(CELL, ()), "M", SDA.key, "Grasp")


def test_a_match_on_another_key_is_confirmed_under_that_key() -> None:
    policy = ConfidentApproval("sam", 0.0)
    policy.attach(FakeSession(lines=[line("Grasp", decision_context(CELL, ()), sda="MT=1")]))  # type: ignore[arg-type]
    other = Proposal(
        "Grasp",
        Evidence(
            "M", SDA.key, "MT=1", "nearest", {"Grasp": 3}, matched_session="M", confidence=0.5
        ),
    )
    assert not policy.needs_person(choose(other))
    unmatched = Proposal("Grasp", other.evidence._replace(matched="RR=1"))
    assert policy.needs_person(choose(unmatched))
    in_session = Proposal("Grasp", other.evidence._replace(matched_session=""))
    assert not policy.needs_person(choose(in_session))


def test_events_confirm_successes_and_withdraw_standing_approvals() -> None:
    policy = confident(threshold=0.0, standing=("Nail",))
    assert policy.needs_person(choose(proposal("Grasp", Grasp=1)))
    policy(DecisionRequested(choose(proposal("Grasp"), blocked={"Release": "why"})))
    policy(StepRecorded(record("Grasp")))
    blocked_context = decision_context(CELL, ("Release",))
    assert policy.confirmed == {(blocked_context, "M", SDA.key, "Grasp"): 1}
    assert policy.needs_person(choose(proposal("Grasp", Grasp=1)))  # another context
    assert not policy.needs_person(choose(proposal("Grasp", Grasp=1), blocked={"Release": "x"}))
    policy(StepRecorded(record("Grasp", decided_by="default")))
    policy(StepRecorded(record("Grasp", sda="MT=1")))  # no decision seen: nothing refused
    assert policy.confirmed[(decision_context(CELL, ()), "M", "MT=1", "Grasp")] == 1
    policy(StepRecorded(record("Grasp", sda="MT=1")))
    assert policy.confirmed[(decision_context(CELL, ()), "M", "MT=1", "Grasp")] == 2
    policy(DecisionRequested(plan_of()))  # a plan decision leaves the contexts alone
    assert policy.confirmed[(blocked_context, "M", SDA.key, "Grasp")] == 1  # default: ignored
    policy(StepRecorded(record("Grasp", success=False)))
    assert policy.active_standing == {"Nail"} and policy.withdrawn == []
    policy(StepRecorded(record("Nail", success=False, decided_by="default")))
    assert policy.active_standing == {"Nail"}
    policy(StepRecorded(record("not a primitive(", success=False)))
    policy(StepRecorded(record("Nail", success=False)))
    assert policy.active_standing == frozenset()
    assert policy.withdrawn == [("Nail", 7, "slip: it slipped")]
    policy(StepRecorded(record("Nail", success=False, message="")))
    assert policy.withdrawn == [("Nail", 7, "slip: it slipped")]
    silent = confident(standing=("Nail",))
    silent(StepRecorded(record("Nail", success=False, message="")))
    assert silent.withdrawn == [("Nail", 7, "slip")]
    policy("not an event")


def _approved_plan(policy: ConfidentApproval, action: str, **plan: Any) -> bool:
    assert not policy.needs_person(choose(proposal(action, **{action: 9})))
    return policy.needs_person(plan_of(action, **plan))


def test_confident_approval_takes_only_the_plans_of_what_it_approved() -> None:
    policy = confident("Grasp", "Nail", "Screw", threshold=0.5, standing=("Nail",))
    assert policy.needs_person(plan_of("Grasp"))  # it approved no proposal
    assert not _approved_plan(policy, "Grasp")
    assert policy.approvals[-1] == (2, "plan", "Grasp", 0.9)
    assert policy.needs_person(plan_of("Grasp"))  # one plan per approval
    assert _approved_plan(policy, "Grasp", decided_by="demonstrated")
    assert not policy.needs_person(choose(proposal("Grasp", Grasp=9)))
    assert policy.needs_person(plan_of("Release"))  # not what it approved
    for changed in ({"workpiece": "other"}, {"session": "C"}, {"sda": CellSDA("upper", ())}):
        assert not policy.needs_person(choose(proposal("Grasp", Grasp=9)))
        assert policy.needs_person(replace(plan_of("Grasp"), **changed))
    assert not _approved_plan(policy, "Nail", irreversible=True)  # standing approval
    assert _approved_plan(policy, "Screw", irreversible=True)  # irreversible, no standing
    assert _approved_plan(policy, "Screw")  # irreversible by the registry's word
    assert policy.needs_person(choose(None))
    assert policy.needs_person(plan_of("Grasp"))  # the choose that asked cleared it
    target = PendingDecision(3, "target", "site", "stud", "upper", "M", SDA, None, ("stud",))
    assert policy.needs_person(target)
    assert not policy._irreversible("Hammer") and policy._irreversible("Nail(target)")


def test_supervision_counter_counts_irreversible_executions_no_person_approved() -> None:
    counter = SupervisionCounter()
    plan = Plan(MotionRequest("Nail", "arm", "stud"), ())
    by_policy = record("Nail", by="policy:confident")
    counter(StepRecorded(by_policy))  # no plan before it (a planning error): not an execution
    assert counter.auto_irreversible == 0
    counter(PlanProposed(plan_of("Nail"), plan))
    counter(StepRecorded(by_policy))
    assert counter.auto_irreversible == 1
    counter(StepRecorded(by_policy))  # the next step had no plan of its own
    assert counter.auto_irreversible == 1
    counter(PlanProposed(plan_of("Grasp"), Plan(MotionRequest("Grasp", "arm", "stud"), ())))
    counter(StepRecorded(by_policy))  # a Nail whose plan was not shown: not an execution
    assert counter.auto_irreversible == 1
    counter(PlanProposed(plan_of("Nail"), plan))
    counter(StepRecorded(record("Nail", by="ana")))
    counter(PlanProposed(plan_of("Nail"), plan))
    counter(StepRecorded(record("Nail", by="ana", parameters={"plan_approved_by": "policy:x"})))
    assert counter.auto_irreversible == 2
    counter(PlanProposed(plan_of("Nail"), plan))
    counter(DecisionCancelled("stud", "Nail", "ana"))
    counter(StepRecorded(by_policy))
    counter(PlanProposed(plan_of("Grasp"), plan))
    counter(StepRecorded(record("Grasp", by="policy:confident")))
    counter(PlanProposed(plan_of("Nail"), plan))
    counter(StepRecorded(record("Nail", by="policy:x", decided_by="default")))
    hammer = Plan(MotionRequest("Hammer", "arm", "stud"), ())
    counter(PlanProposed(plan_of("Hammer"), hammer))
    counter(StepRecorded(record("Hammer", by="policy:x")))  # not a registered primitive
    counter(PlanProposed(plan_of("Nail"), plan))
    counter(StepRecorded(record("not a primitive(", by="policy:x")))
    counter("not an event")
    assert counter.auto_irreversible == 2


# -- the failure watch -------------------------------------------------------------------------
def test_the_budget_defaults_and_its_checks() -> None:
    assert (MAX_CONSECUTIVE_FAILURES, MAX_STEPS_PER_INSTANCE) == (5, 50)
    budget = StepBudget()
    assert (budget.max_consecutive_failures, budget.steps_per_instance) == (5, 50)
    assert budget.halted is None and budget.spent is None
    for bad in ({"max_consecutive_failures": 0}, {"steps_per_instance": 0}):
        with pytest.raises(ValueError) as error:
            StepBudget(**bad)  # type: ignore[arg-type]
        assert str(error.value) == f"{next(iter(bad))} must be >= 1"
    StepBudget(max_consecutive_failures=1, steps_per_instance=1)


def test_consecutive_failures_spend_the_budget_and_a_success_renews_it() -> None:
    budget = StepBudget(max_consecutive_failures=3)
    budget.record(record("Grasp", success=False))
    budget.record(record("Grasp", success=False))
    assert budget.halted is None and budget.failures == 2
    budget.record(record("Grasp"))
    assert budget.failures == 0
    for _ in range(3):
        budget.record(record("Grasp", success=False))
    assert budget.spent == ("stuck", "Grasp on stud failed 3 times in a row (slip: it slipped)")
    assert budget.halted == "Grasp on stud failed 3 times in a row (slip: it slipped)"
    budget.record(record("Grasp", success=False))  # spent stays as it was
    assert budget.halted == "Grasp on stud failed 3 times in a row (slip: it slipped)"
    budget.start_workpiece(2)  # a new workpiece does not end a run of failures
    assert budget.spent is not None
    budget.record(record("Grasp"))
    assert budget.spent is None and budget.failures == 0


def test_refusals_count_as_failures() -> None:
    budget = StepBudget(max_consecutive_failures=2)
    budget.refused("stud", "Nail", "arm holds board")
    assert budget.halted is None and budget.failures == 1
    budget.refused("stud", "Nail", "arm holds board")
    assert budget.spent == (
        "stuck",
        "Nail on stud failed 2 times in a row (refused: arm holds board)",
    )
    budget.refused("stud", "Grasp", "other")
    assert budget.halted == "Nail on stud failed 2 times in a row (refused: arm holds board)"
    budget.reset()
    assert budget.spent is None and budget.failures == 0 and budget.on_workpiece == 0
    budget.refused("stud", "Nail", "x")
    budget.record(record("Grasp", success=False))
    assert budget.spent == ("stuck", "Grasp on stud failed 2 times in a row (slip: it slipped)")


def test_a_workpiece_has_a_step_budget_per_instance() -> None:
    budget = StepBudget(steps_per_instance=2)
    budget.start_workpiece(1)  # (1 + 2) * 2 = 6 steps
    assert budget.allowed == 6 and budget.on_workpiece == 0
    for _ in range(6):
        budget.record(record("Reach(material)"))
    assert budget.halted is None and budget.on_workpiece == 6
    budget.record(record("Grasp", session="M", sda="MT=1"))
    assert budget.spent == (
        "no_progress",
        "the steps go round in circles on stud: 7 steps without finishing it "
        "(last Grasp at M SDA MT=1)",
    )
    budget.record(record("Grasp"))  # spent stays; a success does not renew a step budget
    assert budget.spent is not None and budget.spent[0] == "no_progress"
    budget.start_workpiece(0)
    assert budget.spent is None and budget.allowed == 4 and budget.on_workpiece == 0
    budget.reset()
    assert budget.on_workpiece == 0
    unbounded = StepBudget()
    for _ in range(500):
        unbounded.record(record("Reach(material)"))
    assert unbounded.halted is None  # no workpiece started: no step budget yet
