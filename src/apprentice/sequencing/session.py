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

import datetime as _dt
import random
import time as _time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from apprentice.errors import ConflictError, InvalidChoiceError, PlanningError
from apprentice.knowledge.kb import KnowledgeBase
from apprentice.knowledge.policy import PaperProposalPolicy, ProposalPolicy
from apprentice.primitives.base import HIGH_LEVEL_OPERATIONS, Action, Method
from apprentice.primitives.registry import Registry, default_registry
from apprentice.scene import arrays
from apprentice.scene.at import at
from apprentice.scene.pose import Pose
from apprentice.scene.sda import SDA, CellSDA, TransitSDA
from apprentice.sequencing.approval import ApprovalPolicy, AskEveryStep
from apprentice.sequencing.decisions import (
    DecidedBy,
    DecisionKind,
    PendingDecision,
    StepJournal,
    StepRecord,
    _frozen,
)
from apprentice.sequencing.events import (
    DecisionCancelled,
    DecisionRequested,
    EventBus,
    Handler,
    PlanProposed,
    SessionFinished,
    StepRecorded,
    WorkpieceFinished,
    WorkpieceStarted,
)
from apprentice.site.model import Component, Site
from apprentice.twin.base import MotionRequest, Outcome, Plan, SceneView, Twin

#: The session's values live in apprentice.sequencing.decisions; importers find them here too.
__all__ = ["OPERATION_ORDER", "PendingDecision", "Session", "StepJournal", "StepRecord"]

OPERATION_ORDER: tuple[str, ...] = ("material_processing", "connection", "finishing")


#: (UTC second, its ISO 8601 text): _utc_now formats the date and time once a second.
_second_text: tuple[int, str] = (-1, "")


def _utc_now() -> str:
    """Now as ``datetime.now(UTC).isoformat(timespec="milliseconds")`` writes it.

    Every step is stamped; building and formatting a datetime each time was a few
    per cent of a simulated job, so only the milliseconds are formatted per call.
    """
    global _second_text
    second, nanoseconds = divmod(_time.time_ns(), 1_000_000_000)
    if second != _second_text[0]:
        moment = _dt.datetime.fromtimestamp(second, _dt.UTC)
        _second_text = (second, moment.isoformat(timespec="seconds").removesuffix("+00:00"))
    return f"{_second_text[1]}.{nanoseconds // 1_000_000:03d}+00:00"


@dataclass
class _Upper:
    workpiece: Component
    material: str | None = None


@dataclass
class _Transit:
    operation: str
    last_method: Method | None = None


@dataclass
class _Bottom:
    method: Method
    instance: Component
    device: str
    reached: bool = False


@dataclass
class _Choice:
    """A chosen motion primitive waiting for its plan to be approved."""

    action: Action
    decided_by: DecidedBy
    by: str
    rejected: bool
    proposal: str | None
    sda: SDA
    session: str
    layer: str
    request: MotionRequest
    plans: list[Plan] = field(default_factory=list)
    explanation: Mapping[str, Any] | None = None


class Session:
    """One job (site) with one knowledge base, twin and set of policies.

    The constructor is pure; :meth:`setup` connects the twin and runs up to the
    first decision (py_trees style).
    """

    def __init__(
        self,
        site: Site,
        kb: KnowledgeBase,
        twin: Twin,
        *,
        registry: Registry | None = None,
        proposal_policy: ProposalPolicy | None = None,
        approval_policy: ApprovalPolicy | None = None,
        robot: str | None = None,
        clock: Callable[[], str] | None = None,
        rng: random.Random | None = None,
        confirm_targets: bool = False,
        step_offset: int = 0,
        journal: StepJournal | None = None,
    ) -> None:
        self.site = site
        self.kb = kb
        self.twin = twin
        self.registry = registry or default_registry()
        self.proposal_policy: ProposalPolicy = proposal_policy or PaperProposalPolicy()
        self.approval_policy: ApprovalPolicy = approval_policy or AskEveryStep()
        self.clock = clock or _utc_now
        self.rng = rng if rng is not None else random.Random(site.simulation.seed)
        self.confirm_targets = confirm_targets
        self.journal = journal
        self.bus = EventBus()
        handlers = site.devices_with("Grasp")
        if not handlers:
            raise InvalidChoiceError(f"{site.source}: no device of the cell owns Grasp")
        self.handler = handlers[0].name
        self.robot = robot or self.handler
        self._targets: list[Component] = list(site.targets)
        self._index = 0
        self._upper: _Upper | None = None
        self._transit: _Transit | None = None
        self._bottom: _Bottom | None = None
        self._choice: _Choice | None = None
        self._pending: PendingDecision | None = None
        self._decision_ids = 0
        self._steps = step_offset
        self._done = False
        self._started = False
        # Materials not yet built in, by type, in file order (a dict: O(1) removal).
        self._available: dict[str, dict[str, None]] = {}
        for material in site.materials:
            self._available.setdefault(material.type or "", {})[material.name] = None
        self._scene: SceneView | None = None
        self._tool_cache: dict[str, str] = {}
        # Per-step caches: fractions are asked twice per upper step for the same scene.
        self._fractions_cache: tuple[SceneView, Component, dict[str, float]] | None = None
        self._handler_options: tuple[str, ...] | None = None
        # The plan planned for a proposal before it was approved (see preview_proposal).
        self._preview: tuple[int, MotionRequest, Plan] | None = None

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

    def _next_id(self) -> int:
        self._decision_ids += 1
        return self._decision_ids

    def _record(
        self,
        *,
        layer: str,
        session: str,
        sda: SDA,
        decided_by: DecidedBy,
        proposal: str | None,
        primitive: str,
        parameters: Mapping[str, Any] | None = None,
        outcome: Outcome | None = None,
        rejected: bool = False,
        by: str = "robot",
        explanation: Mapping[str, Any] | None = None,
    ) -> StepRecord:
        assert self._upper is not None
        self._steps += 1
        time = self.clock()
        success = outcome.success if outcome is not None else True
        outcome_kind = outcome.kind if outcome is not None else "ok"
        journal = self.journal
        decision_id = ""
        if journal is not None and decided_by != "default":
            decision_id = journal.decision_id(self._steps)
        record = StepRecord(
            step=self._steps,
            site=self.site.name,
            workpiece=self._upper.workpiece.name,
            layer=layer,
            session=session,
            sda=sda.key,
            sda_cells=sda.to_json(),
            decided_by=decided_by,
            proposal=proposal,
            primitive=primitive,
            parameters=_frozen(parameters),
            outcome=outcome_kind,
            success=success,
            rejected=rejected,
            by=by,
            time=time,
            message=outcome.message if outcome is not None else "",
            decision_id=decision_id,
            explanation=explanation,
        )
        # Journal first, then the KB, then the acknowledgement (events, log, screens): a
        # stop in between is repaired from the journal, and the decision id keeps the KB
        # from counting a re-recorded step twice.
        if journal is not None:
            record = journal.commit(record)
        if record.decided_by != "default":
            self.kb.record(
                record.session,
                record.sda,
                record.primitive,
                methods=sda.methods_key,
                robot=self.robot,
                coworker=record.by,
                decided_by=record.decided_by,
                outcome=record.outcome,
                time=record.time,
                decision_id=record.decision_id,
                site=self.site.name,
            )
        self.bus.emit(StepRecorded(record))
        return record

    def _start_workpiece(self, workpiece: Component) -> None:
        """Default transition 5: take the next target and build its upper arrays."""
        self._pending = None
        self._upper = _Upper(workpiece)
        self.bus.emit(WorkpieceStarted(workpiece.name, self._index, self.site.name))
        scene = self.twin.sense()
        sda = self._upper_sda(scene)
        self._record(
            layer="upper",
            session="M",
            sda=sda,
            decided_by="default",
            proposal=None,
            primitive="Start",
            parameters={"target": workpiece.name},
        )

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
                    )
                    self.bus.emit(DecisionRequested(self._pending))
                    if not self.approval_policy.needs_person(self._pending):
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
        """Let the approval policy take the pending decision; True when it did."""
        pending = self._pending
        if pending is None or self.twin.stopped or self.approval_policy.needs_person(pending):
            return False  # a stopped cell: only people answer (it would refuse anyway)
        by = f"policy:{self.approval_policy.name}"
        if pending.kind == "plan":
            self._execute_choice(by=by)
            return True
        if pending.kind == "choose" and pending.proposal is not None:
            self._choose(pending, Action.parse(pending.proposal.action), "learned", by, False, None)
            return True
        return False

    # -- layers -----------------------------------------------------------
    def _fractions(self, scene: SceneView, workpiece: Component) -> dict[str, float]:
        cached = self._fractions_cache
        if cached is not None and cached[0] is scene and cached[1] is workpiece:
            return cached[2]
        fractions: dict[str, float] = {}
        for operation in OPERATION_ORDER:
            info = HIGH_LEVEL_OPERATIONS[operation]
            names = workpiece.methods_of(info["field"])
            if not names:
                continue
            total = done = 0
            for name in dict.fromkeys(names):
                method = self.registry.method(name)
                for instance in self.site.instances_of(workpiece.name, name):
                    total += 1
                    if arrays.instance_done(scene, instance.name, method):
                        done += 1
            fractions[info["cell"]] = done / total if total else 1.0
        self._fractions_cache = (scene, workpiece, fractions)
        return fractions

    def _upper_sda(self, scene: SceneView) -> CellSDA:
        assert self._upper is not None
        workpiece = self._upper.workpiece
        current = arrays.upper_current(
            scene,
            workpiece,
            self._upper.material,
            self.handler,
            self._fractions(scene, workpiece),
            self.site.tolerance,
        )
        return arrays.upper_sda(arrays.upper_goal(workpiece), current)

    def _step_upper(self, scene: SceneView) -> bool:
        assert self._upper is not None
        sda = self._upper_sda(scene)
        if sda.is_zero:
            # Default transition 6: the workpiece is done.
            workpiece = self._upper.workpiece
            self._record(
                layer="upper",
                session="M",
                sda=sda,
                decided_by="default",
                proposal=None,
                primitive="Finish",
                parameters={"target": workpiece.name},
            )
            material = self._upper.material
            if material is not None:
                self._available.get(workpiece.type or "", {}).pop(material, None)
            self._upper = None
            self._index += 1
            self.bus.emit(WorkpieceFinished(workpiece.name, self.site.name))
            return True
        self._ask("upper", "M", sda, self._upper_options(scene))
        return False

    def _operation_methods(self, operation: str) -> list[Method]:
        assert self._upper is not None
        names = self._upper.workpiece.methods_of(HIGH_LEVEL_OPERATIONS[operation]["field"])
        return [self.registry.method(n) for n in dict.fromkeys(names)]

    def _transit_sda(self, scene: SceneView) -> tuple[TransitSDA, list[Method]]:
        assert self._upper is not None and self._transit is not None
        methods = self._operation_methods(self._transit.operation)
        groups = [self.site.instances_of(self._upper.workpiece.name, m.name) for m in methods]
        current, goal = arrays.transit_rows(scene, methods, groups)
        return arrays.transit_sda(current, goal), methods

    def _step_transit(self, scene: SceneView) -> bool:
        assert self._transit is not None
        transit = self._transit
        session = HIGH_LEVEL_OPERATIONS[transit.operation]["transit"]
        sda, methods = self._transit_sda(scene)
        if sda.is_zero:
            # Default transition 1: all of this operation is done; go up.
            self._record(
                layer="transit",
                session=session,
                sda=sda,
                decided_by="default",
                proposal=None,
                primitive="return_upper_layer",
            )
            self._transit = None
            return True
        pending = sda.pending
        by_id = {m.motion_id: m for m in methods}
        chosen: Method | None = None
        last = transit.last_method
        if last is not None and last.motion_id in pending:
            chosen = last  # default transition 4: keep on with the same method
        elif len(pending) == 1:
            chosen = by_id[next(iter(pending))]  # default transition 2: the only one
        if chosen is not None:
            outcome = self._start_method(chosen, scene)
            self._record(
                layer="transit",
                session=session,
                sda=sda,
                decided_by="default",
                proposal=None,
                primitive=chosen.start_primitive,
                outcome=outcome,
                parameters=self._bottom_parameters(),
            )
            return True
        options = tuple(m.start_primitive for m in methods if m.motion_id in pending)
        self._ask("transit", session, sda, options)
        return False

    def _bottom_parameters(self) -> dict[str, Any]:
        if self._bottom is None:
            return {}
        return {"instance": self._bottom.instance.name, "device": self._bottom.device}

    def _step_bottom(self, scene: SceneView) -> bool:
        assert self._upper is not None and self._bottom is not None
        bottom = self._bottom
        session = bottom.method.session
        if not bottom.reached:
            tolerance = self.site.tolerance_for(bottom.method.name)
            if at(scene.tcp(bottom.device), scene.pose(bottom.instance.name), tolerance):
                bottom.reached = True  # TR is latched
        goal = arrays.bottom_goal(bottom.method)
        current = arrays.bottom_current(
            scene,
            bottom.method,
            bottom.instance.name,
            self._upper.workpiece.name,
            bottom.device,
            bottom.reached,
        )
        sda = arrays.bottom_sda(bottom.method, goal, current)
        if sda.is_zero:
            # Default transitions 1 and 3: the instance is done; back to the transit layer.
            self._record(
                layer="bottom",
                session=session,
                sda=sda,
                decided_by="default",
                proposal=None,
                primitive="return_transit",
                parameters={"instance": bottom.instance.name},
            )
            assert self._transit is not None
            self._transit.last_method = bottom.method
            self._bottom = None
            return True
        self._ask("bottom", session, sda, self._bottom_options())
        return False

    def _tool_device(self, method: Method) -> str:
        cached = self._tool_cache.get(method.name)
        if cached is not None:
            return cached
        for device in self.site.cell:
            if all(m in device.primitives for m in method.motions):
                self._tool_cache[method.name] = device.name
                return device.name
        raise InvalidChoiceError(
            f"no device of the cell executes {method.name}", [d.name for d in self.site.cell]
        )

    def _start_method(self, method: Method, scene: SceneView) -> Outcome:
        """start_<method>: create the bottom array of the next pending instance."""
        assert self._upper is not None
        for instance in self.site.instances_of(self._upper.workpiece.name, method.name):
            if not arrays.instance_done(scene, instance.name, method):
                self._bottom = _Bottom(method, instance, self._tool_device(method))
                return Outcome(True, data={"instance": instance.name})
        return Outcome(False, "not_applicable", f"no pending {method.name} instance")

    # -- options and proposals ---------------------------------------------
    def _motion_options(self) -> tuple[str, ...]:
        """The handling robot's upper-layer motions (tool motions need an instance)."""
        if self._handler_options is not None:
            return self._handler_options
        device = self.site.device(self.handler)
        tool_only = {m for method in self.registry.methods() for m in method.motions}
        options: list[str] = []
        for name in device.primitives:
            primitive = self.registry.primitive(name)
            if not primitive.is_motion or name in tool_only:
                continue
            if primitive.roles:
                options.extend(
                    f"{name}({r})" for r in ("material", "target") if r in primitive.roles
                )
            else:
                options.append(name)
        self._handler_options = tuple(options)
        return self._handler_options

    def _upper_options(self, scene: SceneView) -> tuple[str, ...]:
        assert self._upper is not None
        options = list(self._motion_options())
        fractions = self._fractions(scene, self._upper.workpiece)
        for operation in OPERATION_ORDER:
            info = HIGH_LEVEL_OPERATIONS[operation]
            if (
                self._upper.workpiece.methods_of(info["field"])
                and fractions.get(info["cell"], 1.0) < 1.0
            ):
                options.append(info["start"])
        return tuple(options)

    def _bottom_options(self) -> tuple[str, ...]:
        assert self._bottom is not None
        device = self.site.device(self._bottom.device)
        options: list[str] = []
        if "Reach" in device.primitives:
            options.append("Reach(indicator)")
        options.extend(m for m in self._bottom.method.motions if m in device.primitives)
        if "Withdraw" in device.primitives:
            options.append("Withdraw")
        return tuple(options)

    def _ask(self, layer: str, session: str, sda: SDA, options: tuple[str, ...]) -> None:
        assert self._upper is not None
        proposal = self.proposal_policy.propose(self.kb, session, sda, options)
        self._pending = PendingDecision(
            self._next_id(),
            "choose",
            self.site.name,
            self._upper.workpiece.name,
            layer,
            session,
            sda,
            proposal,
            options,
            instance=self._bottom.instance.name if self._bottom else None,
            method=self._bottom.method.name if self._bottom else None,
        )
        self.bus.emit(DecisionRequested(self._pending))

    # -- choosing and executing ------------------------------------------
    def _choose(
        self,
        pending: PendingDecision,
        action: Action,
        decided_by: DecidedBy,
        by: str,
        rejected: bool,
        parameters: Mapping[str, Any] | None,
    ) -> None:
        primitive = self.registry.primitive(action.primitive)
        proposal = pending.proposal.action if pending.proposal else None
        explanation = pending.proposal.evidence.to_json() if pending.proposal else None
        if not primitive.is_motion:
            self._pending = None
            outcome = self._reason(action.primitive)
            self._record(
                layer=pending.layer,
                session=pending.session,
                sda=pending.sda,
                decided_by=decided_by,
                proposal=proposal,
                primitive=str(action),
                outcome=outcome,
                rejected=rejected,
                by=by,
                parameters=self._bottom_parameters(),
                explanation=explanation,
            )
            return
        # Resolve parameters first: a bad one raises and leaves the decision pending.
        request = self._request(action, pending.layer, parameters)
        self._pending = None
        choice = _Choice(
            action,
            decided_by,
            by,
            rejected,
            proposal,
            pending.sda,
            pending.session,
            pending.layer,
            request,
            explanation=explanation,
        )
        self._choice = choice
        preview, self._preview = self._preview, None
        try:
            if preview is not None and preview[0] == pending.id and preview[1] == request:
                plan = preview[2]
            else:
                plan = self.twin.plan(request)
        except PlanningError as error:
            self._choice = None
            self._record(
                layer=pending.layer,
                session=pending.session,
                sda=pending.sda,
                decided_by=decided_by,
                proposal=proposal,
                primitive=str(action),
                outcome=Outcome(False, error.kind, str(error), error.data),
                rejected=rejected,
                by=by,
                parameters=self._request_parameters(request),
                explanation=explanation,
            )
            return
        choice.plans.append(plan)
        self._offer_plan(plan)

    def _offer_plan(self, plan: Plan) -> None:
        choice = self._choice
        assert choice is not None and self._upper is not None
        primitive = self.registry.primitive(choice.action.primitive)
        self._pending = PendingDecision(
            self._next_id(),
            "plan",
            self.site.name,
            self._upper.workpiece.name,
            choice.layer,
            choice.session,
            choice.sda,
            None,
            ("approve", "another_plan", "cancel"),
            plan=plan,
            chosen=str(choice.action),
            decided_by=choice.decided_by,
            irreversible=primitive.irreversible,
            instance=choice.request.instance,
            method=choice.request.method,
            parameters=self._request_parameters(choice.request),
        )
        self.bus.emit(PlanProposed(self._pending, plan))

    def _execute_choice(self, *, by: str) -> None:
        choice = self._choice
        pending = self._pending
        assert choice is not None and pending is not None and pending.plan is not None
        self._pending = None
        self._choice = None
        outcome = self.twin.execute(pending.plan)
        upper = self._upper
        if (
            outcome.success
            and upper is not None
            and upper.material is None
            and choice.action.primitive == "Grasp"
        ):
            grabbed = outcome.data.get("material")
            if isinstance(grabbed, str):
                upper.material = grabbed
        parameters = self._request_parameters(choice.request)
        if by != choice.by:
            parameters["plan_approved_by"] = by
        self._record(
            layer=choice.layer,
            session=choice.session,
            sda=choice.sda,
            decided_by=choice.decided_by,
            proposal=choice.proposal,
            primitive=str(choice.action),
            outcome=outcome,
            rejected=choice.rejected,
            by=choice.by,
            parameters=parameters,
            explanation=choice.explanation,
        )

    @staticmethod
    def _request_parameters(request: MotionRequest) -> dict[str, Any]:
        parameters: dict[str, Any] = {"device": request.device}
        if request.role:
            parameters["role"] = request.role
        if request.component:
            parameters["component"] = request.component
        if request.instance:
            parameters["instance"] = request.instance
        if request.poses:
            parameters["poses"] = [p.as_list() for p in request.poses]
        return parameters

    def _reason(self, primitive: str) -> Outcome:
        """Execute a reasoning primitive: switch layers."""
        assert self._upper is not None
        for operation, info in HIGH_LEVEL_OPERATIONS.items():
            if primitive == info["start"]:
                if self._transit is not None or self._bottom is not None:
                    return Outcome(False, "not_applicable", f"{primitive} only on the upper layer")
                if not self._upper.workpiece.methods_of(info["field"]):
                    return Outcome(
                        False,
                        "not_applicable",
                        f"{self._upper.workpiece.name} needs no {operation}",
                    )
                self._transit = _Transit(operation)
                return Outcome(True)
        method = self.registry.method_for_start(primitive)
        if method is not None:
            if (
                self._transit is None
                or self._transit.operation != method.operation
                or self._bottom is not None
            ):
                return Outcome(
                    False,
                    "not_applicable",
                    f"{primitive} needs the {method.operation} transit layer",
                )
            scene = self.twin.sense()
            return self._start_method(method, scene)
        if primitive == "return_upper_layer" and self._transit is not None and self._bottom is None:
            self._transit = None
            return Outcome(True)
        if primitive == "return_transit" and self._bottom is not None:
            assert self._transit is not None
            self._transit.last_method = self._bottom.method
            self._bottom = None
            return Outcome(True)
        return Outcome(False, "not_applicable", f"{primitive} does nothing here")

    def _material_for(self, requested: str | None) -> str | None:
        assert self._upper is not None
        workpiece = self._upper.workpiece
        available = self._available.get(workpiece.type or "", {})
        if requested is not None:
            if requested not in available:
                raise InvalidChoiceError(
                    f"{requested!r} is not an available material of type {workpiece.type}",
                    list(available)[:20],
                )
            self._upper.material = requested
        elif self._upper.material is None and available:
            self._upper.material = next(iter(available))
        return self._upper.material

    def _resolved(self, component: Component) -> tuple[Pose, ...]:
        """The component's pose sequence moved to where it is sensed now (re-detection)."""
        scene = self._scene or self.twin.sense()
        sensed = scene.pose(component.name)
        design = component.pose
        if sensed == design:
            return component.poses
        shift = sensed.compose(design.inverse())
        return tuple(shift.compose(p) for p in component.poses)

    def _request(
        self,
        action: Action,
        layer: str,
        parameters: Mapping[str, Any] | None,
    ) -> MotionRequest:
        assert self._upper is not None
        workpiece = self._upper.workpiece
        requested = None
        if parameters and isinstance(parameters.get("component"), str):
            requested = str(parameters["component"])
        name = action.primitive
        if layer == "bottom":
            assert self._bottom is not None
            bottom = self._bottom
            instance = bottom.instance
            poses = self._resolved(instance)
            if name != "Reach":
                poses = (poses[-1],) if name != "Withdraw" else ()
            return MotionRequest(
                name,
                bottom.device,
                workpiece.name,
                poses,
                instance.name,
                instance.name,
                action.role,
                bottom.method.name,
            )
        if name == "Reach":
            if action.role == "material":
                material = self._material_for(requested)
                if material is None:
                    return MotionRequest(
                        name, self.handler, workpiece.name, (), None, None, "material"
                    )
                return MotionRequest(
                    name,
                    self.handler,
                    workpiece.name,
                    self._resolved(self.site.component(material)),
                    material,
                    None,
                    "material",
                )
            return MotionRequest(
                name,
                self.handler,
                workpiece.name,
                workpiece.poses,
                workpiece.name,
                None,
                action.role or "target",
            )
        component = self._upper.material if name in ("Grasp", "Release") else None
        return MotionRequest(name, self.handler, workpiece.name, (), component, None, None)
