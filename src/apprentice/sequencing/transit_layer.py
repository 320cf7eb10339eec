"""The transit layer of the Scene Distance Array: which method of an operation works next.

Default transitions 1 (the operation is done: back up), 2 (one method is left) and
4 (keep on with the same method) run here; otherwise the co-worker chooses the
``start_<method>`` to take.
"""

from __future__ import annotations

import apprentice.sequencing.arrays as arrays
from apprentice.primitives.base import HIGH_LEVEL_OPERATIONS, Action, Method
from apprentice.scene.sda import TransitSDA
from apprentice.sequencing.bottom_layer import BottomLayer
from apprentice.sequencing.events import StepRefused
from apprentice.twin.base import SceneView


class TransitLayer(BottomLayer):
    """The transit layer's steps (a part of Session)."""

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
            start = Action(chosen.start_primitive)
            reason = self._precondition(start, "transit", scene)
            if reason is not None:
                # A default transition is checked like any step: refused, it hands the
                # decision to a person, who may leave the operation to put things right.
                assert self._upper is not None
                self.budget.refused(self._upper.workpiece.name, str(start), reason)
                self.bus.emit(
                    StepRefused(
                        self._upper.workpiece.name,
                        "transit",
                        str(start),
                        reason,
                        "default",
                        "robot",
                    )
                )
                options = (
                    *(m.start_primitive for m in methods if m.motion_id in pending),
                    "return_upper_layer",
                )
                self._ask(
                    "transit",
                    session,
                    sda,
                    options,
                    refusal=f"default transition {start} refused: {reason}",
                )
                return False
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
