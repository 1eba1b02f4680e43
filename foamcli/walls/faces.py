"""Which walls are visible, and how much of each is a face (model.md §7).

A wall is the disk where two spheres cross (planes.py). It is *visible* when some part
of it is not cut away by the walls of a third bubble: decided exactly, as the
feasibility of a disk intersected with half-planes (disk.py), so it looks at the whole
disk, not at one point of it. The bubbles that can cut a wall are those overlapping
both.

These are numpy functions over batches of pairs: the reference that the finder's
compiled kernel (kernels.py) is held to, and what one-off callers use.

A spring that switches on and off with its wall has no equilibrium at the switch (a
compressed pair pushes itself apart until its face vanishes, then drifts back: it
flickered every step and a random foam never settled). So each spring is weighted by
its face: the exact area of the face (face_shares), ramped smoothly to full strength
at FACE_RAMP x π r_min², which nearly every real face exceeds (face_weights).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .cells import FaceGeometry, cut_face_geometry, whole_face_geometry
from .disk import CHUNK, disk_meets_halfplanes, face_fraction
from .planes import plane_basis, wall_planes

VISIBILITY_SLACK = 1e-6      # a wall is visible while cut away by less than this x (r_i + r_j)
FACE_RAMP = 0.02             # a spring's weight ramps up while its face grows to this x π r_min²
AREA_CERTAIN = 0.05          # faces are measured exactly below this x π r_min² (> FACE_RAMP)


def adjacency(i: np.ndarray, j: np.ndarray, n: int) -> sp.csr_matrix:
    m = len(i)
    return sp.csr_matrix((np.ones(2 * m, np.int8), (np.concatenate([i, j]), np.concatenate([j, i]))),
                         shape=(n, n))


def visible_walls(p: np.ndarray, r: np.ndarray, i: np.ndarray, j: np.ndarray,
                  subset: np.ndarray | None = None, adj=None) -> np.ndarray:
    """For overlapping pairs (i, j): whether their wall is visible, (m,) bool (see _faces)."""
    return _faces(p, r, i, j, subset, adj, areas=None)[0]


def face_weights(p: np.ndarray, r: np.ndarray, i: np.ndarray, j: np.ndarray,
                 subset: np.ndarray | None = None, adj=None) -> np.ndarray:
    """For overlapping pairs (i, j): the weight of their face's spring, (m,) in [0, 1].

    A smooth ramp in the face's area a = A / (π min(r_i, r_j)²): 0 for a hidden wall,
    1 from a = FACE_RAMP on, which nearly every real face exceeds, so that a spring fades
    in and out with its face instead of switching (a switched spring has no equilibrium
    at the switch: the pair flickers on and off every step and the foam never settles).
    Measured against the smaller bubble rather than the wall's own disk, a spring also
    fades in as two bubbles begin to touch (no jump in force at contact), and a small disk
    that is cut does not make the weight steep. A pair where one sphere holds the other
    has no face and weighs 0: it is pushed apart by the squeeze rule (sim/springs.py), which
    is continuous there (a held pair weighing 1 made the weight jump from 1 to 0 as the
    smaller sphere came out through the larger one's surface).
    """
    share = face_shares(p, r, i, j, subset, adj, exact_below=AREA_CERTAIN)
    if subset is not None:
        i, j = i[subset], j[subset]
    return _weights(r, i, j, share, wall_planes(p, r, i, j)[2])


def _weights(r, i, j, share, rho2):
    """face_weights from the faces' shares of their disks."""
    x = np.clip(share * np.maximum(rho2, 0.0) / (FACE_RAMP * np.minimum(r[i], r[j]) ** 2), 0.0, 1.0)
    return np.where(rho2 <= 0.0, 0.0, x * x * (3.0 - 2.0 * x))          # smoothstep


def face_shares(p: np.ndarray, r: np.ndarray, i: np.ndarray, j: np.ndarray,
                subset: np.ndarray | None = None, adj=None, exact_below: float = 1.0) -> np.ndarray:
    """For overlapping pairs (i, j): the share of each wall's disk that is their face, (m,).

    0 for a hidden wall, 1 for a wall no third bubble cuts (or one sphere inside the other).
    A face that provably has an area of at least ``exact_below`` x π min(r_i, r_j)² may
    be given as 1: the exact area is computed only where it could matter.
    """
    return _faces(p, r, i, j, subset, adj, areas=exact_below)[1]


def _faces(p, r, i, j, subset, adj, areas: float | None, geometry: bool = False):
    """(visible (m,) bool, visible share of the disk (m,) float or None, FaceGeometry or
    None) for pairs (i, j); shares are computed (exactly below ``areas``, see face_shares)
    unless areas is None; ``geometry``: also each face's FaceGeometry (cells.py), and
    every share exactly.

    ``i, j`` must be all the overlapping pairs (they define who can cut a wall);
    ``subset`` restricts the answer to those pair indices (the result then has their length).
    ``adj``: their adjacency matrix, where the caller has it.

    A point x of the wall of i and j belongs to their shared face unless a third bubble
    k has a smaller power there: |x-p_k|² - r_k² < |x-p_i|² - r_i² (= that of j on the
    wall). Only bubbles k overlapping both i and j can do that. In the wall's plane each
    such k is a half-plane; the face is non-empty iff the disk meets all of them. A pair
    where one sphere holds the other (no circle of contact) counts as a contact, so the
    spring can push them apart.
    """
    n_b = len(r)
    i_all, j_all = i, j
    if subset is not None:
        i, j = i[subset], j[subset]
    m = len(i)
    normal, c, rho2 = wall_planes(p, r, i, j)
    visible = np.ones(m, bool)
    fraction = np.ones(m) if areas is not None else None
    held = rho2 <= 0.0
    rho = np.sqrt(np.maximum(rho2, 0.0))

    def done(pairs=np.zeros(0, int), G=None, S=None, count=None, tol=None, angles=None):
        if not geometry:
            return visible, fraction, None
        return visible, fraction, _geometry(p, r, i, j, c, rho, visible & ~held, pairs, G, S,
                                            count, tol, angles, fraction)
    if m == 0:
        return done()
    # third bubbles overlapping both: nonzeros of A[i] * A[j]
    if adj is None:
        adj = adjacency(i_all, j_all, n_b)
    common = adj[i].multiply(adj[j]).tocoo()
    q, k = common.row, common.col
    if len(q) == 0:
        return done()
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
    q, gu, dist, k = q[cuts], g[cuts] / gn[cuts, None], dist[cuts], k[cuts]
    # per pair, the cutting lines sorted from the deepest cut outwards, padded to one width
    # (one float key, pair + depth in [0, 1): the order within a pair only guides the
    # active set of disk_meets_halfplanes, so ties that rounding merges do not matter)
    order = np.argsort(q + 0.5 * (1.0 + dist / rho[q]) * (1.0 - 1e-9), kind="stable")
    q, gu, dist, k = q[order], gu[order], dist[order], k[order]
    start = np.flatnonzero(np.r_[True, q[1:] != q[:-1]]) if len(q) else np.zeros(0, int)
    pairs, count = q[start], np.diff(np.r_[start, len(q)])
    width = int(count.max()) if len(count) else 0
    slot = np.arange(len(q)) - np.repeat(start, count)
    G = np.tile([1.0, 0.0], (len(pairs), width, 1))
    S = np.full((len(pairs), width), np.inf)
    row = np.repeat(np.arange(len(pairs)), count)
    G[row, slot] = gu
    S[row, slot] = dist
    rho_p = rho[pairs]
    tol = VISIBILITY_SLACK * (r[i[pairs]] + r[j[pairs]])
    visible[pairs], depth = disk_meets_halfplanes(G, S, rho_p, tol)
    visible[held] = True
    if geometry:
        # each line's third bubble k: the angles of the triangle (i, j, k) at i and at j
        # (atan2 of |n x e| and n·e: the cross product is the same from i and from j)
        e_i, e_j = p[k] - p[i[q]], p[k] - p[j[q]]
        cross = np.linalg.norm(np.cross(normal[q], e_i), axis=1)
        angles = np.zeros((2, len(pairs), width))
        angles[0, row, slot] = np.arctan2(cross, np.einsum("ij,ij->i", normal[q], e_i))
        angles[1, row, slot] = np.arctan2(cross, -np.einsum("ij,ij->i", normal[q], e_j))
        return done(pairs, G, S, count, tol, angles)
    if areas is not None:
        fraction[~visible] = 0.0
        # a face that holds a disk of radius sqrt(areas) r_min has at least that area over
        # π r_min²: the exact area is needed only below
        seen = visible[pairs] & (depth < np.sqrt(areas) * np.minimum(r[i[pairs]], r[j[pairs]]))
        # O(lines²) per face: batch faces with similar numbers of lines, not all padded
        # to the most crowded one
        at = np.flatnonzero(seen)
        at = at[np.argsort(count[at], kind="stable")]
        for lo in range(0, len(at), CHUNK):
            idx = at[lo:lo + CHUNK]
            wide = int(count[idx].max())
            fraction[pairs[idx]] = face_fraction(G[idx, :wide], S[idx, :wide], rho_p[idx], tol[idx])
        fraction[held] = 1.0
    return visible, fraction, None


def _geometry(p, r, i, j, c, rho, faced, pairs, G, S, count, tol, angles, fraction):
    """FaceGeometry of the pairs (i, j) with a face (``faced``): those cut by lines
    (``pairs``, with their G, S, count, tol and the angles (2, b, w) of the triangles
    (i, j, k) at i and j) and whole disks; sets the exact shares into
    ``fraction`` (where given). A held pair (one sphere inside the other) has no face."""
    m = len(i)
    d = np.linalg.norm(p[j] - p[i], axis=1)
    out = FaceGeometry.empty(m)
    cut = np.zeros(m, bool)
    if len(pairs):
        keep = faced[pairs]
        at = pairs[keep]
        cut[at] = True
        out.put(at, cut_face_geometry(r[i[at]], r[j[at]], c[at], d[at], rho[at],
                                      G[keep], S[keep], count[keep], tol[keep],
                                      angles[:, keep]))
    whole = np.flatnonzero(faced & ~cut)
    out.put(whole, whole_face_geometry(r[i[whole]], r[j[whole]], c[whole], d[whole], rho[whole]))
    out.h_i[:], out.d[:] = c, d
    if fraction is not None:
        fraction[:] = np.where(faced, out.area / np.maximum(np.pi * rho ** 2, 1e-300), 0.0)
        fraction[~faced & (rho ** 2 <= 0.0)] = 1.0        # held pairs: as face_shares says
    return out


def face_geometry(p: np.ndarray, r: np.ndarray, i: np.ndarray, j: np.ndarray,
                  subset: np.ndarray | None = None, adj=None):
    """(weights (m,) as face_weights gives them, FaceGeometry (cells.py)) of overlapping
    pairs (i, j), or of pairs ``subset``: every face measured exactly."""
    _, share, geo = _faces(p, r, i, j, subset, adj, areas=1.0, geometry=True)
    if subset is not None:
        i, j = i[subset], j[subset]
    return _weights(r, i, j, share, wall_planes(p, r, i, j)[2]), geo
