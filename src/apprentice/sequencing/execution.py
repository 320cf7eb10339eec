"""Choosing a primitive and executing it: motion requests, plans and reasoning primitives.

A chosen motion primitive becomes a motion request (its poses moved to where the
twin senses them now, its material picked), is planned and offered as a plan
decision, and executes once the plan is approved; a reasoning primitive switches
layers. Every outcome is recorded as one step.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from apprentice.errors import InvalidChoiceError, PlanningError
from apprentice.primitives.base import HIGH_LEVEL_OPERATIONS, Action
from apprentice.scene.pose import Pose
from apprentice.sequencing.bottom_layer import BottomLayer
from apprentice.sequencing.decisions import DecidedBy, PendingDecision
from apprentice.sequencing.events import PlanProposed
from apprentice.sequencing.session_state import _Choice, _Transit
from apprentice.site.model import Component
from apprentice.twin.base import MotionRequest, Outcome, Plan


class MotionExecution(BottomLayer):
    """Choosing, planning and executing a primitive (a part of Session)."""

    def _choose(
        self,
        pending: PendingDecision,
        action: Action,
        decided_by: DecidedBy,
        by: str,
        rejected: bool,
        parameters: Mapping[str, Any] | None,
    ) -> None:
        self._check_choice(pending, action)
        primitive = self.registry.primitive(action.primitive)
        proposal = pending.proposal.action if pending.proposal else None
        explanation = pending.proposal.evidence.to_json() if pending.proposal else None
        if not primitive.is_motion:
            self._pending = None
            if primitive.requires and self._refuse(action, pending.layer, decided_by, by):
                return  # nothing ran; the decision is asked again, of a person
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
                blocked=tuple(pending.blocked),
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
            blocked=tuple(pending.blocked),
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
                blocked=tuple(pending.blocked),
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
            refusal=self.budget.halted or self._not_level(plan),
        )
        self.bus.emit(PlanProposed(self._pending, plan))

    @staticmethod
    def _not_level(plan: Plan) -> str | None:
        """A carry that cannot stay level is offered as such, to a person, never silently."""
        carry = plan.data.get("carry")
        if not isinstance(carry, dict) or carry.get("level", True):
            return None
        return (
            f"carries {plan.request.workpiece} tilted {float(carry['tilt_deg']):.0f}°, "
            f"{float(carry['height']):.1f} m high: no level carry was found, a person decides"
        )

    def _execute_choice(self, *, by: str) -> None:
        choice = self._choice
        pending = self._pending
        assert choice is not None and pending is not None and pending.plan is not None
        self._pending = None
        self._choice = None
        if self._refuse(choice.action, choice.layer, choice.decided_by, choice.by):
            return  # the scene no longer allows it: nothing runs, a person decides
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
        if outcome.success:
            # Checked against the world, not against the twin's word: what the primitive
            # should have made true is sensed, or the step counts as failed.
            missing = self._effect_missing(choice.action, choice.layer, self.twin.sense())
            if missing is not None:
                outcome = Outcome(False, "effect_not_sensed", missing, outcome.data)
        parameters = self._request_parameters(choice.request)
        carry = pending.plan.data.get("carry")
        if isinstance(carry, dict):
            parameters["carry"] = dict(carry)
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
            blocked=choice.blocked,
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
