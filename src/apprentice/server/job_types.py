"""The small values the served job and its parts share: the :class:`Snapshot` of
the state every page is sent, the :class:`ActionError` an action is refused with
(the HTTP status, and what is valid now), and who took a decision when."""

from __future__ import annotations

import datetime as _dt
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds")


class ActionError(Exception):
    """An action the job refuses; carries the HTTP status and what is valid now."""

    def __init__(self, status: int, message: str, valid: Iterable[str] = (), **extra: Any) -> None:
        super().__init__(message)
        self.status = status
        self.valid = list(valid)
        self.extra = extra
        self.snapshot: Snapshot | None = None

    def body(self) -> dict[str, Any]:
        return {"detail": str(self), "valid": self.valid, **self.extra}


@dataclass
class _Taken:
    user: str
    verb: str
    time: str


@dataclass(frozen=True)
class Snapshot:
    version: int
    text: str
