"""Fig. 21 / Fig. 22 style charts (matplotlib, written as PNG)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any


def decision_chart(
    labels: Sequence[str],
    rows: Sequence[dict[str, Any]],
    title: str,
    out: Path,
) -> Path:
    """Stacked bars of demonstrated / learned / default per item, with teaching effort (%)
    and teaching efficiency (10 when nothing was demonstrated, as the paper plots it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    demo = [r["demonstrated"] for r in rows]
    learned = [r["learned"] for r in rows]
    default = [r["default"] for r in rows]
    effort = [100.0 * d / (d + n) if d + n else 0.0 for d, n in zip(demo, learned, strict=True)]
    efficiency = [n / d if d else 10.0 for d, n in zip(demo, learned, strict=True)]
    x = list(range(len(labels)))
    fig, ax = plt.subplots(figsize=(max(6.0, 1.3 * len(labels) + 3), 4.5), dpi=120)
    ax.bar(x, demo, color="#d95f02", label="demonstrated")
    ax.bar(x, learned, bottom=demo, color="#1b9e77", label="learned")
    ax.bar(
        x,
        default,
        bottom=[a + b for a, b in zip(demo, learned, strict=True)],
        color="#7570b3",
        label="default transition",
    )
    for i, r in enumerate(rows):
        ax.text(i, r["steps"] + 0.5, str(r["steps"]), ha="center", va="bottom", fontsize=8)
    ax.set_xticks(x, labels)
    ax.set_ylabel("steps")
    ax.set_title(title)
    right = ax.twinx()
    right.plot(x, effort, "o-", color="black", label="teaching effort (%)")
    right.plot(
        x, [10.0 * e for e in efficiency], "s--", color="grey", label="teaching efficiency (x10)"
    )
    right.set_ylim(0, 105)
    right.set_ylabel("teaching effort % / efficiency x10")
    handles = ax.get_legend_handles_labels()
    more = right.get_legend_handles_labels()
    ax.legend(handles[0] + more[0], handles[1] + more[1], loc="upper left", fontsize=7)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def reproduce_plots(report: dict[str, Any], directory: Path) -> list[Path]:
    frame = report["wooden_frame"]["ours"]["workpieces"]
    cases = [r["ours"] for r in report["table10"]]
    return [
        decision_chart(
            [w["name"] for w in frame],
            frame,
            "Wooden frame: decisions per stud (Fig. 21)",
            directory / "fig21_wooden_frame.png",
        ),
        decision_chart(
            [r["scenario"] for r in report["table10"]],
            cases,
            "Case studies: decisions per scenario (Fig. 22)",
            directory / "fig22_case_studies.png",
        ),
    ]
