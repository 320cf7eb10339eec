"""How the served job checks an answer against what was shown, and keeps what ran.

:class:`JobAnswers` is the part of :class:`~apprentice.server.job.Job` (which
inherits it) that checks an approval of a motion against the plan shown (its
content hash), offers another plan with a learned proposal (the decision keeps
its number, its version moves on), and adds executed motions and joint states to
the playback recording (:mod:`~apprentice.server.recording`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from apprentice.sequencing.session import PendingDecision, Session
from apprentice.server.cell_view import CellView
from apprentice.server.job_types import ActionError
from apprentice.server.job_views import content_hash
from apprentice.server.recording import Recording
from apprentice.server.users import User
from apprentice.twin.base import Plan

#: What "another plan" did, said to the operator whose click it overtook.
ANOTHER_PLAN = "asked for another plan"


class JobAnswers:
    """Plan-hash checks, another plan for a proposal, and the playback recording."""

    # -- the job's state used here (set by Job.__init__) ---------------------------------
    preview_plan: Plan | None
    decision_id: int | None
    decision_version: int
    version_note: str
    _decision_print: str | None
    recording: Recording
    cell_view: CellView | None
    _offered: Plan | None

    if TYPE_CHECKING:  # Job's own views, used here

        def _plan_preview(self, plan: Plan) -> dict[str, Any] | None: ...

        def _joints(self, view: CellView) -> dict[str, list[float]]: ...

    def _another_preview(self, session: Session, pending: PendingDecision, user: User) -> None:
        """Another plan shown with a proposal (before it is approved): the decision stays
        pending at its next version; approving it with its plan runs the new plan."""
        if self.preview_plan is None:
            raise ActionError(
                409,
                "no plan is shown with this proposal (it does not move an arm)",
                ["approve", "reject", "demonstrate"],
            )
        self.preview_plan = session.another_preview(decision=pending.id)
        self.decision_version += 1
        self.version_note = f"{user.name} {ANOTHER_PLAN}"
        self._decision_print = None

    def _check_plan_hash(
        self, verb: str, pending: PendingDecision, decision: int, plan_hash: str | None
    ) -> None:
        """An approval of a motion names the plan it approves by its content hash."""
        if verb == "approve" and pending.kind == "plan" and pending.plan is not None:
            shown: Plan | None = pending.plan
        elif verb == "approve_with_plan":
            shown = self.preview_plan
        else:
            return
        if shown is None:
            return  # approve_with_plan without a plan is refused by its own check
        expected = content_hash(shown)
        if plan_hash is None:
            raise ActionError(
                428,
                f"name the plan you approve (?plan=<hash>): decision {decision} shows "
                f"plan {expected}",
                pending=decision,
                plan=expected,
            )
        if plan_hash != expected:
            raise ActionError(
                409,
                f"decision {decision} shows plan {expected}, not the plan {plan_hash} you "
                "approved: look at it again",
                pending=decision,
                plan=expected,
                changed={
                    "decision": decision,
                    "version": self.decision_version,
                    "what": "the plan shown changed",
                },
            )

    def _record_step(self, line: dict[str, Any]) -> None:
        """Playback: the motion an executed step ran (if it moved an arm), then the
        joint angles of every device after it."""
        parameters = line.get("parameters") or {}
        device = parameters.get("device")
        plan = self._offered
        moved: dict[str, list[float]] = {}
        if plan is not None and isinstance(device, str) and plan.request.device == device:
            self._offered = None
            q = [list(v) for v in plan.joint_trajectory]
            names = list(plan.joint_names)
            times = list(plan.times)
            if not q and self.cell_view is not None:
                preview = self._plan_preview(plan)
                if preview:
                    q, names, times = preview["q"], preview["joint_names"], preview["times"]
            self.recording.add(
                "motion",
                {
                    "step": line["step"],
                    "site_index": line.get("site_index"),
                    "workpiece": line.get("workpiece"),
                    "primitive": line["primitive"],
                    "device": device,
                    "success": line["success"],
                    "outcome": line.get("outcome"),
                    "by": line.get("by"),
                    "plan": content_hash(plan),
                    "joint_names": names,
                    "times": times,
                    "joint_trajectory": q,
                    "tool_path": [p.as_list() for p in plan.tool_path],
                },
            )
            if q and line["success"]:
                moved[device] = q[-1]
        devices = self._joints(self.cell_view) if self.cell_view is not None else moved
        if devices:
            self.recording.add(
                "joint_state",
                {"step": line["step"], "devices": {k: list(v) for k, v in devices.items()}},
            )
