"""The regular (power) triangulation of the bubbles, kept across steps (model.md §7).

The dual of the power diagram is the regular triangulation: the lower convex hull of the
lifted points (p, |p|² - r²), which qhull builds in 4-d. A pair of bubbles has a face
only if it is an edge of it, and the ring of bubbles around that edge bounds the face,
so the finder takes its third bubbles from there (contacts._faces).

While a foam settles its bubbles move a little each step and only a handful of the
~6 n tetrahedra change: building the hull again every step is nearly all wasted. So the triangulation is kept, as a kinetic data structure:

- each update checks the triangles around the bubbles that moved for local regularity:
  the vertex across a triangle must not lie below the lifted plane of the tetrahedron
  on this side (``_gaps``); a triangulation of a fixed convex domain whose tetrahedra are
  all positively oriented and whose triangles are all locally regular is the regular
  triangulation;
- a triangle that is not is repaired by a 2-3 or 3-2 flip, and the triangles of the new
  tetrahedra are checked again, until none is left (the standard flip algorithm);
- a bubble without a power cell (no vertex) is found by a walk through the tetrahedra;
  once it rises below the lifted triangulation it gets a cell and is inserted (1-4 split,
  then flips); a motion that would turn a tetrahedron inside out is followed in halves;
- qhull builds it again where that cannot work (an inverted tetrahedron even in halves,
  a triangle no flip can repair, a bubble leaving the room the ghosts leave), and for a
  few updates after repairs failed, while the foam moves too fast for them.

Four ghost points (radius 0, the corners of a tetrahedron well around the foam) make
the domain fixed: without them every move of a bubble on the foam's surface would
change the convex hull. A ghost cannot change any face: on the disk of a wall inside the
spheres the bubbles' power is negative, a ghost's |x - g|² is not.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

GHOST_MARGIN = 1.0           # the ghosts' inscribed sphere: the foam's reach (+ 4 r) grown by this x it
GAP_TOLERANCE = 1e-12        # x (scale of a tetrahedron)²: a lift gap below -this is a violation
SUBSTEPS = 3                 # a motion that inverts a tetrahedron is followed in up to 2^this parts
MAX_COOLDOWN = 8             # after repairs fail n times in a row, build the next n - 1 (at most this)
MAX_WALK = 200               # steps a walk may take to find the tetrahedron holding a point
_TETRAHEDRON = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float)   # inradius 1
_FACE_OF = np.array([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]])   # face opposite vertex v


class RegularTriangulation:
    """The regular triangulation of ``points`` (bubble indices) at positions p, repaired
    by flips as they move (``update``). ``rings()`` gives its edges with their rings."""

    def __init__(self, radii: np.ndarray):
        self.r = np.asarray(radii, dtype=float)
        self.points = None           # bubble indices triangulated, (m,)
        self.tets = None             # (T, 4) vertex ids: 0..m-1 bubbles, m..m+3 ghosts
        self.nbr = None              # (T, 4) tetrahedron across the face opposite vertex v, -1 outside
        self.live = None             # (T,) bool
        self.ghosts = None           # (4, 3)
        self.redundant = None        # vertex ids without a power cell
        self._located = None         # the tetrahedron each was last found in
        self._room = None            # (centre, radius): where bubbles may go without a rebuild
        self._rings = None
        self._inner = None           # (t, v, u, tets[t], far vertex) of the interior triangles
        self._p = None               # the points' positions it was last made regular for
        self._failed = ""
        self._failures = 0           # repairs failed in a row (reset by one that works)
        self._cooldown = 0           # updates left that build at once, without trying flips
        self.builds = 0
        self.why = {}                # why it was built again: reason -> count
        self.flips = 0
        self.checks = 0

    # -- positions and the lifting ------------------------------------------------------

    def _coords(self, p):
        return np.concatenate([p[self.points], self.ghosts])

    def _weights(self):
        return np.concatenate([self.r[self.points], np.zeros(len(self.ghosts))]) ** 2

    # -- building ----------------------------------------------------------------------

    def build(self, p: np.ndarray, points: np.ndarray, why: str = "first", ghosts=None) -> bool:
        """Triangulate from scratch (qhull). False when qhull cannot (degenerate points).
        ``ghosts``: (4, 3) corners to use instead of new ones around the points (they decide
        the tetrahedra outside the spheres, so only equal ghosts give equal rings)."""
        self.why[why] = self.why.get(why, 0) + 1
        self.points = np.asarray(points)
        self._rings = self._inner = None
        if len(self.points) < 5:
            self.tets = None
            return False
        pts = p[self.points]
        centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        reach = float(np.max(np.linalg.norm(pts - centre, axis=1))) + 4.0 * float(self.r[self.points].max())
        # a regular tetrahedron whose inscribed sphere holds the foam with room to move
        self.ghosts = (centre + 3.0 * (1.0 + GHOST_MARGIN) * reach * _TETRAHEDRON
                       if ghosts is None else np.array(ghosts, dtype=float))
        self._room = (centre, (1.0 + GHOST_MARGIN) * reach)
        x = self._coords(p)
        centre = x.mean(axis=0)
        lift = np.c_[x - centre, np.sum((x - centre) ** 2, 1) - self._weights()]
        try:
            # Q5 Q8: no outer planes, no near-inside points (neither is used, and qhull
            # is faster without them; the tetrahedra are the same)
            hull = ConvexHull(lift, qhull_options="Qt Qbb Q5 Q8")
        except (QhullError, ValueError):
            self.tets = None
            return False
        lower = hull.equations[:, 3] < 0
        low = np.flatnonzero(lower)
        renumber = np.full(len(lower), -1)
        renumber[low] = np.arange(len(low))
        tets = hull.simplices[low].copy()
        nbr = renumber[hull.neighbors[low]]                 # upper facets: -1 (the ghosts' hull)
        # orient every tetrahedron positively (swap two vertices and their neighbours)
        neg = _orient(x[tets]) < 0
        tets[neg] = tets[neg][:, [1, 0, 2, 3]]
        nbr[neg] = nbr[neg][:, [1, 0, 2, 3]]
        self.tets, self.nbr, self.live = tets, nbr, np.ones(len(tets), bool)
        used = np.zeros(len(x), bool)
        used[tets.ravel()] = True
        self.redundant = np.flatnonzero(~used)
        self._located = np.zeros(len(self.redundant), int)
        self._p = pts.copy()
        self.builds += 1
        return True

    # -- keeping it regular ------------------------------------------------------------

    def update(self, p: np.ndarray, points: np.ndarray, moved: np.ndarray | None = None,
               radii: np.ndarray | None = None) -> bool:
        """Make this the regular triangulation of ``points`` at p (and ``radii``, where
        they change): check, flip, or build. ``moved``: the only bubbles that moved or
        changed radius since the last update (None: any may have); only the tetrahedra
        around them are checked. False when no triangulation exists (qhull fails)."""
        if radii is not None:
            self.r = np.asarray(radii, dtype=float)
        if self.tets is None or len(points) != len(self.points) or not np.array_equal(points, self.points):
            return self.build(p, points, "bubbles")
        centre, room = self._room
        if moved is None:
            verts = None
        else:
            at = np.minimum(np.searchsorted(self.points, moved), len(self.points) - 1)
            verts = at[self.points[at] == moved]            # the moved bubbles that are points
            if not len(verts):
                return True
        if np.any(np.sum((p[self.points] - centre) ** 2, axis=1) >= room ** 2):
            return self.build(p, points, "room")  # a bubble left the ghosts' inscribed sphere
        if self._cooldown > 0:                    # flips failed lately: the foam moves fast
            self._cooldown -= 1
            return self.build(p, points, "cooldown")
        if self._follow(self._p, p, verts, SUBSTEPS) is None:
            self._failures += 1
            self._cooldown = min(self._failures, MAX_COOLDOWN) - 1
            return self.build(p, points, self._failed)
        self._failures = 0
        self._p = p[self.points].copy()
        return True

    def _follow(self, start, p, verts, depth: int):
        """Flip along the motion from ``start`` (positions of the points) to p; where a
        tetrahedron would turn inside out on the way, in halves of it (``depth`` times).
        ``verts``: the vertices that moved (None: any)."""
        end = p[self.points]
        x = self._coords(p)
        self.checks += 1
        if verts is None:
            live = np.flatnonzero(self.live)
        else:                                       # only what holds a moved vertex can change
            touched = np.zeros(len(x), bool)
            touched[verts] = True
            near = _holding(touched, self.tets) & self.live
            live = np.flatnonzero(near)
        if np.any(_orient(x[self.tets[live]]) <= 0.0):       # a tetrahedron turned inside out
            if depth == 0:
                self._failed = "inverted"
                return None
            half = p.copy()
            half[self.points] = 0.5 * (start + end)
            if self._follow(start, half, verts, depth - 1) is None:
                return None
            return self._follow(half[self.points], p, verts, depth - 1)
        w = self._weights()
        if self._inner is None:          # the interior triangles, each once (t < u)
            every = np.flatnonzero(self.live)
            t, v = np.nonzero(self.nbr[every] >= 0)
            t = every[t]
            u = self.nbr[t, v]
            once = t < u
            t, v, u = t[once], v[once], u[once]
            self._inner = (t, v, u, self.tets[t], self._far_vertex(t, u))
        t, v, u, tets, far = self._inner
        if verts is not None:
            pick = np.flatnonzero(near[t] | near[u])
            t, v, tets, far = t[pick], v[pick], tets[pick], far[pick]
        bad = _gaps(x, w, tets, far, scaled=True) < -GAP_TOLERANCE
        if bad.any() and not self._flip(x, w, list(zip(t[bad].tolist(), v[bad].tolist()))):
            self._failed = "flips"
            return None
        if len(self.redundant) and not self._keep_redundant(x, w):
            self._failed = "redundant"
            return None
        return True

    def _far_vertex(self, t, u):
        """The vertex of tetrahedron u that is not in its neighbour t, (k,)."""
        tu = self.tets[u]
        inside = (tu[:, :, None] == self.tets[t][:, None, :]).any(axis=2)
        return tu[np.arange(len(u)), np.argmin(inside, axis=1)]

    def _flip(self, x, w, queue) -> bool:
        """Flip until every triangle checked is locally regular; False if one cannot be."""
        budget = 50 * len(queue) + 1000
        stuck = 0
        while queue:
            budget -= 1
            if budget < 0 or stuck > len(queue):
                return False
            t, v = queue.pop()
            if not self.live[t]:
                stuck = 0
                continue
            u = int(self.nbr[t, v])
            if u < 0:
                continue
            d = int(self.tets[t, v])
            e = int(self._far_vertex(np.array([t]), np.array([u]))[0])
            if _gaps(x, w, self.tets[t][None], np.array([e]), scaled=True)[0] >= -GAP_TOLERANCE:
                stuck = 0
                continue
            new = self._flip_one(x, t, v, u, d, e)
            if new is None:
                queue.insert(0, (t, v))            # perhaps flippable once others are done
                stuck += 1
                continue
            stuck = 0
            self.flips += 1
            for s in new:
                queue.extend((s, k) for k in range(4))
        return True

    def _flip_one(self, x, t, v, u, d, e):
        """Flip the triangle abc between t = abcd and u = abce: 2-3 if the segment de
        crosses it, 3-2 if a third tetrahedron abde closes the reflex edge ab. Returns the
        new tetrahedra, or None if neither applies."""
        a, b, c = (int(k) for k in self.tets[t, _FACE_OF[v]])
        # seen from edge ab, d and e on opposite sides of the plane abd-e: for a positively
        # oriented abcd the segment de crosses the triangle iff all three are -orient(abcd)
        ref = np.sign(_orient(x[np.array([[a, b, c, d]])])[0])
        s = np.sign(_orient(x[np.array([[a, b, d, e], [b, c, d, e], [c, a, d, e]])]))
        if ref == 0 or np.any(s == 0):
            return None                                 # degenerate: a 4-4 flip, not done here
        reflex = np.flatnonzero(s == ref)
        if len(reflex) == 0:
            return self._replace([t, u], [(a, b, d, e), (b, c, d, e), (c, a, d, e)], x)
        if len(reflex) > 1:
            return None
        # one reflex edge: flip it away if exactly three tetrahedra share it
        p0, p1, other = [(a, b, c), (b, c, a), (c, a, b)][int(reflex[0])]
        w3 = self._across(t, (p0, p1, d))
        if w3 < 0 or w3 != self._across(u, (p0, p1, e)) or set(self.tets[w3].tolist()) != {p0, p1, d, e}:
            return None
        return self._replace([t, u, w3], [(p0, other, d, e), (p1, other, d, e)], x)

    def _across(self, t, face):
        """The tetrahedron across face (three vertex ids) of tetrahedron t."""
        verts = self.tets[t].tolist()
        v = [k for k in range(4) if verts[k] not in face]
        return int(self.nbr[t, v[0]]) if len(v) == 1 else -1

    def _replace(self, old, new_verts, x):
        """Put tetrahedra new_verts in place of old (the same region), linking neighbours."""
        new_verts = [np.array(q) for q in new_verts]
        for k, q in enumerate(new_verts):
            vol = _orient(x[q[None]])[0]
            if vol == 0:
                return None
            if vol < 0:
                new_verts[k] = q[[1, 0, 2, 3]]
        outside = {}
        for t in old:
            for k in range(4):
                nb = int(self.nbr[t, k])
                if nb not in old:
                    outside[frozenset(self.tets[t, _FACE_OF[k]].tolist())] = nb
        ids = list(old[:len(new_verts)])
        for t in old[len(new_verts):]:
            self.live[t] = False
        while len(ids) < len(new_verts):
            ids.append(self._grow())
        inner = {}
        for t, q in zip(ids, new_verts):
            self.tets[t] = q
            self.live[t] = True
        for t, q in zip(ids, new_verts):
            for k in range(4):
                face = frozenset(q[_FACE_OF[k]].tolist())
                if face in inner:
                    s, ks = inner.pop(face)
                    self.nbr[t, k], self.nbr[s, ks] = s, t
                elif face in outside:
                    nb = outside[face]
                    self.nbr[t, k] = nb
                    if nb >= 0:
                        back = [m for m in range(4) if int(self.tets[nb, m]) not in face][0]
                        self.nbr[nb, back] = t
                else:
                    inner[face] = (t, k)
        self._rings = self._inner = None
        return ids

    def _grow(self) -> int:
        """A free slot for a tetrahedron (marked live)."""
        dead = np.flatnonzero(~self.live)
        if not len(dead):
            extra = max(len(self.tets) // 8, 16)
            self.tets = np.concatenate([self.tets, np.zeros((extra, 4), self.tets.dtype)])
            self.nbr = np.concatenate([self.nbr, np.full((extra, 4), -1, self.nbr.dtype)])
            self.live = np.concatenate([self.live, np.zeros(extra, bool)])
            dead = np.flatnonzero(~self.live)
        self.live[dead[0]] = True
        return int(dead[0])

    def _locate(self, q, x):
        """The tetrahedra holding points q (vertex ids), (k,), or None if a walk fails.

        Walks from where each was last found, all at once: across the face with the most
        negative barycentric coordinate until none is negative."""
        at = self._located if len(self._located) == len(q) else np.zeros(len(q), int)
        at = np.where(self.live[at], at, np.flatnonzero(self.live)[0])
        for _ in range(MAX_WALK):
            bary = _barycentric(x[self.tets[at]], x[q])
            worst = np.argmin(bary, axis=1)
            out = bary[np.arange(len(q)), worst] < -1e-12
            if not out.any():
                return at
            step = self.nbr[at[out], worst[out]]
            if np.any(step < 0):
                return None                       # walked out of the domain
            at[out] = step
        return None

    def _keep_redundant(self, x, w) -> bool:
        """Bubbles without a power cell must still lie above the lifted triangulation; one
        that does not has a cell now and is inserted (a 1-4 split of the tetrahedron
        holding it, then flips). False where that fails."""
        at = self._locate(self.redundant, x)
        if at is None:
            return False
        self._located = at
        emerged = _gaps(x, w, self.tets[at], self.redundant, scaled=True) < -GAP_TOLERANCE
        if not emerged.any():
            return True
        for q in self.redundant[emerged].tolist():
            keep = self.redundant != q
            self.redundant, self._located = self.redundant[keep], self._located[keep]
            t = self._locate(np.array([q]), x)
            if t is None:
                return False
            a, b, c, d = self.tets[int(t[0])].tolist()
            new = self._replace([int(t[0])], [(q, b, c, d), (a, q, c, d), (a, b, q, d), (a, b, c, q)], x)
            if new is None or not self._flip(x, w, [(s, k) for s in new for k in range(4)]):
                return False
        return True

    # -- what the contact finder wants -------------------------------------------------

    def rings(self):
        """(e0, e1, third) for every triangle's three edges between bubbles: edge
        (e0, e1) (bubble indices, e0 < e1) has the bubble ``third`` in its ring."""
        if self._rings is None:
            live = np.flatnonzero(self.live)
            t, v = np.repeat(live, 4), np.tile(np.arange(4), len(live))
            nb = self.nbr[t, v]
            keep = (nb < 0) | (t < nb)
            tri = self.tets[t[keep][:, None], _FACE_OF[v[keep]]]          # (f, 3)
            e0 = tri[:, [0, 0, 1]].ravel()
            e1 = tri[:, [1, 2, 2]].ravel()
            third = tri[:, [2, 1, 0]].ravel()
            m = len(self.points)
            real = (e0 < m) & (e1 < m) & (third < m)        # ghosts bound no face
            e0, e1, third = self.points[e0[real]], self.points[e1[real]], self.points[third[real]]
            self._rings = (np.minimum(e0, e1), np.maximum(e0, e1), third)
        return self._rings


def _holding(flags: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Whether each tetrahedron (T, 4) holds a vertex whose flag (bool) is set, (T,): the
    four flags of a row read as one int32 (far cheaper than any(axis=1))."""
    return flags[tets].view(np.int32).ravel() != 0


def _orient(q: np.ndarray) -> np.ndarray:
    """Orientation det[b-a, c-a, d-a] of tetrahedra q (k, 4, 3)."""
    rel = q[:, 1:] - q[:, :1]
    return _det3(rel[:, 0], rel[:, 1], rel[:, 2])


def _det3(a, b, c):
    """det[a, b, c] = a·(b x c) of rows (k, 3) each."""
    return (a[:, 0] * (b[:, 1] * c[:, 2] - b[:, 2] * c[:, 1])
            + a[:, 1] * (b[:, 2] * c[:, 0] - b[:, 0] * c[:, 2])
            + a[:, 2] * (b[:, 0] * c[:, 1] - b[:, 1] * c[:, 0]))


def _gaps(x, w, tets, far, scaled: bool = False):
    """Lift gap of vertex ``far`` over the lifted plane of each tetrahedron, (k,):
    negative when it lies below (the triangle between them is not locally regular).

    In coordinates relative to the first vertex a, rows X = x - a with lift
    l = |X|² - w + w_a for b, c, d, e: δ = det[X l] / det[X_b X_c X_d] (reducing the
    last column by the plane leaves δ there). ``scaled``: δ over the tetrahedron's size²."""
    a = tets[:, 0]
    rows = np.concatenate([tets[:, 1:], far[:, None]], axis=1)        # (k, 4)
    rel = x[rows] - x[a][:, None, :]
    sq = np.einsum("kij,kij->ki", rel, rel)
    lift = sq - w[rows] + w[a][:, None]
    b, c, d, e = rel[:, 0], rel[:, 1], rel[:, 2], rel[:, 3]
    # det4 expanded along the lift column (signs -, +, -, +)
    bcd = _det3(b, c, d)
    det4 = (-lift[:, 0] * _det3(c, d, e) + lift[:, 1] * _det3(b, d, e)
            - lift[:, 2] * _det3(b, c, e) + lift[:, 3] * bcd)
    with np.errstate(divide="ignore", invalid="ignore"):
        gap = det4 / bcd
        if scaled:
            gap = gap / sq.max(axis=1)
    return np.where(np.isnan(gap), -np.inf, gap)            # a flat tetrahedron: not regular


def _barycentric(q: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Barycentric coordinates of points y (k, 3) in tetrahedra q (k, 4, 3), (k, 4)."""
    m = np.transpose(q[:, 1:] - q[:, :1], (0, 2, 1))
    ok = np.abs(np.linalg.det(m)) > 0
    lam = np.zeros((len(q), 3))
    lam[ok] = np.linalg.solve(m[ok], (y[ok] - q[ok, 0])[..., None])[..., 0]
    return np.c_[1.0 - lam.sum(axis=1), lam]
