"""The sequencing session: the workflow of the paper's Fig. 3 and the layer process of Fig. 4.

A session is driven step by step. At any time it exposes at most one
:class:`PendingDecision`:

* ``kind == "target"`` (only with ``confirm_targets``): confirm the BIM's next
  target or reselect another (``approve()`` / ``reselect_target(name)``);
* ``kind == "choose"``: the robot's proposal with its evidence, or a request
  for a demonstration. Answer with ``approve()``, ``reject(choice)``,
  ``demonstrate(choice)``;
* ``kind == "plan"``: the preview of a motion plan for the chosen motion
  primitive. Answer with ``approve()``, ``another_plan()`` or ``cancel()``.

Default transitions (the paper's six) run by themselves between decisions.
Every step is re-sensed from the twin; a failed execution leaves the scene
unchanged, so the next decision is a new step on the same SDA.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import replace
from typing import Any

from apprentice.errors import ConflictError, InvalidChoiceError, PlanningError
from apprentice.primitives.base import Action
from apprentice.scene.sda import CellSDA
from apprentice.sequencing.decisions import DecisionKind, PendingDecision, StepJournal, StepRecord
from apprentice.sequencing.events import (
    DecisionCancelled,
    DecisionRequested,
    Handler,
    SessionFinished,
)
from apprentice.sequencing.execution import MotionExecution
from apprentice.sequencing.transit_layer import TransitLayer
from apprentice.sequencing.upper_layer import UpperLayer
from apprentice.site.model import Component
from apprentice.twin.base import Plan

#: The session's values live in apprentice.sequencing.decisions; importers find them here too.
__all__ = ["PendingDecision", "Session", "StepJournal", "StepRecord"]


class Session(MotionExecution, UpperLayer, TransitLayer):
    """One job (site) with one knowledge base, twin and set of policies.

    The constructor is pure; :meth:`setup` connects the twin and runs up to the
    first decision (py_trees style).

    Its state and constructor are in :mod:`apprentice.sequencing.session_state`, the
    steps of each layer in the ``*_layer`` modules, choosing and executing a primitive
    in :mod:`apprentice.sequencing.execution`; here are the public calls and the loop
    that runs the default transitions between decisions.
    """

    # -- wiring -----------------------------------------------------------
    def subscribe(self, handler: Handler) -> Callable[[], None]:
        return self.bus.subscribe(handler)

    def setup(self) -> Session:
        if self._started:
            return self
        self._started = True
        self.twin.setup(self.site, rng=self.rng)
        self._advance()
        return self

    # -- state ------------------------------------------------------------
    @property
    def pending(self) -> PendingDecision | None:
        return self._pending

    @property
    def done(self) -> bool:
        return self._done

    def earlier_plan(self, alternative: int) -> Plan | None:
        """The plan with this alternative number shown before for the pending motion
        (what ``use_plan`` offers again), or None when there is none."""
        pending = self._pending
        if self._choice is None or pending is None or pending.kind != "plan":
            return None
        for plan in self._choice.plans:
            if plan is not pending.plan and plan.alternative == alternative:
                return plan
        return None

    @property
    def steps(self) -> int:
        return self._steps

    @property
    def workpiece(self) -> Component | None:
        return self._upper.workpiece if self._upper else None

    @property
    def layer(self) -> str:
        if self._bottom is not None:
            return "bottom"
        if self._transit is not None:
            return "transit"
        return "upper"

    def remaining_targets(self) -> list[str]:
        return [c.name for c in self._targets[self._index :]]

    # -- front-end calls --------------------------------------------------
    def _expect(self, decision: int | None, *kinds: DecisionKind) -> PendingDecision:
        pending = self._pending
        if pending is None:
            raise InvalidChoiceError("no decision is pending (the job is finished)")
        if decision is not None and decision != pending.id:
            raise ConflictError(
                f"decision {decision} was already taken; the pending decision is {pending.id}"
            )
        if pending.kind not in kinds:
            raise InvalidChoiceError(
                f"the pending decision is a {pending.kind} decision",
                self._verbs(pending),
            )
        return pending

    @staticmethod
    def _verbs(pending: PendingDecision) -> tuple[str, ...]:
        if pending.kind == "plan":
            return ("approve", "another_plan", "cancel")
        if pending.kind == "target":
            return ("approve", "reselect_target")
        if pending.proposal is None:
            return ("demonstrate",)
        return ("approve", "reject", "demonstrate")

    def approve(self, *, by: str = "co-worker", decision: int | None = None) -> None:
        """Approve the proposal, the plan or the suggested target."""
        pending = self._expect(decision, "choose", "plan", "target")
        if pending.kind == "target":
            self._start_workpiece(self._targets[self._index])
            self._advance()
            return
        if pending.kind == "plan":
            self._execute_choice(by=by)
            self._advance()
            return
        if pending.proposal is None:
            raise InvalidChoiceError(
                "the robot has no proposal here: demonstrate a primitive", pending.options
            )
        self._choose(pending, Action.parse(pending.proposal.action), "learned", by, False, None)
        self._advance()

    def reject(
        self,
        choice: str,
        *,
        by: str = "co-worker",
        decision: int | None = None,
        parameters: Mapping[str, Any] | None = None,
    ) -> None:
        """Reject the proposal and choose another primitive (a demonstration)."""
        pending = self._expect(decision, "choose")
        if pending.proposal is None:
            raise InvalidChoiceError(
                "there is no proposal to reject: demonstrate instead", pending.options
            )
        action = self._valid(pending, choice)
        if str(action) == pending.proposal.action:
            raise InvalidChoiceError(
                f"{choice} is the proposal itself: approve it, or choose another", pending.options
            )
        self._choose(pending, action, "demonstrated", by, True, parameters)
        self._advance()

    def demonstrate(
        self,
        choice: str,
        *,
        by: str = "co-worker",
        decision: int | None = None,
        parameters: Mapping[str, Any] | None = None,
    ) -> None:
        """Choose a primitive. With a proposal pending, choosing it approves it and
        choosing another rejects it."""
        pending = self._expect(decision, "choose")
        action = self._valid(pending, choice)
        if pending.proposal is not None:
            if str(action) == pending.proposal.action:
                self._choose(pending, action, "learned", by, False, parameters)
            else:
                self._choose(pending, action, "demonstrated", by, True, parameters)
        else:
            self._choose(pending, action, "demonstrated", by, False, parameters)
        self._advance()

    def reconsider(self) -> bool:
        """Propose again for the pending choice from the knowledge base as it is now.

        For a correction made while the decision is shown (a supervisor's forget): the
        proposal on screen may rest on counts that are gone. The decision keeps its id
        (nothing was answered); a front end sees its content change. True when the
        proposal changed. An approval policy that takes the new proposal takes it now.
        """
        pending = self._pending
        if pending is None or pending.kind != "choose":
            return False
        proposal = self.proposal_policy.propose(
            self.kb, pending.session, pending.sda, pending.options
        )
        if proposal == pending.proposal:
            return False
        self._pending = replace(pending, proposal=proposal)
        if self._preview is not None and self._preview[0] == pending.id:
            self._preview = None  # planned for the old proposal
        self.bus.emit(DecisionRequested(self._pending))
        self._advance()
        return True

    def preview_proposal(self, decision: int | None = None) -> Plan | None:
        """Plan the pending proposal now, so its plan can be shown with it.

        Approving the proposal then reuses exactly this plan (the plan decision that
        follows carries it), so a front end may approve proposal and plan as one
        confirmation of what it showed. None for a reasoning primitive or when
        planning fails; nothing else changes.
        """
        pending = self._expect(decision, "choose")
        if pending.proposal is None or self._upper is None:
            return None
        action = Action.parse(pending.proposal.action)
        if not self.registry.primitive(action.primitive).is_motion:
            return None
        material = self._upper.material
        try:
            request = self._request(action, pending.layer, None)
            plan = self.twin.plan(request)
        except (PlanningError, InvalidChoiceError):
            return None
        finally:
            self._upper.material = material  # _request picks a material: not yet
        self._preview = (pending.id, request, plan)
        self._preview_rejected = []
        return plan

    def another_preview(self, decision: int | None = None) -> Plan:
        """Another plan for the pending proposal's preview (one that differs from every
        plan previewed for it so far); approving the proposal then runs this one.

        Raises PlanningError ('no_alternative') when none is left (the previewed plan
        stays), InvalidChoiceError when no plan was previewed for this decision.
        """
        pending = self._expect(decision, "choose")
        preview = self._preview
        if preview is None or preview[0] != pending.id:
            raise InvalidChoiceError(
                "no plan is shown with this proposal: approve it, then ask for another plan",
                ["approve"],
            )
        _, request, shown = preview
        rejected = [*self._preview_rejected, shown]
        plan = self.twin.plan(request, rejected=rejected)
        self._preview_rejected = rejected
        self._preview = (pending.id, request, plan)
        return plan

    def another_plan(self, *, by: str = "co-worker", decision: int | None = None) -> None:
        """Ask for a different plan. Raises PlanningError ('no_alternative') when none is left;
        the current plan then stays pending."""
        pending = self._expect(decision, "plan")
        choice = self._choice
        assert choice is not None and pending.plan is not None
        plan = self.twin.plan(choice.request, rejected=[*choice.plans])
        choice.plans.append(plan)
        self._offer_plan(plan)
        self._advance()

    def use_plan(
        self, alternative: int, *, by: str = "co-worker", decision: int | None = None
    ) -> None:
        """Offer again a plan shown before for this choice (to compare, then approve)."""
        pending = self._expect(decision, "plan")
        choice = self._choice
        assert choice is not None
        earlier = [p for p in choice.plans if p is not pending.plan]
        for plan in earlier:
            if plan.alternative == alternative:
                self._offer_plan(plan)
                self._advance()
                return
        raise InvalidChoiceError(
            f"no earlier plan {alternative} for {pending.chosen}",
            [str(p.alternative) for p in earlier],
        )

    def cancel(self, *, by: str = "co-worker", decision: int | None = None) -> None:
        """Cancel the chosen motion primitive before it executes; nothing is recorded."""
        pending = self._expect(decision, "plan")
        assert pending.chosen is not None
        self._choice = None
        self._pending = None
        self.bus.emit(DecisionCancelled(pending.workpiece, pending.chosen, by))
        self._advance()

    def reselect_target(
        self, name: str, *, by: str = "co-worker", decision: int | None = None
    ) -> None:
        """Work on target ``name`` next instead of the BIM's suggestion."""
        self._expect(decision, "target")
        remaining = self.remaining_targets()
        if name not in remaining:
            raise InvalidChoiceError(f"{name!r} is not a remaining target", remaining)
        position = self._index + remaining.index(name)
        chosen = self._targets.pop(position)
        self._targets.insert(self._index, chosen)
        self._start_workpiece(chosen)
        self._advance()

    # -- the engine -------------------------------------------------------
    def _valid(self, pending: PendingDecision, choice: str) -> Action:
        try:
            action = Action.parse(choice)
        except ValueError as exc:
            raise InvalidChoiceError(str(exc), pending.options) from None
        if str(action) not in pending.options:
            raise InvalidChoiceError(
                f"{choice} is not possible on the {pending.layer} layer of {pending.workpiece}",
                pending.options,
            )
        return action

    def _advance(self) -> None:
        """Run default transitions up to the next decision that needs someone."""
        while True:
            if self._pending is not None:
                if self._auto():
                    continue
                return
            if self._upper is None:
                if self._index >= len(self._targets):
                    if not self._done:
                        self._done = True
                        self.bus.emit(SessionFinished(self.site.name))
                    return
                target = self._targets[self._index]
                if self.confirm_targets:
                    self._pending = PendingDecision(
                        self._next_id(),
                        "target",
                        self.site.name,
                        target.name,
                        "upper",
                        "M",
                        CellSDA("upper", ()),
                        None,
                        tuple(self.remaining_targets()),
                        refusal=self.budget.halted,
                    )
                    self.bus.emit(DecisionRequested(self._pending))
                    if self._pending.refusal is None and not self.approval_policy.needs_person(
                        self._pending
                    ):
                        self._start_workpiece(target)
                        continue
                    return
                self._start_workpiece(target)
                continue
            scene = self.twin.sense()
            self._scene = scene
            if self._bottom is not None:
                if self._step_bottom(scene):
                    continue
            elif self._transit is not None:
                if self._step_transit(scene):
                    continue
            elif self._step_upper(scene):
                continue

    def _auto(self) -> bool:
        """Let the approval policy take the pending decision; True when it did.

        Never a decision with a refusal (a failed precondition, a refused execution, a
        spent failure budget) nor a proposal whose preconditions fail: those go to a
        person whatever the policy says.
        """
        pending = self._pending
        if pending is None or self.twin.stopped or pending.refusal is not None:
            return False  # a stopped cell: only people answer (it would refuse anyway)
        if pending.proposal is not None and pending.proposal.action in pending.blocked:
            return False
        if self.approval_policy.needs_person(pending):
            return False
        by = f"policy:{self.approval_policy.name}"
        if pending.kind == "plan":
            self._execute_choice(by=by)
            return True
        if pending.kind == "choose" and pending.proposal is not None:
            self._choose(pending, Action.parse(pending.proposal.action), "learned", by, False, None)
            return True
        return False
