"""The springs of one set of face weights, and the squeeze rule (model.md §7).

The contact finder (contacts.py) decides each overlapping pair's face weight; the
spring set turns them into the springs at given positions: the pairs with a face, and
any overlapping pair squeezed well below its rest length, which pushes.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from .forces import rest_length
from .neighbours import OVERLAP_MARGIN

SQUEEZE = 0.2                # any overlap pushes in full once squeezed this x L below its rest length


class SpringSet:
    """The springs of one set of face weights (built when those change); ``at(p)`` adds
    the squeeze rule and gives the springs at positions p.

    A small bubble among larger ones can have its whole cell cut away (its power cell
    empty): with no wall it would have no spring, stay where it is and vanish inside the
    foam. So every overlapping pair also pushes once it is squeezed well below its rest
    length: w = 1 - (1 - w_face)(1 - w_squeeze), w_squeeze a smoothstep from 0 at l = L
    to 1 at l = (1 - SQUEEZE) L. It depends on the pair alone and only pushes (keeping
    stretched overlaps would pull the foam in and collapse it), and a spring on a real
    face (w_face = 1) is unchanged.

    The squeeze weight changes with the length, so ∂f/∂p has a term the weight held
    fixed leaves out: k_s (l - L) ∂w/∂l n nᵀ = k_s (1 - w_face) 6 x² (1 - x) n nᵀ, x the
    squeeze (l = (1 - SQUEEZE x) L). It stiffens the pair along its axis (>= 0, so the
    system stays definite), by up to 1.5x the spring's own k_s w at x = 1/2. Left out of
    the implicit step it acts explicitly: a light bubble held by squeezes alone (no face)
    then hops to and fro every step (h² k_s / m ~ 80 for r = 0.02 at the defaults) and a
    foam with one never settles. ``at`` leaves these numbers in ``stiffening`` (per
    spring, x k_s; None while nothing is squeezed) for the assembler.
    """

    def __init__(self, r, i, j, face):
        self.i, self.j, self.face = i, j, face
        self.radii = r               # the rest lengths' radii (_rest: computed where needed)
        self.soft = np.flatnonzero(face < 1.0)                 # where squeezing can add
        self.margin = OVERLAP_MARGIN * float(r.min())
        self._near_p = None
        self._paired = None          # (n,) bool: the bubbles in a pair (_near, made there)
        self._faces = None           # the springs on a face (face > 0), their pairs
        self._faces_only = None      # (i, j, weights) while nothing is squeezed
        self._extra = None           # squeezed pairs with no face, and the springs with them
        self.stiffening = None       # the last ``at``'s squeeze stiffening (m,), x k_s

    def with_faces(self, face, changed, before=None):
        """This set with new face weights ``face`` where ``changed`` (indices; None: any),
        ``before`` the weights there until now (default: this set's; given where ``face``
        is this set's own array, written in place): the near scan is carried over, so that
        deciding a few walls again does not scan every soft pair again, and so are the
        soft pairs while none of ``changed`` became or stopped being soft (a settled
        100,000-bubble foam: ~18 ms a step for the scan of 2.6 M weights)."""
        new = SpringSet.__new__(SpringSet)
        new.i, new.j, new.face, new.margin = self.i, self.j, face, self.margin
        new.radii = self.radii
        new._paired = self._paired
        if changed is not None and before is None:
            before = self.face[changed]
        if changed is not None and np.array_equal(face[changed] < 1.0, before < 1.0):
            new.soft = self.soft
        else:
            new.soft = np.flatnonzero(face < 1.0)
        new._near_p = None
        if changed is not None and self._near_p is not None:
            old, old_slack = self._near_soft, self._near_slack
            stay = (face[old] < 1.0) & ~np.isin(old, changed, assume_unique=True)
            c = changed[face[changed] < 1.0]
            q, qr = self._near_p, self._near_r          # the scan's positions and radii
            slack = (np.linalg.norm(q[self.j[c]] - q[self.i[c]], axis=1)
                     - rest_length(qr[self.i[c]], qr[self.j[c]]))
            c, slack = c[slack < self._near_margin], slack[slack < self._near_margin]
            near = np.concatenate([old[stay], c])
            slack = np.concatenate([old_slack[stay], slack])
            order = np.argsort(slack, kind="stable")
            new._near_soft, new._near_slack = near[order], slack[order]
            new._near_p, new._near_r, new._near_margin = q, qr, self._near_margin
        new._faces = new._faces_only = new._extra = new.stiffening = None
        if changed is not None and self._faces is not None and np.array_equal(
                face[changed] > 0.0, before > 0.0):
            # no face came or went: the same springs, so the same pair arrays (the solver's
            # per-pair terms and the matrix layout are kept while those stay identical)
            new._faces, new._face_pairs = self._faces, self._face_pairs
            if self._extra is not None:
                new._extra, new._idx, new._pairs = self._extra, self._idx, self._pairs
        return new

    def with_radii(self, r):
        """This set for sphere radii r (its rest lengths), the same springs: the pair
        arrays are kept, and so is the near scan (_near bounds how far the radii moved
        the rest lengths since)."""
        new = SpringSet.__new__(SpringSet)
        new.__dict__.update(self.__dict__)
        new.radii = r
        new.margin = OVERLAP_MARGIN * float(r.min())
        return new

    def _rest(self, s):
        """The rest lengths (5.2) of the pairs ``s`` (indices) at the set's radii: only
        the soft pairs' are ever asked for, and the radii change every step."""
        return rest_length(self.radii[self.i.take(s)], self.radii[self.j.take(s)])

    def _near(self, p):
        """The soft pairs that may be squeezed: those within ``margin`` of their rest length
        at the last full scan (made again once the bubbles or their radii have drifted half
        of it), and of those only the ones whose slack then was under twice that drift. A
        pair's slack (length - rest) falls by at most twice the farthest move plus twice
        the largest change of a radius (a rest length changes by at most as much as the
        radii: |∂L/∂R| <= 1, (5.2)), of the bubbles in a pair: one in none (fallen away
        from the foam, falling on its own past it) moves no pair's slack, and must not
        make every step scan again."""
        drift = np.inf
        if self._near_p is not None:
            if self._paired is None:
                self._paired = np.zeros(len(p), bool)
                self._paired[self.i] = True
                self._paired[self.j] = True
            moved = np.where(self._paired, np.sum((p - self._near_p) ** 2, axis=1), 0.0)
            grown = np.where(self._paired, np.abs(self.radii - self._near_r), 0.0)
            drift = np.sqrt(np.max(moved, initial=0.0)) + np.max(grown, initial=0.0)
        if self._near_p is None or drift > 0.5 * self._near_margin:
            s, slack = _slack_below(p, self.radii, self.i, self.j, self.soft, self.margin)
            order = np.argsort(slack, kind="stable")
            self._near_soft, self._near_slack = s[order], slack[order]
            self._near_p, self._near_r = p.copy(), np.array(self.radii, float)
            self._near_margin = self.margin
            drift = 0.0
        k = int(np.searchsorted(self._near_slack, 2.0 * drift, side="right"))
        return self._near_soft[:k]

    def at(self, p):
        """(i, j, weights) of the springs at positions p, sorted like the pairs."""
        s = self._near(p)
        length = np.linalg.norm(p[self.j[s]] - p[self.i[s]], axis=1)
        rest = self._rest(s)
        x = np.clip((rest - length) / (SQUEEZE * rest), 0.0, 1.0)
        on = np.flatnonzero(x > 0.0)
        if self._faces is None:
            f = self._faces = np.flatnonzero(self.face > 0.0)
            self._face_pairs = (self.i[f], self.j[f])
        if len(on) == 0:                     # the common case: nothing squeezed
            self.stiffening = None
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
        soft = 1.0 - weight[at]
        weight[at] = 1.0 - soft * (1.0 - x * x * (3.0 - 2.0 * x))
        self.stiffening = np.zeros(len(weight))
        self.stiffening[at] = soft * 6.0 * x * x * (1.0 - x)      # k_s (l - L) ∂w/∂l / k_s
        return self._pairs[0], self._pairs[1], weight


@nb.njit(cache=True)
def _slack_below(p, r, i, j, soft, margin):
    """The pairs of ``soft`` (indices) whose slack |p_j - p_i| - L_ij (rest lengths at
    radii r, 5.2) is below ``margin``, and their slacks: one pass over the ~185,000 soft
    pairs of a 10,000-bubble foam instead of half a dozen array passes (in the order of
    neighbours._squared_distances and forces.rest_length: the same bits)."""
    keep = np.empty(len(soft), np.int64)
    slack = np.empty(len(soft))
    count = 0
    for t in range(len(soft)):
        q = soft[t]
        a, b = i[q], j[q]
        dx, dy, dz = p[b, 0] - p[a, 0], p[b, 1] - p[a, 1], p[b, 2] - p[a, 2]
        gap = math.sqrt(dx * dx + dy * dy + dz * dz) - math.sqrt(r[a] * r[a] + r[b] * r[b] - r[a] * r[b])
        if gap < margin:
            keep[count], slack[count] = q, gap
            count += 1
    return keep[:count].copy(), slack[:count].copy()
