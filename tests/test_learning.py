"""Improved learning mode (knowledge/improved.py): what it generalises, and its goals."""

from __future__ import annotations

import random

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from apprentice.jobs.run import run_site
from apprentice.knowledge.improved import (
    NEAREST_THRESHOLD,
    ImprovedProposalPolicy,
    confidence,
    confidence_of,
)
from apprentice.knowledge.kb import KnowledgeBase, open_kb
from apprentice.knowledge.policy import PaperProposalPolicy
from apprentice.reproduce import load_inputs, reproduce
from apprentice.scene.sda import CellSDA, TransitSDA
from apprentice.sequencing.events import DecisionRequested, StepRecorded
from apprentice.sequencing.jobs import random_job

from builders import case_teacher, panel_site

C_OPTIONS = ("Reach(indicator)", "Screw", "Withdraw")
UPPER_OPTIONS = ("Reach(material)", "Reach(target)", "Grasp", "Release", "Withdraw")


def bottom(**cells: float) -> CellSDA:
    order = ("TR", "TT", "RR")
    return CellSDA("bottom", tuple((c, cells[c]) for c in order if c in cells))


def upper(**cells: float) -> CellSDA:
    order = ("MM", "MT", "MR", "TT", "RM", "RT", "RR", "CC")
    return CellSDA("upper", tuple((c, cells[c]) for c in order if c in cells))


def taught_nailing() -> KnowledgeBase:
    kb = open_kb(None)
    kb.record("C", "TR=1,TT=1,RR=1", "Reach(indicator)", coworker="ana")
    kb.record("C", "TT=1,RR=1", "Nail", coworker="ana")
    kb.record("C", "RR=1", "Withdraw", coworker="ana")
    return kb


def test_a_nailing_instance_teaches_screwing_with_its_own_motion() -> None:
    kb = taught_nailing()
    policy = ImprovedProposalPolicy()
    assert PaperProposalPolicy().propose(kb, "C", bottom(TR=1, TT=3, RR=1), C_OPTIONS) is None
    reach = policy.propose(kb, "C", bottom(TR=1, TT=3, RR=1), C_OPTIONS)
    assert reach is not None and reach.action == "Reach(indicator)"
    assert reach.evidence.match == "generalised"
    assert reach.evidence.matched == "TR=1,TT=1,RR=1" and reach.evidence.matched_session == "C"
    screw = policy.propose(kb, "C", bottom(TT=3, RR=1), C_OPTIONS)
    assert screw is not None and screw.action == "Screw"  # not Nail: the method's own motion
    assert "nailing" in screw.evidence.reason
    caulk = policy.propose(kb, "C", bottom(TT=2, RR=1), ("Reach(indicator)", "Caulk", "Withdraw"))
    assert caulk is not None and caulk.action == "Caulk"
    # across operations: cutting in session MP has the same cells as nailing
    cut = policy.propose(kb, "MP", bottom(TT=1, RR=1), ("Reach(indicator)", "Cut", "Withdraw"))
    assert cut is not None and cut.action == "Cut" and cut.evidence.matched_session == "C"


def test_failures_are_kept_apart_and_a_failed_first_try_is_proposed_as_a_retry() -> None:
    kb = open_kb(None)
    kb.record("M", "MT=1,RM=-1,RR=1", "Grasp", outcome="slip")
    sda = upper(MT=1, RM=-1, RR=1)
    paper = PaperProposalPolicy().propose(kb, "M", sda, UPPER_OPTIONS)
    assert paper is not None and paper.action == "Grasp"  # the paper counts a failure too
    retry = ImprovedProposalPolicy().propose(kb, "M", sda, UPPER_OPTIONS)
    # Proposed again (a person demonstrating the same Grasp again would be wasted), but
    # with confidence 0: no approval policy ever takes it by itself.
    assert retry is not None and retry.action == "Grasp"
    assert retry.evidence.match == "retry" and retry.evidence.confidence == 0.0
    assert retry.evidence.successes == 0 and retry.evidence.failures == 1
    assert ImprovedProposalPolicy().propose(kb, "M", sda, ("Reach(material)",)) is None
    kb.record("M", "MT=1,RM=-1,RR=1", "Grasp", outcome="ok")
    kb.record("M", "MT=1,RM=-1,RR=1", "Release", outcome="slip")
    kb.record("M", "MT=1,RM=-1,RR=1", "Release", outcome="slip")
    proposal = ImprovedProposalPolicy().propose(kb, "M", sda, UPPER_OPTIONS)
    # paper: Release has the higher count (2 failures); improved: Grasp, the only success
    assert PaperProposalPolicy().propose(kb, "M", sda, UPPER_OPTIONS).action == "Release"  # type: ignore[union-attr]
    assert proposal is not None and proposal.action == "Grasp"
    assert proposal.evidence.successes == 1 and proposal.evidence.failures == 3
    assert proposal.evidence.confidence == confidence("exact", 1, 4)


def test_nearest_upper_sda_differs_only_in_operation_cells() -> None:
    kb = open_kb(None)
    kb.record("M", "MT=1,RR=1", "Reach(material)")
    kb.record("M", "MT=1,RR=1", "Reach(material)")
    policy = ImprovedProposalPolicy()
    near = policy.propose(kb, "M", upper(MT=1, RR=1, CC=1), UPPER_OPTIONS)
    assert near is not None and near.action == "Reach(material)"
    assert near.evidence.match == "nearest" and near.evidence.distance == 1.0
    assert near.evidence.confidence is not None and near.evidence.confidence < 0.5
    # two operations more is beyond the threshold; a robot/material cell may never differ
    assert NEAREST_THRESHOLD < 2
    assert policy.propose(kb, "M", upper(MM=1, MT=1, RR=1, CC=1), UPPER_OPTIONS) is None
    assert policy.propose(kb, "M", upper(MT=1, RM=-1, RR=1, CC=1), UPPER_OPTIONS) is None


def test_withdraw_carries_between_layers_but_not_when_something_is_held() -> None:
    kb = taught_nailing()
    policy = ImprovedProposalPolicy()
    withdraw = policy.propose(kb, "M", upper(RM=-1, RT=-1, RR=1), UPPER_OPTIONS)
    assert withdraw is not None and withdraw.action == "Withdraw"
    assert withdraw.evidence.matched_session == "C"
    assert policy.propose(kb, "M", upper(MR=-1, RM=-1, RT=-1, RR=1), UPPER_OPTIONS) is None


def test_transit_order_is_learned_as_a_rule_across_method_sets() -> None:
    kb = open_kb(None)
    policy = ImprovedProposalPolicy()
    # nothing observed: the BIM's order (the options' order), marked as a prior
    prior = policy.propose(
        kb, "TC", TransitSDA(((1, 2), (3, 4))), ("start_screwing", "start_nailing")
    )
    assert (
        prior is not None and prior.action == "start_screwing" and prior.evidence.match == "prior"
    )
    # the co-worker starts screwing before nailing, and caulking before screwing
    kb.record("TC", "1:2,3:2", "start_screwing", methods="1+3")
    kb.record("TC", "2:1,3:5", "start_caulking", methods="2+3")
    rule = policy.propose(
        kb, "TC", TransitSDA(((1, 3), (3, 1))), ("start_nailing", "start_screwing")
    )
    # same method set as a learned key: the paper's fuzzy search answers first
    assert rule is not None and rule.evidence.match == "fuzzy" and rule.action == "start_screwing"
    # a method set never seen (nailing + caulking), no pair of them observed, one count
    # rule observation only: once anything was observed, no guess - ask
    unseen = TransitSDA(((1, 3), (2, 1)))
    assert policy.propose(kb, "TC", unseen, ("start_nailing", "start_caulking")) is None
    # a second choice of the method with the fewest instances left makes it a rule ...
    kb.record("TC", "1:4,3:2", "start_screwing", methods="1+3")
    fewest = policy.propose(kb, "TC", unseen, ("start_nailing", "start_caulking"))
    assert fewest is not None and fewest.action == "start_caulking"
    assert fewest.evidence.match == "rule" and "fewest" in fewest.evidence.reason
    # ... which transfers across operations: material preparation was never observed
    cut = policy.propose(
        kb, "TM", TransitSDA(((1, 1), (2, 4))), ("start_drilling", "start_cutting")
    )
    assert cut is not None and cut.action == "start_cutting" and cut.evidence.match == "rule"
    # a contradiction withdraws the count rule
    kb.record("TC", "2:5,3:1", "start_caulking", methods="2+3")
    assert policy.propose(kb, "TC", unseen, ("start_nailing", "start_caulking")) is None
    # the observed order transfers to a method set never seen as such
    kb = open_kb(None)
    kb.record("TC", "1:2,2:2,3:2", "start_screwing", methods="1+2+3")
    order = policy.propose(
        kb, "TC", TransitSDA(((1, 5), (3, 5))), ("start_nailing", "start_screwing")
    )
    assert order is not None and order.action == "start_screwing"
    assert order.evidence.match == "rule" and "observed order" in order.evidence.reason


def test_confidence_grows_with_evidence_and_falls_with_disagreement() -> None:
    assert confidence("exact", 1, 1) == 0.5
    assert confidence("exact", 3, 3) == 0.75
    assert confidence("exact", 3, 4) < confidence("exact", 3, 3)
    assert confidence("generalised", 3, 3) < confidence("exact", 3, 3)
    assert confidence("nearest", 3, 3, distance=1) < confidence("nearest", 3, 3)
    assert confidence("exact", 4, 4, coworkers=1, coworkers_total=2) == 0.4
    assert confidence("exact", 0, 3) == 0.0
    kb = open_kb(None)
    kb.record("M", "MT=1,RR=1", "Reach(material)")
    paper = PaperProposalPolicy().propose(kb, "M", upper(MT=1, RR=1), UPPER_OPTIONS)
    assert paper is not None and confidence_of(paper.evidence, paper.action) == 0.5


def test_improved_studies_and_wooden_frame_meet_the_goals() -> None:
    report = reproduce(learning="improved")
    studies = report["table10"]
    assert sum(r["ours"]["demonstrated"] for r in studies) <= 10  # paper: 20
    assert all(r["ours"]["rejected"] <= 2 for r in studies)
    frame = report["wooden_frame"]["ours"]
    assert frame["demonstrated"] <= 7  # paper: 13
    # the step counts do not change: only who decides
    for row in studies:
        assert row["ours"]["steps"] == row["paper"]["steps"]
        assert row["ours"]["default"] == row["paper"]["default"]
    assert report["learning"] == "improved"


def test_paper_mode_stays_the_default_and_exact() -> None:
    report = reproduce()
    assert report["match"] and report["learning"] == "paper"
    assert sum(r["ours"]["asked"] for r in report["table10"]) == 137


def test_every_proposal_carries_its_explanation_into_the_log() -> None:
    scenarios, _, teacher, _ = load_inputs()
    kb = open_kb(None)
    policy = ImprovedProposalPolicy()
    seen: list[StepRecorded] = []
    for site in scenarios.values():
        run_site(site, teacher, kb, proposal_policy=policy, observers=[seen.append])
    proposed = [e.record for e in seen if isinstance(e, StepRecorded) and e.record.proposal]
    assert proposed
    for record in proposed:
        line = record.to_log()
        assert line["explanation"]["match"] in ("exact", "generalised", "nearest", "rule", "prior")
        assert 0.0 <= line["explanation"]["confidence"] <= 1.0
    kinds = {r.to_log()["explanation"]["match"] for r in proposed}
    assert {"exact", "generalised", "nearest", "prior"} <= kinds


@settings(
    max_examples=12,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)
@given(seed=st.integers(0, 10_000), phases=st.integers(1, 3))
def test_never_more_demonstrations_than_paper_mode_in_any_phase(seed: int, phases: int) -> None:
    sites, teacher = random_job(random.Random(seed), phases)
    demos: dict[str, list[int]] = {}
    for mode, policy in (("paper", PaperProposalPolicy()), ("improved", ImprovedProposalPolicy())):
        kb = open_kb(None)
        demos[mode] = [
            run_site(site, teacher, kb, proposal_policy=policy).report(supervision=True)["total"][
                "demonstrated"
            ]
            for site in sites
        ]
    assert all(i <= p for p, i in zip(demos["paper"], demos["improved"], strict=True)), demos


def test_the_api_proposal_object_carries_the_explanation() -> None:
    site = panel_site("nailing", 2, panels=2)
    kb = open_kb(None)
    policy = ImprovedProposalPolicy()
    requested: list[DecisionRequested] = []
    run_site(site, case_teacher(), kb, proposal_policy=policy, observers=[requested.append])
    with_proposal = [
        e.decision.to_json()
        for e in requested
        if isinstance(e, DecisionRequested) and e.decision.proposal is not None
    ]
    assert with_proposal
    evidence = with_proposal[-1]["proposal"]["evidence"]
    for key in ("matched", "match", "counts", "distance", "confidence", "reason", "successes"):
        assert key in evidence


def test_an_attached_policy_sees_what_a_fresh_one_reads_from_the_provenance() -> None:
    site = panel_site("screwing", 3, panels=2)
    kb = open_kb(None)
    kb.record("C", "TT=1,RR=1", "Nail", outcome="misfire", coworker="ben")
    attached = ImprovedProposalPolicy()
    asked: list[DecisionRequested] = []
    run_site(site, case_teacher(), kb, proposal_policy=attached, observers=[asked.append])
    fresh = ImprovedProposalPolicy()
    decisions = [e.decision for e in asked if isinstance(e, DecisionRequested)]
    assert decisions
    for d in decisions:
        if d.kind != "choose":
            continue
        a = attached.propose(kb, d.session, d.sda, d.options)
        b = fresh.propose(kb, d.session, d.sda, d.options)
        assert (a is None) == (b is None)
        if a is not None and b is not None:
            assert a.action == b.action and a.evidence == b.evidence
