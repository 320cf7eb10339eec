"""What the session checks before anything runs: preconditions and the failure budget.

Every decision the session asks for carries, per option, the precondition that
fails in the sensed scene (``PendingDecision.blocked``); a proposal that is blocked,
a default transition that would be, an execution refused just before it ran, or a
spent failure budget set ``PendingDecision.refusal``, and such a decision waits for
a person whatever the approval policy says. Just before a primitive executes, the
scene is sensed again and its preconditions checked once more (:meth:`_refuse`):
what runs is what the scene allows, whoever decided it.
"""

from __future__ import annotations

from collections.abc import Iterable

import apprentice.sequencing.arrays as arrays
from apprentice.errors import InvalidChoiceError
from apprentice.primitives.base import HIGH_LEVEL_OPERATIONS, Action, Method
from apprentice.scene.sda import SDA
from apprentice.sequencing.decisions import PendingDecision
from apprentice.sequencing.events import DecisionRequested, StepRefused
from apprentice.sequencing.preconditions import Situation, failed_condition, missing_effect
from apprentice.sequencing.session_state import SessionState
from apprentice.site.model import Device
from apprentice.twin.base import SceneView

_START_OPERATION = {info["start"]: op for op, info in HIGH_LEVEL_OPERATIONS.items()}


class SafetyChecks(SessionState):
    """Preconditions, effects, refusals (a part of Session)."""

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

    # -- the situation a condition is checked in ------------------------------------
    def _acting(self, layer: str) -> Device:
        if layer == "bottom" and self._bottom is not None:
            return self.site.device(self._bottom.device)
        return self.site.device(self.handler)

    def _tools_for(self, primitive: str, scene: SceneView) -> tuple[Device, ...]:
        """The devices a ``start_*`` primitive would put to work (pending methods only)."""
        assert self._upper is not None
        workpiece = self._upper.workpiece
        method = self.registry.method_for_start(primitive)
        if method is not None:
            return (self.site.device(self._tool_device(method)),)
        operation = _START_OPERATION.get(primitive)
        if operation is None:
            return ()
        names: dict[str, None] = {}
        for name in workpiece.methods_of(HIGH_LEVEL_OPERATIONS[operation]["field"]):
            method = self.registry.method(name)
            if any(
                not arrays.instance_done(scene, i.name, method)
                for i in self.site.instances_of(workpiece.name, name)
            ):
                names[self._tool_device(method)] = None
        return tuple(self.site.device(n) for n in names)

    def _situation(
        self, primitive: str, layer: str, scene: SceneView, base: Situation | None = None
    ) -> Situation:
        """Where ``primitive`` would act; ``base``, one made for the same layer and scene,
        saves building the parts all primitives share."""
        assert self._upper is not None
        tools = self._tools_for(primitive, scene)
        if base is not None and base.scene is scene:
            if not tools:
                return base
            device, material, instance = base.device, base.material, base.instance
        else:
            device, material = self._acting(layer), self._upper.material
            bottom = self._bottom
            instance = bottom.instance.name if bottom is not None and layer == "bottom" else None
        return Situation(
            scene,
            device,
            self._upper.workpiece,
            material,
            self.site.tolerance,
            self.site.cell,
            tools,
            instance,
        )

    def _precondition(
        self, action: Action, layer: str, scene: SceneView, base: Situation | None = None
    ) -> str | None:
        """The failed precondition of ``action`` in ``scene`` (plain words), or None."""
        primitive = self.registry.primitive(action.primitive)
        if not primitive.requires:
            return None
        situation = self._situation(action.primitive, layer, scene, base)
        return failed_condition(primitive, action.role, situation)

    def _effect_missing(self, action: Action, layer: str, scene: SceneView) -> str | None:
        primitive = self.registry.primitive(action.primitive)
        if not primitive.effects:
            return None
        return missing_effect(
            primitive, action.role, self._situation(action.primitive, layer, scene)
        )

    def _blocked(self, options: Iterable[str], layer: str, scene: SceneView) -> dict[str, str]:
        """The options whose preconditions fail in ``scene``, with the reason. Each
        option is checked once per sensed scene (the bottom layer asks twice)."""
        memo = self._blocked_memo
        if memo is None or memo[0] is not scene or memo[1] != layer:
            memo = (scene, layer, {})
            self._blocked_memo = memo
        reasons = memo[2]
        blocked: dict[str, str] = {}
        base: Situation | None = None
        for option in options:
            if option in reasons:
                reason = reasons[option]
            else:
                if base is None:
                    base = self._situation("", layer, scene)
                action = Action.parse(option)
                reason = reasons[option] = self._precondition(action, layer, scene, base)
            if reason is not None:
                blocked[option] = reason
        return blocked

    # -- asking -----------------------------------------------------------------------
    def _ask(
        self,
        layer: str,
        session: str,
        sda: SDA,
        options: tuple[str, ...],
        *,
        refusal: str | None = None,
    ) -> None:
        assert self._upper is not None
        proposal = self.proposal_policy.propose(self.kb, session, sda, options)
        scene = self._scene if self._scene is not None else self.twin.sense()
        blocked = self._blocked(options, layer, scene)
        if refusal is None:
            refusal, self._refused = self._refused, None
        if refusal is None and proposal is not None and proposal.action in blocked:
            refusal = f"{proposal.action} refused: {blocked[proposal.action]}"
        if refusal is None:
            refusal = self.budget.halted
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
            blocked=blocked,
            refusal=refusal,
        )
        self.bus.emit(DecisionRequested(self._pending))

    def _check_choice(self, pending: PendingDecision, action: Action) -> None:
        """A chosen option whose precondition fails is refused: nothing runs, the decision
        stays pending, and the error lists the options that are allowed now."""
        reason = pending.blocked.get(str(action))
        if reason is not None:
            raise InvalidChoiceError(
                f"{action} refused: {reason}",
                [o for o in pending.options if o not in pending.blocked],
            )

    def _refuse(self, action: Action, layer: str, decided_by: str, by: str) -> bool:
        """Sense the scene now and check ``action``'s preconditions just before it runs.

        True when it is refused: the refusal is counted as a failure of the failure
        budget, announced (StepRefused) and shown on the next decision, which waits for a
        person.
        """
        scene = self.twin.sense()
        reason = self._precondition(action, layer, scene)
        if reason is None:
            return False
        assert self._upper is not None
        self._refused = f"{action} refused just before it ran: {reason}"
        self.budget.refused(self._upper.workpiece.name, str(action), reason)
        self.bus.emit(
            StepRefused(self._upper.workpiece.name, layer, str(action), reason, decided_by, by)
        )
        return True
