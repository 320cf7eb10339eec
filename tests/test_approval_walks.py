"""Safety, walked: no motion executes without an approval, and one approval moves once.

Random walks over whole jobs (timber: Cut, Drill, Screw; sheathing: Nail; both end
with Release, Withdraw and the end of the workpiece): each decision is mostly the
co-worker's step, sometimes another option, another plan or a cancel. A spy twin
checks every execution against the approvals, **by decision id**: the plan the
session offered under decision N may run only if a person approved N, or the
approval policy said N needs no person; it may run once. With the supervisor's
auto-approval, irreversible motions (Nail, Cut) must still have a person's approval.
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from apprentice.errors import InputError, InvalidChoiceError, PlanningError
from apprentice.jobs.run import run_site
from apprentice.knowledge import open_kb
from apprentice.knowledge.kb import KnowledgeBase
from apprentice.sequencing.approval import AskEveryStep, SupervisorAutoApproval
from apprentice.sequencing.events import PlanProposed, WorkpieceFinished
from apprentice.sequencing.session import PendingDecision, Session
from apprentice.sequencing.teacher import SimulatedCoworker, load_teacher
from apprentice.site.file import load_site
from apprentice.twin.base import Outcome, Plan
from apprentice.twin.kinematic import KinematicTwin
from fuzzing import EXAMPLES, TEACHER

IRREVERSIBLE = ("Nail", "Cut")
WALKED = ("Release", "Nail", "Screw", "Cut")


@dataclass
class Ledger:
    """Approvals and executions, by decision id."""

    offered: int | None = None  # the decision whose plan is pending
    offered_plan: Plan | None = None
    by_person: set[int] = field(default_factory=set)
    by_policy: set[int] = field(default_factory=set)
    executed: dict[int, str] = field(default_factory=dict)
    violations: list[str] = field(default_factory=list)
    primitives: list[str] = field(default_factory=list)
    finished: int = 0


class SpyTwin(KinematicTwin):
    def __init__(self, ledger: Ledger, *, irreversible_by_person: bool = True) -> None:
        super().__init__()
        self.ledger = ledger
        self.irreversible_by_person = irreversible_by_person

    def execute(self, plan: Plan) -> Outcome:
        ledger = self.ledger
        decision = ledger.offered
        primitive = plan.request.primitive
        if decision is None or plan != ledger.offered_plan:
            ledger.violations.append(f"{primitive}: not the plan of a pending decision")
        elif decision in ledger.executed:
            ledger.violations.append(f"{primitive}: decision {decision} executed twice")
        elif decision not in ledger.by_person and decision not in ledger.by_policy:
            ledger.violations.append(f"{primitive}: decision {decision} was never approved")
        elif (
            self.irreversible_by_person
            and primitive in IRREVERSIBLE
            and decision not in ledger.by_person
        ):
            ledger.violations.append(f"{primitive}: irreversible, approved by policy only")
        else:
            ledger.executed[decision] = primitive
        ledger.primitives.append(primitive)
        return super().execute(plan)


class SpyPolicy:
    """Wraps a policy and notes the decisions it took (by id)."""

    def __init__(self, inner: Any, ledger: Ledger) -> None:
        self.inner = inner
        self.ledger = ledger
        self.name = inner.name

    def needs_person(self, decision: PendingDecision) -> bool:
        needs = bool(self.inner.needs_person(decision))
        if not needs and decision.kind == "plan":
            self.ledger.by_policy.add(decision.id)
        return needs


def _observe(ledger: Ledger, event: object) -> None:
    if isinstance(event, PlanProposed):
        ledger.offered = event.decision.id
        ledger.offered_plan = event.plan
    elif isinstance(event, WorkpieceFinished):
        ledger.finished += 1


def _trained_kb() -> KnowledgeBase:
    """A KB that knows the case studies' steps, so that the robot proposes and a
    supervisor's policy has learned proposals to auto-approve."""
    kb = open_kb(None)
    teacher = load_teacher(TEACHER)
    for name in ("sheathing.yaml", "timber.yaml"):
        run_site(load_site(EXAMPLES / name), teacher, kb)
    return kb


def walk(site_name: str, policy_name: str, choices: Sequence[int], trained: bool) -> Ledger:
    ledger = Ledger()
    site = load_site(EXAMPLES / site_name)
    policies = {
        "ask": AskEveryStep(),
        "supervisor": SupervisorAutoApproval("sam"),
        "supervisor+irreversible": SupervisorAutoApproval("sam", include_irreversible=True),
    }
    policy = SpyPolicy(policies[policy_name], ledger)
    # Only a supervisor who included irreversible motions lets the policy run them.
    twin = SpyTwin(ledger, irreversible_by_person=policy_name != "supervisor+irreversible")
    kb = _trained_kb() if trained else open_kb(None)
    session = Session(site, kb, twin, approval_policy=policy, rng=random.Random(0))
    session.subscribe(lambda event: _observe(ledger, event))
    coworker = SimulatedCoworker(load_teacher(TEACHER)).attach(session)
    session.setup()
    values = iter(choices)
    for _ in range(800):
        pending = session.pending
        if pending is None:
            break
        value = next(values, 0)  # after the drawn prefix: the co-worker's own steps
        try:
            if pending.kind in ("plan", "target"):
                if pending.kind == "plan" and value % 10 == 8:
                    session.another_plan(decision=pending.id)
                elif pending.kind == "plan" and value % 10 == 9:
                    session.cancel(decision=pending.id)
                else:
                    ledger.by_person.add(pending.id)
                    session.approve(decision=pending.id)
                continue
            if value % 10 == 9:  # another option than the co-worker's
                option = pending.options[(value // 10) % len(pending.options)]
                session.demonstrate(option, decision=pending.id)
                continue
            coworker.respond(pending)
        except (InvalidChoiceError, PlanningError):
            continue
        except InputError:  # a detour the co-worker cannot recover from: the walk ends
            break
    return ledger


@pytest.mark.parametrize("policy", ["ask", "supervisor", "supervisor+irreversible"])
@pytest.mark.parametrize("site", ["sheathing.yaml", "timber.yaml"])
def test_the_co_workers_walk_reaches_every_motion_and_the_end(site: str, policy: str) -> None:
    ledger = walk(site, policy, (), trained=policy != "ask")
    assert ledger.violations == []
    assert ledger.finished == 1
    wanted = {"Release", "Nail"} if site == "sheathing.yaml" else {"Release", "Cut", "Screw"}
    assert wanted <= set(ledger.primitives)
    assert set(ledger.executed.values()) == set(ledger.primitives)
    if policy.startswith("supervisor"):
        assert ledger.by_policy, "the supervisor's policy approved nothing"
    irreversible = [d for d, p in ledger.executed.items() if p in IRREVERSIBLE]
    if policy == "supervisor":
        assert irreversible and all(d in ledger.by_person for d in irreversible)
    if policy == "supervisor+irreversible":  # the supervisor let the policy nail and cut
        assert irreversible and all(d in ledger.by_policy for d in irreversible)


@settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(
    site=st.sampled_from(["sheathing.yaml", "timber.yaml"]),
    policy=st.sampled_from(["ask", "supervisor", "supervisor+irreversible"]),
    choices=st.lists(st.integers(min_value=0, max_value=10_000), max_size=150),
)
def test_no_motion_runs_without_its_own_approval_on_random_walks(
    site: str, policy: str, choices: list[int]
) -> None:
    ledger = walk(site, policy, choices, trained=policy != "ask")
    assert ledger.violations == []
    assert len(ledger.executed) == len(ledger.primitives)


def test_the_spy_catches_a_motion_executed_twice_for_one_approval() -> None:
    ledger = Ledger()
    site = load_site(EXAMPLES / "sheathing.yaml")
    twin = SpyTwin(ledger)
    session = Session(site, open_kb(None), twin, rng=random.Random(0))
    session.subscribe(lambda event: _observe(ledger, event))
    session.setup()
    session.demonstrate("Reach(material)")
    pending = session.pending
    assert pending is not None and pending.kind == "plan" and pending.plan is not None
    ledger.by_person.add(pending.id)
    session.approve(decision=pending.id)
    assert ledger.violations == []
    twin.execute(pending.plan)  # the same approval, a second motion
    assert ledger.violations == [f"Reach: decision {pending.id} executed twice"]
    session.demonstrate("Grasp")
    assert session.pending is not None and session.pending.plan is not None
    twin.execute(session.pending.plan)  # never approved
    assert ledger.violations[-1].endswith("was never approved")
