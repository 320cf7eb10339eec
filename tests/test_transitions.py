"""Each of the six default transitions, observed through the session's step records."""

from __future__ import annotations

from apprentice.jobs.run import run_site
from apprentice.knowledge import open_kb
from apprentice.sequencing.events import StepRecorded
from apprentice.sequencing.session import StepRecord

from builders import case_teacher, panel_site, timber_site


def records(site, kb=None) -> list[StepRecord]:
    out: list[StepRecord] = []
    run_site(
        site,
        case_teacher(),
        kb or open_kb(None),
        observers=[lambda e: out.append(e.record) if isinstance(e, StepRecorded) else None],
    )
    return out


def defaults(rs: list[StepRecord]) -> list[str]:
    return [r.primitive for r in rs if r.decided_by == "default"]


def test_rule5_start_and_rule6_finish_frame_each_workpiece() -> None:
    rs = records(panel_site(panels=2))
    starts = [r for r in rs if r.primitive == "Start"]
    finishes = [r for r in rs if r.primitive == "Finish"]
    assert [r.workpiece for r in starts] == ["panel-1", "panel-2"]
    assert [r.workpiece for r in finishes] == ["panel-1", "panel-2"]
    assert all(r.sda == "0" for r in finishes)  # rule 6 fires on an all-zero upper SDA
    assert rs[0].primitive == "Start" and rs[0].sda == "MT=1,RR=1,CC=1"


def test_rule2_single_method_starts_by_itself() -> None:
    rs = records(panel_site())
    first_transit = next(r for r in rs if r.layer == "transit")
    assert first_transit.primitive == "start_nailing"
    assert first_transit.decided_by == "default"
    assert first_transit.sda == "1:4"


def test_rule1_and_rule3_return_from_bottom_then_from_transit() -> None:
    rs = records(panel_site())
    returns = [r for r in rs if r.primitive == "return_transit"]
    assert len(returns) == 4 and all(r.sda == "0" for r in returns)
    # only one instance's bottom array at a time: each return_transit is followed by a start
    order = defaults(rs)
    assert order.count("start_nailing") == 4
    up = [r for r in rs if r.primitive == "return_upper_layer"]
    assert len(up) == 1 and up[0].sda == "0:0"


def test_rule4_keeps_on_with_the_same_method_even_if_others_are_pending() -> None:
    # Drilling and cutting both pending: after the first drill the robot keeps drilling.
    site = timber_site()
    rs = records(site)
    transit = [r for r in rs if r.session == "TM"]
    assert transit[0].decided_by == "demonstrated" and transit[0].primitive == "start_cutting"
    # after cutting: drilling is the only one left (rule 2); then rule 4 for the other holes
    assert [r.primitive for r in transit[1:5]] == ["start_drilling"] * 4
    assert all(r.decided_by == "default" for r in transit[1:])


def test_rule4_with_two_pending_methods_after_an_instance() -> None:
    # Teacher prefers drilling first; with cutting still pending, rule 4 (not a question)
    # continues drilling after each hole.
    from apprentice.sequencing.teacher import teacher_from_mapping

    from builders import CASE_TEACHER

    data = dict(CASE_TEACHER)
    data["first"] = {"material_processing": ["drilling", "cutting"]}
    teacher = teacher_from_mapping(data, file="t")
    out: list[StepRecord] = []
    run_site(
        timber_site(),
        teacher,
        open_kb(None),
        observers=[lambda e: out.append(e.record) if isinstance(e, StepRecorded) else None],
    )
    transit = [(r.sda, r.primitive, r.decided_by) for r in out if r.session == "TM"]
    assert transit[0] == ("1:1,2:4", "start_drilling", "demonstrated")
    assert transit[1] == ("1:1,2:3", "start_drilling", "default")
    assert transit[2] == ("1:1,2:2", "start_drilling", "default")
    assert transit[3] == ("1:1,2:1", "start_drilling", "default")
    assert transit[4] == ("0:0,1:1", "start_cutting", "default")
