"""Which bubbles are joined by springs (model.md §2 and §7).

``overlap``: every overlapping pair, the thesis's rule. ``walls`` (default): only the
pairs that share a visible wall of the foam — adjacent cells of the power diagram
restricted to the union of the spheres — and any overlapping pair squeezed well below
its rest length, so that a bubble whose walls are all cut away is pushed back out
(_SpringSet). A wall is visible when some part of its disk
(the circle where the two spheres cross) is not cut away by the walls of a third
bubble; this is decided exactly, as the feasibility of a disk intersected with
half-planes, so it looks at the whole disk, not at one point of it.

A spring that switches on and off with its wall has no equilibrium at the switch (a
compressed pair pushes itself apart until its face vanishes, then drifts back: it
flickered every step and a random foam never settled). So each spring is weighted by
its face: the exact area of the face (face_shares), ramped smoothly to full strength
at FACE_RAMP x π r_min², which nearly every real face exceeds (face_weights).

Pairs are found with a cKDTree and kept in a Verlet neighbour list (candidate pairs
within r_i + r_j + skin), as molecular-dynamics codes do: a bubble's pairs are listed
again once it has moved a third of the skin (candidates). The bubbles that can cut a pair's wall come from the
regular triangulation (the power diagram's dual), kept across steps by flips
(triangulation.py); walls are decided again only around bubbles that moved (springs).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..walls import plane_basis, wall_planes
from .parallel import in_parts
from .triangulation import RegularTriangulation

SKIN = 0.3                   # Verlet skin, in units of the largest radius
RELIST_FRACTION = 0.1        # more bubbles than this share moving a third of it: a new list
VISIBILITY_SLACK = 1e-6      # a wall is visible while cut away by less than this x (r_i + r_j)
REUSE_DISTANCE = 1e-4        # visibility is re-decided once a bubble moved this x min radius
_CHUNK = 4096                # pairs per vectorised visibility batch
VISIBILITY_PARALLEL_MIN = 2000   # walls decided in one part per core from this many on
POWER_MIN_BUBBLES = 64       # below this, third bubbles come from the overlap graph
POWER_MIN_FRACTION = 0.01    # one-off calls: triangulate when deciding this share of pairs or more
FACE_RAMP = 0.02             # a spring's weight ramps up while its face grows to this x π r_min²
OVERLAP_MARGIN = 0.05        # x min radius: pairs this near touching are re-checked every step
SQUEEZE = 0.2                # any overlap pushes in full once squeezed this x L below its rest length
AREA_CERTAIN = 0.05          # faces are measured exactly below this x π r_min² (> FACE_RAMP)


class ContactFinder:
    """Finds the spring pairs of one model at each step; counts its work."""

    def __init__(self, radii: np.ndarray, rule: str = "walls"):
        if rule not in ("walls", "overlap"):
            raise ValueError(f"unknown contact rule {rule!r}")
        self.r = np.asarray(radii, dtype=float)
        self.rule = rule
        self.skin = SKIN * float(self.r.max()) if len(self.r) else 0.0
        self._list_p = None
        self._list_alive = None
        self._cand = (np.zeros(0, int), np.zeros(0, int))
        self._overlap = None
        self._vis_p = None
        self._vis_pairs = None
        self._weights = None
        self._vis_source = None
        self._springs_of = None
        self._triangulation = None
        self._ring_sig = None
        self._ring_hash = None
        self._triples_of = None      # (rings, pair keys, their triples, their signatures)
        self.list_builds = 0         # whole lists made
        self.relists = 0             # lists with some bubbles' pairs made again
        self.visibility_evaluations = 0

    def candidates(self, p: np.ndarray, alive: np.ndarray):
        """Candidate pairs (i < j) of alive bubbles within r_i + r_j + skin, sorted.

        Each bubble has its own reference, its position when its pairs were last listed.
        A bubble that has moved a third of the skin from it has its pairs listed again
        (all of them, from a fresh tree); once a pair is listed, the end listed later has
        moved less than skin/3 since, the other less than 2 skin/3 (skin/3 before, skin/3
        after), so no pair left out can overlap yet. So a few fast bubbles in a large foam
        cost their own pairs, not a new list (1.1 s at 100,000 bubbles); where many move,
        or bubbles spawn, the whole list is made again."""
        if self._list_p is None or not np.array_equal(alive, self._list_alive):
            fast = None
        else:
            moved2 = np.sum((p - self._list_p) ** 2, axis=1)
            fast = np.flatnonzero(alive & (moved2 > (self.skin / 3.0) ** 2))
            if len(fast) == 0:
                return self._cand
            if len(fast) > RELIST_FRACTION * np.count_nonzero(alive):
                fast = None
        idx = np.flatnonzero(alive)
        reach = 2.0 * float(self.r[idx].max()) + self.skin if len(idx) else 0.0
        if fast is None:
            if len(idx) < 2:
                pairs = np.zeros((0, 2), int)
            else:
                pairs = idx[cKDTree(p[idx]).query_pairs(reach, output_type="ndarray")]
            self._cand = _within_reach(p, self.r, pairs[:, 0], pairs[:, 1], self.skin)
            self._list_p, self._list_alive = p.copy(), alive.copy()
            self.list_builds += 1
        else:
            self._cand = self._relist(p, idx, fast, reach)
            self._list_p[fast] = p[fast]
            self.relists += 1
        return self._cand

    def _relist(self, p, idx, fast, reach):
        """The candidate pairs with the pairs of bubbles ``fast`` listed again at p."""
        n = len(self.r)
        near = cKDTree(p[fast]).sparse_distance_matrix(cKDTree(p[idx]), reach, output_type="ndarray")
        a, b = fast[near["i"]], idx[near["j"]]
        a, b = np.minimum(a, b), np.maximum(a, b)
        keep = a != b
        i, j = _within_reach(p, self.r, a[keep], b[keep], self.skin)
        fresh = np.unique(i * n + j)                    # a pair of two fast bubbles comes twice
        i, j = self._cand
        is_fast = np.zeros(n, bool)
        is_fast[fast] = True
        old = (i * n + j)[~(is_fast[i] | is_fast[j])]
        key = np.concatenate([old, fresh])
        key.sort(kind="stable")
        return key // n, key % n

    def overlapping(self, p: np.ndarray, alive: np.ndarray):
        """Pairs (i < j) of alive bubbles with |p_j - p_i| < r_i + r_j, sorted.

        Exact every call, but cheap while a foam rests: after a full pass, only candidates
        within OVERLAP_MARGIN of touching can change until some bubble has moved half of
        it, and of those only the ones whose gap was under twice the farthest move since.
        """
        i, j = self.candidates(p, alive)
        margin = OVERLAP_MARGIN * float(self.r.min()) if len(self.r) else 0.0
        ov = self._overlap
        moved2 = (np.max(np.sum((p - ov["p"]) ** 2, axis=1), initial=0.0)
                  if ov is not None and ov["list"] is self._cand else np.inf)
        if moved2 > (0.5 * margin) ** 2:
            touch = self.r[i] + self.r[j]
            gap = np.sqrt(_squared_distances(p, i, j)) - touch
            keep = gap < 0.0
            near = np.flatnonzero(np.abs(gap) < margin)
            near = near[np.argsort(np.abs(gap[near]))]           # nearest to touching first
            self._overlap = ov = {"list": self._cand, "p": p.copy(), "keep": keep,
                                  "near": near, "slack": np.abs(gap[near]),
                                  "touch2": touch[near] ** 2, "pairs": (i[keep], j[keep])}
            return ov["pairs"]
        # a gap changes by at most the two ends' moves
        k = int(np.searchsorted(ov["slack"], 2.0 * np.sqrt(moved2), side="right"))
        near = ov["near"][:k]
        now = np.sum((p[j[near]] - p[i[near]]) ** 2, axis=1) < ov["touch2"][:k]
        if not np.array_equal(now, ov["keep"][near]):
            ov["keep"][near] = now
            ov["pairs"] = (i[ov["keep"]], j[ov["keep"]])
        return ov["pairs"]

    def find(self, p: np.ndarray, alive: np.ndarray):
        """The spring pairs (i, j), i < j, under this finder's rule (weights > 0)."""
        i, j, _ = self.springs(p, alive)
        return i, j

    def springs(self, p: np.ndarray, alive: np.ndarray):
        """The spring pairs (i, j), i < j, and their weights (m,) in (0, 1] (face_weights).

        Walls rule, incrementally. Walls are decided on reference positions: each bubble's
        position when it was last looked at, renewed once it has moved more than
        REUSE_DISTANCE x min radius from it. A pair is decided again when one of its
        bubbles is renewed: i, j and those that could cut its wall (in a foam of many
        bubbles the ring of its edge in the regular triangulation of the reference
        positions, kept across steps, see triangulation.py, and so also when that ring
        changes; in a small one every bubble overlapping both). So every weight is exact
        for positions within that distance of the present ones, and a bubble that does
        not move that far costs nothing.
        """
        pairs = self.overlapping(p, alive)
        i, j = pairs
        if self.rule == "overlap" or len(i) == 0:
            return i, j, np.ones(len(i))
        n = len(self.r)
        # overlapping() hands back the very same arrays while the overlaps are unchanged
        key = self._vis_pairs if pairs is self._vis_source else i * n + j
        self._vis_source = pairs
        need = None                                     # the pairs decided again, if any
        if self._vis_pairs is None:
            self._vis_p = p.copy()
            triples, self._ring_sig = self._triples(p, alive, i, j, None, key)
            weight = _face_weights_in_parts(p, self.r, i, j, np.arange(len(i)), None, triples, "auto")
            self.visibility_evaluations += 1
        else:
            tau = REUSE_DISTANCE * float(self.r.min())
            dirty = np.sum((p - self._vis_p) ** 2, axis=1) > tau * tau
            old_key, old_weight, sig = self._vis_pairs, self._weights, self._ring_sig
            if key is old_key or np.array_equal(key, old_key):
                weight, new = old_weight, np.zeros(len(key), bool)
            else:
                at = np.minimum(np.searchsorted(old_key, key), len(old_key) - 1)
                found = old_key[at] == key if len(old_key) else np.zeros(len(key), bool)
                weight = np.where(found, old_weight[at] if len(old_key) else 0.0, 1.0)
                sig = np.where(found[:, None], sig[at] if len(old_key) else np.nan, np.nan)
                new = ~found
                # both sorted: the old pairs not found among the new ones
                back = np.minimum(np.searchsorted(key, old_key), len(key) - 1)
                gone = old_key[key[back] != old_key] if len(key) else old_key
                for ends in (i[new], j[new], gone // n, gone % n):
                    dirty[ends] = True
            if dirty.any():
                self._vis_p[dirty] = p[dirty]
                ref = self._vis_p
                adj = None
                triples, now = self._triples(ref, alive, i, j, np.flatnonzero(dirty), key)
                if triples is None:
                    adj = _adjacency(i, j, n)
                    near_dirty = adj @ dirty.astype(np.int8) > 0
                    need = dirty[i] | dirty[j] | (near_dirty[i] & near_dirty[j]) | new
                else:
                    q, k, adjacent = triples
                    moved = dirty[i] | dirty[j]
                    cut_moved = np.zeros(len(i), bool)
                    cut_moved[q[dirty[k]]] = True               # 10 -> 3 ms at 100k (a bincount)
                    # a pair that is no edge has no face (weight 0) while its ring stays empty
                    need = new | (adjacent & (moved | cut_moved))
                    if now is not sig:                  # the rings or the pairs changed
                        need |= np.any(now != sig, axis=1)
                    sig = now
                need = np.flatnonzero(need)
                if len(need):
                    weight = weight.copy()
                    weight[need] = _face_weights_in_parts(ref, self.r, i, j, need, adj, triples,
                                                          "overlap" if triples is None else "auto")
                    self.visibility_evaluations += 1
            self._ring_sig = sig
        if self._springs_of is None or key is not self._vis_pairs:
            self._springs_of = _SpringSet(self.r, i, j, weight)
        elif weight is not self._weights:               # the same pairs, some weights new
            self._springs_of = self._springs_of.with_faces(weight, need)
        self._vis_pairs, self._weights = key, weight
        return self._springs_of.at(p)

    def _triples(self, ref, alive, i, j, moved, key):
        """(power_triples for all the pairs at the reference positions, their rings'
        signatures (m, 3)) from the triangulation kept across steps (``moved``: the
        bubbles renewed since it was last made regular, None: any); (None, NaN rows) for
        a small foam (POWER_MIN_BUBBLES) or where there is no triangulation. Both are kept
        while neither the rings nor the pairs change.

        A signature is the ring's count and two sums of random integers below 2^20 per
        bubble: exact in floats, whatever the order, so equal rings give equal rows."""
        if len(self.r) >= POWER_MIN_BUBBLES:
            if self._triangulation is None:
                self._triangulation = RegularTriangulation(self.r)
            if self._triangulation.update(ref, np.flatnonzero(alive), moved):
                rings = self._triangulation.rings()
                cached = self._triples_of
                if (cached is None or cached[0] is not rings
                        or not (cached[1] is key or np.array_equal(cached[1], key))):
                    triples = power_triples(ref, self.r, i, j, rings=rings)
                    self._triples_of = cached = (rings, key, triples, self._signature(triples, len(i)))
                return cached[2], cached[3]
        return None, np.full((len(i), 3), np.nan)

    def _signature(self, triples, m: int):
        if self._ring_hash is None:
            self._ring_hash = np.random.default_rng(0).integers(0, 2 ** 20, (2, len(self.r))).astype(float)
        q, k, _ = triples
        return np.stack([np.bincount(q, minlength=m).astype(float),
                         np.bincount(q, weights=self._ring_hash[0, k], minlength=m),
                         np.bincount(q, weights=self._ring_hash[1, k], minlength=m)], axis=1)


class _SpringSet:
    """The springs of one set of face weights (built when those change); ``at(p)`` adds
    the squeeze rule and gives the springs at positions p.

    A small bubble among larger ones can have its whole cell cut away (its power cell
    empty): with no wall it would have no spring, stay where it is and vanish inside the
    foam. So every overlapping pair also pushes once it is squeezed well below its rest
    length: w = 1 - (1 - w_face)(1 - w_squeeze), w_squeeze a smoothstep from 0 at l = L
    to 1 at l = (1 - SQUEEZE) L. It depends on the pair alone and only pushes (keeping
    stretched overlaps would pull the foam in and collapse it), and a spring on a real
    face (w_face = 1) is unchanged.
    """

    def __init__(self, r, i, j, face):
        from .formations import rest_length
        self.i, self.j, self.face = i, j, face
        self.rest = rest_length(r[i], r[j])
        self.soft = np.flatnonzero(face < 1.0)                 # where squeezing can add
        self.margin = OVERLAP_MARGIN * float(r.min())
        self._near_p = None
        self._faces = None           # the springs on a face (face > 0), their pairs
        self._faces_only = None      # (i, j, weights) while nothing is squeezed
        self._extra = None           # squeezed pairs with no face, and the springs with them

    def with_faces(self, face, changed):
        """This set with new face weights ``face`` where ``changed`` (indices; None: any):
        the near scan is carried over, so that deciding a few walls again does not scan
        every soft pair again (~8 ms at 10k bubbles)."""
        new = _SpringSet.__new__(_SpringSet)
        new.i, new.j, new.face, new.rest, new.margin = self.i, self.j, face, self.rest, self.margin
        soft = face < 1.0
        new.soft = np.flatnonzero(soft)
        new._near_p = None
        if changed is not None and self._near_p is not None:
            old, old_slack = self._near_soft, self._near_slack
            stay = soft[old] & ~np.isin(old, changed, assume_unique=True)
            c = changed[soft[changed]]
            q = self._near_p
            slack = np.linalg.norm(q[self.j[c]] - q[self.i[c]], axis=1) - self.rest[c]
            c, slack = c[slack < self.margin], slack[slack < self.margin]
            near = np.concatenate([old[stay], c])
            slack = np.concatenate([old_slack[stay], slack])
            order = np.argsort(slack, kind="stable")
            new._near_soft, new._near_slack, new._near_p = near[order], slack[order], self._near_p
        new._faces = new._faces_only = new._extra = None
        if changed is not None and self._faces is not None and np.array_equal(
                face[changed] > 0.0, self.face[changed] > 0.0):
            # no face came or went: the same springs, so the same pair arrays (the solver's
            # per-pair terms and the matrix layout are kept while those stay identical)
            new._faces, new._face_pairs = self._faces, self._face_pairs
            if self._extra is not None:
                new._extra, new._idx, new._pairs = self._extra, self._idx, self._pairs
        return new

    def _near(self, p):
        """The soft pairs that may be squeezed: those within ``margin`` of their rest length
        at the last full scan (made again once some bubble has moved half of it), and of
        those only the ones whose length was under rest + twice the farthest move since."""
        moved2 = (np.max(np.sum((p - self._near_p) ** 2, axis=1), initial=0.0)
                  if self._near_p is not None else np.inf)
        if moved2 > (0.5 * self.margin) ** 2:
            s = self.soft
            slack = np.linalg.norm(p[self.j[s]] - p[self.i[s]], axis=1) - self.rest[s]
            s, slack = s[slack < self.margin], slack[slack < self.margin]
            order = np.argsort(slack, kind="stable")
            self._near_soft, self._near_slack = s[order], slack[order]
            self._near_p = p.copy()
            moved2 = 0.0
        k = int(np.searchsorted(self._near_slack, 2.0 * np.sqrt(moved2), side="right"))
        return self._near_soft[:k]

    def at(self, p):
        """(i, j, weights) of the springs at positions p, sorted like the pairs."""
        s = self._near(p)
        length = np.linalg.norm(p[self.j[s]] - p[self.i[s]], axis=1)
        x = np.clip((self.rest[s] - length) / (SQUEEZE * self.rest[s]), 0.0, 1.0)
        on = np.flatnonzero(x > 0.0)
        if self._faces is None:
            f = self._faces = np.flatnonzero(self.face > 0.0)
            self._face_pairs = (self.i[f], self.j[f])
        if len(on) == 0:                     # the common case: nothing squeezed
            if self._faces_only is None:
                self._faces_only = (*self._face_pairs, self.face[self._faces])
            return self._faces_only
        order = np.argsort(s[on])            # s runs nearest first; springs run by pair
        x, q = x[on][order], s[on][order]
        extra = q[self.face[q] == 0.0]       # squeezed, with no face: springs of their own
        if self._extra is None or not np.array_equal(extra, self._extra):
            # the same pair arrays while the same springs exist (the assembler checks identity)
            if len(extra):
                idx = np.insert(self._faces, np.searchsorted(self._faces, extra), extra)
                pairs = (self.i[idx], self.j[idx])
            else:                            # the springs on a face, as when nothing is squeezed
                idx, pairs = self._faces, self._face_pairs
            self._extra, self._idx, self._pairs = extra, idx, pairs
        weight = self.face[self._idx]
        at = np.searchsorted(self._idx, q)
        weight[at] = 1.0 - (1.0 - weight[at]) * (1.0 - x * x * (3.0 - 2.0 * x))
        return self._pairs[0], self._pairs[1], weight


def _squared_distances(p, i, j):
    """|p_j - p_i|², (m,), one coordinate at a time (no (m, 3) temporaries: 2-3x faster for
    the millions of candidate pairs of a large foam)."""
    d2 = np.zeros(len(i))
    for c in range(p.shape[1]):
        x = np.ascontiguousarray(p[:, c])
        d = x.take(j)
        d -= x.take(i)
        d *= d
        d2 += d
    return d2


def _within_reach(p, r, i, j, skin):
    """The pairs (i < j) with |p_j - p_i| < r_i + r_j + skin, sorted by (i, j). One
    coordinate at a time and sorted as one int64 key: at 100k bubbles the tree's 6.8M
    pairs are filtered and sorted in 0.75 s, not 1.3-1.8 (arrays of (m, 3) and lexsort)."""
    d2 = _squared_distances(p, i, j)
    reach = r.take(i)
    reach += r.take(j)
    reach += skin
    reach *= reach
    keep = d2 < reach
    n = len(r)
    key = i[keep].astype(np.int64) * n + j[keep]
    key.sort()
    return key // n, key % n


def _adjacency(i: np.ndarray, j: np.ndarray, n: int) -> sp.csr_matrix:
    m = len(i)
    return sp.csr_matrix((np.ones(2 * m, np.int8), (np.concatenate([i, j]), np.concatenate([j, i]))),
                         shape=(n, n))


def visible_walls(p: np.ndarray, r: np.ndarray, i: np.ndarray, j: np.ndarray,
                  subset: np.ndarray | None = None, adj=None, third: str = "auto") -> np.ndarray:
    """For overlapping pairs (i, j): whether their wall is visible, (m,) bool (see _faces)."""
    return _faces(p, r, i, j, subset, adj, third, areas=None)[0]


def _face_weights_in_parts(p, r, i, j, subset, adj, triples, third) -> np.ndarray:
    """face_weights of pairs ``subset``, one part per core: the visibility batches are
    numpy (GIL released), so two threads decide the 10k foam's 63k walls in 200 ms, not 350."""
    out = np.empty(len(subset))

    def part(sl):
        out[sl] = face_weights(p, r, i, j, subset=subset[sl], adj=adj, third=third, triples=triples)
    in_parts(part, len(subset), VISIBILITY_PARALLEL_MIN)
    return out


def face_weights(p: np.ndarray, r: np.ndarray, i: np.ndarray, j: np.ndarray,
                 subset: np.ndarray | None = None, adj=None, third: str = "auto",
                 triples=None) -> np.ndarray:
    """For overlapping pairs (i, j): the weight of their face's spring, (m,) in [0, 1].

    A smooth ramp in the face's area a = A / (π min(r_i, r_j)²): 0 for a hidden wall,
    1 from a = FACE_RAMP on, which nearly every real face exceeds, so that a spring fades
    in and out with its face instead of switching (a switched spring has no equilibrium
    at the switch: the pair flickers on and off every step and the foam never settles).
    Measured against the smaller bubble rather than the wall's own disk, a spring also
    fades in as two bubbles begin to touch (no jump in force at contact), and a small disk
    that is cut does not make the weight steep. A pair where one sphere holds the other
    has no face and weighs 0: it is pushed apart by the squeeze rule (_SpringSet), which
    is continuous there (a held pair weighing 1 made the weight jump from 1 to 0 as the
    smaller sphere came out through the larger one's surface).
    """
    share = face_shares(p, r, i, j, subset, adj, third, exact_below=AREA_CERTAIN, triples=triples)
    if subset is not None:
        i, j = i[subset], j[subset]
    _, _, rho2 = wall_planes(p, r, i, j)
    x = np.clip(share * np.maximum(rho2, 0.0) / (FACE_RAMP * np.minimum(r[i], r[j]) ** 2), 0.0, 1.0)
    return np.where(rho2 <= 0.0, 0.0, x * x * (3.0 - 2.0 * x))          # smoothstep


def face_shares(p: np.ndarray, r: np.ndarray, i: np.ndarray, j: np.ndarray,
                subset: np.ndarray | None = None, adj=None, third: str = "auto",
                exact_below: float = 1.0, triples=None) -> np.ndarray:
    """For overlapping pairs (i, j): the share of each wall's disk that is their face, (m,).

    0 for a hidden wall, 1 for a wall no third bubble cuts (or one sphere inside the other).
    A face that provably has an area of at least ``exact_below`` x π min(r_i, r_j)² may
    be given as 1: the exact area is computed only where it could matter.
    """
    return _faces(p, r, i, j, subset, adj, third, areas=exact_below, triples=triples)[1]


def _wants_power(n_bubbles: int, asked: int, pairs: int) -> bool:
    """Whether third bubbles for ``asked`` of ``pairs`` pairs come from the triangulation."""
    return n_bubbles >= POWER_MIN_BUBBLES and asked >= POWER_MIN_FRACTION * pairs


def _faces(p, r, i, j, subset, adj, third, areas: float | None, triples=None):
    """(visible (m,) bool, visible share of the disk (m,) float or None) for pairs (i, j);
    shares are computed (exactly below ``areas``, see face_shares) unless areas is None.

    ``i, j`` must be all the overlapping pairs (they define who can cut a wall);
    ``subset`` restricts the answer to those pair indices (the result then has their length).
    ``third``: where the bubbles that may cut a wall come from: ``overlap`` (every bubble
    overlapping both), ``power`` (the ring of the pair's edge in the regular
    triangulation, see power_triples), or ``auto`` (power for many pairs of many bubbles).
    ``triples``: power_triples' answer for all the pairs (i, j), if the caller has it.

    A point x of the wall of i and j belongs to their shared face unless a third bubble
    k has a smaller power there: |x-p_k|² - r_k² < |x-p_i|² - r_i² (= that of j on the
    wall). Only bubbles k overlapping both i and j can do that. In the wall's plane each
    such k is a half-plane; the face is non-empty iff the disk meets all of them. A pair
    where one sphere holds the other (no circle of contact) counts as a contact, so the
    spring can push them apart.
    """
    n_b = len(r)
    asked = len(i) if subset is None else len(subset)
    use_power = triples is not None or third == "power" or (
        third == "auto" and _wants_power(n_b, asked, len(i)))
    if use_power and triples is None:
        # the triangulation is of every bubble in a contact, whichever pairs are asked about
        in_contact = np.flatnonzero(np.bincount(np.concatenate([i, j]), minlength=n_b))
        triples = power_triples(p, r, i, j, in_contact)
    i_all, j_all = i, j
    if subset is not None:
        if triples is not None:                      # keep the subset's pairs, renumbered
            q, k, adjacent = triples
            where = np.full(len(i), -1)
            where[subset] = np.arange(len(subset))
            mine = where[q] >= 0
            triples = (where[q[mine]], k[mine], adjacent[subset])
        i, j = i[subset], j[subset]
    m = len(i)
    normal, c, rho2 = wall_planes(p, r, i, j)
    visible = np.ones(m, bool)
    fraction = np.ones(m) if areas is not None else None
    held = rho2 <= 0.0
    rho = np.sqrt(np.maximum(rho2, 0.0))
    if m == 0:
        return visible, fraction
    q = k = None
    if triples is not None:
        q, k, adjacent = triples
        visible[~adjacent] = False            # no face in the power diagram at all
    if q is None:
        # third bubbles overlapping both: nonzeros of A[i] * A[j]
        if adj is None:
            adj = _adjacency(i_all, j_all, n_b)
        common = adj[i].multiply(adj[j]).tocoo()
        q, k = common.row, common.col
    if len(q) == 0:
        return visible, fraction
    u1, u2 = plane_basis(normal)
    e = p[k] - p[i[q]]                               # (t, 3), relative to p_i for precision
    # 2 z·e <= |e|² - r_k² + r_i² with z = c n + a u1 + b u2 in the wall's plane
    g = 2.0 * np.stack([np.einsum("ij,ij->i", u1[q], e), np.einsum("ij,ij->i", u2[q], e)], 1)
    s = np.sum(e * e, 1) - r[k] ** 2 + r[i[q]] ** 2 - 2.0 * c[q] * np.einsum("ij,ij->i", normal[q], e)
    gn = np.linalg.norm(g, axis=1)
    scale = r[i[q]] + r[j[q]]
    flat = gn < 1e-12 * scale                         # k on the line through i and j
    dist = np.where(flat, np.where(s >= 0, np.inf, -np.inf), s / np.maximum(gn, 1e-300))
    killed = dist <= -rho[q]                          # this half-plane misses the disk
    visible[q[killed]] = False
    cuts = ~killed & (dist < rho[q]) & ~flat & visible[q]
    q, gu, dist = q[cuts], g[cuts] / gn[cuts, None], dist[cuts]
    # per pair, the cutting lines sorted from the deepest cut outwards, padded to one width
    # (one float key, pair + depth in [0, 1): the order within a pair only guides the
    # active set of _disk_meets_halfplanes, so ties that rounding merges do not matter)
    order = np.argsort(q + 0.5 * (1.0 + dist / rho[q]) * (1.0 - 1e-9), kind="stable")
    q, gu, dist = q[order], gu[order], dist[order]
    start = np.flatnonzero(np.r_[True, q[1:] != q[:-1]]) if len(q) else np.zeros(0, int)
    pairs, count = q[start], np.diff(np.r_[start, len(q)])
    width = int(count.max()) if len(count) else 0
    slot = np.arange(len(q)) - np.repeat(start, count)
    G = np.tile([1.0, 0.0], (len(pairs), width, 1))
    S = np.full((len(pairs), width), np.inf)
    G[np.repeat(np.arange(len(pairs)), count), slot] = gu
    S[np.repeat(np.arange(len(pairs)), count), slot] = dist
    rho_p = rho[pairs]
    tol = VISIBILITY_SLACK * (r[i[pairs]] + r[j[pairs]])
    visible[pairs], depth = _disk_meets_halfplanes(G, S, rho_p, tol)
    visible[held] = True
    if areas is not None:
        fraction[~visible] = 0.0
        # a face that holds a disk of radius sqrt(areas) r_min has at least that area over
        # π r_min²: the exact area is needed only below
        seen = visible[pairs] & (depth < np.sqrt(areas) * np.minimum(r[i[pairs]], r[j[pairs]]))
        # O(lines²) per face: batch faces with similar numbers of lines, not all padded
        # to the most crowded one
        at = np.flatnonzero(seen)
        at = at[np.argsort(count[at], kind="stable")]
        for lo in range(0, len(at), _CHUNK):
            idx = at[lo:lo + _CHUNK]
            wide = int(count[idx].max())
            fraction[pairs[idx]] = _face_fraction(G[idx, :wide], S[idx, :wide], rho_p[idx], tol[idx])
        fraction[held] = 1.0
    return visible, fraction


def power_triples(p: np.ndarray, r: np.ndarray, i: np.ndarray, j: np.ndarray,
                  points: np.ndarray | None = None, rings=None):
    """Third bubbles that bound each pair's face, from the regular triangulation.

    A pair (i, j) has a face only if it is an edge of the regular triangulation (the
    power diagram's dual, see triangulation.py), and its face is bounded by the ring of
    bubbles around that edge, so only those can cut its disk. ``rings``: the
    triangulation's (e0, e1, third), as RegularTriangulation.rings() gives them; else it
    is built here of ``points`` (default: the bubbles of the pairs), which must hold every
    bubble that can cut the pairs' walls, so asking about a few pairs still needs the
    whole foam's triangulation. Returns (pair index q, third bubble k, adjacent (m,) bool),
    or None when qhull cannot triangulate (too few or degenerate points). Where points are
    exactly cospherical (symmetric formations) qhull's triangulation can drop edges whose
    faces have zero area; that is why small systems use the overlap graph
    (POWER_MIN_BUBBLES).
    """
    if rings is None:
        alive = (np.flatnonzero(np.bincount(np.concatenate([i, j]), minlength=len(r)))
                 if points is None else points)
        tri = RegularTriangulation(r)
        if not tri.build(p, alive):
            return None
        rings = tri.rings()
    e0, e1, third = rings
    n = len(r)
    key = e0 * n + e1
    # looked up in key order, so that the search walks the pairs once (100k bubbles:
    # 3.3M ring entries in 2.7M pairs, 0.6-1.0 s unsorted, 0.3 sorted first)
    by_key = np.argsort(key, kind="stable")
    key, third = key[by_key], third[by_key]
    pair_key = i * n + j                     # sorted (i, j) as the finder makes them
    order = np.argsort(pair_key) if np.any(np.diff(pair_key) < 0) else None
    sorted_pairs = pair_key if order is None else pair_key[order]
    at = np.minimum(np.searchsorted(sorted_pairs, key), len(pair_key) - 1)
    hit = sorted_pairs[at] == key
    q = at[hit] if order is None else order[at[hit]]
    k = third[hit]
    adjacent = np.zeros(len(i), bool)
    adjacent[q] = True                       # every edge of a triangle has a third
    return q, k, adjacent


def _disk_meets_halfplanes(G: np.ndarray, S: np.ndarray, rho: np.ndarray, tol: np.ndarray):
    """Whether {|y| <= rho} ∩ {G_l·y <= S_l for all l} is non-empty, (b,) bool, and a
    lower bound on the radius of a disk inside that region, (b,) (0 where unknown).

    G : (b, w, 2) unit normals, S : (b, w) offsets, sorted deepest cut first and padded
    with S = inf. Active set: decide with the first K lines — if they already leave
    nothing, the pair is hidden; if the centroid of their feasible vertices meets every
    line, it is visible (and its distance to the nearest line or the circle bounds the
    region's inradius) — and double K for the pairs still open. At K = w it is exact.
    """
    b, w, _ = G.shape
    result = np.zeros(b, bool)
    depth = np.zeros(b)
    open_ = np.arange(b)
    k = 4
    while len(open_):
        k = min(k, w)
        for lo in range(0, len(open_), _CHUNK):
            idx = open_[lo:lo + _CHUNK]
            g, s = G[idx, :k], np.where(np.isfinite(S[idx, :k]), S[idx, :k], 4.0 * rho[idx, None])
            y = _vertices(g, s, rho[idx])                                    # (c, q, 2)
            slack = s[:, None, :] - _dots(y, g)
            ok = (np.minimum(slack.min(axis=2), rho[idx, None] - np.linalg.norm(y, axis=2))
                  >= -tol[idx, None])
            any_ok = ok.any(axis=1)
            centroid = (y * ok[..., None]).sum(axis=1) / np.maximum(ok.sum(axis=1), 1)[:, None]
            all_s = np.where(np.isfinite(S[idx]), S[idx], np.inf)
            room = np.minimum((all_s - np.einsum("cd,cld->cl", centroid, G[idx])).min(axis=1),
                              rho[idx] - np.linalg.norm(centroid, axis=1))
            meets_all = room >= -tol[idx]
            result[idx] = any_ok & (meets_all | (k >= w))
            depth[idx] = np.where(any_ok, np.maximum(room, 0.0), 0.0)
            # decided: hidden (no vertex), visible (centroid meets all), or exact (k = w)
            undecided = any_ok & ~meets_all & (k < w)
            open_[lo:lo + _CHUNK] = np.where(undecided, idx, -1)
        open_ = open_[open_ >= 0]
        k *= 2
    return result, depth


def _covered_angle(start: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Total angle covered by arcs [start, start + width] on a circle, (b,), for (b, w)
    arcs of width in [0, 2π]: sorted by start, each arc adds what reaches past the
    furthest end so far (an arc through angle 0 is split in two)."""
    start = np.mod(start, 2.0 * np.pi)
    end = start + width
    lo = np.concatenate([start, np.zeros_like(start)], axis=1)
    hi = np.concatenate([np.minimum(end, 2.0 * np.pi), np.maximum(end - 2.0 * np.pi, 0.0)], axis=1)
    order = np.argsort(lo, axis=1)
    lo, hi = np.take_along_axis(lo, order, 1), np.take_along_axis(hi, order, 1)
    reach = np.maximum.accumulate(hi, axis=1)
    before = np.concatenate([np.zeros((len(lo), 1)), reach[:, :-1]], axis=1)
    return np.minimum(np.sum(np.maximum(hi - np.maximum(lo, before), 0.0), axis=1), 2.0 * np.pi)


def _face_fraction(G: np.ndarray, S: np.ndarray, rho: np.ndarray, tol: np.ndarray) -> np.ndarray:
    """Area of {|y| <= rho} ∩ {G_l·y <= S_l for all l} over the disk's area, (b,).

    Green's theorem on the region's boundary, A = ½ ∮ y·n ds: a piece of line l (where
    y·n = S_l) adds ½ S_l × its length, an arc of the circle ½ rho² × its angle. Line l's
    piece is its chord clipped by the other lines (1-d intervals); the arcs are the
    circle less the union of the caps the lines cut off. G, S as in _disk_meets_halfplanes.
    """
    b, w, _ = G.shape
    S = np.where(np.isfinite(S), S, 4.0 * rho[:, None])
    along = np.stack([-G[..., 1], G[..., 0]], -1)                   # direction of each line
    foot = G * S[..., None]
    half = np.sqrt(np.maximum(rho[:, None] ** 2 - S ** 2, 0.0))     # half its chord
    # line l's points foot_l + t along_l meet line m's half-plane where t·c <= e
    c = _dots(along, G)
    e = S[:, None, :] - _dots(foot, G)
    other = ~np.eye(w, dtype=bool)[None]
    up, down = (c > 1e-12) & other, (c < -1e-12) & other
    bound = e / np.where(up | down, c, 1.0)
    hi = np.minimum(half, np.where(up, bound, np.inf).min(axis=2))
    lo = np.maximum(-half, np.where(down, bound, -np.inf).max(axis=2))
    parallel_out = (other & ~up & ~down & (e < -tol[:, None, None])).any(axis=2)
    crosses = np.abs(S) < rho[:, None]
    length = np.where(crosses & ~parallel_out, np.maximum(hi - lo, 0.0), 0.0)
    area = 0.5 * np.sum(S * length, axis=1)
    # the arcs: what the caps leave of the circle, line l's cap spanning phi_l ± alpha_l
    # (measured as a union of intervals: no tolerance decides which crossings count)
    phi = np.arctan2(G[..., 1], G[..., 0])
    alpha = np.arccos(np.clip(S / rho[:, None], -1.0, 1.0))
    theta = 2.0 * np.pi - _covered_angle(phi - alpha, 2.0 * alpha)
    return np.clip((area + 0.5 * rho ** 2 * theta) / (np.pi * rho ** 2), 0.0, 1.0)


def _dots(a: np.ndarray, g: np.ndarray) -> np.ndarray:
    """out[b, q, l] = a[b, q]·g[b, l] for 2-vectors (einsum is slow for so short a sum)."""
    return a[:, :, None, 0] * g[:, None, :, 0] + a[:, :, None, 1] * g[:, None, :, 1]


def _vertices(g: np.ndarray, s: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Candidate vertices of a disk cut by half-planes, (b, q, 2).

    If the region is non-empty one of these lies in it: the disk centre (no line touches
    the region), a line-circle crossing, or a line-line crossing.
    """
    b, cnt, _ = g.shape
    cands = [np.zeros((b, 1, 2))]
    foot = g * s[..., None]
    t = np.sqrt(np.maximum(rho[:, None] ** 2 - s ** 2, 0.0))[..., None]
    perp = np.stack([-g[..., 1], g[..., 0]], -1)
    cands += [foot + t * perp, foot - t * perp]
    if cnt > 1:
        a, c = np.triu_indices(cnt, 1)
        ga, gc, sa, sc = g[:, a], g[:, c], s[:, a], s[:, c]
        det = ga[..., 0] * gc[..., 1] - ga[..., 1] * gc[..., 0]
        ok = np.abs(det) > 1e-12
        det = np.where(ok, det, 1.0)
        y = np.stack([(sa * gc[..., 1] - sc * ga[..., 1]) / det,
                      (ga[..., 0] * sc - gc[..., 0] * sa) / det], -1)
        cands.append(np.where(ok[..., None], y, 0.0))
    return np.concatenate(cands, axis=1)
