"""The exception hierarchy.

Every error apprentice raises derives from :class:`ApprenticeError`. Errors about
user input (:class:`InputError`) carry the file, the component and the field, so
that the CLI can exit with status 2 and a GUI can highlight the offending entry.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any


class ApprenticeError(Exception):
    """Root of every apprentice error."""


def _alternatives(valid: Iterable[str]) -> str:
    items = sorted(set(valid))
    return ", ".join(repr(v) for v in items) if items else "(none)"


class InputError(ApprenticeError):
    """Bad user input: a site, teacher, knowledge or IFC file that is not valid.

    The message reads ``FILE: component NAME: FIELD: what was expected``.
    """

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        component: str | None = None,
        field: str | None = None,
        valid: Iterable[str] | None = None,
    ) -> None:
        self.file = file
        self.component = component
        self.field = field
        self.detail = message
        self.valid = tuple(sorted(set(valid))) if valid is not None else None
        parts: list[str] = []
        if file:
            parts.append(str(file))
        if component:
            parts.append(f"component {component}")
        if field:
            parts.append(str(field))
        text = message
        if self.valid is not None:
            text = f"{message} (valid: {_alternatives(self.valid)})"
        parts.append(text)
        super().__init__(": ".join(parts))

    def with_file(self, file: str) -> InputError:
        """The same error, attributed to ``file`` (when it had none)."""
        if self.file:
            return self
        return InputError(
            self.detail, file=file, component=self.component, field=self.field, valid=self.valid
        )


class UnknownNameError(ApprenticeError, KeyError):
    """A name (primitive, method, backend, session, ...) that is not registered."""

    def __init__(self, what: str, name: str, valid: Iterable[str]) -> None:
        self.what = what
        self.name = name
        self.valid = tuple(sorted(set(valid)))
        super().__init__(f"unknown {what} {name!r} (valid: {_alternatives(self.valid)})")

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class InvalidChoiceError(ApprenticeError):
    """A front end asked the session for something that is not allowed now."""

    def __init__(self, message: str, valid: Iterable[str] = ()) -> None:
        self.valid = tuple(valid)
        text = message if not self.valid else f"{message} (valid now: {', '.join(self.valid)})"
        super().__init__(text)


class ConflictError(InvalidChoiceError):
    """The decision was already taken (by another front end or co-worker)."""


class ExecutionFault(ApprenticeError):
    """A primitive failed while executing (failed grasp, unreachable pose, ...).

    Faults are recoverable: the session logs them, leaves the scene as it was and
    asks for the next decision. ``data`` carries what a GUI needs to show why
    (colliding geom pairs, the unreachable pose's index, a partial path).
    """

    def __init__(self, kind: str, message: str, data: Mapping[str, Any] | None = None) -> None:
        self.kind = kind
        self.data = dict(data or {})
        super().__init__(f"{kind}: {message}")


class PlanningError(ExecutionFault):
    """No plan could be made (unreachable pose, collision, no alternative left)."""
