"""Which bubbles are joined by springs, decided incrementally (model.md §2 and §7).

``overlap``: every overlapping pair, the thesis's rule. ``walls`` (default): only the
pairs that share a visible wall of the foam (walls/faces.py) — adjacent cells of the
power diagram restricted to the union of the spheres — each weighted by its face, and
any overlapping pair squeezed well below its rest length (springs.py).

The overlapping pairs come from a Verlet neighbour list (neighbours.py). The bubbles
that can cut a pair's wall come from the regular triangulation, kept across steps by
flips (walls/triangulation.py); walls are decided again only around bubbles that moved
(ContactFinder.springs).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..walls.cells import Cells, FaceGeometry, cells, curvature
from ..walls.faces import (POWER_MIN_BUBBLES, adjacency, face_geometry_in_parts,
                           face_weights_in_parts, power_triples)
from ..walls.triangulation import RegularTriangulation
from .neighbours import NeighbourList
from .springs import SpringSet

REUSE_DISTANCE = 1e-4        # visibility is re-decided once a bubble moved this x min radius


@dataclass
class _RingTriples:
    """power_triples of the finder's pairs for one set of rings, and their signatures."""
    rings: tuple                 # RegularTriangulation.rings() they were found in
    key: np.ndarray              # the pairs, as keys i * n + j
    triples: tuple               # (pair index q, third bubble k, adjacent (m,) bool)
    signature: np.ndarray        # (m, 3), see ContactFinder._signature


class ContactFinder:
    """Finds the spring pairs of one model at each step; counts its work."""

    def __init__(self, radii: np.ndarray, rule: str = "walls", with_geometry: bool = False):
        if rule not in ("walls", "overlap"):
            raise ValueError(f"unknown contact rule {rule!r}")
        self.r = np.asarray(radii, dtype=float)
        self.rule = rule
        self.with_geometry = with_geometry   # also keep each face's FaceGeometry (cells)
        self.neighbours = NeighbourList(self.r)
        self._vis_p = None           # each bubble's reference position (see springs)
        self._vis_r = None           # ... and radius
        self._geometry = None        # FaceGeometry of the pairs decided (with_geometry)
        self._vis_pairs = None       # the pairs decided, as keys i * n + j
        self._weights = None         # their face weights
        self._vis_source = None      # the overlap arrays they were decided for
        self._springs_of = None      # the SpringSet of those weights
        self._triangulation = None
        self._ring_sig = None
        self._ring_hash = None
        self._triples_of = None      # _RingTriples
        self.visibility_evaluations = 0
        self.frame = (np.eye(3), np.zeros(3))   # the foam's rigid motion: world = R body + t
        self._last_p = None          # the positions (and who was alive) at the last call

    def find(self, p: np.ndarray, alive: np.ndarray):
        """The spring pairs (i, j), i < j, under this finder's rule (weights > 0)."""
        i, j, _ = self.springs(p, alive)
        return i, j

    def springs(self, p: np.ndarray, alive: np.ndarray, radii: np.ndarray | None = None):
        """The spring pairs (i, j), i < j, and their weights (m,) in (0, 1] (face_weights),
        for sphere radii ``radii`` (default: the finder's own).

        Walls rule, incrementally. Walls are decided on reference positions and radii: each
        bubble's when it was last looked at, renewed once it has moved, or its radius has
        changed, more than REUSE_DISTANCE x min radius. A pair is decided again when one
        of its bubbles is renewed: i, j and those that could cut its wall (in a foam of
        many bubbles the ring of its edge in the regular triangulation of the reference
        positions, kept across steps, see triangulation.py, and so also when that ring
        changes; in a small one every bubble overlapping both). So every weight is exact
        for positions within that distance of the present ones, and a bubble that does
        not move that far costs nothing.

        All of it is decided in the foam's own frame (``_body``): the positions less the
        rigid motion that best carries the references onto them, so that a foam that falls
        or turns as a whole moves no bubble from its reference and decides nothing again
        (pairs and weights depend on distances alone).
        """
        r = self.r if radii is None else np.asarray(radii, dtype=float)
        world, p = p, self._body(p, alive)
        pairs = self.neighbours.overlapping(p, alive, r)
        i, j = pairs
        if len(i) == 0 or (self.rule == "overlap" and not self.with_geometry):
            return i, j, np.ones(len(i))
        n = len(self.r)
        # overlapping() hands back the very same arrays while the overlaps are unchanged
        key = self._vis_pairs if pairs is self._vis_source else i * n + j
        self._vis_source = pairs
        need = None                                     # the pairs decided again, if any
        geometry = self._geometry
        if self._vis_pairs is None:
            self._vis_p, self._vis_r = p.copy(), r.copy()
            triples, self._ring_sig = self._triples(p, self._vis_r, alive, i, j, None, key)
            weight, geometry = self._decide(p, self._vis_r, i, j, np.arange(len(i)), None, triples,
                                            "auto")
            self.visibility_evaluations += 1
        else:
            tau = REUSE_DISTANCE * float(self.r.min())
            dirty = np.sum((p - self._vis_p) ** 2, axis=1) > tau * tau
            if r is not self._vis_r:
                dirty |= np.abs(r - self._vis_r) > tau
            old_key, old_weight, sig = self._vis_pairs, self._weights, self._ring_sig
            if key is old_key or np.array_equal(key, old_key):
                weight, new = old_weight, np.zeros(len(key), bool)
            else:
                at = np.minimum(np.searchsorted(old_key, key), len(old_key) - 1)
                found = old_key[at] == key if len(old_key) else np.zeros(len(key), bool)
                weight = np.where(found, old_weight[at] if len(old_key) else 0.0, 1.0)
                sig = np.where(found[:, None], sig[at] if len(old_key) else np.nan, np.nan)
                if geometry is not None:
                    geometry = geometry.take(at) if len(old_key) else FaceGeometry.empty(len(key))
                new = ~found
                # both sorted: the old pairs not found among the new ones
                back = np.minimum(np.searchsorted(key, old_key), len(key) - 1)
                gone = old_key[key[back] != old_key] if len(key) else old_key
                for ends in (i[new], j[new], gone // n, gone % n):
                    dirty[ends] = True
            if dirty.any():
                self._vis_p[dirty] = p[dirty]
                self._vis_r[dirty] = r[dirty]
                ref, ref_r = self._vis_p, self._vis_r
                adj = None
                triples, now = self._triples(ref, ref_r, alive, i, j, np.flatnonzero(dirty), key)
                if triples is None:
                    adj = adjacency(i, j, n)
                    near_dirty = adj @ dirty.astype(np.int8) > 0
                    need = dirty[i] | dirty[j] | (near_dirty[i] & near_dirty[j]) | new
                else:
                    q, k, adjacent = triples
                    moved = dirty[i] | dirty[j]
                    cut_moved = np.zeros(len(i), bool)
                    cut_moved[q[dirty[k]]] = True
                    # a pair that is no edge has no face (weight 0) while its ring stays empty
                    need = new | (adjacent & (moved | cut_moved))
                    if now is not sig:                  # the rings or the pairs changed
                        need |= np.any(now != sig, axis=1)
                    sig = now
                need = np.flatnonzero(need)
                if len(need):
                    weight = weight.copy()
                    weight[need], fresh = self._decide(ref, ref_r, i, j, need, adj, triples,
                                                       "overlap" if triples is None else "auto")
                    if geometry is not None:
                        geometry.put(need, fresh)
                    self.visibility_evaluations += 1
            self._ring_sig = sig
        if self._springs_of is None or key is not self._vis_pairs:
            self._springs_of = SpringSet(r, i, j, weight)
        elif weight is not self._weights:               # the same pairs, some weights new
            self._springs_of = self._springs_of.with_faces(weight, need)
        if not (self._springs_of.radii is r or np.array_equal(self._springs_of.radii, r)):
            self._springs_of = self._springs_of.with_radii(r)
        self._vis_pairs, self._weights, self._geometry = key, weight, geometry
        if self.rule == "overlap":          # the walls were decided for the cells alone
            return i, j, np.ones(len(i))
        return self._springs_of.at(world)

    def _body(self, p: np.ndarray, alive: np.ndarray) -> np.ndarray:
        """Positions p (n, 3) in the foam's own frame: p less its rigid motion.

        The motion since the last call is fitted (Kabsch's least squares over the bubbles
        alive in both) and added to the frame's, where that carries the references at least
        twice as near the bubbles as the frame so far, for the median bubble: a foam that
        falls or turns moves its frame with it, exactly; a cluster at rest that a few
        bubbles fly into keeps its frame (a fit to those few would move every other bubble
        off its reference). Fitting each step's motion, not the references (of different
        ages, each within the reuse distance), keeps the frame from drifting."""
        last, self._last_p = self._last_p, (p.copy(), alive.copy())
        if self._vis_p is None or last is None:
            return (p - self.frame[1]) @ self.frame[0]
        both = alive & last[1]
        if np.count_nonzero(both) < 1:
            return (p - self.frame[1]) @ self.frame[0]
        before, now = last[0][both], p[both]
        c_before, c_now = before.mean(axis=0), now.mean(axis=0)
        u, _, vt = np.linalg.svd((before - c_before).T @ (now - c_now))
        flip = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
        turn = vt.T @ np.diag([1.0, 1.0, flip]) @ u.T         # now - c_now ≈ turn (before - c_before)
        rotation, shift = self.frame
        moved = (turn @ rotation, turn @ (shift - c_before) + c_now)
        ref = self._vis_p[both]

        def off(frame):
            return float(np.median(np.sum(((now - frame[1]) @ frame[0] - ref) ** 2, axis=1)))
        if off(moved) < 0.25 * off(self.frame):
            self.frame = moved
        rotation, shift = self.frame
        return (p - shift) @ rotation

    def _decide(self, p, r, i, j, subset, adj, triples, third):
        """(face weights, FaceGeometry or None) of pairs ``subset``."""
        if not self.with_geometry:
            return face_weights_in_parts(p, r, i, j, subset, adj, triples, third), None
        return face_geometry_in_parts(p, r, i, j, subset, adj, triples, third)

    def cells(self, radii: np.ndarray, alive: np.ndarray, p: np.ndarray | None = None,
              p_next: np.ndarray | None = None) -> Cells:
        """The cells at the last ``springs`` call's state, for sphere radii ``radii``: the
        faces are those decided on the reference positions and radii, and the volumes are
        carried from the reference radii to ``radii`` by the Jacobian (each within the
        reuse distance of its reference). With positions ``p`` (that state's) and
        ``p_next``, the volumes are carried on to p_next to first order: a wall moves with
        its pair's distance d, by (1 - c/d) Δd from one centre and c/d Δd from the other.
        Needs a finder made ``with_geometry``."""
        n = len(self.r)
        if self._vis_pairs is None:
            return cells(radii, alive, np.zeros(0, int), np.zeros(0, int), FaceGeometry.empty(0))
        key = self._vis_pairs
        i, j = key // n, key % n
        at_ref = cells(self._vis_r, alive, i, j, self._geometry)
        at_ref.volume = at_ref.volume + (at_ref.jacobian @ (radii ** 2 - self._vis_r ** 2)) * alive
        if p_next is not None:
            g = self._geometry
            grow = g.area * (np.linalg.norm(p_next[j] - p_next[i], axis=1)
                             - np.linalg.norm(p[j] - p[i], axis=1))
            share = np.clip(g.h_i / np.maximum(g.d, 1e-300), 0.0, 1.0)
            at_ref.volume = at_ref.volume + (np.bincount(i, grow * (1.0 - share), n)
                                             + np.bincount(j, grow * share, n)) * alive
        return at_ref

    def wall_curvatures(self, radii: np.ndarray, alive: np.ndarray, i, j) -> np.ndarray:
        """The curvature of the walls of pairs (i, j) (sorted, among the last ``springs``
        call's), 1/m, each its Laplace curvature |1/R_i - 1/R_j| as far as the cells
        curve it (walls/cells.py, wall_curving); zeros without geometry."""
        if not self.with_geometry or self._vis_pairs is None or not len(i):
            return np.zeros(len(i))
        n = len(self.r)
        curving = self.cells(radii, alive).curving
        at = np.minimum(np.searchsorted(self._vis_pairs, i * n + j), len(self._vis_pairs) - 1)
        found = self._vis_pairs[at] == i * n + j
        return np.where(found, curving[at], 0.0) * curvature(radii[i], radii[j])

    def _triples(self, ref, ref_r, alive, i, j, moved, key):
        """(power_triples for all the pairs at the reference positions, their rings'
        signatures (m, 3)) from the triangulation kept across steps (``moved``: the
        bubbles renewed since it was last made regular, None: any); (None, NaN rows) for
        a small foam (POWER_MIN_BUBBLES) or where there is no triangulation. Both are kept
        while neither the rings nor the pairs change.

        A signature is the ring's count and two sums of random integers below 2^20 per
        bubble: exact in floats, whatever the order, so equal rings give equal rows."""
        if len(self.r) >= POWER_MIN_BUBBLES:
            if self._triangulation is None:
                self._triangulation = RegularTriangulation(ref_r)
            if self._triangulation.update(ref, np.flatnonzero(alive), moved, ref_r):
                rings = self._triangulation.rings()
                cached = self._triples_of
                if (cached is None or cached.rings is not rings
                        or not (cached.key is key or np.array_equal(cached.key, key))):
                    triples = power_triples(ref, ref_r, i, j, rings=rings)
                    cached = _RingTriples(rings, key, triples, self._signature(triples, len(i)))
                    self._triples_of = cached
                return cached.triples, cached.signature
        return None, np.full((len(i), 3), np.nan)

    def _signature(self, triples, m: int):
        if self._ring_hash is None:
            self._ring_hash = np.random.default_rng(0).integers(0, 2 ** 20, (2, len(self.r))).astype(float)
        q, k, _ = triples
        return np.stack([np.bincount(q, minlength=m).astype(float),
                         np.bincount(q, weights=self._ring_hash[0, k], minlength=m),
                         np.bincount(q, weights=self._ring_hash[1, k], minlength=m)], axis=1)
