"""Conjugate gradients on the cells' scalar systems, compiled (numba): the enclosed
cells' pressures (cells.pressures) and the volume solve's Newton steps (sim/volume.py),
both symmetric positive definite, one unknown per cell, laid out as CSR arrays
(cellpass.symmetric_csr).

scipy's cg took ~1.8 ms of a settled 10,000-bubble step for each of the two (a Python
loop of a few dozen iterations), and the scipy matrices they need ~2-3 ms more to make
(the pressures' CSR constructor checking and converting its int64 arrays, the Newton
step's Jacobian plus a diagonal, its diagonal read twice). Here the matrix is read as
the arrays that make it, and a shift of the diagonal and a set of rows are arguments.
The iteration is scipy's (Jacobi-preconditioned, stopping where |r| <= rtol |b|); its
product runs its rows in parallel (a moving 10,000-bubble foam's pressures: ~8,400
unknowns, 11-37 iterations a step, 0.38 ms an iteration on one thread, 0.25 on two).

The kernels read the indices as uint32 (views of scipy's int32, no copy; other index
arrays are copied): numba checks every signed index for wrapping around from the end,
which doubled the product's time.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np


def _unsigned(index: np.ndarray) -> np.ndarray:
    """An index array as uint32: a view of int32 (scipy's, symmetric_csr's), else a copy."""
    index = np.asarray(index)
    if index.dtype == np.int32:
        return index.view(np.uint32)
    if len(index) and (index.min() < 0 or index.max() > np.iinfo(np.uint32).max):
        raise ValueError("CSR indices out of uint32 range")
    return index.astype(np.uint32)


def csr_diagonal(indptr, indices, data) -> np.ndarray:
    """The diagonal (n,) of the n x n CSR matrix (indptr, indices, data)."""
    return _diagonal(_unsigned(indptr), _unsigned(indices), data)


def jacobi_cg(indptr, indices, data, shift, active, b, x0, rtol: float, maxiter: int):
    """x (n,) with (A + diag(shift)) x = b on the rows ``active`` (n,) bool, the others
    left out of the system (x = 0 there), for A the symmetric n x n CSR matrix (indptr,
    indices, data); from x0, Jacobi-preconditioned, until |r| <= rtol |b|.
    Returns (x, iterations, converged): not converged where maxiter ran out, the iteration
    broke down (a direction of no curvature) or a number became NaN."""
    return _jacobi_cg(_unsigned(indptr), _unsigned(indices), data,
                      np.asarray(shift, float), np.asarray(active, np.bool_), np.asarray(b, float),
                      np.asarray(x0, float), float(rtol), int(maxiter))


@nb.njit(cache=True)
def _diagonal(indptr, indices, data):
    n = len(indptr) - 1
    out = np.zeros(n)
    for r in range(n):
        for e in range(indptr[r], indptr[r + 1]):
            out[r] += data[e] * (indices[e] == r)      # branch-free: its outcome is unpredictable
    return out


@nb.njit(cache=True, parallel=True)
def _product(indptr, indices, data, shift, active, x, out):
    """out = (A + diag(shift)) x on the rows ``active`` (0 elsewhere), for x that is 0
    off them (so the columns need no test). Rows in parallel, each summed in its order:
    the same bits on any number of threads."""
    for r in nb.prange(len(indptr) - 1):
        s = 0.0
        if active[r]:
            s = shift[r] * x[r]
            for e in range(indptr[r], indptr[r + 1]):
                s += data[e] * x[indices[e]]
        out[r] = s


@nb.njit(cache=True, fastmath={"reassoc", "nsz"})
def _dot(a, b):
    # reassociated: vectorised, four times faster than one add after another (~2 us for
    # 8,400 unknowns, ~8 serial); its order is the compiler's, the same on any thread count
    s = 0.0
    for k in range(len(a)):
        s += a[k] * b[k]
    return s


@nb.njit(cache=True)
def _jacobi_cg(indptr, indices, data, shift, active, b, x0, rtol, maxiter):
    # x, the residual and the directions stay 0 off the active rows (inv = 0 there)
    n = len(b)
    inv = np.zeros(n)
    d = _diagonal(indptr, indices, data)
    x = np.zeros(n)
    rhs = np.zeros(n)
    for r in range(n):
        if active[r]:
            inv[r] = 1.0 / max(d[r] + shift[r], 1e-300)
            x[r] = x0[r]
            rhs[r] = b[r]
    scale = math.sqrt(_dot(rhs, rhs))
    if scale == 0.0:
        return np.zeros(n), 0, True
    tol = rtol * scale
    q = np.empty(n)
    _product(indptr, indices, data, shift, active, x, q)
    res = rhs - q
    z = inv * res
    p = z.copy()
    rz = _dot(res, z)
    for it in range(maxiter + 1):
        norm = math.sqrt(_dot(res, res))
        if norm <= tol:
            return x, it, True
        if it == maxiter or not math.isfinite(norm):
            break
        _product(indptr, indices, data, shift, active, p, q)
        curvature = _dot(p, q)
        if not curvature > 0.0:
            break
        alpha = rz / curvature
        for k in range(n):
            x[k] += alpha * p[k]
            res[k] -= alpha * q[k]
            z[k] = inv[k] * res[k]
        rz_next = _dot(res, z)
        beta = rz_next / rz
        rz = rz_next
        for k in range(n):
            p[k] = z[k] + beta * p[k]
    return x, maxiter, False
