"""The registry of primitives and methods.

Mirrors dm_control's suite registry: a decorator-free ``register`` plus a
module-level default that the built-ins populate, and lookups whose errors
list the valid names.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import replace

from apprentice.errors import UnknownNameError
from apprentice.primitives.base import HIGH_LEVEL_OPERATIONS, Method, Primitive
from apprentice.primitives.conditions import (
    OPERATION_START_REQUIRES,
    OPERATION_TOOL_REQUIRES,
    Condition,
    conditions,
)

#: A tool motion's effect: the instance it works on is sensed complete.
_COMPLETED = conditions("completed")


class Registry:
    """Primitives by name and methods by name; copy it to customise per job."""

    def __init__(
        self, primitives: Iterable[Primitive] = (), methods: Iterable[Method] = ()
    ) -> None:
        self._primitives: dict[str, Primitive] = {}
        self._methods: dict[str, Method] = {}
        for primitive in primitives:
            self.register(primitive)
        for method in methods:
            self.register_method(method)

    # -- primitives -------------------------------------------------------
    def register(self, primitive: Primitive, *, replace: bool = False) -> Primitive:
        if primitive.name in self._primitives and not replace:
            raise ValueError(f"primitive {primitive.name!r} is already registered")
        self._primitives[primitive.name] = primitive
        return primitive

    def primitive(self, name: str) -> Primitive:
        try:
            return self._primitives[name]
        except KeyError:
            raise UnknownNameError("primitive", name, self._primitives) from None

    def has_primitive(self, name: str) -> bool:
        return name in self._primitives

    def primitives(self) -> Iterator[Primitive]:
        return iter(self._primitives.values())

    # -- methods ----------------------------------------------------------
    def register_method(self, method: Method, *, replace: bool = False) -> Method:
        """Register a method and its ``start_<method>`` reasoning primitive.

        ``start_<method>`` gets its operation's preconditions (the workpiece placed, the
        tool devices free); a motion of the method that declares no preconditions gets
        those of a tool motion of its operation (safe by default: a plug-in ``Staple``
        does not run on a holding arm either).
        """
        if method.name in self._methods and not replace:
            raise ValueError(f"method {method.name!r} is already registered")
        for motion in method.motions:
            if motion not in self._primitives:
                raise UnknownNameError("primitive", motion, self._primitives)
            if not self._primitives[motion].is_motion:
                raise ValueError(f"method {method.name}: {motion} is not a motion primitive")
        for other in self._methods.values():
            if (
                other.name != method.name
                and other.operation == method.operation
                and other.motion_id == method.motion_id
            ):
                raise ValueError(
                    f"method {method.name}: motion id {method.motion_id} is already used by "
                    f"{other.name} in {method.operation}"
                )
        self._methods[method.name] = method
        for motion in method.motions:
            primitive = self._primitives[motion]
            if not primitive.requires:
                self._primitives[motion] = _with_conditions(
                    primitive, OPERATION_TOOL_REQUIRES[method.operation], _COMPLETED
                )
        start = Primitive(
            method.start_primitive,
            kind="reasoning",
            description=f"create the bottom-layer array of one {method.name} instance",
            requires=OPERATION_START_REQUIRES[method.operation],
        )
        self._primitives[start.name] = start
        return method

    def method(self, name: str) -> Method:
        try:
            return self._methods[name]
        except KeyError:
            raise UnknownNameError("method", name, self._methods) from None

    def has_method(self, name: str) -> bool:
        return name in self._methods

    def methods(self) -> Iterator[Method]:
        return iter(self._methods.values())

    def method_by_id(self, operation: str, motion_id: int) -> Method:
        for method in self._methods.values():
            if method.operation == operation and method.motion_id == motion_id:
                return method
        raise UnknownNameError(
            f"{operation} method id",
            str(motion_id),
            (str(m.motion_id) for m in self._methods.values() if m.operation == operation),
        )

    def method_for_start(self, primitive: str) -> Method | None:
        if primitive.startswith("start_"):
            return self._methods.get(primitive[len("start_") :])
        return None

    def copy(self) -> Registry:
        clone = Registry()
        clone._primitives = dict(self._primitives)
        clone._methods = dict(self._methods)
        return clone


def _with_conditions(
    primitive: Primitive, requires: tuple[Condition, ...], effects: tuple[Condition, ...]
) -> Primitive:
    return replace(
        primitive,
        requires=(*primitive.requires, *requires),
        effects=primitive.effects or effects,
    )


def _tool(name: str, description: str, operation: str, end_effector: str) -> Primitive:
    """A built-in tool motion: its operation's preconditions and its end effector."""
    return Primitive(
        name,
        "motion",
        irreversible=True,
        description=description,
        requires=(
            *OPERATION_TOOL_REQUIRES[operation],
            Condition("end_effector", end_effector),
        ),
        effects=_COMPLETED,
    )


def builtin_registry() -> Registry:
    """Table 8's primitives plus start_finishing, Caulk and Paint, and the six methods,
    with their preconditions and effects."""
    registry = Registry()
    motions = [
        Primitive(
            "Reach",
            "motion",
            roles=("material", "target", "indicator"),
            description="move the end-effector along a pose sequence",
            # A tool device that carries a board would drag it to the indicator.
            requires=(Condition("holds_nothing", roles=("indicator",)),),
        ),
        Primitive(
            "Grasp",
            "motion",
            description="close the gripper (vacuum on)",
            requires=(
                Condition("holds_nothing"),
                Condition("end_effector", "grip|vacuum|suction"),
            ),
            effects=conditions("holds_material"),
        ),
        Primitive(
            "Release",
            "motion",
            description="open the gripper (vacuum off)",
            requires=conditions("holds_material", "material_at_target"),
            effects=conditions("holds_nothing"),
        ),
        Primitive(
            "Withdraw",
            "motion",
            description="pull the end-effector back from the work",
            effects=conditions("withdrawn"),
        ),
        _tool("Nail", "drive a nail", "connection", "nail"),
        _tool("Screw", "drive a screw", "connection", "screw"),
        _tool("Cut", "cut along a cutting plane", "material_processing", "saw|spindle|router|cut"),
        _tool("Drill", "drill a hole", "material_processing", "drill"),
        _tool("Caulk", "run a bead of caulk", "connection", "caulk"),
        _tool("Paint", "paint a surface", "finishing", "paint|spray"),
    ]
    for primitive in motions:
        registry.register(primitive)
    for operation, info in HIGH_LEVEL_OPERATIONS.items():
        registry.register(
            Primitive(
                info["start"],
                "reasoning",
                description=f"create the transit-layer array of {operation}",
                requires=OPERATION_START_REQUIRES[operation],
            )
        )
    registry.register(
        Primitive("return_upper_layer", "reasoning", description="leave the transit layer")
    )
    registry.register(
        Primitive("return_transit", "reasoning", description="leave the bottom layer")
    )
    for method in (
        Method("nailing", "connection", 1, "Nail"),
        Method("caulking", "connection", 2, "Caulk"),
        Method("screwing", "connection", 3, "Screw"),
        Method("cutting", "material_processing", 1, "Cut"),
        Method("drilling", "material_processing", 2, "Drill"),
        Method("painting", "finishing", 1, "Paint"),
    ):
        registry.register_method(method)
    return registry


_DEFAULT: Registry | None = None


def default_registry() -> Registry:
    """The process-wide registry the built-ins populate; extend it to add primitives."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = builtin_registry()
    return _DEFAULT


def register_primitive(primitive: Primitive) -> Primitive:
    """Register ``primitive`` in the default registry (for plug-ins)."""
    return default_registry().register(primitive)
