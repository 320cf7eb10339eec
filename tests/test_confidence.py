"""Confident supervision (sequencing/confidence.py): who approves what, and its safety."""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from apprentice.jobs.run import run_site
from apprentice.knowledge.improved import ImprovedProposalPolicy, confidence_of
from apprentice.knowledge.kb import open_kb
from apprentice.knowledge.policy import PaperProposalPolicy
from apprentice.primitives.base import Action
from apprentice.primitives.registry import default_registry
from apprentice.reproduce import load_inputs
from apprentice.sequencing.confidence import ConfidentApproval
from apprentice.sequencing.events import DecisionRequested, PlanProposed, StepRecorded
from apprentice.site.model import Fault, Simulation

from builders import frame_site, frame_teacher


def _second_frame(
    learning: str, standing: tuple[str, ...], threshold: float = 0.75
) -> tuple[dict[str, Any], ConfidentApproval]:
    _, frame, _, teacher = load_inputs()
    kb = open_kb(None)
    policy = ImprovedProposalPolicy() if learning == "improved" else PaperProposalPolicy()
    run_site(frame, teacher, kb, proposal_policy=policy)
    supervisor = ConfidentApproval("sue", threshold, standing)
    result = run_site(frame, teacher, kb, proposal_policy=policy, approval_policy=supervisor)
    return result.report(supervision=True)["total"], supervisor


@pytest.mark.parametrize("learning", ["paper", "improved"])
def test_repeated_work_asks_a_quarter_or_less_with_a_standing_nail(learning: str) -> None:
    total, _ = _second_frame(learning, ("Nail",))
    non_default = total["demonstrated"] + total["learned"]
    assert total["asked"] <= 0.25 * non_default, total
    assert total["auto_irreversible"] == 24  # the nails, under the standing approval


@pytest.mark.parametrize("learning", ["paper", "improved"])
def test_without_a_standing_approval_no_irreversible_step_runs_without_a_person(
    learning: str,
) -> None:
    total, supervisor = _second_frame(learning, ())
    assert total["auto_irreversible"] == 0
    assert total["asked"] >= 24  # every nail's plan waited for a person
    assert any(kind == "plan" for _, kind, _, _ in supervisor.approvals)  # others did not


def test_ask_mode_counts_every_decision_as_asked() -> None:
    _, frame, _, teacher = load_inputs()
    total = run_site(frame, teacher, open_kb(None)).report(supervision=True)["total"]
    motions = total["demonstrated"] + total["learned"] - 3  # three start_connection
    assert total["asked"] == total["demonstrated"] + total["learned"] + motions


def test_a_standing_approval_is_withdrawn_at_the_first_failure() -> None:
    site = frame_site()
    kb = open_kb(None)
    run_site(site, frame_teacher(), kb)
    faulty = dataclasses.replace(
        site, simulation=Simulation(faults=(Fault("Nail", workpiece="top-2"),), seed=3)
    )
    supervisor = ConfidentApproval("sue", 0.5, ("Nail",))
    total = run_site(faulty, frame_teacher(), kb, approval_policy=supervisor).report(
        supervision=True
    )["total"]
    assert [p for p, _, _ in supervisor.withdrawn] == ["Nail"]
    assert "Nail" not in supervisor.active_standing
    # top-1's 8 nails (and the one that misfired) ran on the standing approval; after it,
    # every nail waited for a person
    assert total["auto_irreversible"] == 9


def test_standing_approvals_are_only_for_irreversible_known_primitives() -> None:
    with pytest.raises(ValueError, match="not irreversible"):
        ConfidentApproval("sue", 0.5, ("Grasp",))
    with pytest.raises(KeyError):
        ConfidentApproval("sue", 0.5, ("Staple",))
    with pytest.raises(ValueError):
        ConfidentApproval("", 0.5)
    with pytest.raises(ValueError):
        ConfidentApproval("sue", 1.5)


class Audit:
    """Observes a run: the proposals, plans and executed motions, and failures so far."""

    def __init__(self) -> None:
        self.confidence: float | None = None
        self.planned = False
        self.failed: set[str] = set()
        self.executed: list[tuple[str, str, float | None, frozenset[str]]] = []

    def __call__(self, event: object) -> None:
        if isinstance(event, DecisionRequested) and event.decision.kind == "choose":
            proposal = event.decision.proposal
            self.confidence = (
                None if proposal is None else confidence_of(proposal.evidence, proposal.action)
            )
        elif isinstance(event, PlanProposed):
            self.planned = True
        elif isinstance(event, StepRecorded):
            record = event.record
            if record.decided_by == "default":
                return
            primitive = Action.parse(record.primitive).primitive
            if self.planned:
                approver = str(record.parameters.get("plan_approved_by") or record.by)
                self.executed.append((primitive, approver, self.confidence, frozenset(self.failed)))
            self.planned = False
            if not record.success:
                self.failed.add(primitive)


@settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    derandomize=True,
)
@given(
    threshold=st.floats(0.0, 1.0),
    standing=st.sampled_from([(), ("Nail",)]),
    improved=st.booleans(),
    fault=st.sampled_from([None, "Nail", "Grasp", "Reach", "Release"]),
    taught_first=st.booleans(),
)
def test_no_motion_executes_without_an_approval_in_confident_mode(
    threshold: float,
    standing: tuple[str, ...],
    improved: bool,
    fault: str | None,
    taught_first: bool,
) -> None:
    site = frame_site()
    kb = open_kb(None)
    policy = ImprovedProposalPolicy() if improved else PaperProposalPolicy()
    if taught_first:
        run_site(site, frame_teacher(), kb, proposal_policy=policy)
    if fault is not None:
        site = dataclasses.replace(
            site, simulation=Simulation(faults=(Fault(fault, workpiece="top-1"),), seed=1)
        )
    supervisor = ConfidentApproval("sue", threshold, standing)
    audit = Audit()
    run_site(
        site,
        frame_teacher(),
        kb,
        proposal_policy=policy,
        approval_policy=supervisor,
        observers=[audit],
    )
    registry = default_registry()
    assert audit.executed
    for primitive, approver, value, failed_before in audit.executed:
        assert approver, "every executed motion names who approved it"
        if not approver.startswith("policy:"):
            continue  # a person approved the plan
        # the policy approved: only a proposal at or above the supervisor's threshold ...
        assert value is not None and value >= threshold
        # ... and an irreversible primitive only under a standing approval not withdrawn
        if registry.primitive(primitive).irreversible:
            assert primitive in standing and primitive not in failed_before
