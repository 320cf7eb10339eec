"""How a job is configured: one frozen :class:`JobOptions`, built once and passed down.

The command line builds it from its flags (``apprentice.cli.job``), the operator app
from ``serve``'s flags, a test or a script directly; the job's code reads only this
object, never ``argparse`` namespaces. It validates what it can on its own when it is
made (bad input: :class:`~apprentice.errors.InputError`, exit 2, before anything is
opened): the learning and approval modes, the threshold, and that standing approvals
come with confident approval.

A job journal keeps the learning and supervision fields (:meth:`JobOptions.policy_flags`)
so that ``resume`` goes on in the same mode (:meth:`JobOptions.with_policy_flags`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

from apprentice.errors import InputError
from apprentice.knowledge.improved import LEARNING_MODES, proposal_policy
from apprentice.knowledge.policy import ProposalPolicy
from apprentice.sequencing.approval import ApprovalPolicy
from apprentice.sequencing.confidence import APPROVAL_MODES, DEFAULT_THRESHOLD

__all__ = ["POLICY_FIELDS", "TWINS", "JobOptions", "default_robot"]

#: Twin backends a job can run on (``apprentice.twin.make_twin``).
TWINS: tuple[str, ...] = ("kinematic", "mujoco", "ros2")

#: The learning and supervision fields a journal keeps, so `resume` goes on in that mode.
POLICY_FIELDS = ("learning", "approval", "threshold", "standing", "supervisor")


@dataclass(frozen=True)
class JobOptions:
    """Everything that configures one job (``simulate``, ``resume``, ``replay``, ``serve``)."""

    #: Site files, in the order they run.
    sites: tuple[str, ...] = ()
    #: Teacher file of the simulated co-worker (``simulate``; ``replay --resume``).
    teacher: str | None = None
    #: Twin backend (None: ``$APPRENTICE_TWIN`` or kinematic).
    twin: str | None = None
    #: Knowledge base: a SQLite path, a ``postgresql://`` URL, or None (in memory).
    kb: str | None = None
    #: Local SQLite cache and outbox of a ``postgresql://`` KB.
    cache: str | None = None
    #: Proposal policy: ``paper`` (the paper's rules) or ``improved``.
    learning: str = "paper"
    #: Approval policy: ``ask`` (a person approves everything) or ``confident``.
    approval: str = "ask"
    #: Confidence a proposal needs under confident approval (0..1).
    threshold: float = DEFAULT_THRESHOLD
    #: Irreversible primitives a supervisor gave a standing approval.
    standing: tuple[str, ...] = ()
    #: Who switched confident approval on (None: ``$USER``).
    supervisor: str | None = None
    #: Job journal (SQLite): every step durable, ``resume`` goes on after any stop.
    journal: str | None = None
    #: JSON Lines decision log, one line per step.
    log: str | None = None
    #: The robot's name in provenance (None: :func:`default_robot`, host and device).
    robot: str | None = None
    #: The MuJoCo twin's pose sensing: ``truth`` or ``markers`` (None: ``$APPRENTICE_SENSING``).
    sensing: str | None = None

    def __post_init__(self) -> None:
        # Sequences arrive as lists from argparse and JSON: keep the value hashable.
        object.__setattr__(self, "sites", tuple(self.sites))
        object.__setattr__(self, "standing", tuple(self.standing))
        if self.learning not in LEARNING_MODES:
            raise InputError(
                f"unknown learning mode {self.learning!r}", field="learning", valid=LEARNING_MODES
            )
        if self.approval not in APPROVAL_MODES:
            raise InputError(
                f"unknown approval mode {self.approval!r}", field="approval", valid=APPROVAL_MODES
            )
        if self.robot is not None:
            check_robot_name(self.robot)
        if self.twin is not None and self.twin not in TWINS:
            raise InputError(f"unknown twin {self.twin!r}", field="twin", valid=TWINS)
        if self.approval == "ask":
            if self.standing:
                raise InputError("--standing needs --approval confident", field="standing")
        else:
            self.approval_policy()  # a bad threshold or standing primitive: refused now

    # -- policies ------------------------------------------------------------------
    def proposal_policy(self) -> ProposalPolicy:
        """A new proposal policy of this job's learning mode."""
        return proposal_policy(self.learning)

    def approval_policy(self) -> ApprovalPolicy | None:
        """A new approval policy (None: a person approves everything)."""
        if self.approval == "ask":
            return None
        from apprentice.sequencing.confidence import ConfidentApproval

        supervisor = self.supervisor or os.environ.get("USER") or "supervisor"
        try:
            return ConfidentApproval(supervisor, float(self.threshold), self.standing)
        except (ValueError, KeyError) as exc:
            message = exc.args[0] if exc.args else str(exc)
            field = "standing" if self.standing else "threshold"
            raise InputError(str(message), field=field) from None

    # -- what a journal keeps ----------------------------------------------------------
    def policy_flags(self) -> dict[str, Any]:
        """The learning and supervision fields, JSON-ready (kept in a job journal)."""
        flags = {name: getattr(self, name) for name in POLICY_FIELDS}
        flags["standing"] = list(self.standing)
        return flags

    def with_policy_flags(self, flags: Mapping[str, Any]) -> JobOptions:
        """These options in the mode a journal kept (unknown or null entries ignored)."""
        known = {f.name for f in fields(self)}
        kept = {k: v for k, v in flags.items() if k in known and k in POLICY_FIELDS}
        kept = {k: v for k, v in kept.items() if v is not None or k == "supervisor"}
        return replace(self, **kept)


def check_robot_name(name: str) -> None:
    """A robot name for provenance: one line of printable text (exit 2 otherwise)."""
    if not name.strip() or not name.isprintable() or len(name) > 200:
        raise InputError(
            f"a robot name is one line of printable text (at most 200 characters), got {name!r}",
            field="robot",
        )


def default_robot(site: Any, robot: str | None = None) -> str | None:
    """The robot name a job records: ``robot`` if given, else ``HOST/DEVICE`` (this
    machine's host name and the site's handling device), so that the robots of a
    fleet stay apart in provenance and ``kb conflicts --by robot``."""
    if robot:
        return robot
    import socket

    handlers = site.devices_with("Grasp")
    if not handlers:
        return None  # the session refuses the site itself
    return f"{socket.gethostname()}/{handlers[0].name}"
