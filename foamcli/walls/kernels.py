"""The walls' hot loop, compiled (numba): one pass per pair decides its face.

For each pair (i, j) of overlapping bubbles it finds the third bubbles that cut the wall's
disk (those overlapping both, from the overlap graph's sorted rows), decides whether any
of the disk is left (region.py: the active-set test of disk.disk_meets_halfplanes), and
measures what is left: its share of the disk and, through measure.py, the solid angles
it subtends from both centres, the lens of its Laplace cap, its moments and its edges'
pull on the cells' pressures (disk.boundary, solid_angle, lens_volume, moments). The numpy functions of
disk.py and faces.py are the same computation in batches; the tests hold this kernel to
them. Compiled once per machine (cache=True, in numba's cache folder).
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..parallel import threads
from .faces import FACE_RAMP, VISIBILITY_SLACK
from .measure import LENS_NODES, LENS_WEIGHTS, _edges, _lens, _moments, _solid_angles
from .region import _boundary, _meets, _prune

HIDERS = 4                   # bubbles kept per pair that together hid its wall (_meets' first round)
VISIBLE = -2                 # hiders[q, 0] of a wall visible when last decided: [q, 1] holds its reach
REACH_ROOM = 0.05            # ... its face's last reach, and this share more (decide_faces)
FIELDS = ("area", "h_i", "omega_i", "omega_j", "lens", "d", "polar", "quartic", "edge_i",
          "edge_j")


def no_hiders(m: int) -> np.ndarray:
    """(m, HIDERS) int32 of -1: pairs that nothing is known to hide (decide_faces)."""
    return np.full((m, HIDERS), -1, np.int32)


def decide(p, r, i, j, indptr, indices, subset, hiders, weight, geometry=None) -> None:
    """decide_faces for the pairs ``subset`` of (i, j), at positions p (n, 3) and radii r
    (n,), into ``weight`` (m,) and ``geometry`` (cells.FaceGeometry of m, or None) in
    place; the overlap graph's rows indptr, indices; ``hiders`` (m, HIDERS) tried first
    and updated."""
    fields = ([getattr(geometry, f) for f in FIELDS] if geometry is not None
              else [np.empty(0)] * len(FIELDS))
    decide_faces(p, r, i, j, np.asarray(subset, np.int64), indptr, indices, VISIBILITY_SLACK,
                 FACE_RAMP, geometry is not None, hiders, weight, *fields, LENS_NODES,
                 LENS_WEIGHTS, 4 * threads())


def changed_walls(p, r, i, j, need, graph, hiders, moved, p_was, r_was) -> np.ndarray:
    """The pairs of ``need`` (indices, sorted) whose walls may have changed when the
    bubbles ``moved`` (n,) bool went from p_was, r_was to p, r (n, 3), (n,) (both
    positions of every bubble; the others the same in both), given the overlap graph's
    rows (indptr, indices, pair: pairs.overlap_graph with_pairs) and each pair's
    ``hiders`` from its last decision: all but the visible walls of two unmoved bubbles
    whose moved third bubbles lie beyond their face's last reach both before and after.

    decide_faces leaves out every line farther from a visible wall's centre than its
    face's last reach (hiders[q, 1]), so such a third bubble's moves change none of that
    wall's bits: in a settled 100,000-bubble foam ~120 creeping bubbles a step had ~85,000
    pairs decided again, ~27,000 of them visible walls (~1.2 us each), most for a third
    bubble far from their face. Hidden walls all stay (their hiders are tried first:
    ~0.1 us). It rests on decide_faces' reach logic as it is (the lines kept below the
    bound, _prune's stop before the farther ones, the retry's test with REACH_ROOM):
    a change there must keep the sift's test, or change it with it; the test of
    test_incremental holds it to a fresh decision to the bit."""
    return _changed_walls(p, r, i, j, need, *graph, np.flatnonzero(moved), moved, hiders, p_was,
                          r_was)


@nb.njit(cache=True)
def _changed_walls(p, r, pi, pj, need, indptr, indices, pair, movers, moved, hiders, p_was, r_was):
    """changed_walls: first near[q] for each visible wall q of two unmoved bubbles that a
    bubble of ``movers`` overlapping both reaches (its line nearer the wall's centre than
    the face's last reach, before or after), from each mover's row: the pairs of its
    neighbours that it overlaps (marked); then the pairs of ``need`` that are not such
    walls, or are near."""
    near = np.zeros(len(pi), np.bool_)
    mark = np.full(len(indptr) - 1, -1, np.int64)
    bound_f = np.empty(1, np.float32)
    bound_i = bound_f.view(np.int32)
    for k in movers:
        for e in range(indptr[k], indptr[k + 1]):
            mark[indices[e]] = k
        for e in range(indptr[k], indptr[k + 1]):
            a = indices[e]
            if moved[a]:
                continue
            for f in range(indptr[a], indptr[a + 1]):
                b = indices[f]             # the pair (a, b), a < b: its ends i, j
                if b <= a or mark[b] != k or moved[b] or near[pair[f]]:
                    continue
                q = pair[f]
                d, nx, ny, nz, c, rho2 = _axis(p, r, a, b)
                if rho2 <= 0.0:
                    continue
                rho = math.sqrt(rho2)
                ux, uy, uz, vx, vy, vz = _basis(nx, ny, nz)
                room = 1e-9 * (r[a] + r[b])   # beyond the kernel's own test (dd < bound), for rounding
                # the nearer of k's lines, before and after (a pair's hiders are read only
                # where one cuts its disk: most do not, and the read misses the caches)
                dd = np.inf
                for now in (True, False):
                    g1, g2, s, _ = (_line(p, r, a, k, c, nx, ny, nz, ux, uy, uz, vx, vy, vz) if now else
                                    _line(p_was, r_was, a, k, c, nx, ny, nz, ux, uy, uz, vx, vy, vz))
                    gn = math.sqrt(g1 * g1 + g2 * g2)
                    dd = min(dd, -np.inf if gn < 1e-12 * (r[a] + r[b]) else s / gn)
                if dd >= rho + room or hiders[q, 0] != VISIBLE:
                    continue
                bound_i[0] = hiders[q, 1]
                if dd < min(rho, np.float64(bound_f[0])) + room:
                    near[q] = True
    keep = np.empty(len(need), np.bool_)
    for t in range(len(need)):
        q = need[t]
        keep[t] = moved[pi[q]] or moved[pj[q]] or hiders[q, 0] != VISIBLE or near[q]
    return need[keep]


@nb.njit(cache=True, inline="always")
def _smoothstep(x):
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


@nb.njit(cache=True, parallel=True)
def decide_faces(p, r, pi, pj, subset, indptr, indices, slack, face_ramp, geometry, hiders,
                 weight, area, h_i, omega_i, omega_j, lens, dist, polar, quartic, edge_i,
                 edge_j, nodes, weights, parts):
    """For the pairs ``subset`` of (pi, pj): face weights (faces.face_weights) into
    ``weight`` and, with ``geometry``, their FaceGeometry fields (cells.py) into area, h_i,
    omega_i, omega_j, lens, dist, polar, quartic, edge_i, edge_j (all indexed like the pairs:
    the others are left as they are). Third bubbles come from
    the overlap graph (indptr, indices: CSR, sorted rows). ``hiders`` (m, HIDERS),
    indexed like the pairs: the bubbles that hid each pair's wall when it was last
    decided (-1 padded: none), tried first, and updated: most overlapping pairs are
    hidden, by one bubble or by a few together, and mostly by the same from one step to
    the next; a wall then visible has VISIBLE and its face's reach instead (the lines
    sorted first, below). Each thread works through its share of the pairs
    with scratch arrays of its own, sized by the graph's widest row. nodes, weights: the
    Gauss-Legendre rule of the lens integral; parts: how many shares to deal out (a few
    per thread)."""
    width = 1
    for b in range(len(indptr) - 1):
        width = max(width, indptr[b + 1] - indptr[b])
    parts = max(1, min(len(subset), parts))
    for part in nb.prange(parts):
        gx = np.empty(width)
        gy = np.empty(width)
        S = np.empty(width)
        ids = np.empty(width, np.int64)
        third = np.empty(width, np.int64)
        slot = np.empty(width, np.int64)
        lines = np.empty((5, width))
        lo = np.empty(width)
        hi = np.empty(width)
        yx = np.empty(1 + 2 * width + width * (width - 1) // 2)
        yy = np.empty_like(yx)
        starts = np.empty(2 * width)
        ends = np.empty(2 * width)
        px = np.empty(8 + width)
        py = np.empty(8 + width)
        qx = np.empty(8 + width)
        qy = np.empty(8 + width)
        mark = np.full(len(indptr) - 1, -1, np.int64)    # which row marked each bubble last
        line_of = np.empty(len(indptr) - 1, np.int64)    # each third bubble's column of lines
        stamped = np.full(1, -1, np.int64)
        bound_f = np.empty(1, np.float32)             # a reach, kept in a hiders' int32
        bound_i = bound_f.view(np.int32)
        first = part * len(subset) // parts
        last = (part + 1) * len(subset) // parts
        for t in range(first, last):
            q = subset[t]
            i, j, hide = pi[q], pj[q], hiders[q]
            d, nx, ny, nz, c, rho2 = _axis(p, r, i, j)
            weight[q] = 0.0
            if geometry:
                _clear(q, c, d, area, h_i, omega_i, omega_j, lens, dist, polar, quartic,
                       edge_i, edge_j)
            if rho2 <= 0.0:
                _hidden_by(hide, -1)
                continue                           # one sphere holds the other: no face
            rho = math.sqrt(rho2)
            ux, uy, uz, vx, vy, vz = _basis(nx, ny, nz)
            scale = r[i] + r[j]
            tol = slack * scale
            # most hidden walls are hidden by the same bubbles as last time: tried first
            if hide[0] >= 0 and _hidden_again(p, r, i, j, c, rho, slack, nx, ny, nz, ux, uy, uz,
                                              vx, vy, vz, hide, gx, gy, S, ids, yx, yy):
                continue
            # else from all its third bubbles (the code is inline, not in a function of its
            # own: a call costs ~0.5 us, numba counting references to each array it passes).
            # A wall visible when last decided takes, first, only the lines nearer its
            # disk's centre than its face then reached, and REACH_ROOM more (sorting all
            # ~26 that cut a moving foam's visible wall was a third of deciding it): where
            # the face they leave reaches less far, every line left out misses it, and
            # _prune would have stopped before them (the same lines, the same bits); else
            # all of them, again
            bound = rho
            if hide[0] == VISIBLE:
                bound_i[0] = hide[1]
                bound = min(rho, np.float64(bound_f[0]))
            hidden = False
            reach2 = -1.0
            while True:
                w = _third_lines(p, r, i, j, c, rho, nx, ny, nz, ux, uy, uz, vx, vy, vz, indptr,
                                 indices, mark, stamped, third, lines, slot, gx, gy, S, ids,
                                 hide, geometry, line_of, bound)
                if w < 0:
                    hidden = True                  # one of them hides it alone
                    break
                if w > 0:
                    empty = _meets(gx, gy, S, w, rho, tol, yx, yy)
                    if empty > 0:                  # the deepest `empty` lines leave nothing
                        if empty <= len(hide):
                            for h in range(empty):
                                hide[h] = ids[h]
                        hidden = True
                        break
                w, reach2 = _prune(gx, gy, S, ids, w, rho, tol, px, py, qx, qy)   # those that bound it
                if bound >= rho or (reach2 >= 0.0 and math.sqrt(reach2) * (1.0 + 1e-9) + tol < bound):
                    break
                bound = rho
            if hidden:
                continue
            if reach2 >= 0.0:
                bound_f[0] = math.sqrt(reach2) * (1.0 + REACH_ROOM) + 2.0 * tol
                hide[0], hide[1] = VISIBLE, bound_i[0]
            arc = _boundary(gx, gy, S, w, rho, tol, lo, hi, starts, ends)
            covered = 0.5 * rho2 * arc
            for l in range(w):
                covered += 0.5 * S[l] * (hi[l] - lo[l])
            share = min(max(covered / (math.pi * rho2), 0.0), 1.0)
            small = min(r[i], r[j])
            weight[q] = _smoothstep(share * rho2 / (face_ramp * small * small))
            if geometry:
                area[q] = share * math.pi * rho2
                omega_i[q], omega_j[q] = _solid_angles(S, lo, hi, w, arc, c, d - c, r[i], r[j])
                kappa = abs(r[i] - r[j]) / (r[i] * r[j])
                polar[q], quartic[q], sextic = _moments(S, lo, hi, w, arc, rho2)
                lens[q] = _lens(S, lo, hi, w, arc, rho, kappa, nodes, weights, area[q], polar[q],
                                quartic[q], sextic)
                edge_i[q], edge_j[q] = _edges(lines, line_of, ids, lo, hi, w, d)


@nb.njit(cache=True, inline="always")
def _axis(p, r, i, j):
    """The wall of the pair (i, j): d = |p_j - p_i|, the unit axis n (x for coincident
    centres), the wall's distance c from p_i along it and its disk's rho² (<= 0: one
    sphere holds the other)."""
    dx, dy, dz = p[j, 0] - p[i, 0], p[j, 1] - p[i, 1], p[j, 2] - p[i, 2]
    d = math.sqrt(dx * dx + dy * dy + dz * dz)
    safe = max(d, 1e-12)
    nx, ny, nz = dx / safe, dy / safe, dz / safe
    if d < 1e-12:
        nx, ny, nz = 1.0, 0.0, 0.0
    c = (r[i] * r[i] - r[j] * r[j] + d * d) / (2.0 * safe)
    return d, nx, ny, nz, c, r[i] * r[i] - c * c


@nb.njit(cache=True, inline="always")
def _basis(nx, ny, nz):
    """The wall plane's basis u, v for the axis n, as walls.planes.plane_basis."""
    hx, hy, hz = (1.0, 0.0, 0.0) if abs(nx) < 0.9 else (0.0, 1.0, 0.0)
    ux, uy, uz = ny * hz - nz * hy, nz * hx - nx * hz, nx * hy - ny * hx
    un = math.sqrt(ux * ux + uy * uy + uz * uz)
    ux, uy, uz = ux / un, uy / un, uz / un
    return ux, uy, uz, ny * uz - nz * uy, nz * ux - nx * uz, nx * uy - ny * ux


@nb.njit(cache=True, inline="always")
def _misses(s, gn, rho, scale):
    """Whether a third bubble's half-plane (s, |g|: _line) leaves nothing of the disk:
    the wall is hidden by that bubble alone."""
    return (s < 0.0) if gn < 1e-12 * scale else (s / gn <= -rho)


@nb.njit(cache=True, inline="always")
def _clear(q, c, d, area, h_i, omega_i, omega_j, lens, dist, polar, quartic, edge_i, edge_j):
    """Pair q's FaceGeometry where it has no face: its axis, nothing else."""
    area[q], omega_i[q], omega_j[q], lens[q] = 0.0, 0.0, 0.0, 0.0
    polar[q], quartic[q], edge_i[q], edge_j[q] = 0.0, 0.0, 0.0, 0.0
    h_i[q], dist[q] = c, d


@nb.njit(cache=True, inline="always")
def _line(p, r, i, k, c, nx, ny, nz, ux, uy, uz, vx, vy, vz):
    """Third bubble k's half-plane in the wall's plane: (g1, g2, s) with the wall's
    points z = c n + a u + b v where k has the smaller power at 2 (a, b)·(g1, g2)... as
    faces._faces: 2 z·e <= |e|² - r_k² + r_i², e = p_k - p_i; and n·e."""
    ex, ey, ez = p[k, 0] - p[i, 0], p[k, 1] - p[i, 1], p[k, 2] - p[i, 2]
    g1 = 2.0 * (ux * ex + uy * ey + uz * ez)
    g2 = 2.0 * (vx * ex + vy * ey + vz * ez)
    along = nx * ex + ny * ey + nz * ez
    s = ex * ex + ey * ey + ez * ez - r[k] * r[k] + r[i] * r[i] - 2.0 * c * along
    return g1, g2, s, along


@nb.njit(cache=True, inline="always")
def _hidden_by(hide, k):
    hide[0] = k
    for h in range(1, len(hide)):
        hide[h] = -1


@nb.njit(cache=True, inline="always")
def _insert(gx, gy, S, ids, w, g1, g2, dd, gn, k):
    """Line k into (gx, gy, S, ids)[:w], kept sorted deepest cut first (insertion: few
    lines, and stable)."""
    at = w
    while at > 0 and S[at - 1] > dd:
        gx[at], gy[at], S[at], ids[at] = gx[at - 1], gy[at - 1], S[at - 1], ids[at - 1]
        at -= 1
    gx[at], gy[at], S[at], ids[at] = g1 / gn, g2 / gn, dd, k


@nb.njit(cache=True, inline="always")
def _hidden_again(p, r, i, j, c, rho, slack, nx, ny, nz, ux, uy, uz, vx, vy, vz, hide, gx, gy, S,
                  ids, yx, yy):
    """Whether the bubbles that hid the wall of (i, j) when it was last decided, ``hide``
    (HIDERS,), -1 padded, hide it still: one whose half-plane misses the disk (then it
    alone is kept in ``hide``), or all of them together. gx, gy, S, ids, yx, yy: scratch."""
    scale = r[i] + r[j]
    w = np.int64(0)                    # not the literal 0: _meets would compile for that too
    for h in range(len(hide)):
        k = hide[h]
        if k < 0:
            break
        g1, g2, s, _ = _line(p, r, i, k, c, nx, ny, nz, ux, uy, uz, vx, vy, vz)
        gn = math.sqrt(g1 * g1 + g2 * g2)
        if _misses(s, gn, rho, scale):
            _hidden_by(hide, k)
            return True
        if gn >= 1e-12 * scale and s / gn < rho:
            _insert(gx, gy, S, ids, w, g1, g2, s / gn, gn, k)
            w += 1
    return w > 1 and _meets(gx, gy, S, w, rho, slack * scale, yx, yy) > 0


@nb.njit(cache=True, inline="always")
def _third_lines(p, r, i, j, c, rho, nx, ny, nz, ux, uy, uz, vx, vy, vz, indptr, indices, mark,
                 stamped, third, lines, slot, gx, gy, S, ids, hide, geometry, line_of, bound):
    """The lines of the third bubbles that cut the disk of the wall of (i, j) (c, rho, the
    axis n, the plane's basis u, v) into (gx, gy, S, ids), deepest first; returns how many,
    or -1 where one of them hides the wall alone (then it is kept in ``hide``, else
    ``hide`` is cleared). mark, stamped, third, lines, slot: scratch (decide_faces). With
    ``geometry``, each cutting bubble k's column of ``lines`` in line_of[k]: rows 3 and 4
    hold 2 |n x e| and n·e there (e = p_k - p_i: _edges). Only lines nearer the centre
    than ``bound`` (<= rho) are kept, the deepest of those that cut the disk."""
    scale = r[i] + r[j]
    # the third bubbles: row j's members that row i holds (marked with i, once for the
    # run of pairs of one i: the pairs come sorted by i); in order of k, as a merge
    if stamped[0] != i:
        for a in range(indptr[i], indptr[i + 1]):
            mark[indices[a]] = i
        stamped[0] = i
    found = 0
    for b in range(indptr[j], indptr[j + 1]):     # kept without a branch: a third of
        k = indices[b]                            # them are not, at no pattern
        third[found] = k
        found += (mark[k] == i) & (k != i) & (k != j)
    # their lines in a loop of arithmetic alone (the compiler vectorises it), tested after
    for e in range(found):
        g1, g2, s, along = _line(p, r, i, third[e], c, nx, ny, nz, ux, uy, uz, vx, vy, vz)
        lines[0, e], lines[1, e], lines[2, e] = g1, g2, s
        lines[3, e] = math.sqrt(g1 * g1 + g2 * g2)     # 2 |n x e|: g is twice e in the plane
        lines[4, e] = along
    # those that cut the disk, in order of k ...
    w = 0
    for e in range(found):
        g1, g2, s, gn = lines[0, e], lines[1, e], lines[2, e], lines[3, e]
        if _misses(s, gn, rho, scale):             # its half-plane misses the disk: hidden
            _hidden_by(hide, third[e])
            return -1
        dd = s / gn
        # kept where it cuts the disk, without a branch (line e's s is read no more); not
        # where k is on the line through i and j, beyond (gn = 0 there: the prange body
        # divides in numpy's error model, inf, not an exception, and the test drops it)
        lines[2, w], slot[w] = dd, e
        w += (dd < bound) & (gn >= 1e-12 * scale)
    # ... then sorted deepest first, stable, by rank: a branch-free count the compiler
    # vectorises (~26 lines cut a moving foam's visible wall: an insertion sort of four
    # arrays, its branches unpredictable, was a sixth of the kernel)
    dds = lines[2]
    for t in range(w):
        dd = dds[t]
        rank = 0
        for u in range(w):
            rank += (dds[u] < dd) | ((dds[u] == dd) & (u < t))
        e = slot[t]
        gn = lines[3, e]
        gx[rank], gy[rank], S[rank], ids[rank] = lines[0, e] / gn, lines[1, e] / gn, dd, third[e]
        if geometry:
            line_of[third[e]] = e
    _hidden_by(hide, -1)
    return w
