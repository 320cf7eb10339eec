"""The simulated co-worker: a method statement that stands in for the person at the GUI.

See ``sequencing.md``: the co-worker's next step is the first entry it has not
yet completed in the current context (the workpiece's upper list, or the
current instance's list); an entry is completed when its execution succeeds.
When asked it demonstrates that step; when the robot proposes, it approves if
the proposal equals that step, otherwise it rejects and demonstrates its own.

Like a person, it does not insist on a step the scene refuses: when its next
upper entry's precondition fails (``PendingDecision.blocked``: a tool step while
the arm that would do it holds the board, a Release away from the target), it
takes the first later entry of its list that the scene allows (Release, then
start_connection on a one-arm cell), and comes back to the skipped one after.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import yaml

from apprentice.errors import InputError
from apprentice.primitives.base import HIGH_LEVEL_OPERATIONS, Action
from apprentice.primitives.registry import Registry, default_registry
from apprentice.scene.sda import CellSDA
from apprentice.sequencing.events import StepRecorded, WorkpieceStarted
from apprentice.sequencing.session import PendingDecision, Session

TEACHER_KEYS = ("upper", "first", "operations", "name")


@dataclass(frozen=True)
class Teacher:
    """A parsed teacher file."""

    upper: tuple[Action, ...]
    first: Mapping[str, tuple[str, ...]] = field(default_factory=lambda: MappingProxyType({}))
    operations: Mapping[str, tuple[Action, ...]] = field(
        default_factory=lambda: MappingProxyType({})
    )
    name: str = "co-worker"
    source: str = "<memory>"


def _actions(value: Any, file: str, where: str, registry: Registry) -> tuple[Action, ...]:
    if not isinstance(value, list) or not value:
        raise InputError("expected a non-empty list of primitives", file=file, field=where)
    actions = []
    for i, item in enumerate(value):
        if not isinstance(item, str):
            raise InputError(
                f"expected a primitive name, got {item!r}", file=file, field=f"{where}[{i}]"
            )
        try:
            action = Action.parse(item)
        except ValueError as exc:
            raise InputError(str(exc), file=file, field=f"{where}[{i}]") from None
        if not registry.has_primitive(action.primitive):
            raise InputError(
                f"unknown primitive {action.primitive!r}",
                file=file,
                field=f"{where}[{i}]",
                valid=[p.name for p in registry.primitives()],
            )
        actions.append(action)
    return tuple(actions)


def teacher_from_mapping(data: Any, *, file: str, registry: Registry | None = None) -> Teacher:
    registry = registry or default_registry()
    if not isinstance(data, dict):
        raise InputError(
            "a teacher file is a mapping with 'upper', 'first', 'operations'", file=file
        )
    for key in data:
        if key not in TEACHER_KEYS:
            raise InputError(f"unknown key {key!r}", file=file, field=str(key), valid=TEACHER_KEYS)
    if "upper" not in data:
        raise InputError("missing required key 'upper'", file=file, field="upper")
    upper = _actions(data["upper"], file, "upper", registry)
    first_raw = data.get("first") or {}
    if not isinstance(first_raw, dict):
        raise InputError("expected a mapping of operation -> methods", file=file, field="first")
    first: dict[str, tuple[str, ...]] = {}
    for operation, methods in first_raw.items():
        if operation not in HIGH_LEVEL_OPERATIONS:
            raise InputError(
                f"unknown high-level operation {operation!r}",
                file=file,
                field=f"first.{operation}",
                valid=HIGH_LEVEL_OPERATIONS,
            )
        if not isinstance(methods, list):
            raise InputError("expected a list of methods", file=file, field=f"first.{operation}")
        for i, method in enumerate(methods):
            if not isinstance(method, str) or not registry.has_method(method):
                raise InputError(
                    f"unknown method {method!r}",
                    file=file,
                    field=f"first.{operation}[{i}]",
                    valid=[m.name for m in registry.methods()],
                )
        first[operation] = tuple(methods)
    operations_raw = data.get("operations") or {}
    if not isinstance(operations_raw, dict):
        raise InputError(
            "expected a mapping of method -> primitives", file=file, field="operations"
        )
    operations: dict[str, tuple[Action, ...]] = {}
    for method, steps in operations_raw.items():
        if not registry.has_method(str(method)):
            raise InputError(
                f"unknown method {method!r}",
                file=file,
                field=f"operations.{method}",
                valid=[m.name for m in registry.methods()],
            )
        operations[str(method)] = _actions(steps, file, f"operations.{method}", registry)
    name = data.get("name", "co-worker")
    if not isinstance(name, str) or not name:
        raise InputError("expected a non-empty name", file=file, field="name")
    if any(c < " " or c == "\x7f" for c in name):
        raise InputError("the name contains a control character (a NUL?)", file=file, field="name")
    return Teacher(upper, MappingProxyType(first), MappingProxyType(operations), name, file)


def load_teacher(path: str | Path, registry: Registry | None = None) -> Teacher:
    from apprentice.inputs.files import read_input_bytes
    from apprentice.inputs.text import decode_utf8, yaml_problem
    from apprentice.site.file import _Loader as site_yaml_loader

    p = Path(path)
    raw = read_input_bytes(p, "teacher")
    text = decode_utf8(raw, str(p))
    try:
        # The site file's loader: libyaml when present, duplicate keys refused.
        data = yaml.load(text, Loader=site_yaml_loader)  # a SafeLoader
    except (yaml.YAMLError, RecursionError, ValueError) as exc:
        raise InputError(f"not valid YAML ({yaml_problem(exc, text)})", file=str(p)) from None
    return teacher_from_mapping(data, file=str(p), registry=registry)


class SimulatedCoworker:
    """Answers a session's pending decisions from a teacher file.

    It observes the session's events to know which entries it has completed.
    """

    def __init__(self, teacher: Teacher, registry: Registry | None = None) -> None:
        self.teacher = teacher
        self.registry = registry or default_registry()
        self._upper_done = 0
        # Upper entries done ahead of their turn (a refused entry was skipped for them).
        self._ahead: set[int] = set()
        self._jump: int | None = None
        self._instance: str | None = None
        self._instance_done = 0
        self._session: Session | None = None

    @property
    def name(self) -> str:
        return self.teacher.name

    def attach(self, session: Session) -> SimulatedCoworker:
        self._session = session
        session.subscribe(self._observe)
        return self

    def _observe(self, event: object) -> None:
        if isinstance(event, WorkpieceStarted):
            self._upper_done = 0
            self._ahead = set()
            self._jump = None
            self._instance = None
            return
        if not isinstance(event, StepRecorded):
            return
        record = event.record
        instance = record.parameters.get("instance")
        if record.layer != "upper" and isinstance(instance, str) and instance != self._instance:
            self._instance = instance
            self._instance_done = 0
        if not record.success or record.decided_by == "default":
            return
        if record.layer == "upper":
            position = self._upper_position(record.workpiece)
            upper = self.teacher.upper
            jump, self._jump = self._jump, None
            if position < len(upper) and str(upper[position]) == record.primitive:
                self._upper_done = position + 1
            elif jump is not None and str(upper[jump]) == record.primitive:
                self._ahead.add(jump)
        elif record.layer == "bottom" and record.parameters.get("instance") == self._instance:
            method = (
                self._session.site.component(self._instance).method
                if self._session and self._instance
                else None
            )
            steps = self.teacher.operations.get(method or "", ())
            done = self._instance_done
            if done < len(steps) and str(steps[done]) == record.primitive:
                self._instance_done += 1

    def _needs(self, action: Action, workpiece: str) -> bool:
        """``start_X`` entries are skipped when the workpiece needs no X."""
        assert self._session is not None
        for info in HIGH_LEVEL_OPERATIONS.values():
            if action.primitive == info["start"]:
                component = self._session.site.component(workpiece)
                return bool(component.methods_of(info["field"]))
        return True

    def _upper_position(self, workpiece: str) -> int:
        position = self._upper_done
        upper = self.teacher.upper
        while position < len(upper) and (
            position in self._ahead or not self._needs(upper[position], workpiece)
        ):
            position += 1
        return position

    def _allowed_instead(self, decision: PendingDecision, position: int) -> int | None:
        """The first later upper entry the scene allows, for a refused one (or None)."""
        upper = self.teacher.upper
        for later in range(position + 1, len(upper)):
            text = str(upper[later])
            if (
                later not in self._ahead
                and self._needs(upper[later], decision.workpiece)
                and text in decision.options
                and text not in decision.blocked
            ):
                return later
        return None

    def _repair_placement(self, decision: PendingDecision) -> None:
        """Go back to picking the material up when a placement came undone.

        A drifted Release leaves the material off its target: the sensed SDA shows
        MT again although the co-worker already released it, so the placement
        entries (from the material's Reach on) are done again; operations already
        complete are not offered any more and are skipped.
        """
        upper = self.teacher.upper
        released = [i for i, a in enumerate(upper) if a.primitive == "Release"]
        cells = decision.sda.as_dict() if isinstance(decision.sda, CellSDA) else {}
        if (
            not released
            or self._upper_done <= released[0]
            or not cells.get("MT")
            or cells.get("MR")  # still held: nothing to repair yet
        ):
            return
        picks = [i for i, a in enumerate(upper) if a.primitive == "Reach" and a.role == "material"]
        self._upper_done = picks[0] if picks and picks[0] < released[0] else 0
        self._ahead = {i for i in self._ahead if i < self._upper_done}

    def _skip_unoffered(self, decision: PendingDecision) -> int:
        """Skip ``start_X`` entries the session does not offer (that operation is done)."""
        starts = {info["start"] for info in HIGH_LEVEL_OPERATIONS.values()}
        upper = self.teacher.upper
        position = self._upper_position(decision.workpiece)
        while (
            position < len(upper)
            and upper[position].primitive in starts
            and str(upper[position]) not in decision.options
        ):
            self._upper_done = position + 1
            position = self._upper_position(decision.workpiece)
        return position

    def next_step(self, decision: PendingDecision) -> str:
        """The entry this co-worker would choose now."""
        assert self._session is not None
        if decision.layer == "upper":
            self._repair_placement(decision)
            position = self._skip_unoffered(decision)
            if position >= len(self.teacher.upper):
                raise InputError(
                    f"the teacher has no step left for {decision.workpiece} at upper SDA "
                    f"{decision.sda.key}",
                    file=self.teacher.source,
                    field="upper",
                )
            step = str(self.teacher.upper[position])
            refused = decision.blocked.get(step)
            if refused is None:
                return step
            instead = self._allowed_instead(decision, position)
            if instead is None:
                raise InputError(
                    f"the teacher's next step for {decision.workpiece}, {step}, is refused "
                    f"({refused}) and no later step of its list is allowed",
                    file=self.teacher.source,
                    field=f"upper[{position}]",
                )
            self._jump = instead
            return str(self.teacher.upper[instead])
        if decision.layer == "transit":
            operation = next(
                op
                for op, info in HIGH_LEVEL_OPERATIONS.items()
                if info["transit"] == decision.session
            )
            order = list(self.teacher.first.get(operation, ()))
            candidates = [o for o in decision.options]
            for method in order:
                start = f"start_{method}"
                if start in candidates:
                    return start
            return candidates[0]
        assert decision.method is not None
        method_name: str = decision.method
        steps = self.teacher.operations.get(method_name)
        if steps is None:
            raise InputError(
                f"the teacher has no operation list for {method_name}",
                file=self.teacher.source,
                field=f"operations.{method_name}",
            )
        done = self._instance_done if decision.instance == self._instance else 0
        if done >= len(steps):
            raise InputError(
                f"the teacher has no step left for {decision.instance} at bottom SDA "
                f"{decision.sda.key}",
                file=self.teacher.source,
                field=f"operations.{method_name}",
            )
        return str(steps[done])

    def respond(self, decision: PendingDecision) -> None:
        """Take the pending decision the way the teacher file says."""
        session = self._session
        assert session is not None
        by = self.teacher.name
        if decision.kind in ("plan", "target"):
            session.approve(by=by, decision=decision.id)
            return
        step = self.next_step(decision)
        if decision.proposal is None:
            session.demonstrate(step, by=by, decision=decision.id)
        elif decision.proposal.action == step:
            session.approve(by=by, decision=decision.id)
        else:
            session.reject(step, by=by, decision=decision.id)
