"""What supervisors and operators do to the served job as a whole.

:class:`JobControls` is the part of :class:`~apprentice.server.job.Job` (which
inherits it) that switches the auto-approval policy (and lets it take the
pending decision), pauses, stops and resumes the job, forgets what the robot was
taught, and keeps the news said to every page.
"""

from __future__ import annotations

import collections
import logging
import threading
from typing import TYPE_CHECKING, Any, Literal

from apprentice.jobs.serving import ServedJournal
from apprentice.knowledge.kb import KnowledgeBase
from apprentice.sequencing.approval import ApprovalPolicy, AskEveryStep, SupervisorAutoApproval
from apprentice.sequencing.session import Session
from apprentice.server.job_types import ActionError, Snapshot, _now, _Taken
from apprentice.server.users import User
from apprentice.twin.base import Plan, Twin

log = logging.getLogger("apprentice.server")


class JobControls:
    """The approval policy, pause/stop/resume and forgetting of the served job.

    :class:`~apprentice.server.job.Job` holds the state and takes the decisions.
    """

    # -- the job's state these controls change (set by Job.__init__) ---------------
    lock: threading.RLock
    kb: KnowledgeBase
    journal: ServedJournal | None
    session: Session | None
    twin: Twin | None
    policy: ApprovalPolicy
    policy_by: str | None
    decision_id: int | None
    taken: collections.OrderedDict[int, _Taken]
    preview_plan: Plan | None
    halt: dict[str, Any] | None
    halt_seq: int
    news: collections.deque[dict[str, Any]]
    news_seq: int

    if TYPE_CHECKING:  # Job's own steps, used here

        def _note(self, entry: dict[str, Any]) -> None: ...

        def _start_next(self) -> None: ...

        def _bump(self) -> Snapshot: ...

    # -- auto-approval ------------------------------------------------------------
    def set_policy(
        self, user: User, mode: str, *, include_irreversible: bool = False, min_count: int = 1
    ) -> Snapshot:
        with self.lock:
            if mode == "ask-every-step":
                self.policy = AskEveryStep()
                self.policy_by = user.name
            else:
                self.policy = SupervisorAutoApproval(
                    user.name, include_irreversible=include_irreversible, min_count=min_count
                )
                self.policy_by = user.name
            if self.session is not None:
                self.session.approval_policy = self.policy
            if self.journal is not None:
                self.journal.policy(mode, user.name, include_irreversible, min_count)
            self._note(
                {
                    "time": _now(),
                    "user": user.name,
                    "role": user.role,
                    "verb": "policy",
                    "policy": self.policy.name,
                    "result": "ok",
                }
            )
            log.info(
                "%s (%s) switched the approval policy to %s", user.name, user.role, self.policy.name
            )
            self._auto_current()
            return self._bump()

    def _auto_current(self) -> None:
        """Let a just-switched-on policy take the decision that was already pending."""
        while self.halt is None:
            session = self.session
            pending = session.pending if session is not None else None
            if session is None or pending is None or self.policy.needs_person(pending):
                return
            if pending.kind == "choose" and pending.proposal is None:
                return
            if pending.kind == "target":
                return
            decision = self.decision_id
            session.approve(by=f"policy:{self.policy.name}", decision=pending.id)
            if decision is not None:
                self.taken[decision] = _Taken(f"policy:{self.policy.name}", "approve", _now())
            self._start_next()

    # -- pause, stop, resume ----------------------------------------------------------
    def set_halt(
        self,
        user: User,
        state: Literal["paused", "stopped", "running"],
        version: int | None = None,
    ) -> Snapshot:
        """Pause or stop the job (no approval is accepted), or resume it (supervisors).

        Pause and Stop need nothing (they are always safe); a resume names the halt it
        ends (``version``, the halt's number as shown): a Stop pressed after the Pause a
        supervisor saw is not resumed by that supervisor's click (409).
        """
        told = False
        twin = self.twin
        if state == "stopped" and twin is not None:
            # Before the lock: an approved motion holds it while it executes, and Stop is
            # for exactly that motion (a ROS 2 cell holds its arms and fails it `stopped`).
            told = twin.stop()
        with self.lock:
            if state == "running":
                if self.halt is None:
                    raise ActionError(409, "the job is running: nothing to resume")
                shown = self.halt.get("version")
                if version is None:
                    raise ActionError(
                        428, f'name the halt you resume (If-Match: "{shown}" or ?version=)'
                    )
                if version != shown:
                    halt = self.halt
                    raise ActionError(
                        409,
                        f"the job was {halt['state']} by {halt['by']} at {halt['time'][11:19]} "
                        "after the halt you saw: look at it again",
                        halt=halt,
                    )
                self.halt = None
                if self.twin is not None:
                    self.twin.resume()
                self._say({"kind": "info", "text": f"Resumed by {user.name}."})
                self._note(self._entry(user, "resume"))
                log.info("%s (%s) resumed the job", user.name, user.role)
                self._auto_current()
                return self._bump()
            self.halt_seq += 1
            self.halt = {
                "version": self.halt_seq,
                "state": state,
                "by": user.name,
                "role": user.role,
                "time": _now(),
                "twin_stopped": told,
            }
            word = "Paused" if state == "paused" else "Stopped"
            self._say(
                {
                    "kind": "error" if state == "stopped" else "info",
                    "text": f"{word} by {user.name}: no approvals are accepted until a "
                    "supervisor resumes.",
                }
            )
            self._note(self._entry(user, "pause" if state == "paused" else "stop"))
            log.warning("%s (%s) %s the job", user.name, user.role, state)
            return self._bump()

    @staticmethod
    def _entry(user: User, verb: str) -> dict[str, Any]:
        return {"time": _now(), "user": user.name, "role": user.role, "verb": verb, "result": "ok"}

    def _say(self, item: dict[str, Any]) -> None:
        self.news_seq += 1
        self.news.append({"seq": self.news_seq, "time": _now(), **item})

    # -- correcting the robot -------------------------------------------------------
    def forget(
        self,
        user: User,
        session: str,
        sda: str,
        action: str | None,
        coworker: str | None,
    ) -> tuple[int, Snapshot]:
        with self.lock:
            try:
                removed = self.kb.store.forget(
                    session, sda, action, coworker, by=user.name, time=_now()
                )
            except NotImplementedError as error:
                raise ActionError(501, str(error)) from None
            engine = self.session
            shown = engine.pending if engine is not None else None
            if engine is not None and removed and engine.reconsider():
                now = engine.pending
                if shown is not None and now is not None and now.id == shown.id:
                    # the same decision with another proposal (or none): plan what it shows
                    self.preview_plan = None
                    if now.proposal is not None:
                        self.preview_plan = engine.preview_proposal(now.id)
            what = action or "every primitive"
            whose = f" taught by {coworker}" if coworker else ""
            entry = self._entry(user, "forget")
            entry.update(choice=f"{session} {sda} {what}{whose}", removed=removed)
            self._note(entry)
            self._say(
                {
                    "kind": "info",
                    "text": f"{user.name} made the robot forget {what}{whose} under "
                    f"{session} {sda} ({removed} counts removed).",
                }
            )
            log.info(
                "%s forgot %s %s %s%s: %d counts", user.name, session, sda, what, whose, removed
            )
            return removed, self._bump()
