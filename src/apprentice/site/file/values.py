"""Reading one site-file value: its type, its range and its units, or an InputError.

:class:`_Values` holds the file's units and turns a decoded YAML/JSON value (a mapping's
keys, text, numbers, names, poses, lengths) into a checked Python value; every error names
the file, the component and the field. :class:`~apprentice.site.file.parser._Parser` reads
the sections of a site file with it.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import NoReturn, TypeGuard

from apprentice.errors import InputError
from apprentice.scene.pose import Pose
from apprentice.site.model import Units

_MAX_ECHO = 40  # longest text echoed back in an error message


# --------------------------------------------------------------------------- helpers
def _describe(value: object) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"{str(value).lower()} (a boolean)"
    if isinstance(value, str):
        if len(value) > _MAX_ECHO:  # never echo a 4 KB scalar back
            return f"{value[:_MAX_ECHO]!r}... (text of {len(value)} characters)"
        return f"{value!r} (text)"
    if isinstance(value, int) and abs(value) >= 10**18:
        return f"an integer of about {int(value.bit_length() * 0.30103) + 1} digits"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, Mapping):
        return "a mapping"
    if isinstance(value, list | tuple):
        return f"a list of {len(value)} item" + ("" if len(value) == 1 else "s")
    return type(value).__name__


def _is_number(value: object) -> TypeGuard[int | float]:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _is_finite(value: int | float) -> bool:
    """Whether a number is a finite float; huge integers (10**400) are not (no OverflowError)."""
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


def _is_list(value: object) -> TypeGuard[list[object] | tuple[object, ...]]:
    return isinstance(value, list | tuple)


def _join(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key


class _Values:
    """Reads the values of one file (``source``) in its units, raising at the first problem."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.units = Units()

    # -- errors -------------------------------------------------------------------
    def fail(
        self,
        message: str,
        *,
        component: str | None = None,
        field: str | None = None,
        valid: Iterable[str] | None = None,
    ) -> NoReturn:
        raise InputError(
            message, file=self.source, component=component, field=field or None, valid=valid
        )

    # -- shapes -------------------------------------------------------------------
    def mapping(
        self,
        value: object,
        allowed: Sequence[str],
        required: Sequence[str] = (),
        *,
        component: str | None,
        field: str,
        what: str = "a mapping",
    ) -> Mapping[str, object]:
        if not isinstance(value, Mapping):
            self.fail(f"expected {what}, got {_describe(value)}", component=component, field=field)
        for key in value:
            if not isinstance(key, str):
                self.fail(f"key {key!r} is not text", component=component, field=field or None)
        for key in value:
            if key not in allowed:
                close = difflib.get_close_matches(key, allowed, n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                self.fail(
                    f"unknown key{hint}",
                    component=component,
                    field=_join(field, key),
                    valid=allowed,
                )
        for key in required:
            if key not in value:
                self.fail("required key is missing", component=component, field=_join(field, key))
        return value

    def text(self, value: object, *, component: str | None, field: str) -> str:
        if not isinstance(value, str):
            self.fail(f"expected text, got {_describe(value)}", component=component, field=field)
        if not value.strip():
            self.fail("must not be empty", component=component, field=field)
        bad = next((c for c in value if (c < " " and c not in "\t\n\r") or c == "\x7f"), None)
        if bad is not None:
            # A NUL ends a C string: PostgreSQL, ROS 2 and IFC cannot store it.
            self.fail(
                f"contains the control character U+{ord(bad):04X} at offset {value.index(bad)}",
                component=component,
                field=field,
            )
        return value

    def optional_text(self, value: object, *, component: str | None, field: str) -> str | None:
        if value is None:
            return None
        return self.text(value, component=component, field=field)

    def number(self, value: object, *, component: str | None, field: str) -> float:
        if not _is_number(value):
            hint = ""
            if isinstance(value, str):
                try:
                    float(value)
                    hint = " (write it without quotes)"
                except ValueError:
                    pass
            self.fail(
                f"expected a number, got {_describe(value)}{hint}",
                component=component,
                field=field,
            )
        if not _is_finite(value):
            self.fail(
                f"expected a finite number, got {_describe(value)}",
                component=component,
                field=field,
            )
        return float(value)

    def positive(self, value: object, *, component: str | None, field: str) -> float:
        number = self.number(value, component=component, field=field)
        if number <= 0:
            self.fail(f"must be > 0, got {value!r}", component=component, field=field)
        return number

    def non_negative(self, value: object, *, component: str | None, field: str) -> float:
        number = self.number(value, component=component, field=field)
        if number < 0:
            self.fail(f"must be >= 0, got {value!r}", component=component, field=field)
        return number

    def integer(self, value: object, *, component: str | None, field: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(
                f"expected an integer, got {_describe(value)}", component=component, field=field
            )
        return value

    def names(self, value: object, *, component: str | None, field: str) -> tuple[str, ...]:
        if value is None:
            return ()
        if not _is_list(value):
            self.fail(
                f"expected a list of names, got {_describe(value)}",
                component=component,
                field=field,
            )
        result: list[str] = []
        for index, item in enumerate(value):
            name = self.text(item, component=component, field=f"{field}[{index}]")
            if name in result:
                self.fail(f"{name!r} is listed twice", component=component, field=field)
            result.append(name)
        return tuple(result)

    def choice(
        self, value: object, valid: Sequence[str], what: str, *, component: str | None, field: str
    ) -> str:
        name = self.text(value, component=component, field=field)
        if name not in valid:
            self.fail(f"unknown {what} {name!r}", component=component, field=field, valid=valid)
        return name

    # -- poses --------------------------------------------------------------------
    def pose(self, value: object, *, component: str | None, field: str) -> Pose:
        if not _is_list(value):
            self.fail(
                f"expected a pose [x, y, z, roll, pitch, yaw], got {_describe(value)}",
                component=component,
                field=field,
            )
        if len(value) != 6:
            self.fail(
                f"expected 6 numbers (x, y, z, roll, pitch, yaw), got {len(value)} value"
                + ("" if len(value) == 1 else "s"),
                component=component,
                field=field,
            )
        numbers: list[float] = []
        for index, (label, item) in enumerate(
            zip(("x", "y", "z", "roll", "pitch", "yaw"), value, strict=True)
        ):
            if not _is_number(item) or not _is_finite(item):
                self.fail(
                    f"value {index} ({label}) must be a finite number, got {_describe(item)}",
                    component=component,
                    field=field,
                )
            numbers.append(float(item))
        ls, ang = self.units.length_scale, self.units.angle_scale
        scaled = [n * (ls if i < 3 else ang) for i, n in enumerate(numbers)]
        if not all(math.isfinite(n) for n in scaled):  # finite in the file, not in m / rad
            self.fail(
                "a value is not finite once converted to metres / radians",
                component=component,
                field=field,
            )
        return Pose(
            numbers[0] * ls,
            numbers[1] * ls,
            numbers[2] * ls,
            numbers[3] * ang,
            numbers[4] * ang,
            numbers[5] * ang,
        )

    def poses(self, value: object, *, component: str | None, field: str) -> tuple[Pose, ...]:
        if not _is_list(value):
            self.fail(
                "expected a list of poses [[x, y, z, roll, pitch, yaw], ...], got "
                + _describe(value),
                component=component,
                field=field,
            )
        if not value:
            self.fail("expected at least one pose", component=component, field=field)
        if not any(_is_list(item) for item in value):  # one flat pose
            return (self.pose(value, component=component, field=field),)
        return tuple(
            self.pose(item, component=component, field=f"{field}[{index}]")
            for index, item in enumerate(value)
        )

    def length(self, value: object, *, component: str | None, field: str) -> float:
        return self.positive(value, component=component, field=field) * self.units.length_scale
