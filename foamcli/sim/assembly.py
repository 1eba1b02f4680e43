"""The implicit system's spring terms, compiled (numba): one pass over the springs and
one over the matrix's rows (system.py places them, solver.py asks for them).

Per spring (i, j), i < j, of weight w and rest length L at distance l along n (5.2-5.4):

    f_i = -f_j = w k_s (l - L) n                                   (5.4, its sign fixed)
    K_ij = a I + b n nᵀ,  a = w k_s (1 - L/l), b = (w L/l + σ) k_s  (5.16; clamped: a >= 0)
    A_ij = A_ji = -h² K_ij - h c_lap / sqrt(|O_i||O_j|) I          (5.14-5.15)

(σ: the squeeze weight's own change with length, springs.SpringSet; 0 where unsqueezed)
and per bubble the diagonal block A_ii = (m + h c_i + h² k_frame - h c_lap Σ_j w_ij) I
- Σ_j A_ij and the spring force Σ_j ±f_ij. The spring pass keeps each A_ij (six numbers:
it is symmetric) and f_ij, and writes A_ij into its two places in the BSR data where the
matrix is wanted; the row pass sums each bubble's row (its springs, by column) into its
diagonal block and its force. Rows are independent, so both passes run on every core and
give the same bits on any number of them.

forces.Springs computes the same in numpy: the energy, the explicit integrator's
reference, and the oracle the tests hold this to.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..parallel import threads
from .forces import COINCIDENT


def layout(n: int, i: np.ndarray, j: np.ndarray):
    """The BSR layout of the matrix of springs (i, j) (sorted by (i, j), i < j) among n
    bubbles: (indptr (n + 1,), indices (n + 2m,), int32; at_diag (n,), at_ij, at_ji (m,):
    where each block goes; spring (n + 2m,): each block's spring, -1 on the diagonal).
    Each row holds its bubble's springs by column, the diagonal between: counted, not
    sorted (the pairs come sorted)."""
    i = np.ascontiguousarray(i, np.int64)
    j = np.ascontiguousarray(j, np.int64)
    if len(i) and not (np.all(i < j) and np.all(np.diff(i * n + j) > 0)):
        raise ValueError("the spring pairs must be sorted by (i, j) with i < j")
    m = len(i)
    indptr = np.zeros(n + 1, np.int64)
    lower = np.bincount(j, minlength=n)             # springs (k, b) with k < b: left of b's diagonal
    np.cumsum(1 + lower + np.bincount(i, minlength=n), out=indptr[1:])
    indices = np.empty(n + 2 * m, np.int32)
    spring = np.empty(n + 2 * m, np.int64)
    at_diag, at_ij, at_ji = np.empty(n, np.int64), np.empty(m, np.int64), np.empty(m, np.int64)
    _place(n, i, j, indptr, lower, indices, spring, at_diag, at_ij, at_ji)
    return indptr.astype(np.int32), indices, at_diag, at_ij, at_ji, spring


@nb.njit(cache=True)
def _place(n, i, j, indptr, lower, indices, spring, at_diag, at_ij, at_ji):
    """layout's counting pass: springs in order fill each row's lower part (by i) and
    upper part (by j), both increasing as the pairs are sorted."""
    low = np.zeros(n, np.int64)
    high = np.zeros(n, np.int64)
    for b in range(n):
        at = indptr[b] + lower[b]
        at_diag[b] = at
        indices[at] = b
        spring[at] = -1
    for s in range(len(i)):
        a, b = i[s], j[s]
        at = indptr[b] + low[b]                    # row b, column a < b
        low[b] += 1
        indices[at], spring[at], at_ji[s] = a, s, at
        at = at_diag[a] + 1 + high[a]              # row a, column b > a
        high[a] += 1
        indices[at], spring[at], at_ij[s] = b, s, at


@nb.njit(cache=True, inline="always")
def _spring(p, a, b, rest):
    """Spring (a, b)'s unit direction and length, as forces.Springs: coincident centres
    (closer than COINCIDENT x rest) get a fixed direction of their own and that length."""
    dx, dy, dz = p[b, 0] - p[a, 0], p[b, 1] - p[a, 1], p[b, 2] - p[a, 2]
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    if length < COINCIDENT * rest:
        dx, dy, dz = 1.0, 0.5 * math.sin(a + 2.0 * b), 0.5 * math.cos(a - b)
        norm = math.sqrt(dx * dx + dy * dy + dz * dz)
        return dx / norm, dy / norm, dz / norm, COINCIDENT * rest
    return dx / length, dy / length, dz / length, length


@nb.njit(cache=True, parallel=True)
def spring_pass(p, i, j, weight, rest, k_s, clamped, h, c_lap, lap, stiffening, blocks, at_ij,
                at_ji, data, coef, force, parts):
    """Each spring's force f_ij into force (m, 3) and, with ``blocks``, its block A_ij's
    six numbers (a symmetric block: xx, xy, xz, yy, yz, zz) into coef (m, 6) and, where
    data has rows (the BSR matrix, (n + 2m, 3, 3)), the block into it at at_ij and at_ji;
    lap (m,): the normalised Laplacian's weights; stiffening (m,) or empty (none): σ."""
    m = len(i)
    bsr = len(data) > 0
    squeezed = len(stiffening) > 0
    parts = max(1, min(m, parts))
    for part in nb.prange(parts):
        for s in range(part * m // parts, (part + 1) * m // parts):
            ux, uy, uz, length = _spring(p, i[s], j[s], rest[s])
            kw = k_s * weight[s]
            pull = kw * (length - rest[s])
            force[s, 0], force[s, 1], force[s, 2] = pull * ux, pull * uy, pull * uz
            if not blocks:
                continue
            transverse = 1.0 - rest[s] / length
            if clamped:
                transverse = max(transverse, 0.0)
            along = kw * (1.0 - transverse)
            if squeezed:
                along += k_s * stiffening[s]
            scale = -h * h * along                                # -h² b
            iso = h * c_lap * lap[s] + h * h * (kw * transverse)  # h c_lap w + h² a
            u = (ux, uy, uz)
            at = 0
            for x in range(3):
                for y in range(x, 3):
                    coef[s, at] = u[x] * u[y] * scale - (iso if x == y else 0.0)
                    at += 1
            if bsr:
                for row in (at_ij[s], at_ji[s]):
                    _block_of(coef, s, data, row)


@nb.njit(cache=True, inline="always")
def _block_of(coef, s, data, row):
    """Spring s's symmetric block (coef) as the 3 x 3 data[row]."""
    data[row, 0, 0], data[row, 0, 1], data[row, 0, 2] = coef[s, 0], coef[s, 1], coef[s, 2]
    data[row, 1, 0], data[row, 1, 1], data[row, 1, 2] = coef[s, 1], coef[s, 3], coef[s, 4]
    data[row, 2, 0], data[row, 2, 1], data[row, 2, 2] = coef[s, 2], coef[s, 4], coef[s, 5]


@nb.njit(cache=True, parallel=True)
def row_pass(indptr, indices, spring, force, blocks, coef, data, at_diag, scalar, f_out, diag_out,
             parts):
    """Each bubble b's spring force Σ ±f_ij into f_out[b] (+ where b is the spring's i)
    and, with ``blocks``, its diagonal block scalar[b] I - Σ_j A_bj (from coef) into
    diag_out[b] and, where data has rows (the BSR matrix), into data[at_diag[b]]."""
    n = len(indptr) - 1
    bsr = len(data) > 0
    parts = max(1, min(n, parts))
    for part in nb.prange(parts):
        acc = np.empty(6)
        for b in range(part * n // parts, (part + 1) * n // parts):
            fx, fy, fz = 0.0, 0.0, 0.0
            acc[:] = 0.0
            for k in range(indptr[b], indptr[b + 1]):
                s = spring[k]
                if s < 0:
                    continue
                sign = 1.0 if indices[k] > b else -1.0
                fx += sign * force[s, 0]
                fy += sign * force[s, 1]
                fz += sign * force[s, 2]
                if blocks:
                    for e in range(6):
                        acc[e] -= coef[s, e]
            f_out[b, 0], f_out[b, 1], f_out[b, 2] = fx, fy, fz
            if blocks:
                acc[0] += scalar[b]
                acc[3] += scalar[b]
                acc[5] += scalar[b]
                diag_out[b, 0, 0], diag_out[b, 0, 1], diag_out[b, 0, 2] = acc[0], acc[1], acc[2]
                diag_out[b, 1, 0], diag_out[b, 1, 1], diag_out[b, 1, 2] = acc[1], acc[3], acc[4]
                diag_out[b, 2, 0], diag_out[b, 2, 1], diag_out[b, 2, 2] = acc[2], acc[4], acc[5]
                if bsr:
                    for x in range(3):                  # element by element: an array
                        for y in range(3):              # assignment compiles for seconds
                            data[at_diag[b], x, y] = diag_out[b, x, y]


def parts() -> int:
    """Shares of a pass dealt out to the threads (a few each, for an even finish)."""
    return 4 * threads()
