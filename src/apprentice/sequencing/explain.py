"""Why the robot did what it did at one step of a decision log (``apprentice explain``).

:func:`explain_line` turns one line of a ``--log`` file (JSON Lines, one line per step)
into the step's explanation: who decided, what the robot proposed and on what evidence
(matched key and session, exact / fuzzy / generalised / nearest / rule / prior, counts,
successes and failures, co-workers, distance, confidence, reason), and what was
executed with which outcome. :func:`format_explanation` prints it for a terminal.
"""

from __future__ import annotations

import json
from typing import Any

__all__ = ["DEFAULT_TRANSITIONS", "explain_line", "format_explanation"]

DEFAULT_TRANSITIONS = {
    "Start": "default transition 5: the next target in BIM order; its upper arrays are built",
    "Finish": "default transition 6: the upper SDA is all zero, the workpiece is done",
    "return_transit": "default transitions 1 and 3: the instance's bottom SDA is all zero",
    "return_upper_layer": "default transition 1: the transit SDA is all zero",
}


def explain_line(line: dict[str, Any]) -> dict[str, Any]:
    """The explanation object of one log line."""
    decided_by = line.get("decided_by")
    primitive = str(line.get("primitive"))
    result: dict[str, Any] = {
        "step": line.get("step"),
        "site": line.get("site"),
        "workpiece": line.get("workpiece"),
        "layer": line.get("layer"),
        "session": line.get("session"),
        "sda": line.get("sda"),
        "decided_by": decided_by,
        "proposal": line.get("proposal"),
        "primitive": primitive,
        "rejected": bool(line.get("rejected")),
        "by": line.get("by"),
        "outcome": line.get("outcome"),
        "success": line.get("success"),
    }
    if decided_by == "default":
        transition = DEFAULT_TRANSITIONS.get(primitive)
        if transition is None and primitive.startswith("start_"):
            transition = (
                "default transition 2 or 4: the only pending method, or the same method "
                "while it has pending instances"
            )
        result["why"] = transition or "a default transition"
        return result
    explanation = line.get("explanation")
    if isinstance(explanation, dict):
        result["evidence"] = explanation
        if "confidence" not in explanation:
            from apprentice.knowledge.improved import confidence

            counts = explanation.get("counts") or {}
            proposal = str(line.get("proposal"))
            result["evidence"] = {
                **explanation,
                "confidence": confidence(
                    str(explanation.get("match")),
                    int(counts.get(proposal, 0)),
                    sum(int(v) for v in counts.values()),
                    distance=explanation.get("fuzzy_distance"),
                ),
            }
    if line.get("proposal") is None:
        result["why"] = "no proposal: nothing learned matched this SDA, so a person demonstrated"
    elif line.get("rejected"):
        result["why"] = f"the robot proposed {line.get('proposal')}; {line.get('by')} rejected it"
    else:
        result["why"] = f"the robot proposed {line.get('proposal')}; it was approved"
    return result


def format_explanation(data: dict[str, Any]) -> str:
    out = [
        f"step {data['step']}  {data['site']}  {data['workpiece']}  {data['layer']} layer, "
        f"session {data['session']}",
        f"  SDA          {data['sda']}",
        f"  decided by   {data['decided_by']} ({data['by']})",
    ]
    if data.get("proposal") is not None:
        rejected = "  REJECTED" if data["rejected"] else ""
        out.append(f"  proposal     {data['proposal']}{rejected}")
    evidence = data.get("evidence")
    if isinstance(evidence, dict):
        matched_session = evidence.get("matched_session") or evidence.get("session")
        out.append(
            f"  matched      {evidence.get('match')} key {evidence.get('matched')} "
            f"(session {matched_session})"
        )
        out.append(f"  counts       {json.dumps(evidence.get('counts'))}")
        for name in ("successes", "failures", "candidates"):
            if evidence.get(name) is not None:
                out.append(f"  {name:<13}{evidence[name]}")
        if evidence.get("coworkers_total"):
            out.append(
                f"  co-workers   {evidence.get('coworkers')} of {evidence['coworkers_total']} "
                "who taught here taught this"
            )
        distance = evidence.get("distance", evidence.get("fuzzy_distance"))
        if distance is not None:
            out.append(f"  distance     {distance}")
        out.append(f"  confidence   {evidence.get('confidence')}")
        if evidence.get("reason"):
            out.append(f"  reason       {evidence['reason']}")
    out.append(f"  executed     {data['primitive']} -> {data['outcome']}")
    out.append(f"  why          {data['why']}")
    return "\n".join(out)
