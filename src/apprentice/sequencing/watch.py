"""The failure watch every session keeps: bounded consecutive failures, a step budget.

It sees every step the session records and every step a precondition refused,
whoever decided it (a person, the approval policy, a default transition). When
the same job fails :attr:`StepBudget.max_consecutive_failures` times in a row, or
one workpiece takes more than :attr:`StepBudget.steps_per_instance` steps per
operation instance (plus two for its own motions) without finishing, the budget
is spent: :attr:`StepBudget.halted` says so in one sentence, the session hands
every decision to a person (no approval policy takes one), and a simulated run
ends with exit status 1 (``apprentice.jobs.run``), resumable from its journal.
A success ends a run of failures; finishing the workpiece renews its step budget.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from apprentice.sequencing.decisions import StepRecord

#: Consecutive failed (or refused) steps after which a job stops: a person at the
#: screen would stop and look; a policy or a simulated co-worker would retry for ever.
MAX_CONSECUTIVE_FAILURES = 5
#: Steps one workpiece may take per operation instance (plus two for its own motions)
#: before it is called going round in circles: a real one takes about 5 per instance.
MAX_STEPS_PER_INSTANCE = 50


@dataclass
class StepBudget:
    """Counts a session's steps and failures; see the module docstring."""

    max_consecutive_failures: int = MAX_CONSECUTIVE_FAILURES
    steps_per_instance: int = MAX_STEPS_PER_INSTANCE
    #: Failed or refused steps since the last success.
    failures: int = 0
    #: Steps recorded on the current workpiece.
    on_workpiece: int = 0
    #: The current workpiece's budget (set when it starts).
    allowed: int = 0
    #: ``(kind, sentence)`` once the budget is spent: ``stuck`` or ``no_progress``.
    spent: tuple[str, str] | None = field(default=None)
    _last_failure: str = field(default="", repr=False)

    def __post_init__(self) -> None:
        if self.max_consecutive_failures < 1:
            raise ValueError("max_consecutive_failures must be >= 1")
        if self.steps_per_instance < 1:
            raise ValueError("steps_per_instance must be >= 1")

    @property
    def halted(self) -> str | None:
        """Why the job must stop (one sentence), or None while within budget."""
        return None if self.spent is None else self.spent[1]

    def start_workpiece(self, instances: int) -> None:
        self.on_workpiece = 0
        self.allowed = self.steps_per_instance * (instances + 2)
        if self.spent is not None and self.spent[0] == "no_progress":
            self.spent = None

    def record(self, record: StepRecord) -> None:
        """Count one recorded step (default transitions too)."""
        self.on_workpiece += 1
        if record.success:
            self.failures = 0
            if self.spent is not None and self.spent[0] == "stuck":
                self.spent = None
        else:
            self.failures += 1
            self._last_failure = (
                f"{record.primitive} on {record.workpiece} failed {self.failures} times in a "
                f"row ({record.outcome}: {record.message})"
            )
        self._check(record)

    def refused(self, workpiece: str, primitive: str, reason: str) -> None:
        """Count a step a precondition refused: a failure that executed nothing."""
        self.failures += 1
        self._last_failure = (
            f"{primitive} on {workpiece} failed {self.failures} times in a row (refused: {reason})"
        )
        if self.failures >= self.max_consecutive_failures and self.spent is None:
            self.spent = ("stuck", self._last_failure)

    def reset(self) -> None:
        """Start counting afresh (after a journal's steps were restored)."""
        self.failures = 0
        self.on_workpiece = 0
        self.spent = None

    def _check(self, record: StepRecord) -> None:
        if self.spent is not None:
            return
        if self.failures >= self.max_consecutive_failures:
            self.spent = ("stuck", self._last_failure)
        elif self.allowed and self.on_workpiece > self.allowed:
            self.spent = (
                "no_progress",
                f"the steps go round in circles on {record.workpiece}: {self.on_workpiece} "
                f"steps without finishing it (last {record.primitive} at {record.session} "
                f"SDA {record.sda})",
            )
