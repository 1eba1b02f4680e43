"""The cells' passes over their faces (cells.py), compiled (numba): one loop gathers what
each cell needs of its faces, one measures every face's cap and its share of the volume
Jacobian, one lays the Jacobian out as a sparse matrix.

numpy took ~17 ms of a moving 10,000-bubble foam's cells (~60,000 faces among ~280,000
pairs): a gather of 11 fields onto the faces, a dozen bincounts and the caps' two dozen
passes, each a temporary. The sums keep numpy's order (over the faces in turn, first the
i ends' then the j ends' added), so the cells are numpy's to the last bit or nearly.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from .measure import _lens_series


@nb.njit(cache=True)
def face_sums(n, i, j, on, area, h_i, d, omega_i, omega_j, edge_i, edge_j):
    """Over the faces on (indices of pairs with area), for each of n cells: whether it has
    a face, whether its centre is on the far side of one (outside its cell), and the sums
    of its faces' solid angles, cones h A, areas and plateau edges (cells.plateau_edges),
    each the i ends' plus the j ends'. i, j: the faces' ends, (len(on),); d: the pairs'
    distances (the wall is d - h_i from p_j)."""
    has = np.zeros(n, np.bool_)
    outside = np.zeros(n, np.bool_)
    sums = np.zeros((8, n))           # Ω, h A, A, edges; at i ends (rows 0-3), j ends (4-7)
    for t in range(len(on)):
        q = on[t]
        a, b = i[t], j[t]
        h_j = d[q] - h_i[q]
        has[a] = True
        has[b] = True
        if h_i[q] <= 0.0:
            outside[a] = True
        if h_j <= 0.0:
            outside[b] = True
        sums[0, a] += omega_i[q]
        sums[1, a] += h_i[q] * area[q]
        sums[2, a] += area[q]
        sums[3, a] += edge_i[q]
        sums[4, b] += omega_j[q]
        sums[5, b] += h_j * area[q]
        sums[6, b] += area[q]
        sums[7, b] += edge_j[q]
    return has, outside, sums[0] + sums[4], sums[1] + sums[5], sums[2] + sums[6], sums[3] + sums[7]


@nb.njit(cache=True, parallel=True)
def cap_pass(R, weight, rim_weight, P, i, j, on, area, h_i, d, lens, polar, quartic, curved,
             near_coincident, max_bend, caps, gains):
    """Each face's cap and the Jacobian's off-diagonal, for the faces on (i, j: their
    ends): writes each pair's curvature κ = P_i - P_j and the squared radius of the circle
    its sphere passes through into caps (m, 2) (left 0 where not ``curved``), and each
    face's lens into gains (len(on),); returns the lens each cell gains (n,), Σ gains
    over its faces as i less over those as j, and the faces' ∂V/∂w couplings F / 2d,
    (len(on),).

    A cap through the circle where the two spheres cross (radius rho) has the lens
    ∫∫ (sqrt(1/κ² - r²) - sqrt(1/κ² - rho²)) dA ≈ κ (rho² A - ∫∫r²)/2 + κ³ (rho⁴ A - ∫∫r⁴)/8
    over the face, from its moments (within 1.3% to κ rho = 0.5); at the Laplace curvature
    κ_L (a free wall's) the kernel measured it exactly, and the difference is added as far
    as the wall is free (share, the smaller free weight of its cells). Between free cells the
    cap meets both spheres there, at Plateau's angles. A face with only edges to other
    walls has no sphere to meet: its cap passes through the circle of the face's own area,
    a² = A/π (the mean of r² over the angle round the face: ∮ r² dθ = 2A), which moves the
    same sphere along its axis by sqrt(1/κ² - rho²) - sqrt(1/κ² - a²): a constant over the
    face, the lens less A times it. The circle is mixed by the smaller rim weight of the
    wall's cells (free_weight over RIM_SHARE): only nearly enclosed cells' faces take the
    face's own circle, as their arcs on the spheres' circle are short (a cap through a
    smaller circle dips below the plane there, out of the balls)."""
    n = len(R)
    off = np.empty(len(on))
    # the faces in parallel, each its own; their sums after, in turn (the same bits)
    for t in nb.prange(len(on)):
        q = on[t]
        a, b = i[t], j[t]
        # nearly coincident centres move their wall without bound (c = Δw / 2d): cap that
        off[t] = area[q] / (2.0 * max(d[q], near_coincident * (R[a] + R[b])))
        gains[t] = 0.0
        if curved:
            gains[t] = _cap(R, weight, rim_weight, P, a, b, q, area, h_i, lens, polar, quartic,
                            max_bend, caps)
    gain_i = np.zeros(n)
    gain_j = np.zeros(n)
    if curved:
        # the lens goes to the cell of the higher pressure (the wall bulges out of it)
        for t in range(len(on)):
            gain_i[i[t]] += gains[t]
            gain_j[j[t]] += gains[t]
    return gain_i - gain_j, off


@nb.njit(cache=True, inline="always")
def _cap(R, weight, rim_weight, P, a, b, q, area, h_i, lens, polar, quartic, max_bend, caps):
    """cap_pass for the face of pair q between cells a and b: writes its cap into caps,
    returns its lens."""
    rho2 = max(R[a] * R[a] - h_i[q] * h_i[q], 0.0)
    rim = min(rim_weight[a], rim_weight[b])
    rim2 = rim * rho2 + (1.0 - rim) * area[q] / np.pi
    laplace = (R[b] - R[a]) / (R[a] * R[b])           # signed like kappa
    bound = max(max_bend / max(math.sqrt(max(rho2, rim2)), 1e-300), abs(laplace))
    kappa = min(max(P[a] - P[b], -bound), bound)
    share = min(weight[a], weight[b])
    sign = 1.0 if laplace > 0.0 else (-1.0 if laplace < 0.0 else 0.0)
    gain = (_lens_series(kappa, rho2, area[q], polar[q], quartic[q])
            + share * (sign * lens[q] - _lens_series(laplace, rho2, area[q], polar[q], quartic[q])))
    k2 = kappa * kappa
    shift = (rim2 - rho2) * kappa / (math.sqrt(max(1.0 - k2 * rho2, 0.0))
                                     + math.sqrt(max(1.0 - k2 * rim2, 0.0)))
    gain += area[q] * shift
    caps[q, 0] = kappa
    caps[q, 1] = rim2
    return gain


@nb.njit(cache=True)
def symmetric_csr(n, a, b, value, diag):
    """CSR (indptr, indices, data) of the symmetric n x n matrix with value[t] at (a[t],
    b[t]) and (b[t], a[t]) (a < b) and ``diag`` on the diagonal; where the pairs come
    sorted by (a, b), every row's columns come sorted (its lower part, the diagonal, its
    upper part). int32 indices: scipy's CSR constructor keeps them as they are (int64
    ones it scans and converts, ~0.5 ms at 10,000 cells)."""
    lower = np.zeros(n, np.int32)
    upper = np.zeros(n, np.int32)
    for t in range(len(a)):
        upper[a[t]] += 1
        lower[b[t]] += 1
    indptr = np.zeros(n + 1, np.int32)
    for r in range(n):
        indptr[r + 1] = indptr[r] + lower[r] + 1 + upper[r]
    low = indptr[:-1].copy()                 # each row's next lower slot ...
    up = indptr[:-1] + lower + 1             # ... and upper slot
    indices = np.empty(indptr[n], np.int32)
    data = np.empty(indptr[n])
    for r in range(n):
        indices[indptr[r] + lower[r]] = r
        data[indptr[r] + lower[r]] = diag[r]
    for t in range(len(a)):
        r, c = a[t], b[t]
        indices[up[r]] = c
        data[up[r]] = value[t]
        up[r] += 1
        indices[low[c]] = r
        data[low[c]] = value[t]
        low[c] += 1
    return indptr, indices, data


@nb.njit(cache=True)
def csr_slots(indptr, a, b):
    """Where symmetric_csr put the values of the pairs (a, b) of its matrix of row
    pointers ``indptr``: each pair's (a, b) slot and (b, a) slot, (m,) each, and each
    row's diagonal slot, (n,); so that a matrix of the same pattern is patched in place."""
    n = len(indptr) - 1
    low = np.empty(n, np.int32)              # int32, as symmetric_csr's indptr
    for r in range(n):
        low[r] = indptr[r]
    for t in range(len(a)):
        low[b[t]] += 1
    diagonal = low.copy()                    # after each row's lower part
    up = low + 1
    for r in range(n):
        low[r] = indptr[r]
    upper = np.empty(len(a), np.int32)
    lower = np.empty(len(a), np.int32)
    for t in range(len(a)):
        upper[t] = up[a[t]]
        up[a[t]] += 1
        lower[t] = low[b[t]]
        low[b[t]] += 1
    return upper, lower, diagonal


@nb.njit(cache=True)
def moved_volume(n, p, p_next, i, j, on, area, h_i, d):
    """What each of n cells gains as its faces' walls move with their pairs' distances
    from positions p to p_next (n, 3), to first order, for the faces ``on`` (indices of
    the pairs with area; i, j: their ends): a face of this area whose wall sits at
    c/d = h_i / d of the way from i moves by (1 - c/d) Δd from i and by c/d Δd from j
    (sim/contacts.ContactFinder.cells). Sums in numpy's order (bincount over the faces
    in turn, the i ends' plus the j ends')."""
    gain_i = np.zeros(n)
    gain_j = np.zeros(n)
    for t in range(len(on)):
        q = on[t]
        a, b = i[t], j[t]
        share = min(max(h_i[q] / max(d[q], 1e-300), 0.0), 1.0)
        dx, dy, dz = p_next[b, 0] - p_next[a, 0], p_next[b, 1] - p_next[a, 1], p_next[b, 2] - p_next[a, 2]
        ex, ey, ez = p[b, 0] - p[a, 0], p[b, 1] - p[a, 1], p[b, 2] - p[a, 2]
        grow = area[q] * (math.sqrt(dx * dx + dy * dy + dz * dz) - math.sqrt(ex * ex + ey * ey + ez * ez))
        gain_i[a] += grow * (1.0 - share)
        gain_j[b] += grow * share
    return gain_i + gain_j


@nb.njit(cache=True)
def pressure_faces(where, i, j, area, P, k):
    """The faces (i, j) of the enclosed cells' pressure system (cells.pressures) over
    the k unknown cells, where[c] their index (-1: a known pressure): the faces between
    two unknown ones, (a, b, area) in their indices; and what each unknown cell's faces
    to known ones add to its right-hand side, Σ area P_known, (k,). Sums in numpy's
    order (bincount over the faces in turn, the i ends' plus the j ends')."""
    m = len(i)
    a = np.empty(m, np.int64)
    b = np.empty(m, np.int64)
    w = np.empty(m)
    gain_i = np.zeros(k)
    gain_j = np.zeros(k)
    inner = 0
    for t in range(m):
        wa, wb = where[i[t]], where[j[t]]
        if wa >= 0 and wb >= 0:
            a[inner], b[inner], w[inner] = wa, wb, area[t]
            inner += 1
        elif wa >= 0:
            gain_i[wa] += area[t] * P[j[t]]
        elif wb >= 0:
            gain_j[wb] += area[t] * P[i[t]]
    return a[:inner], b[:inner], w[:inner], gain_i + gain_j
