"""Which bubbles are joined by springs, decided incrementally (model.md §2 and §7).

``overlap``: every overlapping pair, the thesis's rule. ``walls`` (default): only the
pairs that share a visible wall of the foam (walls/faces.py) — adjacent cells of the
power diagram restricted to the union of the spheres — each weighted by its face, and
any overlapping pair squeezed well below its rest length (springs.py).

The overlapping pairs come from a Verlet neighbour list (neighbours.py); the bubbles that
can cut a pair's wall are those overlapping both (the overlap graph's rows), and one
compiled pass decides each face (walls/kernels.py). Walls are decided again only around
bubbles that moved relative to the foam (ContactFinder.springs).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..walls.cellpass import moved_volume
from ..walls.cells import Cells, FaceGeometry, cells, patch_cells
from ..walls.kernels import changed_walls, decide, no_hiders
from ..walls.pairs import match_sorted, overlap_graph, pairs_around
from .neighbours import NeighbourList
from .rigid import fit_foam_motion, frame_offsets
from .springs import SpringSet

REUSE_DISTANCE = 1e-4        # visibility is re-decided once a bubble moved this x min radius
PATCH_SHARE = 0.5            # cells patched, not made again, until this share of them changed ...
PATCH_DRIFT = 10.0           # ... or a reference moved this x the reuse distance (see cells)


@dataclasses.dataclass
class _AtReference:
    """The cells at the finder's references (ContactFinder.cells), kept while they stay."""
    revision: int                # the finder's _revision they were made at
    alive: np.ndarray
    cells: Cells
    on: np.ndarray               # the pairs with a face (indices) ...
    i: np.ndarray                # ... and their ends
    j: np.ndarray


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
        self._vis_source = None      # the pair arrays (i, j) they were decided for (_kept_pairs)
        self._overlaps = None        # the overlapping pairs at the last call (NeighbourList)
        self._in_pairs = None        # (overlaps, (n,) bool): the bubbles in one of them
        self._springs_of = None      # the SpringSet of those weights
        self._graph = None           # (pair keys, indptr, indices, pair): the overlap graph's rows
        self._hiders = None          # each pair's last hiding bubbles (walls/kernels.py) ...
        self._hiders_of = None       # ... for these pair keys
        self.visibility_evaluations = 0
        self._revision = 0           # counts changes of the references or the geometry
        self._at_ref = None          # _AtReference: the cells at the references
        self._touched = None         # (n,) bool: cells whose faces changed since they were made (None: all)
        self._faced = None           # (pairs with a face, their ends), kept while none comes or goes
        self._patched = 0            # cells patched since they were last made whole ...
        self._made_p = None          # ... and the references then
        self.frame = (np.eye(3), np.zeros(3))   # the foam's rigid motion: world = R body + t
        self._last_p = None          # the positions (and who was alive) at the last call
        self.stiffening = None       # the last springs' squeeze stiffening (SpringSet.at)

    def find(self, p: np.ndarray, alive: np.ndarray):
        """The spring pairs (i, j), i < j, under this finder's rule (weights > 0)."""
        i, j, _ = self.springs(p, alive)
        return i, j

    def springs(self, p: np.ndarray, alive: np.ndarray, radii: np.ndarray | None = None):
        """The spring pairs (i, j), i < j, and their weights (m,) in (0, 1] (face_weights),
        for sphere radii ``radii`` (default: the finder's own); the squeezed springs'
        stiffening is left in ``stiffening`` (SpringSet.at).

        Walls rule, incrementally. Walls are decided on reference positions and radii: each
        bubble's when it was last looked at, renewed once it has moved, or its radius has
        changed, more than REUSE_DISTANCE x min radius. A pair is decided again when one
        of its bubbles is renewed: i, j and those that could cut its wall (every bubble
        overlapping both). So every weight is exact for positions within that distance of
        the present ones, and a bubble that does not move that far costs nothing.

        All of it is decided in the foam's own frame (``_body``): the positions less the
        rigid motion that best carries the references onto them, so that a foam that falls
        or turns as a whole moves no bubble from its reference and decides nothing again
        (pairs and weights depend on distances alone).
        """
        r = self.r if radii is None else np.asarray(radii, dtype=float)
        self.stiffening = None
        p = self._body(p, alive)
        pairs, flipped = self._kept_pairs(self.neighbours.overlapping(p, alive, r))
        i, j = pairs
        if len(i) == 0 or (self.rule == "overlap" and not self.with_geometry):
            return i, j, np.ones(len(i))
        n = len(self.r)
        # the very same arrays while the pairs are unchanged (_kept_pairs)
        key = self._vis_pairs if pairs is self._vis_source else i * n + j
        self._vis_source = pairs
        need = None                                     # the pairs decided again, if any
        before = None                                   # their weights until then (in place)
        geometry = self._geometry
        if self._vis_pairs is None:
            self._vis_p, self._vis_r = p.copy(), r.copy()
            weight = np.empty(len(i))
            geometry = FaceGeometry.unset(len(i)) if self.with_geometry else None   # all decided
            self._decide(p, self._vis_r, i, j, key, np.arange(len(i)), weight, geometry)
            self.visibility_evaluations += 1
            self._revision += 1
            self._touched = self._faced = None
        else:
            tau = REUSE_DISTANCE * float(self.r.min())
            dirty = np.sum((p - self._vis_p) ** 2, axis=1) > tau * tau
            if r is not self._vis_r:
                dirty |= np.abs(r - self._vis_r) > tau
            if flipped is not None:
                dirty[flipped] = True                  # pairs kept that came or went
            old_key, old_weight = self._vis_pairs, self._weights
            if key is old_key or np.array_equal(key, old_key):
                # the same pairs in new arrays (the neighbour list relisted a bubble: one
                # fallen away from the foam, in every step): the old key is kept, and
                # with it the spring set, its squeeze scan and the system's layout
                key = old_key
                weight, new = old_weight, np.zeros(len(key), bool)
            else:
                at, vanished = match_sorted(old_key, key)      # both sorted: one pass
                found = at >= 0
                at = np.maximum(at, 0)                         # the new ones: decided below
                weight = np.where(found, old_weight[at], 1.0) if len(old_key) else np.ones(len(key))
                if geometry is not None:
                    # where every pair is decided again (a foam on the move), none is carried
                    carry = len(old_key) and not np.all(dirty[i] | dirty[j])
                    if carry:
                        geometry.take_in_place(at)
                    else:                  # the old can go first; every pair is decided below
                        self._geometry = geometry = None
                        geometry = self._geometry = FaceGeometry.unset(len(key))
                if self._hiders is not None and self._hiders_of is old_key and len(old_key):
                    # carried with the same match (take: 6x faster than a fancy index here)
                    self._hiders = np.take(self._hiders, at, axis=0)
                    self._hiders[~found] = -1
                    self._hiders_of = key
                new = ~found
                self._revision += 1
                self._touched = self._faced = None             # other pairs: cells made whole
                gone = old_key[vanished]
                for ends in (i[new], j[new], gone // n, gone % n):
                    dirty[ends] = True
            if dirty.any():
                self._revision += 1
                # a visible wall's kept hiders hold its face's reach (walls/kernels.py)
                sifted = (not dirty.all() and self._hiders is not None
                          and self._hiders_of is key and len(self._hiders) == len(key))
                was = (self._vis_p.copy(), self._vis_r.copy()) if sifted else None
                self._vis_p[dirty] = p[dirty]
                self._vis_r[dirty] = r[dirty]
                # a wall changes with i, j and the bubbles overlapping both (the new
                # pairs' bubbles are among the dirty ones), and of a visible wall's third
                # bubbles only with those that reach its face (changed_walls)
                graph = self._graph_of(key, i, j)
                need = pairs_around(*graph[1:], dirty, len(key))
                if sifted and len(need):
                    need = changed_walls(self._vis_p, self._vis_r, i, j, need, graph[1:],
                                         self._hiders, dirty, *was)
                if len(need):
                    if weight is old_weight:
                        # decided in place: a copy of every weight (21 MB at 100,000
                        # bubbles) cost ~12 ms a settled step; the spring set is told
                        # the old ones where they change
                        before = weight[need]
                    self._decide(self._vis_p, self._vis_r, i, j, key, need, weight, geometry)
                    self.visibility_evaluations += 1
                if self._touched is not None:
                    self._touched[dirty] = True
                    self._touched[i.take(need)] = True
                    self._touched[j.take(need)] = True
        if self._springs_of is None or key is not self._vis_pairs:
            self._springs_of = SpringSet(r, i, j, weight)
        elif before is not None:                        # the same pairs, some weights new
            # most walls decided again keep their weights to the bit (hidden ones stay
            # 0, most faces stay past the ramp at 1): the spring set hears of the others
            # (~60,000 a settled 100,000-bubble step against a few hundred)
            renewed = weight[need] != before
            if renewed.any():
                self._springs_of = self._springs_of.with_faces(weight, need[renewed], before[renewed])
        if not (self._springs_of.radii is r or np.array_equal(self._springs_of.radii, r)):
            self._springs_of = self._springs_of.with_radii(r)
        self._vis_pairs, self._weights, self._geometry = key, weight, geometry
        if self.rule == "overlap":          # the walls were decided for the cells alone
            return i, j, np.ones(len(i))
        springs = self._springs_of.at(p)           # lengths alone: the foam's own frame will do
        self.stiffening = self._springs_of.stiffening
        return springs

    def _kept_pairs(self, overlaps):
        """The pairs to decide, for the overlapping pairs ``overlaps`` (NeighbourList:
        the same arrays while they are unchanged), and the bubbles of the pairs that came
        or went since the last call (None: none, or the pairs made again).

        Walls rule: a pair that stops overlapping stays among the pairs, decided again
        (no face: it has no spring, and cuts no wall), and one that overlaps again is
        decided again in its old place; only a pair new to them makes the pairs again,
        as any change did before. In a large settled foam a few pairs at the edge of
        touching come and go as the bubbles creep, in every fourth step at 100,000
        bubbles, and each change laid out every pair's arrays, the overlap graph, the
        spring set and the cells again: ~0.5 s a time where a step takes ~0.35 s. The
        pairs only grow, until a pair new to them or a whole overlap pass (a foam that
        moves) makes them again: what is always among them is every pair that overlaps."""
        last, self._overlaps = self._overlaps, overlaps
        source = self._vis_source
        if source is None or overlaps is last:
            return (overlaps if source is None else source), None
        if self.rule != "walls" or last is None or not len(last[0]) or not len(overlaps[0]):
            return overlaps, None              # (a call with no pairs records none: stale)
        change = self.neighbours.last_change
        if change is None:                     # a whole pass: equal pairs in new arrays?
            if all(np.array_equal(a, b) for a, b in zip(overlaps, last)):
                return source, None
            return overlaps, None
        ci, cj = change
        n = len(self.r)
        key = ci * n + cj
        at = np.minimum(np.searchsorted(self._vis_pairs, key), len(self._vis_pairs) - 1)
        if len(self._vis_pairs) == 0 or not np.array_equal(self._vis_pairs[at], key):
            return overlaps, None              # a pair new to them
        return source, np.concatenate([ci, cj])

    def _bubbles_in_pairs(self) -> np.ndarray:
        """(n,) bool: the bubbles that overlap another now (cells: one that does, with
        no face, has no cell), kept while the overlapping pairs stay."""
        if self._in_pairs is None or self._in_pairs[0] is not self._overlaps:
            inside = np.zeros(len(self.r), bool)
            inside[self._overlaps[0]] = True
            inside[self._overlaps[1]] = True
            self._in_pairs = (self._overlaps, inside)
        return self._in_pairs[1]

    def _body(self, p: np.ndarray, alive: np.ndarray) -> np.ndarray:
        """Positions p (n, 3) in the foam's own frame: p less its rigid motion.

        The motion since the last call is fitted (Kabsch's least squares over the bubbles
        alive in both, again without those it leaves far off: rigid.fit_foam_motion) and
        added to the frame's, where that carries the references at least twice as near
        the bubbles as the frame so far, for the median bubble: a foam that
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
        if both.all():                                       # no copies where all are alive
            before, now, ref = last[0], p, self._vis_p
        else:
            before, now, ref = last[0][both], p[both], self._vis_p[both]
        turn, c_before, c_now = fit_foam_motion(before, now)  # now - c_now ≈ turn (before - c_before)
        rotation, shift = self.frame
        moved = (turn @ rotation, turn @ (shift - c_before) + c_now)
        # each bubble's squared distance from its reference in either frame
        off_moved, off_kept = frame_offsets(np.ascontiguousarray(now), np.ascontiguousarray(ref),
                                            *moved, rotation, shift)
        if np.median(off_moved) < 0.25 * np.median(off_kept):
            self.frame = moved
        rotation, shift = self.frame
        return (p - shift) @ rotation

    def _graph_of(self, key, i, j):
        """The overlap graph of pairs (i, j) (keys ``key``), kept while they stay."""
        if self._graph is None or not (self._graph[0] is key or np.array_equal(self._graph[0], key)):
            self._graph = None                                 # the old can go first
            self._graph = (key, *overlap_graph(i, j, len(self.r), with_pairs=True))
        return self._graph

    def _decide(self, p, r, i, j, key, subset, weight, geometry) -> None:
        """The face weights (m,) and FaceGeometry (or None) of pairs ``subset`` at positions
        p and radii r, into ``weight`` and ``geometry`` in place (walls/kernels.py)."""
        _, indptr, indices, _ = self._graph_of(key, i, j)
        if self._hiders is None or len(self._hiders) != len(key) or self._hiders_of is not key:
            self._hiders = self._carry_hiders(key)
        faced = geometry.area[subset] > 0.0 if geometry is not None and self._faced is not None else None
        decide(p, r, i, j, indptr, indices, subset, self._hiders, weight, geometry)
        if faced is not None and not np.array_equal(geometry.area[subset] > 0.0, faced):
            self._faced = None                                 # a face came or went

    def _carry_hiders(self, key):
        """The hiders (walls/kernels.decide_faces) of the last pairs carried to pairs
        ``key`` (none for the new ones)."""
        old_key, old = self._hiders_of, self._hiders
        self._hiders_of = key
        if old is None or old_key is None or not len(old_key):
            return no_hiders(len(key))
        at, _ = match_sorted(old_key, key)
        carried = np.take(old, np.maximum(at, 0), axis=0)
        carried[at < 0] = -1
        return carried

    def cells(self, radii: np.ndarray, alive: np.ndarray, p_next: np.ndarray | None = None) -> Cells:
        """The cells at the last ``springs`` call's state, for sphere radii ``radii``: the
        faces are those decided on the reference positions and radii, and the volumes are
        carried from the reference radii to ``radii`` by the Jacobian (each within the
        reuse distance of its reference). With positions ``p_next`` (n, 3), the volumes
        are carried from the references to p_next to first order: a wall moves with its
        pair's distance d, by (1 - c/d) Δd from one centre and c/d Δd from the other.
        From the references, not from the state's positions: else the cells around a
        bubble renewed once it has moved the reuse distance jump by that move when their
        faces are decided again, and a cell thrown past volume.VOLUME_RTOL takes every
        radius a Newton step (a settled 10,000-bubble foam: 50 Newton steps in 50 steps,
        now 32). A wall's tilt and its cap's change are not carried (first order too).
        Needs a finder made ``with_geometry``."""
        n = len(self.r)
        if self._vis_pairs is None:
            return cells(radii, alive, np.zeros(0, int), np.zeros(0, int), FaceGeometry.empty(0))
        cached = self._at_ref
        if (cached is None or cached.revision != self._revision
                or not np.array_equal(cached.alive, alive)):
            # the cells at the references change only with them: a settled foam reuses them
            i, j = self._vis_source               # the pairs of the keys _vis_pairs
            g = self._geometry
            if self._faced is None:    # a pass over every pair (~7 ms at 100,000 bubbles)
                faced = np.flatnonzero(g.area > 0.0)
                self._faced = faced, (i.take(faced), j.take(faced))
            faced, ends = self._faced
            overlapping = self._bubbles_in_pairs()
            if self._can_patch(cached, alive, faced):
                made = patch_cells(cached.cells, self._vis_r, alive, g, self._touched,
                                   overlapping, ends)
                self._patched += int(np.count_nonzero(self._touched))
            else:
                last = cached.cells.pressure if cached is not None else None
                self._at_ref = cached = None                   # the old can go first
                made = cells(self._vis_r, alive, i, j, g, overlapping=overlapping,
                             pressure_start=last, on=faced, ends=ends, keep_sums=True)
                self._patched, self._made_p = 0, self._vis_p.copy()
            self._touched = np.zeros(n, bool)
            cached = self._at_ref = _AtReference(self._revision, alive.copy(), made, faced, *ends)
        at_ref = dataclasses.replace(cached.cells)
        at_ref.volume = at_ref.volume + (at_ref.jacobian @ (radii ** 2 - self._vis_r ** 2)) * alive
        if p_next is not None:
            # the geometry is the one they were made from (the same revision), at the
            # references (distances alone: their frame, the foam's own, will do)
            g = self._geometry
            at_ref.volume = at_ref.volume + moved_volume(n, self._vis_p, p_next, cached.i, cached.j, cached.on,
                                                         g.area, g.h_i, g.d) * alive
        return at_ref

    def _can_patch(self, cached, alive, faced) -> bool:
        """Whether the cells ``cached`` may be patched (walls/cells.patch_cells) rather than
        made again: the same pairs, faces (``faced``) and bubbles, and since they were last
        made whole, fewer than PATCH_SHARE of them changed and no reference moved
        PATCH_DRIFT x the reuse distance. A patch holds the enclosed cells' pressures,
        which a whole one solves for again: in a settled foam, where a few bubbles creep
        past the reuse distance, most steps patch a few thousand faces instead of making
        all again."""
        if (cached is None or self._touched is None or not np.array_equal(cached.alive, alive)
                or not (cached.on is faced or np.array_equal(cached.on, faced))):
            return False
        if self._patched + np.count_nonzero(self._touched) > PATCH_SHARE * len(self.r):
            return False
        limit = PATCH_DRIFT * REUSE_DISTANCE * float(self.r.min())
        return float(np.max(np.sum((self._vis_p - self._made_p) ** 2, axis=1))) <= limit * limit

    def wall_caps(self, radii: np.ndarray, alive: np.ndarray, i, j) -> np.ndarray:
        """The curved walls of pairs (i, j) (sorted, among the last ``springs`` call's),
        (m, 2): each wall's curvature, 1/m, > 0 where it bulges into j, and the squared
        radius of the circle its sphere passes through (walls/cells.py, Cells.caps), from
        the cells at the references; zeros (flat) without geometry."""
        caps = np.zeros((len(i), 2))
        if not self.with_geometry or self._vis_pairs is None or not len(i):
            return caps
        n = len(self.r)
        known = self.cells(radii, alive).caps
        at = np.minimum(np.searchsorted(self._vis_pairs, i * n + j), len(self._vis_pairs) - 1)
        found = self._vis_pairs[at] == i * n + j
        caps[found] = known[at[found]]
        return caps

