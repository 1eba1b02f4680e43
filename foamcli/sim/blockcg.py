"""CG on the implicit system, Jacobi-preconditioned, compiled (numba): linear.py's loop for
the matrix of 3 x 3 blocks that system.py builds, with the scene default preconditioner.

The loop reads the matrix in its symmetric form (SymmetricBlocks): each spring's block
once, as the six numbers of a symmetric 3 x 3, with its two ends, and each bubble's
diagonal block. That is a third of the BSR matrix's bytes (two full blocks and two column
indices a spring), and the product is bound by its reads (one thread, off the diagonal,
a moving 10,000-bubble foam's system: 0.29-0.33 ms against the BSR product's 0.55-0.64
with its diagonal). The BSR matrix stays for everything else (the other preconditioners,
the direct solve). At 100,000 bubbles the loop took 0.46-0.50 s for 67 iterations where
scipy's products in bands of rows, one a thread, took 1.1-1.26 s.

An iteration is four passes: the springs' products scattered into one buffer per thread
(each owns a share of the springs), the rows' diagonal blocks plus those buffers with
p·q, the updates of x and r with r·M⁻¹r and r·r, and the new direction p = M⁻¹r + beta p.
The sums go share by share in order: the same bits for the same number of threads
(parallel.threads), whatever their timing. A moving 10,000-bubble foam's iteration took
0.82-0.96 ms in numpy, 0.55-0.76 ms on the BSR matrix compiled, and takes 0.46 ms here on
one thread, 0.26-0.27 ms on two (numba's OpenMP layer: foamcli._prefer_openmp).

Compiled twice from one source, each variant a function of its own (see below): serial
for small systems (below ~3,000 bubbles a second thread gains nothing here), parallel for
large ones.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from ..parallel import threads

PARALLEL_MIN_BUBBLES = 5_000        # from this size the passes run on every core
MAX_SCATTERS = 4                    # springs' shares (one (3n,) buffer each) at most


@dataclass
class SymmetricBlocks:
    """A symmetric matrix of 3 x 3 blocks, 3n x 3n: the implicit system (system.py).

    Off the diagonal, spring s's block at (i[s], j[s]) and its transpose at (j[s], i[s]),
    both the symmetric coef[s] = (a00, a01, a02, a11, a12, a22); on it, diag (n, 3, 3)."""
    i: np.ndarray            # (m,) uint32
    j: np.ndarray            # (m,) uint32
    coef: np.ndarray         # (m, 6)
    diag: np.ndarray         # (n, 3, 3)
    _scratch: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return 3 * len(self.diag), 3 * len(self.diag)

    def scratch(self, shares: int) -> np.ndarray:
        """(shares, 3n) zeros for the products, kept (each product leaves them zero: a
        fresh one each time cost its page faults)."""
        if self._scratch is None or self._scratch.shape != (shares, self.shape[0]):
            self._scratch = np.zeros((shares, self.shape[0]))
        return self._scratch

    def __matmul__(self, x: np.ndarray) -> np.ndarray:
        return product(self, x)


def _product(i, j, coef, diag, x, out, scratch, parts):
    """out = A x for the SymmetricBlocks (i, j, coef, diag); returns x·out. scratch
    (k, 3n): zeros, one row per share of the springs, left zero."""
    m, rows, k = len(i), len(diag), scratch.shape[0]
    for part in nb.prange(k):
        y = scratch[part]
        for s in range(part * m // k, (part + 1) * m // k):
            a, b = 3 * i[s], 3 * j[s]
            c00, c01, c02 = coef[s, 0], coef[s, 1], coef[s, 2]
            c11, c12, c22 = coef[s, 3], coef[s, 4], coef[s, 5]
            xa0, xa1, xa2 = x[a], x[a + 1], x[a + 2]
            xb0, xb1, xb2 = x[b], x[b + 1], x[b + 2]
            y[a] += c00 * xb0 + c01 * xb1 + c02 * xb2
            y[a + 1] += c01 * xb0 + c11 * xb1 + c12 * xb2
            y[a + 2] += c02 * xb0 + c12 * xb1 + c22 * xb2
            y[b] += c00 * xa0 + c01 * xa1 + c02 * xa2
            y[b + 1] += c01 * xa0 + c11 * xa1 + c12 * xa2
            y[b + 2] += c02 * xa0 + c12 * xa1 + c22 * xa2
    partial = np.zeros(parts)
    for part in nb.prange(parts):
        acc = 0.0
        for r in range(part * rows // parts, (part + 1) * rows // parts):
            t = 3 * r
            x0, x1, x2 = x[t], x[t + 1], x[t + 2]
            y0 = diag[r, 0, 0] * x0 + diag[r, 0, 1] * x1 + diag[r, 0, 2] * x2
            y1 = diag[r, 1, 0] * x0 + diag[r, 1, 1] * x1 + diag[r, 1, 2] * x2
            y2 = diag[r, 2, 0] * x0 + diag[r, 2, 1] * x1 + diag[r, 2, 2] * x2
            for q in range(k):
                y0 += scratch[q, t]
                y1 += scratch[q, t + 1]
                y2 += scratch[q, t + 2]
                scratch[q, t], scratch[q, t + 1], scratch[q, t + 2] = 0.0, 0.0, 0.0
            out[t], out[t + 1], out[t + 2] = y0, y1, y2
            acc += x0 * y0 + x1 * y1 + x2 * y2
        partial[part] = acc
    total = 0.0
    for part in range(parts):
        total += partial[part]
    return total


def _cg(i, j, coef, diag, inv, b, x, r, rtol, max_iter, scratch, parts):
    """Jacobi-preconditioned CG on x in place from the residual r = b - A x (both
    written): (iterations, ||r|| / ||b||, converged); stops at ||r|| <= rtol ||b||, as
    linear._conjugate_gradients."""
    n = len(b)
    parts = max(1, min(parts, n // 3))
    partial = np.zeros((parts, 3))
    p = np.empty(n)
    q = np.empty(n)
    # the start's sums share by share, as the loop's, but on one thread: once a solve, and
    # each parallel loop is one more function for numba to compile
    for part in range(parts):
        rz, rr, bb = 0.0, 0.0, 0.0
        for t in range(part * n // parts, (part + 1) * n // parts):
            z = inv[t] * r[t]
            p[t] = z
            rz += r[t] * z
            rr += r[t] * r[t]
            bb += b[t] * b[t]
        partial[part, 0], partial[part, 1], partial[part, 2] = rz, rr, bb
    rz, rr, bb = 0.0, 0.0, 0.0
    for part in range(parts):
        rz += partial[part, 0]
        rr += partial[part, 1]
        bb += partial[part, 2]
    bnorm = math.sqrt(bb)
    rnorm = math.sqrt(rr)
    it = 0
    while True:
        rnorm = math.sqrt(rr)
        if rnorm <= rtol * bnorm:
            return it, (rnorm / bnorm if bnorm > 0.0 else 0.0), True
        if it == max_iter:
            break
        pq = _product_inline(i, j, coef, diag, p, q, scratch, parts)
        if not pq > 0.0:                       # not positive definite, or NaN
            break
        alpha = rz / pq
        for part in nb.prange(parts):
            rz_part, rr_part = 0.0, 0.0
            for t in range(part * n // parts, (part + 1) * n // parts):
                x[t] += alpha * p[t]
                r[t] -= alpha * q[t]
                rz_part += r[t] * (inv[t] * r[t])
                rr_part += r[t] * r[t]
            partial[part, 0], partial[part, 1] = rz_part, rr_part
        rz_new, rr = 0.0, 0.0
        for part in range(parts):
            rz_new += partial[part, 0]
            rr += partial[part, 1]
        beta = rz_new / rz
        rz = rz_new
        for part in nb.prange(parts):
            for t in range(part * n // parts, (part + 1) * n // parts):
                p[t] = inv[t] * r[t] + beta * p[t]
        it += 1
    return it, (rnorm / bnorm if bnorm > 0.0 else 0.0), False


# Each source is compiled twice, serial and parallel, each variant a function of its own:
# numba's cache names an entry by the function's name and line and keys it by its code and
# types, not by ``parallel``, so two variants of one function would share one entry (the
# first compiled, run by both). The bodies are inlined (numba's IR, before its parallel
# pass: a prange there is the variant's own).
_product_inline = nb.njit(inline="always")(_product)
_cg_inline = nb.njit(inline="always")(_cg)


@nb.njit(cache=True)
def _product_serial(i, j, coef, diag, x, out, scratch, parts):
    return _product_inline(i, j, coef, diag, x, out, scratch, parts)


@nb.njit(cache=True)
def _cg_serial(i, j, coef, diag, inv, b, x, r, rtol, max_iter, scratch, parts):
    return _cg_inline(i, j, coef, diag, inv, b, x, r, rtol, max_iter, scratch, parts)


@nb.njit(cache=True, parallel=True)
def _cg_parallel(i, j, coef, diag, inv, b, x, r, rtol, max_iter, scratch, parts):
    return _cg_inline(i, j, coef, diag, inv, b, x, r, rtol, max_iter, scratch, parts)


def _shares(rows: int) -> tuple[bool, int, int]:
    """(parallel, parts of the rows, shares of the springs) for a system of this many
    block rows."""
    k = threads()
    if k > 1 and rows >= PARALLEL_MIN_BUBBLES:
        return True, 4 * k, min(k, MAX_SCATTERS)
    return False, 1, 1


def product(A: SymmetricBlocks, x: np.ndarray) -> np.ndarray:
    """A x, compiled; on one thread (CG's starts take two or three of these a step, its
    loop the rest: a parallel variant cost ~2 s more of the first run's compiling for
    ~1 ms a step at 100,000 bubbles)."""
    out = np.empty(A.shape[0])
    _product_serial(A.i, A.j, A.coef, A.diag, np.ascontiguousarray(x, float), out, A.scratch(1), 1)
    return out


def jacobi_cg(A: SymmetricBlocks, b: np.ndarray, x0: np.ndarray, r0: np.ndarray | None,
              inv: np.ndarray, rtol: float, max_iter: int):
    """CG for A x = b from x0 (and its residual r0, if known) with the preconditioner
    1 / diagonal ``inv``: (x, iterations, ||r|| / ||b||, converged)."""
    x = np.array(x0, dtype=float).ravel()
    r = b - product(A, x) if r0 is None else np.array(r0, dtype=float).ravel()
    parallel, parts, scatters = _shares(len(A.diag))
    iterations, residual, converged = (_cg_parallel if parallel else _cg_serial)(
        A.i, A.j, A.coef, A.diag, inv, np.ascontiguousarray(b, float), x, r, float(rtol),
        int(max_iter), A.scratch(scatters), parts)
    return x, iterations, residual, converged
