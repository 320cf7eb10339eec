"""A faster ``__init__`` for the frozen, slotted dataclasses a session builds every step.

A frozen dataclass's generated ``__init__`` stores each field with
``object.__setattr__(self, name, value)``, which looks the attribute up on the type
again for every field: a 17-field value costs about 2 us to build, ten times its
non-frozen twin. A session builds several such values per step (the pending
decision, the step record, the motion request, the provenance line, ...), which
made construction a tenth of a simulated job's run time.

:func:`fast_init` replaces that ``__init__`` with one that stores through each
slot's own descriptor (``type(self).field.__set__``, bound once when the class is
made): the same stores, about half the cost. The class is otherwise untouched: it
stays frozen (assigning a field afterwards raises ``FrozenInstanceError``), hashable
and comparable, and the new ``__init__`` has the same signature, defaults, default
factories, keyword-only fields and ``__post_init__`` call as the generated one.
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable
from typing import Any, TypeVar, cast

T = TypeVar("T")

#: Stands for "use the default factory" in a generated signature (as in dataclasses).
_FACTORY = object()


def fast_init(cls: type[T]) -> type[T]:
    """Decorate a ``@dataclass(frozen=True, slots=True)`` class (put it above that)."""
    params = getattr(cls, "__dataclass_params__", None)
    if params is None or not params.frozen or "__slots__" not in cls.__dict__:
        raise TypeError(f"{cls.__name__}: fast_init is for frozen, slotted dataclasses")
    namespace: dict[str, Any] = {"_FACTORY": _FACTORY}
    positional: list[str] = []
    keyword: list[str] = []
    body: list[str] = []
    for f in dataclasses.fields(cast(Any, cls)):
        setter = f"_set_{f.name}"
        namespace[setter] = cls.__dict__[f.name].__set__
        if f.default is not dataclasses.MISSING:
            namespace[f"_default_{f.name}"] = f.default
            default = f"=_default_{f.name}"
            value = f.name if f.init else f"_default_{f.name}"
        elif f.default_factory is not dataclasses.MISSING:
            namespace[f"_factory_{f.name}"] = f.default_factory
            default = "=_FACTORY"
            made = f"_factory_{f.name}()"
            value = f"{made} if {f.name} is _FACTORY else {f.name}" if f.init else made
        else:
            default = ""
            value = f.name
        if f.init:
            (keyword if f.kw_only else positional).append(f"{f.name}{default}")
        elif default == "":
            continue  # no init, no default: the generated __init__ leaves it unset too
        body.append(f"    {setter}(self, {value})")
    if hasattr(cls, "__post_init__"):
        body.append("    self.__post_init__()")
    signature = ", ".join(["self", *positional, *(["*", *keyword] if keyword else [])])
    source = f"def __init__({signature}) -> None:\n" + "\n".join(body or ["    pass"])
    exec(source, namespace)  # the source is built above from the class's own fields
    init = namespace["__init__"]
    if _shape(init) != _shape(cls.__init__):  # an InitVar, say: not ours to rewrite
        raise TypeError(f"{cls.__name__}: fast_init cannot reproduce its __init__")
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__module__ = cls.__module__
    init.__doc__ = cls.__init__.__doc__
    cls.__init__ = init  # type: ignore[method-assign]
    return cls


def _shape(init: Callable[..., None]) -> list[tuple[str, Any, bool]]:
    """Parameter names, kinds and whether each has a default."""
    return [
        (p.name, p.kind, p.default is not inspect.Parameter.empty)
        for p in inspect.signature(init).parameters.values()
    ]
