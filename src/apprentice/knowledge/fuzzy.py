"""An index for Table 6's fuzzy search: Eq. 2 nearest neighbours per pending-method set.

Transit keys with the same set of pending methods are points of an integer lattice
(the remaining counts in method-id order), and Eq. 2's D is their L1 distance. One
:class:`FuzzyGroup` holds the points of one (session, method set):

1. **Lattice probe.** Points are also kept in a dict, so the L1 spheres of radius
   0, 1, 2, ... around the query are probed directly while that stays cheap (the
   realistic case: learned keys lie densely around the new one, so D is 0 or 1).
   The first radius with a point gives every candidate at the least D.
2. **KD-tree** (SciPy's ``cKDTree``, L1 metric) over the bulk of the points, plus
   a NumPy scan of the few points added since the tree was built: the k nearest,
   and a ball query at the least D when ties might reach beyond k.

Ties in D go to the higher count, then the more recent, then the smaller key (the
README's rule). Each point carries its best action over *all* actions of the key;
that is Table 6's candidate whenever every action of the group is a valid option
(always so for the start_<method> choices of a transit layer). When some action is
not an option :meth:`FuzzyGroup.nearest` returns ``NOT_INDEXED`` and the store
walks the candidates instead (correct, slower).
"""

from __future__ import annotations

import itertools
from collections.abc import Collection, Sequence
from functools import lru_cache
from typing import Any, Final

import numpy as np

from apprentice.knowledge.base import Entry

#: Lattice points probed before the tree is asked (a dict lookup costs about 0.2 µs).
PROBE_BUDGET: Final = 48
#: Groups smaller than this are scanned with NumPy instead of a tree.
TREE_MIN: Final = 384
#: Neighbours asked of the tree at once; more only when ties reach beyond them.
K_NEAREST: Final = 8

NOT_INDEXED: Final = "not-indexed"


@lru_cache(maxsize=256)
def sphere(dims: int, radius: int) -> tuple[tuple[int, ...], ...]:
    """Integer offsets at L1 distance exactly ``radius`` from the origin, in ``dims`` dims."""
    if dims == 1:
        return ((0,),) if radius == 0 else ((radius,), (-radius,))
    out: list[tuple[int, ...]] = []
    for first in range(-radius, radius + 1):
        rest = radius - abs(first)
        for tail in sphere(dims - 1, rest):
            out.append((first, *tail))
    return tuple(out)


def _probe_radii(dims: int) -> int:
    """The largest radius whose spheres 0..r together stay within the probe budget."""
    total = 0
    for radius in itertools.count():
        total += len(sphere(dims, radius))
        if total > PROBE_BUDGET:
            return radius - 1
    raise AssertionError("unreachable")  # pragma: no cover


def _best_entry(entries: Sequence[Entry]) -> Entry:
    best = entries[0]
    for entry in entries[1:]:
        if entry.count > best.count or (
            entry.count == best.count and entry.last_seq > best.last_seq
        ):
            best = entry
    return best


class FuzzyGroup:
    """The learned keys of one (session, pending-method set) as lattice points."""

    __slots__ = (
        "_actions",
        "_alive",
        "_at",
        "_coords",
        "_counts",
        "_dead",
        "_key_actions",
        "_keys",
        "_misses",
        "_n",
        "_probe_radius",
        "_row",
        "_seqs",
        "_top",
        "_tree",
        "_tree_n",
        "dims",
    )

    def __init__(self, dims: int) -> None:
        self.dims = dims
        self._row: dict[str, int] = {}
        self._keys: list[str] = []
        self._top: list[Entry | None] = []
        self._at: dict[tuple[int, ...], list[int]] = {}
        #: action -> how many live keys have it (Table 6 is indexed when all are options)
        self._actions: dict[str, int] = {}
        self._key_actions: list[tuple[str, ...]] = []
        capacity = 16
        self._coords = np.zeros((capacity, dims), dtype=np.int64)
        self._counts = np.zeros(capacity, dtype=np.int64)
        self._seqs = np.zeros(capacity, dtype=np.int64)
        self._alive = np.zeros(capacity, dtype=bool)
        self._n = 0
        self._dead = 0
        self._tree: Any = None
        self._tree_n = 0
        self._probe_radius = _probe_radii(dims)
        self._misses = 0

    def __len__(self) -> int:
        return len(self._row)

    # -- updates ------------------------------------------------------------
    def update(self, key: str, numbers: Sequence[int], entries: Sequence[Entry]) -> None:
        """Set a key's entries (all its actions); none removes the key."""
        row = self._row.get(key)
        if row is not None:
            for action in self._key_actions[row]:
                left = self._actions[action] - 1
                if left:
                    self._actions[action] = left
                else:
                    del self._actions[action]
        if not entries:
            if row is not None:
                self._remove(key, row)
            return
        if row is None:
            row = self._append(key, numbers)
        top = _best_entry(entries)
        self._top[row] = top
        self._counts[row] = top.count
        self._seqs[row] = top.last_seq
        actions = tuple(e.action for e in entries)
        self._key_actions[row] = actions
        for action in actions:
            self._actions[action] = self._actions.get(action, 0) + 1

    def _append(self, key: str, numbers: Sequence[int]) -> int:
        if len(numbers) != self.dims:
            raise ValueError(f"key {key!r} has {len(numbers)} pending methods, not {self.dims}")
        row = self._n
        if row == len(self._alive):
            grow = 2 * row
            self._coords = np.resize(self._coords, (grow, self.dims))
            self._counts = np.resize(self._counts, grow)
            self._seqs = np.resize(self._seqs, grow)
            alive = np.zeros(grow, dtype=bool)
            alive[:row] = self._alive
            self._alive = alive
        self._coords[row] = numbers
        self._alive[row] = True
        self._n += 1
        self._row[key] = row
        self._keys.append(key)
        self._top.append(None)
        self._key_actions.append(())
        self._at.setdefault(tuple(numbers), []).append(row)
        return row

    def _remove(self, key: str, row: int) -> None:
        del self._row[key]
        self._alive[row] = False
        self._top[row] = None
        self._key_actions[row] = ()
        point = tuple(int(v) for v in self._coords[row])
        rows = self._at[point]
        rows.remove(row)
        if not rows:
            del self._at[point]
        self._dead += 1

    # -- queries ------------------------------------------------------------
    def nearest(
        self, wanted: Sequence[int], exclude: str, options: Collection[str]
    ) -> tuple[str, Entry, int, int] | str | None:
        """(key, best entry, D, candidates), None if no candidate, or NOT_INDEXED."""
        for action in self._actions:
            if action not in options:
                return NOT_INDEXED
        candidates = len(self._row) - (1 if exclude in self._row else 0)
        if candidates <= 0:
            return None
        if len(wanted) != self.dims:
            return NOT_INDEXED
        # Probe the lattice only while it pays: after a run of misses (sparse keys), only
        # radius 0 until a tree answer shows a probe would have found it.
        found = self._probe(wanted, exclude, 0 if self._misses >= 8 else self._probe_radius)
        if found is None:
            found = self._search(wanted, exclude)
            if found is not None:
                self._misses = 0 if found[0] <= self._probe_radius else self._misses + 1
        if found is None:  # pragma: no cover - candidates > 0 guarantees a point
            return None
        distance, rows = found
        row = self._tie_break(rows)
        top = self._top[row]
        assert top is not None
        return self._keys[row], top, distance, candidates

    def _probe(
        self, wanted: Sequence[int], exclude: str, radii: int
    ) -> tuple[int, list[int]] | None:
        at = self._at
        keys = self._keys
        if radii == 0:  # sparse keys: one lookup, no offset arithmetic
            here = at.get(tuple(wanted))
            found = [r for r in here if keys[r] != exclude] if here else []
            return (0, found) if found else None
        for radius in range(radii + 1):
            hits: list[int] = []
            for offset in sphere(self.dims, radius):
                rows = at.get(tuple(a + b for a, b in zip(wanted, offset, strict=True)))
                if rows:
                    hits.extend(r for r in rows if keys[r] != exclude)
            if hits:
                return radius, hits
        return None

    def _scan(
        self, start: int, stop: int, query: np.ndarray[Any, Any], exclude: str
    ) -> tuple[int, list[int]] | None:
        """NumPy Eq. 2 over rows [start, stop): the least D and its rows."""
        if stop <= start:
            return None
        d = np.abs(self._coords[start:stop] - query).sum(axis=1)
        d[~self._alive[start:stop]] = np.iinfo(np.int64).max
        excluded = self._row.get(exclude)
        if excluded is not None and start <= excluded < stop:
            d[excluded - start] = np.iinfo(np.int64).max
        least = int(d.min())
        if least == np.iinfo(np.int64).max:
            return None
        rows = (np.flatnonzero(d == least) + start).tolist()
        return least, rows

    def _search(self, wanted: Sequence[int], exclude: str) -> tuple[int, list[int]] | None:
        n = self._n
        if n < TREE_MIN:
            return self._scan(0, n, np.asarray(wanted, dtype=np.int64), exclude)
        if (
            self._tree is None
            or n - self._tree_n > max(256, self._tree_n // 4)
            or (self._dead > n // 4)
        ):
            self._rebuild()
            n = self._n
        best = self._tree_search(wanted, exclude)
        if self._tree_n == n:
            return best
        delta = self._scan(self._tree_n, n, np.asarray(wanted, dtype=np.int64), exclude)
        if best is None:
            return delta
        if delta is None or best[0] < delta[0]:
            return best
        if delta[0] < best[0]:
            return delta
        return best[0], best[1] + delta[1]

    def _rebuild(self) -> None:
        if self._dead:
            self._compact()
        try:
            from scipy.spatial import cKDTree
        except ImportError:  # pragma: no cover - scipy is a dependency
            self._tree, self._tree_n = None, 0
            return
        self._tree = cKDTree(self._coords[: self._n])
        self._tree_n = self._n

    def _compact(self) -> None:
        """Drop removed keys from the arrays (rows are renumbered)."""
        live = [r for r in range(self._n) if self._alive[r]]
        keys = [self._keys[r] for r in live]
        tops = [self._top[r] for r in live]
        acts = [self._key_actions[r] for r in live]
        self._coords[: len(live)] = self._coords[live]
        self._counts[: len(live)] = self._counts[live]
        self._seqs[: len(live)] = self._seqs[live]
        self._alive[:] = False
        self._alive[: len(live)] = True
        self._n = len(live)
        self._keys, self._top, self._key_actions = keys, tops, acts
        self._row = {k: i for i, k in enumerate(keys)}
        self._at = {}
        for i in range(self._n):
            self._at.setdefault(tuple(int(v) for v in self._coords[i]), []).append(i)
        self._dead = 0

    def _tree_search(
        self, query: np.ndarray[Any, Any] | Sequence[int], exclude: str
    ) -> tuple[int, list[int]] | None:
        tree = self._tree
        if tree is None:
            return self._scan(0, self._tree_n, np.asarray(query, dtype=np.int64), exclude)
        k = min(K_NEAREST, self._tree_n)
        # A float64 query is what the tree computes in: no conversion inside.
        point = np.asarray(query, dtype=np.float64)
        found_d, found_r = tree.query(point, k=k, p=1)
        # k is small: plain Python over the k answers beats NumPy's per-call overhead.
        # The distances are sums of integers, exact in float64: compared as they are.
        if k == 1:
            distances, rows = [float(found_d)], [int(found_r)]
        else:
            distances, rows = found_d.tolist(), found_r.tolist()
        excluded = self._row.get(exclude)
        if self._dead or (excluded is not None and excluded in rows):
            # Drop removed keys and the excluded one. Anything beyond the k answers is
            # at least as far as the last of them, so the least valid D found is global.
            top = self._top
            kept = [(d, r) for d, r in zip(distances, rows, strict=True) if top[r] is not None]
            kept = [(d, r) for d, r in kept if r != excluded]
            if not kept:
                return self._scan(0, self._tree_n, np.asarray(query, dtype=np.int64), exclude)
            distances = [d for d, _ in kept]
            rows = [r for _, r in kept]
        least = distances[0]  # the tree answers nearest first
        if len(distances) > 1 and distances[1] > least:
            return round(least), rows[:1]  # the common case: one nearest key, no tie
        if k < self._tree_n and distances[-1] <= least:
            # Ties at the least D may reach past the k nearest: take them all.
            q = np.asarray(query, dtype=np.int64)
            ball = np.asarray(tree.query_ball_point(q, r=least + 0.5, p=1), dtype=np.int64)
            d = np.abs(self._coords[ball] - q).sum(axis=1)
            mask = self._alive[ball] & (d == least)
            if excluded is not None:
                mask &= ball != excluded
            return round(least), ball[mask].tolist()
        return round(least), [r for d, r in zip(distances, rows, strict=True) if d == least]

    def _tie_break(self, rows: list[int]) -> int:
        """Higher count, then more recent, then the smaller key."""
        if len(rows) == 1:
            return rows[0]
        if len(rows) > 16:
            picked = np.asarray(rows, dtype=np.int64)
            counts = self._counts[picked]
            picked = picked[counts == counts.max()]
            seqs = self._seqs[picked]
            picked = picked[seqs == seqs.max()]
            rows = picked.tolist()
            if len(rows) == 1:
                return int(rows[0])
        top = self._top
        keys = self._keys
        best = rows[0]
        best_top = top[best]
        assert best_top is not None
        for row in rows[1:]:
            t = top[row]
            assert t is not None
            if (
                t.count > best_top.count
                or (t.count == best_top.count and t.last_seq > best_top.last_seq)
                or (
                    t.count == best_top.count
                    and t.last_seq == best_top.last_seq
                    and keys[row] < keys[best]
                )
            ):
                best, best_top = row, t
        return best


def group_keys(group: FuzzyGroup) -> list[str]:
    """The live keys of a group, in insertion order."""
    return list(group._row)
