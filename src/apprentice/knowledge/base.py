"""Store interface and value types of the knowledge base."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Collection, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import NamedTuple

from apprentice.scene.fastinit import fast_init
from apprentice.scene.sda import pending_numbers

#: Sessions of the paper: upper (M), transit (TM, TC, TF) and bottom (MP, C, F).
SESSIONS: tuple[str, ...] = ("M", "TM", "TC", "TF", "MP", "C", "F")
TRANSIT_SESSIONS: frozenset[str] = frozenset({"TM", "TC", "TF"})


@dataclass(slots=True)
class Entry:
    """How often ``action`` was executed under one SDA, and when last (a KB-wide sequence).

    Not frozen on purpose: frozen dataclasses construct several times slower, and
    stores build many of these per query. Treat it as a value.
    """

    action: str
    count: int
    last_seq: int


class Nearest(NamedTuple):
    """The fuzzy-search answer: the nearest learned key, its best action, Eq. 2's D."""

    key: str
    entry: Entry
    distance: int
    candidates: int


@dataclass(frozen=True, slots=True)
class Row:
    """One stored mapping: (session, SDA key) -> action with its count."""

    session: str
    sda: str
    methods: str
    action: str
    count: int
    last_seq: int


@fast_init
@dataclass(frozen=True, slots=True)
class Provenance:
    """Who taught what, when: one line per recorded decision."""

    session: str
    sda: str
    action: str
    robot: str
    coworker: str
    decided_by: str
    outcome: str
    time: str
    source: str = "local"
    #: Unique id of the decision that made this line (journal / log / fleet); "" for none.
    #: A store counts a non-empty id at most once, so replays and resumes are idempotent.
    decision_id: str = ""
    #: The site (job) the decision was taken on; "" when unknown (older KBs).
    site: str = ""
    #: The cell context it was taken in (sequencing/cell_context.py); "" when unknown.
    #: Confident approval trusts only evidence earned in the cell it approves for.
    cell: str = ""


class KnowledgeStore(ABC):
    """Where knowledge lives: in memory, or in a SQLite file."""

    @abstractmethod
    def entries(self, session: str, sda: str) -> Sequence[Entry]:
        """Every action learned under one exact key."""

    @abstractmethod
    def candidates(self, session: str, methods: str) -> Sequence[tuple[str, Sequence[Entry]]]:
        """Learned keys of a transit session with this set of pending methods (an index)."""

    def nearest(
        self,
        session: str,
        methods: str,
        exclude: str,
        wanted: Sequence[int],
        options: Collection[str],
    ) -> Nearest | None:
        """Table 6 over the learned keys with this pending-method set.

        ``wanted`` are the new SDA's remaining counts in method-id order. The result
        is the candidate with the least Eq. 2 distance; ties go to the higher count,
        then the more recent, then the smaller key. Stores override this with an
        indexed query; this generic version walks :meth:`candidates`.
        """
        best: tuple[int, int, int, str, Entry] | None = None
        keys = 0
        for key, entries in self.candidates(session, methods):
            if key == exclude:
                continue
            top: Entry | None = None
            for entry in entries:
                if entry.action in options and (
                    top is None or (entry.count, entry.last_seq) > (top.count, top.last_seq)
                ):
                    top = entry
            if top is None:
                continue
            keys += 1
            numbers = pending_numbers(key)
            distance = sum(abs(a - b) for a, b in zip(numbers, wanted, strict=True))
            score = (distance, -top.count, -top.last_seq, key, top)
            if best is None or score[:4] < best[:4]:
                best = score
        if best is None:
            return None
        return Nearest(best[3], best[4], best[0], keys)

    @abstractmethod
    def record(
        self, session: str, sda: str, methods: str, action: str, provenance: Provenance
    ) -> Entry:
        """Count one execution; one transaction.

        If ``provenance.decision_id`` is non-empty and already recorded, nothing is
        counted and the mapping's current entry is returned (exactly-once recording).
        """

    def has_decision(self, decision_id: str) -> bool:
        """Whether a decision with this id has been recorded (generic: walks provenance)."""
        return bool(decision_id) and any(p.decision_id == decision_id for p in self.provenance())

    @abstractmethod
    def rows(self) -> Iterator[Row]:
        """All mappings, for export."""

    @abstractmethod
    def provenance(self) -> Iterator[Provenance]:
        """All provenance lines, oldest first."""

    @abstractmethod
    def merge(self, rows: Iterable[Row], provenance: Iterable[Provenance]) -> int:
        """Add counts (summing) and provenance in one transaction; returns rows merged."""

    @abstractmethod
    def size(self) -> int:
        """Number of stored (session, SDA) keys."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release the store."""

    def forget(
        self,
        session: str,
        sda: str,
        action: str | None = None,
        coworker: str | None = None,
        *,
        by: str,
        time: str,
    ) -> int:
        """Remove counts: one mapping (``action``), every mapping of the key (no action),
        or only what ``coworker`` taught there (their provenance lines, at most the count).

        Returns how many counts were removed and appends one provenance line with
        outcome ``"correction"`` (``decided_by=by``). Stores implement it in one
        transaction; see :func:`forget_plan` for what is removed.
        """
        raise NotImplementedError(f"{type(self).__name__} cannot forget")


def forget_plan(
    entries: Sequence[Entry],
    taught: dict[str, int] | None,
    action: str | None,
) -> dict[str, int]:
    """Counts to remove per action for :meth:`KnowledgeStore.forget`.

    ``taught`` is, per action, how many recorded lines the co-worker being forgotten
    has under the key (None: forget regardless of who taught it).
    """
    plan: dict[str, int] = {}
    for entry in entries:
        if action is not None and entry.action != action:
            continue
        n = entry.count if taught is None else min(entry.count, taught.get(entry.action, 0))
        if n > 0:
            plan[entry.action] = n
    return plan


def correction_line(
    session: str, sda: str, action: str, coworker: str | None, removed: int, by: str, time: str
) -> Provenance:
    """The provenance line a forget appends per mapping it changed: ``source`` says how
    many counts it removed (``correction:N``), so a later forget of the same co-worker
    removes only what is left of their teaching."""
    return Provenance(
        session, sda, action, "", coworker or "", by, "correction", time, f"correction:{removed}"
    )


def taught_by(lines: Iterable[tuple[str, str, str]]) -> dict[str, int]:
    """Per action, what one co-worker's ``(action, outcome, source)`` lines under a key
    still count: their recorded decisions less what earlier corrections removed."""
    taught: dict[str, int] = {}
    for action, outcome, source in lines:
        if outcome == "correction":
            head, _, number = source.partition(":")
            step = -int(number) if head == "correction" and number.isdigit() else 0
        else:
            step = 1
        taught[action] = taught.get(action, 0) + step
    return taught
