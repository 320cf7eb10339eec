"""The served job: the sites one after another on one knowledge base.

:class:`Job` is the state machine behind the operator app: it starts each site's
session, observes its events and takes the decisions people answer (exactly
once, under one lock). It inherits the policy, halt and forget controls
(:mod:`~apprentice.server.job_controls`) and its JSON views
(:mod:`~apprentice.server.job_views`).
"""

from __future__ import annotations

import collections
import json
import logging
import secrets
import threading
from collections.abc import Callable, Sequence
from typing import Any, Literal

from apprentice.errors import ConflictError, InvalidChoiceError, PlanningError
from apprentice.jobs.options import default_robot
from apprentice.jobs.serving import ServedJournal
from apprentice.knowledge.kb import KnowledgeBase
from apprentice.primitives.base import Action
from apprentice.primitives.registry import Registry
from apprentice.sequencing.approval import ApprovalPolicy, AskEveryStep
from apprentice.sequencing.events import (
    DecisionCancelled,
    PlanProposed,
    StepRecorded,
    WorkpieceFinished,
    WorkpieceStarted,
)
from apprentice.sequencing.metrics import Counts
from apprentice.sequencing.session import PendingDecision, Session, StepJournal
from apprentice.server.cell_view import CellView
from apprentice.server.job_answers import ANOTHER_PLAN, JobAnswers
from apprentice.server.job_controls import JobControls
from apprentice.server.job_types import ActionError, Snapshot, _now, _Taken
from apprentice.server.job_views import JobViews
from apprentice.server.plain import say_step
from apprentice.server.recording import Recording
from apprentice.server.users import User
from apprentice.site.model import Site
from apprentice.twin import make_twin
from apprentice.twin.base import Plan, Twin

log = logging.getLogger("apprentice.server")

LOG_KEEP = 5000
NEWS_KEEP = 50
ACTIONS_KEEP = 200
TAKEN_KEEP = 2000

Verb = Literal[
    "approve",
    "approve_with_plan",
    "reject",
    "demonstrate",
    "another_plan",
    "use_plan",
    "cancel",
    "reselect_target",
]
#: What a verb did, said to the operator whose click it overtook.
VERB_WORDS = {
    "approve": "approved it",
    "approve_with_plan": "approved it and its plan",
    "reject": "chose another primitive",
    "demonstrate": "chose a primitive",
    "another_plan": ANOTHER_PLAN,
    "use_plan": "went back to an earlier plan",
    "cancel": "cancelled the choice",
    "reselect_target": "picked another target",
    "policy": "switched the approval policy",
}


class Job(JobControls, JobAnswers, JobViews):
    """The served job: the sites one after another on one knowledge base.

    All mutation goes through :meth:`act` and :meth:`set_policy` under ``lock``;
    a snapshot is taken under the same lock, so every broadcast is consistent.
    """

    def __init__(
        self,
        sites: Sequence[Site],
        kb: KnowledgeBase,
        *,
        twin: str | Callable[[], Twin] = "kinematic",
        registry: Registry | None = None,
        confirm_targets: bool = True,
        journal: ServedJournal | None = None,
        proposal_policy: Any = None,
        approval_policy: ApprovalPolicy | None = None,
        robot: str | None = None,
    ) -> None:
        if not sites:
            raise ValueError("serve needs at least one site")
        self.robot = robot  # provenance's robot (None: host/device, jobs.options)
        self.journal = journal  # serve --journal: durable steps, restored on a restart
        self.proposal_policy = proposal_policy  # `serve --learning` (None: the paper's)
        self.sites = list(sites)
        self.kb = kb
        self.registry = registry
        self.confirm_targets = confirm_targets
        self._twin_factory: Callable[[], Twin] = (
            (lambda: make_twin(twin)) if isinstance(twin, str) or twin is None else twin
        )
        self.lock = threading.RLock()
        self.version = 0
        self.site_index = -1
        self.session: Session | None = None
        self.twin: Twin | None = None
        self.policy: ApprovalPolicy = approval_policy or AskEveryStep()  # `serve --approval`
        self.policy_by: str | None = None
        # -- observed from events ---------------------------------------
        self.log: collections.deque[dict[str, Any]] = collections.deque(maxlen=LOG_KEEP)
        self.log_total = 0
        self.per_workpiece: dict[tuple[int, str], Counts] = {}
        self.workpiece_order: list[tuple[int, str]] = []
        self.per_site: list[Counts] = [Counts() for _ in self.sites]
        self.per_session: dict[str, Counts] = {}
        self.finished: set[tuple[int, str]] = set()
        self.material_of: dict[tuple[int, str], str] = {}
        self.used_materials: set[tuple[int, str]] = set()
        self.touched: set[str] = set()
        self.kb_records = 0
        # -- decisions -------------------------------------------------------
        self.decision_seq = 0
        self._pending_key: tuple[int, int] | None = None
        self.decision_id: int | None = None
        self.taken: collections.OrderedDict[int, _Taken] = collections.OrderedDict()
        self.actions: collections.deque[dict[str, Any]] = collections.deque(maxlen=ACTIONS_KEEP)
        self.action_seq = 0
        self._snapshot: Snapshot | None = None
        if journal is not None:
            self.policy = journal.saved_policy() or self.policy
        # -- what the operator saw: decision versions, previews, halts ----------------
        #: changes with every server process: a page re-syncs from scratch when it does
        self.boot = secrets.token_hex(6)
        self.decision_version = 0
        self._decision_print: str | None = None
        self.version_note = ""
        self.preview_plan: Plan | None = None
        self.previous_plans: dict[int, dict[str, Any]] = {}
        self.halt: dict[str, Any] | None = None
        self.halt_seq = 0  # numbers the halts: a resume names the one it ends
        self.news: collections.deque[dict[str, Any]] = collections.deque(maxlen=NEWS_KEEP)
        self.news_seq = 0
        self.workpiece_steps: dict[tuple[int, str], int] = {}
        self.cell_view: CellView | None = None
        self._cell_index = -1
        self._plan_previews: dict[int, dict[str, Any] | None] = {}
        #: set by another plan / an earlier plan: the next pending decision keeps the number
        self._same_decision: str | None = None
        #: playback: decisions, executed motions and joint states (``recording.py``)
        self.recording = Recording()
        self._offered: Plan | None = None  # the plan last offered (what an approval runs)
        self._start_next()
        if journal is not None and self.decision_id is not None:
            restored = journal.restored_decision(self.site_index)
            if restored is not None:
                self.decision_seq = self.decision_id = restored
                self.decision_version = journal.restored_version(self.site_index)
            self._restore_shown_before(journal)

    def _shown_before(self) -> dict[str, int] | None:
        """The plan shown before the pending one (for the journal), if any."""
        for number, plan in self.previous_plans.items():
            return {"decision": number, "alternative": int(plan["alternative"])}
        return None

    def _restore_shown_before(self, journal: ServedJournal) -> None:
        """Show again, after a restart, the plan shown before the pending one: the
        restored session holds it (``use_plan`` takes it), so the pages offer it too."""
        before = journal.restored_shown_before(self.site_index)
        session = self.session
        if before is None or session is None:
            return
        plan = session.earlier_plan(before["alternative"])
        if plan is None:
            return
        data = self._plan_dict(plan)
        data["decision"] = before["decision"]
        if self.cell_view is not None:
            data["preview"] = self._plan_preview(plan)
        self.previous_plans = {before["decision"]: data}

    # -- sites ----------------------------------------------------------------
    def _start_next(self) -> None:
        while self.session is None or self.session.done:
            if self.site_index + 1 >= len(self.sites):
                break
            steps = self.session.steps if self.session is not None else 0
            if self.twin is not None:
                self.twin.close()
            self.site_index += 1
            self.touched = set()
            site = self.sites[self.site_index]
            self.twin = self._twin_factory()

            def session_for(
                journal: StepJournal | None, site: Site = site, steps: int = steps
            ) -> Session:
                session = Session(
                    site,
                    self.kb,
                    self.twin,  # type: ignore[arg-type]
                    registry=self.registry,
                    approval_policy=self.policy,
                    confirm_targets=self.confirm_targets,
                    step_offset=steps,
                    journal=journal,
                    proposal_policy=self.proposal_policy,
                    robot=default_robot(site, self.robot),
                )
                for policy in (self.proposal_policy, self.policy):
                    attach = getattr(policy, "attach", None)
                    if callable(attach):
                        attach(session)  # improved learning / confident approval follow steps
                session.subscribe(self._observe)
                return session

            if self.journal is not None:
                self.session = self.journal.start(session_for, self.site_index)
            else:
                self.session = session_for(None)
                self.session.setup()
        self._sync_pending()

    def close(self) -> None:
        with self.lock:
            if self.twin is not None:
                self.twin.close()
                self.twin = None

    def _sync_pending(self) -> None:
        pending = self.session.pending if self.session is not None else None
        key = None if pending is None else (self.site_index, pending.id)
        same, self._same_decision = self._same_decision, None
        if key != self._pending_key and same is not None and pending is not None:
            # Another plan for the same choice: the decision the pages show goes on,
            # at its next version (an approval of the plan shown before is refused).
            self._pending_key = key
            self.decision_version += 1
            self.version_note = same
            self._decision_print = None
            return
        if key != self._pending_key:
            self._pending_key = key
            self.decision_version = 0
            self._decision_print = None
            self.version_note = ""
            self.preview_plan = None
            if key is None:
                self.decision_id = None
            else:
                self.decision_seq += 1
                self.decision_id = self.decision_seq
                assert pending is not None and self.session is not None
                if pending.kind == "choose" and pending.proposal is not None:
                    # Planned now so the page shows proposal and plan together: one click.
                    self.preview_plan = self.session.preview_proposal(pending.id)

    # -- events ---------------------------------------------------------------
    def _observe(self, event: object) -> None:
        index = self.site_index
        if isinstance(event, StepRecorded):
            record = event.record
            line = record.to_log()
            line["site_index"] = index
            self.log.append(line)
            self.log_total += 1
            key = (index, record.workpiece)
            counts = self.per_workpiece.get(key)
            if counts is None:
                counts = self.per_workpiece[key] = Counts()
                self.workpiece_order.append(key)
            failed = not record.success
            counts.add(record.decided_by, record.rejected, failed)
            self.per_site[index].add(record.decided_by, record.rejected, failed)
            self.per_session.setdefault(record.session, Counts()).add(
                record.decided_by, record.rejected, failed
            )
            if record.decided_by != "default":
                self.kb_records += 1
            self.workpiece_steps[key] = self.workpiece_steps.get(key, 0) + 1
            self._record_step(line)
            said = say_step(line, self.sites[index])
            if said is not None:
                self._say(said)
            component = record.parameters.get("component")
            if record.primitive == "Reach(material)" and isinstance(component, str):
                self.material_of[key] = component
            if isinstance(component, str):
                self.touched.add(component)
            if record.primitive == "Finish":
                material = self.material_of.get(key)
                if material is not None:
                    self.used_materials.add((index, material))
        elif isinstance(event, PlanProposed):
            self._offered = event.plan
            decision = event.decision
            component = decision.parameters.get("component")
            if decision.chosen == "Reach(material)" and isinstance(component, str):
                self.material_of[(index, decision.workpiece)] = component
                self.touched.add(component)
        elif isinstance(event, WorkpieceFinished):
            self.finished.add((index, event.workpiece))
        elif isinstance(event, WorkpieceStarted | DecisionCancelled):
            pass

    # -- actions ----------------------------------------------------------------
    def act(
        self,
        user: User,
        verb: Verb,
        decision: int,
        *,
        choice: str | None = None,
        parameters: dict[str, Any] | None = None,
        target: str | None = None,
        version: int | None = None,
        alternative: int | None = None,
        plan_hash: str | None = None,
    ) -> Snapshot:
        """Answer decision ``decision`` at ``version`` (the one the person saw).

        Without a version the answer is 428, on another version 409 naming what
        changed; approving a plan also needs the plan's content hash
        (``plan_hash``, the ``hash`` of the plan shown), so a person approves
        exactly the motion they saw.
        """
        with self.lock:
            entry: dict[str, Any] = {
                "time": _now(),
                "user": user.name,
                "role": user.role,
                "verb": verb,
                "decision": decision,
            }
            if version is not None:
                entry["version"] = version
            if choice is not None:
                entry["choice"] = choice
            if target is not None:
                entry["target"] = target
            if parameters:
                entry["parameters"] = dict(parameters)
            try:
                self._act(
                    user,
                    verb,
                    decision,
                    choice,
                    parameters,
                    target,
                    version,
                    alternative,
                    plan_hash,
                )
            except ActionError as error:
                entry.update(result="refused", status=error.status, message=str(error))
                self._note(entry)
                log.warning(
                    "%s (%s) %s decision %s refused (%d): %s",
                    user.name,
                    user.role,
                    verb,
                    decision,
                    error.status,
                    error,
                )
                error.snapshot = self._bump()
                raise
            entry["result"] = "ok"
            self._note(entry)
            log.info(
                "%s (%s) %s decision %s%s",
                user.name,
                user.role,
                verb,
                decision,
                f" {choice or target}" if (choice or target) else "",
            )
            return self._bump()

    def _act(
        self,
        user: User,
        verb: Verb,
        decision: int,
        choice: str | None,
        parameters: dict[str, Any] | None,
        target: str | None,
        version: int | None = None,
        alternative: int | None = None,
        plan_hash: str | None = None,
    ) -> None:
        if self.halt is not None:
            halt = self.halt
            raise ActionError(
                423,
                f"the job is {halt['state']} by {halt['by']} ({halt['time'][11:19]}): "
                "no approvals until a supervisor resumes",
                halt=halt,
            )
        session = self.session
        pending = session.pending if session is not None else None
        if session is None or pending is None or self.decision_id is None:
            taken = self.taken.get(decision)
            who = f" by {taken.user} ({taken.verb})" if taken else ""
            raise ActionError(
                409,
                f"decision {decision} was already taken{who}; "
                "the job is finished, nothing is pending",
                pending=None,
            )
        current = self.decision_id
        if decision != current:
            taken = self.taken.get(decision)
            if taken is not None:
                message = (
                    f"decision {decision} was already taken by {taken.user} "
                    f"({taken.verb.replace('_', ' ')} at {taken.time}); "
                    f"the pending decision is now {current}"
                )
            else:
                message = f"decision {decision} is not pending; the pending decision is {current}"
            changed = self._what_changed(decision)
            raise ActionError(409, message, pending=current, changed=changed)
        self.snapshot()  # the version below is the one every page was last sent
        if version is None:
            raise ActionError(
                428,
                f"name the version of decision {decision} you saw "
                f"(If-Match or ?version=; it is {self.decision_version} now)",
                pending=current,
            )
        if version != self.decision_version:
            raise ActionError(
                409,
                f"decision {decision} changed after you saw it ({self.version_note}); "
                "look at it again",
                pending=current,
                changed={
                    "decision": current,
                    "version": self.decision_version,
                    "what": self.version_note,
                },
            )
        self._check_plan_hash(verb, pending, decision, plan_hash)
        by = user.name
        engine = pending.id
        steps_before = session.steps
        try:
            if verb == "approve":
                session.approve(by=by, decision=engine)
            elif verb == "approve_with_plan":
                self._approve_with_plan(session, pending, by)
            elif verb == "another_plan" and pending.kind == "choose":
                self._another_preview(session, pending, user)
                return
            elif verb == "another_plan":
                session.another_plan(by=by, decision=engine)
            elif verb == "use_plan":
                if alternative is None:
                    raise ActionError(400, "name the plan's alternative number")
                session.use_plan(alternative, by=by, decision=engine)
            elif verb == "cancel":
                session.cancel(by=by, decision=engine)
            elif verb == "reselect_target":
                if not target:
                    raise ActionError(400, "name the target to work on next", pending.options)
                session.reselect_target(target, by=by, decision=engine)
            else:
                if not choice:
                    raise ActionError(400, "choose a primitive", pending.options)
                params = self._checked_parameters(pending, choice, parameters)
                if verb == "reject":
                    session.reject(choice, by=by, decision=engine, parameters=params)
                else:
                    session.demonstrate(choice, by=by, decision=engine, parameters=params)
        except ConflictError as error:
            raise ActionError(409, str(error), pending=current) from None
        except PlanningError as error:
            raise ActionError(422, str(error), kind=error.kind, pending=current) from None
        except InvalidChoiceError as error:
            raise ActionError(400, str(error), error.valid, pending=current) from None
        replanned = verb in ("another_plan", "use_plan")
        if replanned:
            # The same decision with another plan: its number stays, its version moves on.
            self._same_decision = f"{user.name} {VERB_WORDS[verb]}"
        else:
            self.taken[decision] = _Taken(user.name, verb, _now())
        if replanned and pending.plan is not None:
            self.previous_plans.clear()
            self.previous_plans[decision] = self._plan_json(pending)
        elif not replanned:
            self.previous_plans.clear()
        while len(self.taken) > TAKEN_KEEP:
            self.taken.popitem(last=False)
        if self.journal is not None:
            self.journal.answered(self.site_index, session, verb, steps_before, parameters, by)
        self._start_next()
        self._auto_current()
        if self.journal is not None:
            self._sync_pending()
            self.snapshot()  # the version of the decision now pending, as the pages see it
            self.journal.save_decision(
                self.decision_id, self.site_index, self._shown_before(), self.decision_version
            )

    def _approve_with_plan(self, session: Session, pending: PendingDecision, by: str) -> None:
        """Approve a proposal and the plan shown with it, as one confirmation.

        The plan decision that follows must carry exactly the previewed plan; if it
        does not (the scene changed), it stays pending for a person to look at.
        """
        shown = self.preview_plan
        if pending.kind != "choose" or pending.proposal is None or shown is None:
            raise ActionError(
                409,
                "no plan was shown with this decision: approve the proposal, then its plan",
                ["approve"],
            )
        session.approve(by=by, decision=pending.id)
        follow = session.pending
        if follow is None or follow.kind != "plan" or follow.plan is not shown:
            return
        self._sync_pending()
        if self.decision_id is not None:
            self.taken[self.decision_id] = _Taken(by, "approve_with_plan", _now())
        session.approve(by=by, decision=follow.id)

    def _what_changed(self, decision: int) -> dict[str, Any] | None:
        taken = self.taken.get(decision)
        if taken is None:
            return None
        return {
            "by": taken.user,
            "verb": taken.verb,
            "time": taken.time,
            "what": f"{taken.user} {VERB_WORDS.get(taken.verb, taken.verb)}",
            "decision": self.decision_id,
        }

    def _checked_parameters(
        self, pending: PendingDecision, choice: str, parameters: dict[str, Any] | None
    ) -> dict[str, Any] | None:
        """Validate parameter prompts before the session sees them."""
        if not parameters:
            return None
        unknown = sorted(set(parameters) - {"component"})
        if unknown:
            raise ActionError(400, f"unknown parameters {unknown}", ["component"])
        component = parameters.get("component")
        if component is None:
            return None
        try:
            action = Action.parse(choice)
        except ValueError as exc:
            raise ActionError(400, str(exc), pending.options) from None
        if action.role != "material" or pending.layer != "upper":
            raise ActionError(400, f"{choice} takes no component parameter")
        available = self.available_materials(pending.workpiece)
        if not isinstance(component, str) or component not in available:
            kind = self.site.component(pending.workpiece).type
            raise ActionError(
                400, f"{component!r} is not an available material of type {kind}", available
            )
        return {"component": component}

    def _note(self, entry: dict[str, Any]) -> None:
        """Keep an action (taken or refused) for the activity list, numbered."""
        self.action_seq += 1
        entry["seq"] = self.action_seq
        self.actions.append(entry)
        self.recording.add("decision", {k: v for k, v in entry.items() if k != "seq"})

    def refused(self, user: User, verb: str, status: int, message: str) -> None:
        """Note an action refused before it reached the job (a viewer's, say)."""
        with self.lock:
            self._note(
                {
                    "time": _now(),
                    "user": user.name,
                    "role": user.role,
                    "verb": verb,
                    "result": "refused",
                    "status": status,
                    "message": message,
                }
            )
            self.version += 1
            self._snapshot = None

    # -- snapshots ----------------------------------------------------------------
    def refresh(self) -> Snapshot:
        """A new snapshot (e.g. joint angles and previews once the cell view is on)."""
        with self.lock:
            return self._bump()

    def _bump(self) -> Snapshot:
        self.version += 1
        self._snapshot = None
        return self.snapshot()

    def snapshot(self) -> Snapshot:
        with self.lock:
            self._sync_pending()
            if self._snapshot is None or self._snapshot.version != self.version:
                message = {
                    "type": "state",
                    "version": self.version,
                    "boot": self.boot,
                    "state": self.state(),
                }
                self._snapshot = Snapshot(self.version, json.dumps(message, separators=(",", ":")))
            return self._snapshot
