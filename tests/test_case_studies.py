"""The paper's figures from sites built in code (the shipped examples are tested too)."""

from __future__ import annotations

from apprentice.jobs.run import run_site
from apprentice.knowledge import open_kb

from builders import case_teacher, frame_site, frame_teacher, panel_site, timber_site


def counts(report: dict) -> tuple[int, int, int, int]:
    t = report["total"]
    return (t["steps"], t["demonstrated"], t["learned"], t["default"])


def test_table10_on_one_shared_kb() -> None:
    kb = open_kb(None)
    teacher = case_teacher()
    got = [
        counts(run_site(site, teacher, kb).report())
        for site in (panel_site("nailing"), panel_site("screwing"), timber_site())
    ]
    assert got == [(29, 9, 9, 11), (29, 2, 16, 11), (56, 9, 26, 21)]


def test_wooden_frame_per_stud() -> None:
    report = run_site(frame_site(), frame_teacher(), open_kb(None)).report()
    rows = [
        (w["steps"], w["demonstrated"], w["learned"], w["default"]) for w in report["workpieces"]
    ]
    assert rows == [(7, 5, 0, 2), (7, 0, 5, 2), (48, 8, 21, 19), (48, 0, 29, 19), (48, 0, 29, 19)]
    assert counts(report) == (158, 13, 84, 61)
    assert report["metrics"]["default_transition_quality"] == 0.3861


def test_more_fasteners_cost_no_more_demonstrations() -> None:
    report = run_site(panel_site("nailing", fasteners=12), case_teacher(), open_kb(None)).report()
    # 4 upper demos + 3 for the first nail + Release + Withdraw; all other nails are learned.
    assert report["total"]["demonstrated"] == 9
    assert report["total"]["learned"] == 3 * 11
