"""CG on the implicit system, Jacobi-preconditioned, compiled (numba): linear.py's loop for
the BSR matrix of 3 x 3 blocks that system.py builds, with the scene default
preconditioner.

An iteration is three passes over the rows, each dealt out to the threads in ``parts``
shares: the product q = A p with p·q, the updates of x and r with r·M⁻¹r and r·r, and
the new direction p = M⁻¹r + beta p. In Python each of those was a numpy call or a
thread pool's round: a moving 10,000-bubble foam's iteration took 0.82-0.96 ms there and
takes 0.54-0.81 ms here (interleaved runs; scipy's product alone, banded on two
threads, 0.64 ms, this one 0.47 ms). The dot products are summed share by share in
order: the same bits for the same number of shares (parallel.threads), whatever the
threads' timing.

Compiled twice from one source: serial for small systems (a parallel region costs more
than their rows), parallel for large ones.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..parallel import threads

PARALLEL_MIN_BUBBLES = 5_000        # from this size the passes run on every core


def _product(indptr, indices, data, x, out, parts):
    """out = A x for the BSR matrix (indptr, indices (unsigned), data (blocks, 3, 3));
    returns x·out."""
    rows = len(indptr) - 1
    partial = np.zeros(parts)
    for part in nb.prange(parts):
        acc = 0.0
        for b in range(part * rows // parts, (part + 1) * rows // parts):
            y0, y1, y2 = 0.0, 0.0, 0.0
            for k in range(indptr[b], indptr[b + 1]):
                c = 3 * indices[k]
                x0, x1, x2 = x[c], x[c + 1], x[c + 2]
                y0 += data[k, 0, 0] * x0 + data[k, 0, 1] * x1 + data[k, 0, 2] * x2
                y1 += data[k, 1, 0] * x0 + data[k, 1, 1] * x1 + data[k, 1, 2] * x2
                y2 += data[k, 2, 0] * x0 + data[k, 2, 1] * x1 + data[k, 2, 2] * x2
            out[3 * b], out[3 * b + 1], out[3 * b + 2] = y0, y1, y2
            acc += x[3 * b] * y0 + x[3 * b + 1] * y1 + x[3 * b + 2] * y2
        partial[part] = acc
    total = 0.0
    for part in range(parts):
        total += partial[part]
    return total


def _cg(indptr, indices, data, inv, b, x, r, rtol, max_iter, parts):
    """Jacobi-preconditioned CG on x in place from the residual r = b - A x (both
    written): (iterations, ||r|| / ||b||, converged); stops at ||r|| <= rtol ||b||, as
    linear._conjugate_gradients."""
    n = len(b)
    parts = max(1, min(parts, n // 3))
    partial = np.zeros((parts, 3))
    p = np.empty(n)
    q = np.empty(n)
    for part in nb.prange(parts):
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
        pq = _product_inline(indptr, indices, data, p, q, parts)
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


# inlined into _cg (numba's IR, before its parallel pass: a prange there as in _cg's own)
_product_inline = nb.njit(cache=True, inline="always")(_product)
_product_serial = nb.njit(cache=True)(_product)
_product_parallel = nb.njit(cache=True, parallel=True)(_product)
_cg_serial = nb.njit(cache=True)(_cg)
_cg_parallel = nb.njit(cache=True, parallel=True)(_cg)


def _shares(rows: int) -> tuple[bool, int]:
    """(parallel, parts) for a system of this many block rows."""
    k = threads()
    return (True, 4 * k) if k > 1 and rows >= PARALLEL_MIN_BUBBLES else (False, 1)


def _unsigned(indices: np.ndarray) -> np.ndarray:
    # numba tests a signed index for wrapping round (-1: the last), a branch in the
    # product's inner loop: the int32 column indices read as uint32 (a view, no copy)
    return indices.view(np.uint32) if indices.dtype == np.int32 else indices.astype(np.uint64)


def product(A, x: np.ndarray) -> np.ndarray:
    """A x for a BSR matrix of 3 x 3 blocks, compiled."""
    parallel, parts = _shares(A.shape[0] // 3)
    out = np.empty(A.shape[0])
    (_product_parallel if parallel else _product_serial)(
        A.indptr, _unsigned(A.indices), A.data, np.ascontiguousarray(x, float), out, parts)
    return out


def jacobi_cg(A, b: np.ndarray, x0: np.ndarray, r0: np.ndarray | None, inv: np.ndarray,
              rtol: float, max_iter: int):
    """CG for A x = b (A: BSR of 3 x 3 blocks) from x0 (and its residual r0, if known)
    with the preconditioner 1 / diagonal ``inv``: (x, iterations, ||r|| / ||b||, converged)."""
    x = np.array(x0, dtype=float).ravel()
    r = b - product(A, x) if r0 is None else np.array(r0, dtype=float).ravel()
    parallel, parts = _shares(A.shape[0] // 3)
    iterations, residual, converged = (_cg_parallel if parallel else _cg_serial)(
        A.indptr, _unsigned(A.indices), A.data, inv, np.ascontiguousarray(b, float), x, r,
        float(rtol), int(max_iter), parts)
    return x, iterations, residual, converged
