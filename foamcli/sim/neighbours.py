"""Which pairs of bubbles overlap: a Verlet neighbour list (model.md §2).

Pairs are found on a grid of cells (grid.py) and kept as candidates within
r_i + r_j + skin, as molecular-dynamics codes do: a bubble's pairs are listed again once
it has moved a third of the skin (candidates). The overlapping pairs are exact at every call, and
cheap while a foam rests (overlapping).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .grid import overlap_pass, pairs_within, relisted, search_shares

SKIN = 0.3                   # Verlet skin, in units of the largest radius
RELIST_FRACTION = 0.1        # more bubbles than this share moving a third of it: a new list
OVERLAP_MARGIN = 0.05        # x min radius: pairs this near touching are re-checked every step
FEW_CHANGES = 64             # pairs that came or went in a call, moved in place up to this many


@dataclass
class _OverlapPass:
    """The last full pass over the candidates (NeighbourList.overlapping)."""
    candidates: tuple            # the candidate arrays it was made for
    p: np.ndarray                # positions it was made at
    r: np.ndarray                # radii it was made with
    keep: np.ndarray             # (c,) bool: overlapping now
    near: np.ndarray             # candidates within the margin of touching, nearest first
    slack: np.ndarray            # their |gap| then
    was: np.ndarray              # ... and whether they overlapped then
    pairs: tuple                 # the overlapping pairs (i, j)
    drift2: float = 0.0          # the farthest squared drift of any call since


class NeighbourList:
    """The overlapping pairs of one model's bubbles, kept across steps; counts its work.

    Radii may change from call to call (sphere radii that keep each bubble's air): a
    bubble's drift is how far it moved plus how much its radius grew, since a reference."""

    def __init__(self, radii: np.ndarray):
        self.r = np.asarray(radii, dtype=float)
        self.skin = SKIN * float(self.r.max()) if len(self.r) else 0.0
        self._list_p = None          # each bubble's position when its pairs were last listed
        self._list_r = None          # ... and its radius
        self._list_alive = None
        self._cand = (np.zeros(0, int), np.zeros(0, int))
        self._overlap = None         # the last full overlap pass (see overlapping)
        self._shares = None          # the last whole list's pairs by share of its search
        self.list_builds = 0         # whole lists made
        self.relists = 0             # lists with some bubbles' pairs made again
        self.last_change = None      # the pairs (i, j) that came or went in the last
                                     # overlapping call (None: not known, a full pass)

    def candidates(self, p: np.ndarray, alive: np.ndarray, radii: np.ndarray | None = None):
        """Candidate pairs (i < j) of alive bubbles within r_i + r_j + skin, sorted.

        Each bubble has its own reference, its position and radius when its pairs were
        last listed. A bubble that has drifted a third of the skin from it has its pairs
        listed again (all of them, from a fresh tree); once a pair is listed, the end
        listed later has drifted less than skin/3 since, the other less than 2 skin/3
        (skin/3 before, skin/3 after), so no pair left out can overlap yet. So a few fast
        bubbles in a large foam cost their own pairs, not a new list; where many move, or
        bubbles spawn, the whole list is made again."""
        r = self.r if radii is None else np.asarray(radii, dtype=float)
        if self._list_p is None or not np.array_equal(alive, self._list_alive):
            fast = None
        else:
            drift2 = _drift2(p, self._list_p, r, self._list_r, grown_only=True)
            fast = np.flatnonzero(alive & (drift2 > (self.skin / 3.0) ** 2))
            if len(fast) == 0:
                return self._cand
            if len(fast) > RELIST_FRACTION * np.count_nonzero(alive):
                fast = None
        if fast is None:
            self._cand = self._overlap = None          # the old lists can go first
            found = search_shares(p, r, self.skin, alive, expect=self._shares)
            self._cand, self._shares = found.pairs, found.shares
            self._list_p, self._list_r, self._list_alive = p.copy(), r.copy(), alive.copy()
            self.list_builds += 1
        else:
            self._cand = self._relist(p, r, alive, fast)
            self._list_p[fast], self._list_r[fast] = p[fast], r[fast]
            self.relists += 1
        return self._cand

    def _relist(self, p, r, alive, fast):
        """The candidate pairs with the pairs of bubbles ``fast`` listed again at p
        (grid.relisted: merged in one pass, by rows)."""
        n = len(r)
        a, b = pairs_within(p, r, self.skin, alive, rows=fast)
        is_fast = np.zeros(n, bool)
        is_fast[fast] = True
        i, j = self._cand
        return relisted(n, i, j, is_fast, a, b)

    def overlapping(self, p: np.ndarray, alive: np.ndarray, radii: np.ndarray | None = None):
        """Pairs (i < j) of alive bubbles with |p_j - p_i| < r_i + r_j, sorted.

        Exact every call, but cheap while a foam rests: after a full pass, only candidates
        within OVERLAP_MARGIN of touching can change until some bubble has drifted half of
        it, and of those only the ones whose gap was under twice the farthest drift since
        (of any call since: a pair that came or went, its bubble then back nearer the
        pass, is checked again).
        The pairs that came or went since the last call are left in ``last_change``.
        """
        r = self.r if radii is None else np.asarray(radii, dtype=float)
        i, j = self.candidates(p, alive, r)
        margin = OVERLAP_MARGIN * float(r.min()) if len(r) else 0.0
        ov = self._overlap
        each2 = (_drift2(p, ov.p, r, ov.r) if ov is not None and ov.candidates is self._cand
                 else None)
        drift2 = np.max(each2, initial=0.0) if each2 is not None else np.inf
        if drift2 > (0.5 * margin) ** 2:
            self._overlap = ov = None                  # the old pass can go first
            keep, ki, kj, near, slack = overlap_pass(p, r, i, j, margin)
            order = np.argsort(slack)                            # nearest to touching first
            near = near[order]
            self._overlap = _OverlapPass(self._cand, p.copy(), r.copy(), keep, near,
                                         slack[order], keep[near], (ki, kj))
            self.last_change = None
            return self._overlap.pairs
        # a gap changes by at most the two ends' drifts: within twice the farthest, the
        # pairs whose own two reach their slack are measured, the others are as they were
        ov.drift2 = max(ov.drift2, drift2)
        k = int(np.searchsorted(ov.slack, 2.0 * np.sqrt(ov.drift2), side="right"))
        near = ov.near[:k]
        drift = np.sqrt(each2)
        a, b = i.take(near), j.take(near)
        reach = ov.slack[:k] <= drift.take(a) + drift.take(b)
        now = ov.was[:k].copy()
        a, b = a[reach], b[reach]
        now[reach] = np.sum((p[b] - p[a]) ** 2, axis=1) < (r[a] + r[b]) ** 2
        changed = now != ov.keep[near]
        flipped = near[changed]
        if len(flipped):
            ov.keep[near] = now
            if len(flipped) <= FEW_CHANGES:
                ov.pairs = _changed_pairs(ov.pairs, i[flipped], j[flipped], now[changed])
            else:
                ov.pairs = (i[ov.keep], j[ov.keep])
        self.last_change = (i[flipped], j[flipped])
        return ov.pairs


def _changed_pairs(pairs, ci, cj, came):
    """The sorted pairs (i, j) with the pairs (ci, cj) that ``came`` put in and the
    others taken out, each found by binary search and the arrays copied once, in pieces
    (a mask of every candidate took ~70 ms at 100,000 bubbles; np.insert and np.delete
    mask too)."""
    i, j = pairs
    lo, hi = np.searchsorted(i, ci, "left"), np.searchsorted(i, ci, "right")
    at = [int(a + np.searchsorted(j[a:b], c)) for a, b, c in zip(lo, hi, cj)]
    # by place in the old arrays; a pair put in before the one taken out at its place
    events = sorted((x, not c, a, b) for x, c, a, b in zip(at, came, ci, cj))
    out = []
    for old in (i, j):
        pieces, start = [], 0
        for x, gone, a, b in events:
            pieces.append(old[start:x])
            if gone:
                start = x + 1
            else:
                pieces.append(np.array([a if old is i else b], old.dtype))
                start = x
        pieces.append(old[start:])
        out.append(np.concatenate(pieces))
    return out[0], out[1]


def _drift2(p, p_ref, r, r_ref, grown_only: bool = False) -> np.ndarray:
    """Each bubble's squared drift from its reference: how far it moved plus how much its
    radius changed (grew, with ``grown_only``), (n,)."""
    moved2 = np.sum((p - p_ref) ** 2, axis=1)
    change = r - r_ref
    if grown_only:
        change = np.maximum(change, 0.0)
    if not change.any():                  # radii that stay: the move alone
        return moved2
    return (np.sqrt(moved2) + np.abs(change)) ** 2


def _squared_distances(p, i, j):
    """|p_j - p_i|², (m,), one coordinate at a time (no (m, 3) temporaries, which cost
    more than the arithmetic for the millions of candidate pairs of a large foam)."""
    d2 = np.zeros(len(i))
    for c in range(p.shape[1]):
        x = np.ascontiguousarray(p[:, c])
        d = x.take(j)
        d -= x.take(i)
        d *= d
        d2 += d
    return d2
