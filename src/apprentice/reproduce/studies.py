"""The paper's case studies and wooden frame run on the shipped examples, ours beside theirs."""

from __future__ import annotations

from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from apprentice.knowledge.kb import KnowledgeBase, open_kb
from apprentice.knowledge.policy import ProposalPolicy
from apprentice.sequencing.metrics import Counts, MetricsCollector, metrics_of
from apprentice.sequencing.teacher import Teacher, load_teacher
from apprentice.site.model import Site

if TYPE_CHECKING:
    from apprentice.jobs.run import JobResult
    from apprentice.sequencing.approval import ApprovalPolicy

COUNT_KEYS = ("steps", "demonstrated", "learned", "default")

#: Table 10 of the paper (metrics as fractions; efficiency as printed).
PAPER_TABLE10: dict[str, dict[str, Any]] = {
    "sheathing": {
        "title": "Exterior wall sheathing",
        "steps": 29,
        "demonstrated": 9,
        "learned": 9,
        "default": 11,
        "metrics": {
            "teaching_effort": 0.5,
            "teaching_quality": 0.5,
            "teaching_efficiency": 1.0,
            "default_transition_quality": 0.3793,
        },
    },
    "drywall": {
        "title": "Drywall installation",
        "steps": 29,
        "demonstrated": 2,
        "learned": 16,
        "default": 11,
        "metrics": {
            "teaching_effort": 0.1111,
            "teaching_quality": 0.8889,
            "teaching_efficiency": 8.0,
            "default_transition_quality": 0.3793,
        },
    },
    "timber": {
        "title": "Timber frame construction",
        "steps": 56,
        "demonstrated": 9,
        "learned": 26,
        "default": 21,
        "metrics": {
            "teaching_effort": 0.2571,
            "teaching_quality": 0.7429,
            "teaching_efficiency": 2.89,
            "default_transition_quality": 0.375,
        },
    },
}

#: Section 6 / Fig. 21, per stud as made exact in sequencing.md.
PAPER_WOODEN_FRAME: dict[str, Any] = {
    "steps": 158,
    "demonstrated": 13,
    "learned": 84,
    "default": 61,
    "workpieces": [
        {"name": "base 1", "steps": 7, "demonstrated": 5, "learned": 0, "default": 2},
        {"name": "base 2", "steps": 7, "demonstrated": 0, "learned": 5, "default": 2},
        {"name": "top 1", "steps": 48, "demonstrated": 8, "learned": 21, "default": 19},
        {"name": "top 2", "steps": 48, "demonstrated": 0, "learned": 29, "default": 19},
        {"name": "top 3", "steps": 48, "demonstrated": 0, "learned": 29, "default": 19},
    ],
    # As printed in the paper; its 39.87 % contradicts its own 91.77 % (see sequencing.md).
    "reported_percent": {"taught": 8.23, "learned": 53.16, "default": 39.87, "robot": 91.77},
}

SCENARIO_FILES = {"sheathing": "sheathing.yaml", "drywall": "drywall.yaml", "timber": "timber.yaml"}
WOODEN_FRAME_FILE = "wooden_frame.yaml"
CASE_TEACHER = "teacher-case-studies.yaml"
FRAME_TEACHER = "teacher-wooden-frame.yaml"


def examples_dir() -> Path:
    return Path(str(resources.files("apprentice") / "data" / "examples"))


def _ours(result: JobResult | MetricsCollector) -> dict[str, Any]:
    # a JobResult's total also says who was asked (asked, auto_irreversible)
    report = (
        result.report() if isinstance(result, MetricsCollector) else result.report(supervision=True)
    )
    return {**report["total"], "workpieces": report["workpieces"], "metrics": report["metrics"]}


def _matches(paper: dict[str, Any], ours: dict[str, Any]) -> bool:
    return all(paper[k] == ours[k] for k in COUNT_KEYS)


def load_inputs(directory: Path | None = None) -> tuple[dict[str, Site], Site, Teacher, Teacher]:
    from apprentice.site.file import load_site

    base = directory or examples_dir()
    scenarios = {name: load_site(base / file) for name, file in SCENARIO_FILES.items()}
    frame = load_site(base / WOODEN_FRAME_FILE)
    return (scenarios, frame, load_teacher(base / CASE_TEACHER), load_teacher(base / FRAME_TEACHER))


def reproduce(
    *,
    twin: str | None = None,
    directory: Path | None = None,
    kb: KnowledgeBase | None = None,
    learning: str = "paper",
    approval: Callable[[], ApprovalPolicy | None] | None = None,
) -> dict[str, Any]:
    """Run the three case studies on one KB (empty at start), then the wooden frame on a
    fresh KB; return the `reproduce --json` object.

    ``learning`` is the proposal policy (``paper``: the paper's rules, whose figures must
    match; ``improved``: knowledge/improved.py, same shape, ``ours`` from that mode).
    ``approval`` makes a fresh approval policy per run (default: a person asks all).
    """
    from apprentice.jobs.run import run_site
    from apprentice.knowledge.improved import proposal_policy

    def policy() -> ProposalPolicy:
        return proposal_policy(learning)

    def supervision() -> ApprovalPolicy | None:
        return approval() if approval is not None else None

    scenarios, frame, case_teacher, frame_teacher = load_inputs(directory)
    shared = kb if kb is not None else open_kb(None)
    table10 = []
    all_match = True
    studies_policy = policy()
    studies_approval = supervision()
    for name, site in scenarios.items():
        result = run_site(
            site,
            case_teacher,
            shared,
            twin=twin,
            proposal_policy=studies_policy,
            approval_policy=studies_approval,
        )
        ours = _ours(result)
        paper = {k: v for k, v in PAPER_TABLE10[name].items() if k != "title"}
        ok = _matches(paper, ours)
        all_match &= ok
        table10.append(
            {
                "scenario": name,
                "title": PAPER_TABLE10[name]["title"],
                "paper": paper,
                "ours": ours,
                "match": ok,
            }
        )
    frame_result = run_site(
        frame,
        frame_teacher,
        open_kb(None),
        twin=twin,
        proposal_policy=policy(),
        approval_policy=supervision(),
    )
    ours_frame = _ours(frame_result)
    paper_frame = dict(PAPER_WOODEN_FRAME)
    paper_frame["metrics"] = metrics_of(Counts(158, 13, 84, 61))
    frame_ok = (
        _matches(paper_frame, ours_frame)
        and all(
            all(p[k] == o[k] for k in COUNT_KEYS)
            for p, o in zip(paper_frame["workpieces"], ours_frame["workpieces"], strict=True)
        )
        and len(ours_frame["workpieces"]) == len(paper_frame["workpieces"])
    )
    all_match &= frame_ok
    return {
        "table10": table10,
        "wooden_frame": {"paper": paper_frame, "ours": ours_frame, "match": frame_ok},
        "match": all_match,
        "learning": learning,
    }


def _pct(value: float | None) -> str:
    return "   -   " if value is None else f"{100 * value:6.2f}%"


def _eff(value: float | None) -> str:
    return "  -  " if value is None else f"{value:5.2f}"


def format_report(report: dict[str, Any]) -> str:
    learning = report.get("learning", "paper")
    ours_label = "ours" if learning == "paper" else f"ours, {learning} learning"
    lines = [f"Table 10 - case studies on one shared knowledge base (paper | {ours_label})", ""]
    header = (
        f"{'scenario':<26}{'steps':>12}{'demonstrated':>16}{'learned':>14}{'default':>14}"
        f"{'effort (Eq.4)':>20}{'quality (Eq.5)':>20}{'efficiency (Eq.6)':>20}"
        f"{'default q. (Eq.7)':>22}"
    )
    lines.append(header)
    rows = [(r["title"], r["paper"], r["ours"], r["match"]) for r in report["table10"]]
    frame = report["wooden_frame"]
    for title, paper, ours, ok in rows:
        lines.append(_row(title, paper, ours, ok))
    lines += [
        "",
        f"Wooden frame (section 5) on a fresh knowledge base (paper | {ours_label})",
        "",
        header,
    ]
    for p, o in zip(frame["paper"]["workpieces"], frame["ours"]["workpieces"], strict=False):
        lines.append(
            _row(
                f"{p['name']} ({o['name']})",
                _with_metrics(p),
                _with_metrics(o),
                all(p[k] == o[k] for k in COUNT_KEYS),
            )
        )
    lines.append(_row("total", frame["paper"], frame["ours"], frame["match"]))
    reported = frame["paper"]["reported_percent"]
    lines += [
        "",
        f"The paper prints {reported['taught']} % taught, {reported['learned']} % learned, "
        f"{reported['robot']} % robot decisions and {reported['default']} % default;",
        "61/158 = 38.61 % is the value consistent with its 91.77 % (sequencing.md).",
        "",
        "All figures match the paper."
        if report["match"]
        else (
            "MISMATCH: some figures differ from the paper (marked 'x')."
            if learning == "paper"
            else f"{learning} learning: 'x' marks where it differs from the paper's mode "
            f"({_demonstrated(report)} demonstrations in all, paper "
            f"{sum(r['paper']['demonstrated'] for r in report['table10'])} + "
            f"{report['wooden_frame']['paper']['demonstrated']})."
        ),
    ]
    return "\n".join(lines)


def _demonstrated(report: dict[str, Any]) -> str:
    studies = sum(r["ours"]["demonstrated"] for r in report["table10"])
    return f"studies {studies}, wooden frame {report['wooden_frame']['ours']['demonstrated']}"


def _with_metrics(row: dict[str, Any]) -> dict[str, Any]:
    counts = Counts(row["steps"], row["demonstrated"], row["learned"], row["default"])
    return {**row, "metrics": metrics_of(counts)}


def _row(title: str, paper: dict[str, Any], ours: dict[str, Any], ok: bool) -> str:
    pm, om = paper["metrics"], ours["metrics"]

    def pair(key: str) -> str:
        return f"{paper[key]:>5} | {ours[key]:<5}"

    effort = _pct(pm["teaching_effort"]) + " |" + _pct(om["teaching_effort"])
    quality = _pct(pm["teaching_quality"]) + " |" + _pct(om["teaching_quality"])
    efficiency = _eff(pm["teaching_efficiency"]) + " | " + _eff(om["teaching_efficiency"])
    default = _pct(pm["default_transition_quality"]) + " |" + _pct(om["default_transition_quality"])
    return (
        f"{title:<26}{pair('steps'):>12}{pair('demonstrated'):>16}{pair('learned'):>14}"
        f"{pair('default'):>14}{effort:>20}{quality:>20}{efficiency:>20}{default:>22}"
        f"  {'ok' if ok else 'x'}"
    )
