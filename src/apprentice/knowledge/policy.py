"""Proposal policies: which primitive the robot proposes for an SDA.

The paper's rules are :class:`PaperProposalPolicy`; a session accepts any
object with the same ``propose`` method, so later policies (that generalise
across layers, say) need no change to the session.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Final, NamedTuple, Protocol

from apprentice.knowledge.base import TRANSIT_SESSIONS, Entry
from apprentice.knowledge.kb import KnowledgeBase
from apprentice.scene.fastinit import fast_init
from apprentice.scene.sda import SDA, TransitSDA

_NO_COUNTS: Final[Mapping[str, int]] = MappingProxyType({})


class Evidence(NamedTuple):
    """Why the robot proposes what it proposes (shown to the co-worker).

    A named tuple rather than a frozen dataclass: just as immutable, but it constructs
    in a sixth of the time (a frozen dataclass sets each of these 15 fields through
    ``object.__setattr__``), and every proposal builds one.
    """

    session: str
    sda: str
    matched: str
    #: "exact" | "fuzzy" (paper); the improved policy adds "generalised" | "nearest" |
    #: "rule" | "prior" (see knowledge/improved.py).
    match: str
    counts: Mapping[str, int] = _NO_COUNTS
    fuzzy_distance: int | None = None
    candidates: int = 0
    # -- filled by the improved policy only (None / "" / empty for the paper's) --
    #: Session of the matched key when it is not ``session`` (a transfer between layers).
    matched_session: str = ""
    #: Distance of the matched key to the SDA (upper nearest: Eq. 2 over the cells).
    distance: float | None = None
    #: Successful executions of the proposed action under the matched key(s).
    successes: int | None = None
    #: Failed executions under the matched key(s), all actions (kept apart from successes).
    failures: int | None = None
    #: Co-workers who taught the proposed action / who taught anything there.
    coworkers: int | None = None
    coworkers_total: int | None = None
    #: The proposal's confidence in [0, 1] (sequencing/confidence.py uses it).
    confidence: float | None = None
    #: One sentence: why this proposal.
    reason: str = ""

    def to_json(self) -> dict[str, object]:
        data: dict[str, object] = {
            "session": self.session,
            "sda": self.sda,
            "matched": self.matched,
            "match": self.match,
            "counts": dict(self.counts),
            "fuzzy_distance": self.fuzzy_distance,
            "candidates": self.candidates,
        }
        if self.confidence is not None:
            data.update(
                {
                    "matched_session": self.matched_session or self.session,
                    "distance": self.distance,
                    "successes": self.successes,
                    "failures": self.failures,
                    "coworkers": self.coworkers,
                    "coworkers_total": self.coworkers_total,
                    "confidence": self.confidence,
                    "reason": self.reason,
                }
            )
        return data


_new_tuple = tuple.__new__
#: Evidence's defaults after ``counts``, in field order (an exact match fills no more).
_EXACT_TAIL: Final = tuple(Evidence._field_defaults[f] for f in Evidence._fields[5:])


@fast_init
@dataclass(frozen=True, slots=True)
class Proposal:
    action: str
    evidence: Evidence


class ProposalPolicy(Protocol):
    def propose(
        self, kb: KnowledgeBase, session: str, sda: SDA, options: Collection[str]
    ) -> Proposal | None:
        """The proposal for ``sda`` among ``options``, or None to ask for a demonstration."""
        ...


def best_entry(entries: Sequence[Entry], options: Collection[str] | None = None) -> Entry | None:
    """Highest count; ties go to the most recently executed (largest sequence number)."""
    best: Entry | None = None
    for entry in entries:
        if options is not None and entry.action not in options:
            continue
        if (
            best is None
            or entry.count > best.count
            or (entry.count == best.count and entry.last_seq > best.last_seq)
        ):
            best = entry
    return best


class PaperProposalPolicy:
    """Section 3.4 and Table 6 of the paper.

    1. Exact key: the action with the highest count; ties to the most recent.
    2. Transit sessions only, no exact key: candidates are the learned keys with
       the same set of pending methods (looked up in an index). If every
       candidate's best action is the same, propose it. Otherwise the candidate
       with the least Eq. 2 distance D; ties in D go to the candidate whose best
       action has the higher count, then the more recent one, then the smaller
       key text (so the choice never depends on storage order).
    3. Nothing: ask for a demonstration.

    Only actions valid at this step (``options``) are considered.
    """

    name = "paper"

    #: Exact proposals remembered at most (the keys of the job at hand; cleared when full).
    EXACT_CACHE: Final = 1 << 16

    def __init__(self) -> None:
        # (session, key) -> (the entries it was made from, options, proposal). The
        # in-memory stores (and the SQLite read cache) replace a key's entries tuple on
        # every change and never mutate one, so ``is`` on the entries proves the proposal
        # current. A hit builds no object at all: the latency of the hot path and its
        # tail (allocations, GC). Only tuples are remembered (immutable; a store that
        # builds a new list per call would never hit anyway).
        self._exact: dict[
            tuple[str, str], tuple[tuple[Entry, ...], tuple[str, ...], Proposal | None]
        ] = {}

    def propose(
        self, kb: KnowledgeBase, session: str, sda: SDA, options: Collection[str]
    ) -> Proposal | None:
        key = sda.key
        entries = kb.store.entries(session, key)  # the store's own: one call fewer
        if entries:
            cache = self._exact
            where = (session, key)
            cached = cache.get(where)
            if cached is not None and cached[0] is entries and cached[1] == options:
                proposal = cached[2]
            else:
                proposal = self._exact_proposal(session, key, entries, options)
                if type(entries) is tuple and type(options) is tuple:
                    if len(cache) >= self.EXACT_CACHE:
                        cache.clear()
                    cache[where] = (entries, options, proposal)
            if proposal is not None:
                return proposal
        if session not in TRANSIT_SESSIONS or not isinstance(sda, TransitSDA):
            return None
        return self._fuzzy(kb, session, sda, options)

    @staticmethod
    def _exact_proposal(
        session: str, key: str, entries: Sequence[Entry], options: Collection[str]
    ) -> Proposal | None:
        if len(entries) == 1:  # most keys: one action learned (no loop, no comprehension)
            best = entries[0]
            if best.action not in options:
                return None
            counts = {best.action: best.count}
        else:
            found = best_entry(entries, options)
            if found is None:
                return None
            best = found
            counts = {e.action: e.count for e in entries}
        # Read-only counts: the proposal is shared by every caller the cache answers. The
        # evidence is built as its tuple (the named tuple's Python-level __new__ with 15
        # parameters costs a third more), with the defaults after ``counts``.
        counts_view = MappingProxyType(counts)
        evidence = _new_tuple(Evidence, (session, key, key, "exact", counts_view, *_EXACT_TAIL))
        return Proposal(best.action, evidence)

    def _fuzzy(
        self, kb: KnowledgeBase, session: str, sda: TransitSDA, options: Collection[str]
    ) -> Proposal | None:
        methods, numbers = sda.index_key()
        if not methods:
            return None
        # Table 6: when every candidate agrees, any of them gives the same action;
        # otherwise the nearest (Eq. 2) decides. Both are the nearest candidate.
        key = sda.key
        nearest = kb.nearest(session, methods, key, numbers, options)
        if nearest is None:
            return None
        counts = {e.action: e.count for e in kb.entries(session, nearest.key)}
        evidence = Evidence(
            session, key, nearest.key, "fuzzy", counts, nearest.distance, nearest.candidates
        )
        return Proposal(nearest.entry.action, evidence)
