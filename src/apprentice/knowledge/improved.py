"""The improved learning mode: a ProposalPolicy that generalises what was taught.

The session is unchanged: this policy answers the same ``propose(kb, session,
sda, options)`` call as :class:`~apprentice.knowledge.policy.PaperProposalPolicy`
and reads the same knowledge base (counts per SDA key, provenance per decision).
The first tier that has an answer wins:

1. ``exact`` - the SDA's own key, as in the paper, but scored by *successful*
   executions. Failed executions are kept apart (from the provenance lines'
   ``outcome``). ``retry``: where every action under the key has only failed (a
   Grasp that slipped on its first try), the failed action is proposed again, as the
   paper's count would, with confidence 0: a person is always asked.
2. ``fuzzy`` - the paper's Table 6 search on transit layers (learned keys with the
   same set of pending methods, Eq. 2). Kept before every new tier so that improved
   mode proposes correctly wherever the paper does.
3. ``generalised`` (bottom pattern) - a bottom-layer SDA not seen for this method is
   answered from other methods with the same cells (names and kinds): nailing's
   ``TR=1,TT=1,RR=1 -> Reach(indicator)`` answers screwing's ``TR=1,TT=3,RR=1`` and
   cutting's ``TR=1,TT=1,RR=1`` in session MP; a learned motion primitive maps to the
   target method's own motion primitive in the same cell (Nail -> Screw).
4. ``generalised`` (across layers) - cells of both layers that mean the same thing
   ("the robot has withdrawn", RR in Table 1 and Table 7) carry knowledge between
   the upper and the bottom layer: a bottom ``RR=1`` and an upper SDA whose only
   cells are RR and the At cells (RM, RT) that a withdrawal clears both ask for
   Withdraw. Only role-free actions valid on the target layer transfer.
5. ``nearest`` (upper layer) - the nearest learned upper SDA. Distance in the spirit
   of Eq. 2: ``D = sum_c |A_c - B_c|`` over the cells. The cells saying where the
   robot and the material are (MT MR RM RT RR) must be equal; only the operation
   cells (MM TT CC: which operations the workpiece needs, how far they are done)
   may differ, by at most :data:`NEAREST_THRESHOLD` in all. So a workpiece that
   needs a connection is handled like one that needs none until the operation
   itself comes up, and a one-arm cell and a two-arm cell share every state they
   have in common. Ties: smaller D, more successes, more recent, smaller key.
6. ``rule`` / ``prior`` (transit layer, method sets never seen) - the transit choice
   learned as a rule across operations and method sets: the co-worker's observed
   order (method A started while B was pending, more often than the reverse, for
   every pending pair), else a count rule ("most pending first" / "fewest pending
   first") when at least :data:`MIN_RULE_SUPPORT` observed choices support it and
   none contradicts it. Only before any transit choice has been observed at all
   (a cold start) the ``prior`` answers: the first pending method in the BIM's
   order (the order the workpiece lists its methods; the session passes options
   in that order). Once the co-worker has shown anything, a method set that no
   rule covers asks for a demonstration instead of guessing.

Every proposal carries its explanation in :class:`Evidence` (matched key and
session, match kind, counts, successes, failures, co-workers, distance,
confidence, reason), which the session logs and the server serialises.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from apprentice.knowledge.base import TRANSIT_SESSIONS, KnowledgeStore
from apprentice.knowledge.kb import KnowledgeBase
from apprentice.knowledge.policy import Evidence, PaperProposalPolicy, Proposal
from apprentice.primitives.base import HIGH_LEVEL_OPERATIONS, Action, Method
from apprentice.primitives.registry import Registry, default_registry
from apprentice.scene.sda import SDA, CellSDA, TransitSDA, parse_transit_key

#: Upper-layer cells that say where the robot and the material are: equal for a neighbour.
POSE_CELLS: frozenset[str] = frozenset({"MT", "MR", "RM", "RT", "RR"})
#: Upper-layer cells of the high-level operations: the only ones a neighbour may differ in.
OPERATION_CELLS: frozenset[str] = frozenset({"MM", "TT", "CC"})
#: Largest Eq. 2 distance (over the operation cells) at which a learned upper SDA answers.
NEAREST_THRESHOLD = 1.0
#: Observed transit choices a count rule needs (and none against) before it proposes.
MIN_RULE_SUPPORT = 2

#: What a cell means, where both layers have it (tier 4). At cells are cleared by Withdraw.
_UPPER_MEANING: dict[str, str] = {
    "MT": "placed",
    "MR": "held",
    "RM": "at",
    "RT": "at",
    "RR": "withdrawn",
    "MM": "operation",
    "TT": "operation",
    "CC": "operation",
}
_BOTTOM_MEANING: dict[str, str] = {"reach": "reached", "motion": "motion", "withdraw": "withdrawn"}

#: Weight of each match kind in the confidence (exact knowledge is worth most).
MATCH_WEIGHT: dict[str, float] = {
    "exact": 1.0,
    "generalised": 0.9,
    "nearest": 0.8,
    "fuzzy": 0.8,
    "rule": 0.7,
    "prior": 0.25,
    "retry": 0.0,
}

_BOTTOM_SESSIONS = {info["bottom"]: op for op, info in HIGH_LEVEL_OPERATIONS.items()}
_TRANSIT_OPERATION = {info["transit"]: op for op, info in HIGH_LEVEL_OPERATIONS.items()}


def confidence(
    match: str,
    successes: int,
    total: int,
    *,
    coworkers: int | None = None,
    coworkers_total: int | None = None,
    distance: float | None = None,
) -> float:
    """A proposal's confidence in [0, 1] from its evidence.

    ``successes / (total + 1)`` is the Laplace-smoothed share of the proposed action
    among everything executed under the matched key(s), failures included: 1 success
    gives 0.5, 2 give 0.67, 3 give 0.75, 9 give 0.9; a failure or a competing action
    lowers it. It is multiplied by the agreement among co-workers (the share of those
    who taught anything there who taught this action), by the match kind's weight
    (:data:`MATCH_WEIGHT`) and, for nearest and fuzzy matches, by ``1 / (1 + D)``.
    """
    if successes <= 0:
        return 0.0
    value = successes / (total + 1)
    if coworkers is not None and coworkers_total:
        value *= coworkers / coworkers_total
    value *= MATCH_WEIGHT.get(match, 0.5)
    if distance:
        value /= 1.0 + distance
    return round(max(0.0, min(1.0, value)), 4)


def confidence_of(evidence: Evidence, action: str) -> float:
    """The evidence's own confidence, or one computed from the paper's raw counts."""
    if evidence.confidence is not None:
        return evidence.confidence
    counts = dict(evidence.counts)
    return confidence(
        evidence.match,
        counts.get(action, 0),
        sum(counts.values()),
        distance=evidence.fuzzy_distance,
    )


@dataclass
class _Stat:
    action: str
    successes: int
    failures: int
    last_seq: int
    teachers: frozenset[str]


@dataclass
class _History:
    """Failures and teachers per (session, key, action), and the learned keys per session,
    read incrementally from the store's provenance (oldest first, append-only)."""

    store: KnowledgeStore | None = None
    seen: int = 0
    #: Fed by the session's StepRecorded events (see ImprovedProposalPolicy.attach):
    #: the provenance is then read once per store, not at every proposal.
    live: bool = False
    failures: dict[tuple[str, str, str], int] = field(default_factory=dict)
    teachers: dict[tuple[str, str, str], set[str]] = field(default_factory=dict)
    keys: dict[str, dict[str, None]] = field(default_factory=dict)

    def update(self, kb: KnowledgeBase) -> None:
        if kb.store is not self.store:
            self.store = kb.store
            self.seen = 0
            self.live = False
            self.failures.clear()
            self.teachers.clear()
            self.keys.clear()
        elif self.live:
            return
        for line in itertools.islice(kb.store.provenance(), self.seen, None):
            self.seen += 1
            self.add(line.session, line.sda, line.action, line.coworker, line.outcome)

    def add(self, session: str, sda: str, action: str, coworker: str, outcome: str) -> None:
        if outcome == "correction":
            return  # a forget: counts were removed; kb.entries is the authority
        self.keys.setdefault(session, {})[sda] = None
        where = (session, sda, action)
        if outcome == "ok":
            self.teachers.setdefault(where, set()).add(coworker)
        else:
            self.failures[where] = self.failures.get(where, 0) + 1


def _cells(key: str) -> dict[str, float]:
    if key in ("", "0"):
        return {}
    cells: dict[str, float] = {}
    for part in key.split(","):
        name, _, value = part.partition("=")
        cells[name] = float(value)
    return cells


class ImprovedProposalPolicy:
    """The improved learning mode (``--learning improved``); see the module docstring."""

    name = "improved"

    def __init__(self, registry: Registry | None = None) -> None:
        self.registry = registry or default_registry()
        self._history = _History()
        self._paper = PaperProposalPolicy()

    def attach(self, session: Any) -> Callable[[], None]:
        """Follow ``session``'s recorded steps instead of re-reading the provenance.

        Without it the policy reads the store's provenance (append-only) at every
        proposal, which costs O(lines) each time; attached, it reads it once per store
        and then counts each recorded step from its StepRecorded event.
        """
        history = self._history
        history.update(session.kb)
        history.live = True

        def observe(event: object) -> None:
            record = getattr(event, "record", None)
            if record is None or getattr(record, "decided_by", "default") == "default":
                return
            if session.kb.store is not history.store:
                return
            history.seen += 1
            history.add(record.session, record.sda, record.primitive, record.by, record.outcome)

        unsubscribe: Callable[[], None] = session.subscribe(observe)
        return unsubscribe

    # -- evidence helpers ------------------------------------------------------
    def _stats(self, kb: KnowledgeBase, session: str, key: str) -> list[_Stat]:
        history = self._history
        stats = []
        for entry in kb.entries(session, key):
            where = (session, key, entry.action)
            failures = min(history.failures.get(where, 0), entry.count)
            stats.append(
                _Stat(
                    entry.action,
                    entry.count - failures,
                    failures,
                    entry.last_seq,
                    frozenset(history.teachers.get(where, ())),
                )
            )
        return stats

    @staticmethod
    def _best(stats: Iterable[_Stat], options: Collection[str]) -> _Stat | None:
        best: _Stat | None = None
        for stat in stats:
            if stat.action not in options or stat.successes <= 0:
                continue  # failures never make a proposal by themselves
            if best is None or (stat.successes, stat.last_seq) > (best.successes, best.last_seq):
                best = stat
        return best

    @staticmethod
    def _retry(stats: Sequence[_Stat], options: Collection[str]) -> _Stat | None:
        """The failed action to try again where nothing under the key ever succeeded."""
        best: _Stat | None = None
        for stat in stats:
            if stat.action not in options or stat.failures <= 0:
                continue
            if best is None or (stat.failures, stat.last_seq) > (best.failures, best.last_seq):
                best = stat
        return best

    def _proposal(
        self,
        action: str,
        match: str,
        session: str,
        sda: SDA,
        matched: str,
        stats: Sequence[_Stat],
        *,
        matched_session: str = "",
        distance: float | None = None,
        fuzzy_distance: int | None = None,
        candidates: int = 0,
        reason: str = "",
    ) -> Proposal:
        chosen = [s for s in stats if s.action == action]
        successes = sum(s.successes for s in chosen)
        total = sum(s.successes + s.failures for s in stats)
        agreeing: set[str] = set()
        for s in chosen:
            agreeing |= s.teachers
        everyone: set[str] = set()
        for s in stats:
            everyone |= s.teachers
        counts: dict[str, int] = {}
        for s in stats:
            counts[s.action] = counts.get(s.action, 0) + s.successes + s.failures
        value = confidence(
            match,
            successes,
            total,
            coworkers=len(agreeing) if everyone else None,
            coworkers_total=len(everyone) if everyone else None,
            distance=distance if distance is not None else fuzzy_distance,
        )
        evidence = Evidence(
            session,
            sda.key,
            matched,
            match,
            counts,
            fuzzy_distance=fuzzy_distance,
            candidates=candidates,
            matched_session=matched_session or session,
            distance=distance,
            successes=successes,
            failures=sum(s.failures for s in stats),
            coworkers=len(agreeing),
            coworkers_total=len(everyone),
            confidence=value,
            reason=reason,
        )
        return Proposal(action, evidence)

    # -- the policy ------------------------------------------------------------
    def propose(
        self, kb: KnowledgeBase, session: str, sda: SDA, options: Collection[str]
    ) -> Proposal | None:
        self._history.update(kb)
        key = sda.key
        stats = self._stats(kb, session, key)
        best = self._best(stats, options)
        if best is not None:
            return self._proposal(
                best.action,
                "exact",
                session,
                sda,
                key,
                stats,
                reason=f"learned under this SDA: {best.successes} successful execution(s)",
            )
        retry = self._retry(stats, options)
        if retry is not None:
            return self._proposal(
                retry.action,
                "retry",
                session,
                sda,
                key,
                stats,
                reason=(
                    f"{retry.action} failed {retry.failures} time(s) under this SDA and "
                    "nothing else was tried here: try it again? (never approved by itself)"
                ),
            )
        if isinstance(sda, TransitSDA):
            if session in TRANSIT_SESSIONS:
                fuzzy = self._fuzzy(kb, session, sda, options)
                if fuzzy is not None:
                    return fuzzy
                return self._transit_rule(kb, session, sda, options)
            return None
        if sda.layer == "bottom":
            return self._bottom_pattern(kb, session, sda, options) or self._across_layers(
                kb, session, sda, options
            )
        return self._across_layers(kb, session, sda, options) or self._nearest_upper(
            kb, session, sda, options
        )

    # -- tier 2: the paper's fuzzy search ------------------------------------------
    def _fuzzy(
        self, kb: KnowledgeBase, session: str, sda: TransitSDA, options: Collection[str]
    ) -> Proposal | None:
        paper = self._paper._fuzzy(kb, session, sda, options)
        if paper is None:
            return None
        stats = self._stats(kb, session, paper.evidence.matched)
        chosen = [s for s in stats if s.action == paper.action]
        if not chosen or chosen[0].successes <= 0:
            return None
        return self._proposal(
            paper.action,
            "fuzzy",
            session,
            sda,
            paper.evidence.matched,
            stats,
            fuzzy_distance=paper.evidence.fuzzy_distance,
            candidates=paper.evidence.candidates,
            reason=(
                f"Table 6: nearest learned key with the same pending methods "
                f"(Eq. 2 distance {paper.evidence.fuzzy_distance})"
            ),
        )

    # -- tier 3: bottom-layer pattern transfer ----------------------------------------
    def _target_method(self, session: str, sda: CellSDA, options: Collection[str]) -> Method | None:
        operation = _BOTTOM_SESSIONS.get(session)
        if operation is None:
            return None
        cells = sda.as_dict()
        found: list[Method] = []
        for method in self.registry.methods():
            if method.operation != operation or not method.motions:
                continue
            if not all(m in options for m in method.motions):
                continue
            names = {c.name: c for c in method.cells}
            if any(name not in names for name in cells):
                continue
            if any(
                names[name].kind == "motion" and value != names[name].value
                for name, value in cells.items()
            ):
                continue
            found.append(method)
        return found[0] if len(found) == 1 else None

    def _bottom_pattern(
        self, kb: KnowledgeBase, session: str, sda: CellSDA, options: Collection[str]
    ) -> Proposal | None:
        target = self._target_method(session, sda, options)
        if target is None:
            return None
        layout = [(c.name, c.kind) for c in target.cells]
        target_cells = {c.name: c for c in target.cells}
        tool_motions = {m for method in self.registry.methods() for m in method.motions}
        merged: dict[str, _Stat] = {}
        sources: dict[str, int] = {}
        seen: set[tuple[str, str]] = set()
        for source in self.registry.methods():
            if source.name == target.name or [(c.name, c.kind) for c in source.cells] != layout:
                continue
            source_cells = {c.name: c for c in source.cells}
            translated = []
            for name, value in sda.cells:
                if target_cells[name].kind == "motion":
                    value = float(source_cells[name].value)
                translated.append((name, value))
            source_key = CellSDA("bottom", tuple(translated)).key
            where = (source.session, source_key)
            if where in seen or where == (session, sda.key):
                continue
            seen.add(where)
            motion_map = {
                str(source_cells[c.name].primitive): str(target_cells[c.name].primitive)
                for c in source.cells
                if c.kind == "motion"
            }
            for stat in self._stats(kb, source.session, source_key):
                primitive = Action.parse(stat.action).primitive
                if primitive in motion_map:
                    action = motion_map[primitive]
                elif primitive in tool_motions:
                    continue  # another method's tool motion says nothing about this one
                else:
                    action = stat.action
                label = f"{source.session}:{source_key} ({source.name})"
                sources[label] = sources.get(label, 0) + stat.successes
                held = merged.get(action)
                if held is None:
                    merged[action] = _Stat(
                        action, stat.successes, stat.failures, stat.last_seq, stat.teachers
                    )
                else:
                    held.successes += stat.successes
                    held.failures += stat.failures
                    held.last_seq = max(held.last_seq, stat.last_seq)
                    held.teachers = held.teachers | stat.teachers
        stats = list(merged.values())
        best = self._best(stats, options)
        if best is None:
            return None
        main = max(sources, key=lambda label: sources[label]) if sources else ""
        matched_session, _, rest = main.partition(":")
        return self._proposal(
            best.action,
            "generalised",
            session,
            sda,
            rest.split(" (")[0],
            stats,
            matched_session=matched_session,
            reason=(
                f"bottom pattern of {', '.join(sorted(sources))} transferred to "
                f"{target.name} (same cells, its own motion primitive)"
            ),
        )

    # -- tier 4: across layers, on cells that mean the same --------------------------
    def _bottom_meanings(self, session: str, cells: Iterable[str]) -> dict[str, str] | None:
        operation = _BOTTOM_SESSIONS.get(session)
        kinds: dict[str, str] = {}
        for name in cells:
            for method in self.registry.methods():
                if method.operation != operation:
                    continue
                cell = next((c for c in method.cells if c.name == name), None)
                if cell is not None:
                    kinds[name] = _BOTTOM_MEANING[cell.kind]
                    break
            else:
                return None
        return kinds

    def _signature(self, session: str, layer: str, key: str) -> tuple[tuple[str, float], ...]:
        cells = _cells(key)
        if layer == "upper":
            meaning: Mapping[str, str] | None = _UPPER_MEANING
        else:
            meaning = self._bottom_meanings(session, cells)
        if meaning is None or any(name not in meaning for name in cells):
            return ()
        signature = [
            (meaning[name], 1.0 if value > 0 else -1.0)
            for name, value in cells.items()
            if meaning[name] != "at"
        ]
        if layer != "upper":
            # a bottom layer keeps no At cells: withdrawing is what clears them above
            signature = [s for s in signature if s[0] != "at"]
        return tuple(sorted(signature))

    def _across_layers(
        self, kb: KnowledgeBase, session: str, sda: CellSDA, options: Collection[str]
    ) -> Proposal | None:
        mine = self._signature(session, sda.layer, sda.key)
        # only a withdrawal pattern is known to mean the same on both layers
        if mine != (("withdrawn", 1.0),):
            return None
        if sda.layer == "upper":
            sources = [(s, "bottom") for s in _BOTTOM_SESSIONS]
        else:
            sources = [("M", "upper")]
        merged: dict[str, _Stat] = {}
        labels: list[str] = []
        for other, layer in sources:
            for key in self._history.keys.get(other, {}):
                if self._signature(other, layer, key) != mine:
                    continue
                for stat in self._stats(kb, other, key):
                    if Action.parse(stat.action).role is not None:
                        continue
                    labels.append(f"{other}:{key}")
                    held = merged.get(stat.action)
                    if held is None:
                        merged[stat.action] = _Stat(
                            stat.action, stat.successes, stat.failures, stat.last_seq, stat.teachers
                        )
                    else:
                        held.successes += stat.successes
                        held.failures += stat.failures
                        held.last_seq = max(held.last_seq, stat.last_seq)
                        held.teachers = held.teachers | stat.teachers
        stats = list(merged.values())
        best = self._best(stats, options)
        if best is None:
            return None
        labels = sorted(set(labels))
        first_session, _, first_key = labels[0].partition(":")
        return self._proposal(
            best.action,
            "generalised",
            session,
            sda,
            first_key,
            stats,
            matched_session=first_session,
            reason=(
                "only 'withdrawn' is left on this layer, as in "
                f"{', '.join(labels)} on the other layer"
            ),
        )

    # -- tier 5: nearest learned upper SDA -----------------------------------------
    def _nearest_upper(
        self, kb: KnowledgeBase, session: str, sda: CellSDA, options: Collection[str]
    ) -> Proposal | None:
        if sda.layer != "upper":
            return None
        wanted = sda.as_dict()
        best: tuple[float, int, int, str, _Stat, list[_Stat]] | None = None
        candidates = 0
        for key in self._history.keys.get(session, {}):
            if key == sda.key:
                continue
            cells = _cells(key)
            if any(wanted.get(c, 0.0) != cells.get(c, 0.0) for c in POSE_CELLS):
                continue
            names = set(wanted) | set(cells)
            if not names <= POSE_CELLS | OPERATION_CELLS:
                continue
            distance = round(
                sum(abs(wanted.get(c, 0.0) - cells.get(c, 0.0)) for c in OPERATION_CELLS), 6
            )
            if distance > NEAREST_THRESHOLD:
                continue
            stats = self._stats(kb, session, key)
            top = self._best(stats, options)
            if top is None:
                continue
            candidates += 1
            score = (distance, -top.successes, -top.last_seq, key, top, stats)
            if best is None or score[:4] < best[:4]:
                best = score
        if best is None:
            return None
        distance, _, _, key, top, stats = best
        if Action.parse(top.action).primitive == "Withdraw":
            work = self._work_before_leaving(sda, _cells(key), options)
            if work is not None:
                return self._rule(
                    work,
                    "prior",
                    session,
                    sda,
                    top.successes,
                    0,
                    f"nearest learned upper SDA {key} withdrew with nothing pending; here "
                    f"{work[len('start_') :]} is pending: the work is done before the robot "
                    "leaves the workpiece",
                    matched=key,
                    distance=distance,
                    counts={st.action: st.successes + st.failures for st in stats},
                )
        return self._proposal(
            top.action,
            "nearest",
            session,
            sda,
            key,
            stats,
            distance=distance,
            candidates=candidates,
            reason=(
                f"nearest learned upper SDA {key}: same robot and material cells, "
                f"operation cells differ by D = {distance:g} <= {NEAREST_THRESHOLD:g}"
            ),
        )

    @staticmethod
    def _work_before_leaving(
        sda: CellSDA, neighbour: Mapping[str, float], options: Collection[str]
    ) -> str | None:
        """The start of an operation pending here but not in a neighbour that withdrew."""
        wanted = sda.as_dict()
        for info in HIGH_LEVEL_OPERATIONS.values():
            cell = info["cell"]
            pending_here = wanted.get(cell, 0.0) > 0 and neighbour.get(cell, 0.0) == 0
            if pending_here and info["start"] in options:
                return info["start"]
        return None

    # -- tier 6: transit rules ------------------------------------------------------
    def _names(self, session: str, pending: Mapping[int, int]) -> dict[str, int] | None:
        operation = _TRANSIT_OPERATION.get(session)
        if operation is None:
            return None
        names: dict[str, int] = {}
        for method_id, remaining in pending.items():
            try:
                names[self.registry.method_by_id(operation, method_id).name] = remaining
            except LookupError:
                return None
        return names

    def _transit_rule(
        self, kb: KnowledgeBase, session: str, sda: TransitSDA, options: Collection[str]
    ) -> Proposal | None:
        pending = self._names(session, sda.pending)
        if pending is None or len(pending) < 2:
            return None
        order = [o for o in options]
        precedence: dict[tuple[str, str], int] = {}
        most = [0, 0]
        fewest = [0, 0]
        observed = 0
        for other in TRANSIT_SESSIONS:
            for key in self._history.keys.get(other, {}):
                names = self._names(other, parse_transit_key(key))
                if names is None or len(names) < 2:
                    continue
                for stat in self._stats(kb, other, key):
                    method = self.registry.method_for_start(stat.action)
                    if method is None or method.name not in names or stat.successes <= 0:
                        continue
                    observed += stat.successes
                    chosen = names[method.name]
                    rest = [n for m, n in names.items() if m != method.name]
                    for loser in (m for m in names if m != method.name):
                        pair = (method.name, loser)
                        precedence[pair] = precedence.get(pair, 0) + stat.successes
                    if chosen > max(rest):
                        most[0] += stat.successes
                    elif chosen < max(rest):
                        most[1] += stat.successes
                    if chosen < min(rest):
                        fewest[0] += stat.successes
                    elif chosen > min(rest):
                        fewest[1] += stat.successes
        start_of = {m: self.registry.method(m).start_primitive for m in pending}
        for name in pending:
            others = [m for m in pending if m != name]
            if (
                all(precedence.get((name, o), 0) > precedence.get((o, name), 0) for o in others)
                and start_of[name] in options
            ):
                support = min(precedence.get((name, o), 0) for o in others)
                against = sum(precedence.get((o, name), 0) for o in others)
                return self._rule(
                    start_of[name],
                    "rule",
                    session,
                    sda,
                    support,
                    against,
                    f"co-worker's observed order: {name} before "
                    f"{', '.join(others)} ({support} time(s) at least)",
                )
        counts = sorted(pending.values())
        for label, (won, lost), pick in (
            ("most pending first", most, max),
            ("fewest pending first", fewest, min),
        ):
            if won >= MIN_RULE_SUPPORT and lost == 0 and counts[0] != counts[-1]:
                target = pick(pending, key=lambda m: pending[m])
                unique = list(pending.values()).count(pending[target]) == 1
                if unique and start_of[target] in options:
                    return self._rule(
                        start_of[target],
                        "rule",
                        session,
                        sda,
                        won,
                        lost,
                        f"rule '{label}' held in {won} of {won + lost} observed choices",
                    )
        if order and observed == 0:
            return self._rule(
                order[0],
                "prior",
                session,
                sda,
                1,
                0,
                "no transit choice observed yet: the first pending method in the BIM's order",
            )
        return None

    def _rule(
        self,
        action: str,
        match: str,
        session: str,
        sda: SDA,
        support: int,
        against: int,
        reason: str,
        *,
        matched: str = "",
        distance: float | None = None,
        counts: Mapping[str, int] | None = None,
    ) -> Proposal:
        value = confidence(match, support, support + against, distance=distance)
        evidence = Evidence(
            session,
            sda.key,
            matched or match,
            match,
            dict(counts) if counts is not None else {action: support},
            matched_session=session,
            distance=distance,
            successes=None if match == "prior" else support,
            failures=0,
            coworkers=None,
            coworkers_total=None,
            confidence=value,
            reason=reason,
        )
        return Proposal(action, evidence)


def proposal_policy(
    name: str, registry: Registry | None = None
) -> PaperProposalPolicy | ImprovedProposalPolicy:
    """The policy of ``--learning NAME``."""
    if name == "paper":
        return PaperProposalPolicy()
    if name == "improved":
        return ImprovedProposalPolicy(registry)
    from apprentice.errors import UnknownNameError

    raise UnknownNameError("learning mode", name, ("paper", "improved"))


LEARNING_MODES: tuple[str, ...] = ("paper", "improved")
