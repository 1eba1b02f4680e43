"""The linear system of one implicit step and its solvers.

    A = M - h ∂f/∂v - h² ∂f/∂p          (thesis 5.14, model.md §4)

stored as a 3x3-block sparse (BSR) matrix: one block per bubble and two per spring.
The block layout depends only on the spring pairs, so the sorting that builds it is
done once per contact set and reused while the contacts stay the same.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla


class BlockAssembler:
    """Builds the BSR matrix from diagonal blocks (n, 3, 3) and spring blocks (m, 3, 3)."""

    def __init__(self):
        self._pairs = None
        self._layout = None
        self.layouts = 0          # how often the block layout had to be sorted anew

    def assemble(self, n: int, i: np.ndarray, j: np.ndarray, diag: np.ndarray,
                 off: np.ndarray) -> sp.bsr_matrix:
        if (self._pairs is None or self._pairs[0] != n or not np.array_equal(self._pairs[1], i)
                or not np.array_equal(self._pairs[2], j)):
            rows = np.concatenate([np.arange(n), i, j])
            cols = np.concatenate([np.arange(n), j, i])
            order = np.lexsort((cols, rows))
            indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n))])
            self._layout = (order, cols[order].astype(np.int32), indptr.astype(np.int32))
            self._pairs = (n, i.copy(), j.copy())
            self.layouts += 1
        order, indices, indptr = self._layout
        # spring blocks are symmetric (K_ij = K_ji, damping weight x I), so (j, i) uses them too
        data = np.concatenate([diag, off, off])[order]
        return sp.bsr_matrix((data, indices, indptr), shape=(3 * n, 3 * n))


@dataclass
class SolveInfo:
    iterations: int
    residual: float          # ||b - A x|| / ||b||
    converged: bool


def preconditioner(kind: str, diag_blocks: np.ndarray):
    """Jacobi (1/diagonal) or block-Jacobi (inverse 3x3 blocks) as a LinearOperator."""
    n3 = 3 * len(diag_blocks)
    if kind == "none":
        return None
    if kind == "jacobi":
        inv = 1.0 / np.einsum("bii->bi", diag_blocks).ravel()
        return spla.LinearOperator((n3, n3), matvec=lambda x: inv * x.ravel(), dtype=float)
    if kind == "block-jacobi":
        inv_blocks = np.linalg.inv(diag_blocks)
        return spla.LinearOperator(
            (n3, n3), matvec=lambda x: np.einsum("bij,bj->bi", inv_blocks, x.reshape(-1, 3)).ravel(),
            dtype=float)
    raise ValueError(f"unknown preconditioner {kind!r}")


def solve(A: sp.spmatrix, b: np.ndarray, x0: np.ndarray, method: str, rtol: float,
          max_iter: int, precond: str, diag_blocks: np.ndarray):
    """Solve A x = b; returns x and SolveInfo (never raises on non-convergence)."""
    bnorm = float(np.linalg.norm(b))
    if method == "direct":
        x = spla.spsolve(A.tocsc(), b)
        iterations, cg_ok = 0, True
    else:
        count = [0]

        def tick(_):
            count[0] += 1

        x, _info = spla.cg(A, b, x0=x0, rtol=rtol, atol=0.0, maxiter=max_iter,
                           M=preconditioner(precond, diag_blocks), callback=tick)
        iterations, cg_ok = count[0], _info == 0
    residual = float(np.linalg.norm(b - A @ x)) / bnorm if bnorm > 0 else 0.0
    # CG judges its own recurrence; a direct solve is judged by its true residual
    converged = bool(np.all(np.isfinite(x))) and cg_ok and (method == "cg" or residual < 1e-6)
    return x, SolveInfo(iterations, residual, converged)
