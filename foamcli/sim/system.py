"""The matrix of one implicit step:

    A = M - h ∂f/∂v - h² ∂f/∂p          (thesis 5.14, model.md §4)

in its symmetric form (blockcg.SymmetricBlocks: each spring's block once, and each
bubble's), which the scene default's compiled CG reads, and where a solver wants it as a
3x3-block sparse (BSR) matrix: one block per bubble and two per spring. The block layout
depends only on the spring pairs, so it is laid out once per contact set and reused while
the contacts stay the same; the spring terms are written into it by the compiled passes
of assembly.py. linear.py solves it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from . import assembly
from .blockcg import SymmetricBlocks


@dataclass
class _Layout:
    """Where each block of one contact set goes in the BSR matrix."""
    n: int                       # bubbles
    i: np.ndarray                # the spring pairs it was made for (copies)
    j: np.ndarray
    indptr: np.ndarray           # the BSR matrix's block rows (n + 1,), int32
    indices: np.ndarray          # ... and block columns (n + 2m,), int32
    at_diag: np.ndarray          # (n,) block index of each diagonal block
    at_ij: np.ndarray            # (m,) of each spring's (i, j) block
    at_ji: np.ndarray            # (m,) of its (j, i) block
    spring: np.ndarray           # (n + 2m,) each block's spring, -1 on the diagonal
    symmetric: SymmetricBlocks   # the matrix's symmetric form (coef and diag written by ``system``)
    force: np.ndarray            # (m, 3) scratch: each spring's force
    matrix: sp.bsr_matrix | None = None   # the BSR matrix, made when first asked for


class BlockAssembler:
    """Builds the implicit system's matrix and the spring forces of one set of springs."""

    def __init__(self):
        self._layout: _Layout | None = None
        self._seen = None            # the pair arrays last seen (identity check)
        self.layouts = 0             # how often the block layout had to be laid out anew

    def _ensure_layout(self, n: int, i: np.ndarray, j: np.ndarray) -> _Layout:
        # the contact finder hands back the same arrays while its springs are unchanged:
        # check identity first
        lay = self._layout
        if lay is not None and lay.n == n and self._seen is not None \
                and self._seen[0] is i and self._seen[1] is j:
            return lay
        if lay is not None and lay.n == n and np.array_equal(lay.i, i) and np.array_equal(lay.j, j):
            self._seen = (i, j)
            return lay
        self._layout = None                    # the old one (its matrix) can go first
        m = len(i)
        indptr, indices, at_diag, at_ij, at_ji, spring = assembly.layout(n, i, j)
        symmetric = SymmetricBlocks(i.astype(np.uint32), j.astype(np.uint32), np.empty((m, 6)),
                                    np.empty((n, 3, 3)))
        self._layout = _Layout(n, i.copy(), j.copy(), indptr, indices, at_diag, at_ij, at_ji,
                               spring, symmetric, np.empty((m, 3)))
        self._seen = (i, j)
        self.layouts += 1
        return self._layout

    def system(self, p, i, j, weight, rest, k_s: float, clamped: bool, h: float, c_lap: float,
               lap, scalar, matrix: bool = True, stiffening=None):
        """(A, diag, f): the matrix, its diagonal blocks (n, 3, 3) and the spring forces
        (n, 3), N, for springs (i, j) (sorted) at positions p (n, 3) with weights, rest
        lengths and normalised Laplacian weights ``lap`` (m,); scalar (n,): the diagonal's
        own m + h c_i + h² k_frame - h c_lap Σ_j w_ij; stiffening (m,) or None: the
        squeezed springs' σ (assembly.py). A is the BSR matrix
        (3n x 3n), or with ``matrix=False`` only its symmetric form (blockcg.py: what the
        compiled CG reads; no BSR blocks written, a third of the bytes); either is reused:
        the next call overwrites it."""
        n = len(p)
        lay = self._ensure_layout(n, i, j)
        diag, f = np.empty((n, 3, 3)), np.empty((n, 3))
        if not matrix:
            lay.matrix = None                  # only the form is current now
        elif lay.matrix is None:
            # every block is written by each ``system`` call before it is read
            lay.matrix = sp.bsr_matrix((np.empty((len(lay.indices), 3, 3)), lay.indices, lay.indptr),
                                       shape=(3 * n, 3 * n))
        data = lay.matrix.data if matrix else np.empty((0, 3, 3))
        symmetric = lay.symmetric
        assembly.spring_pass(p, i, j, weight, rest, float(k_s), bool(clamped), float(h),
                             float(c_lap), lap, np.empty(0) if stiffening is None else stiffening,
                             True, lay.at_ij, lay.at_ji, data, symmetric.coef,
                             lay.force, assembly.parts())
        assembly.row_pass(lay.indptr, lay.indices, lay.spring, lay.force, True, symmetric.coef,
                          data, lay.at_diag, scalar, f, diag, assembly.parts())
        symmetric.diag = diag
        return (lay.matrix if matrix else symmetric), diag, f

    def symmetric_of(self, A) -> SymmetricBlocks | None:
        """The symmetric form of A, where A is the last ``system`` call's matrix (or form)."""
        lay = self._layout
        if isinstance(A, SymmetricBlocks):
            return A
        return lay.symmetric if lay is not None and lay.matrix is not None and A is lay.matrix else None

    def forces(self, p, i, j, weight, rest, k_s: float) -> np.ndarray:
        """The spring forces (n, 3), N, alone (as ``system``)."""
        n = len(p)
        lay = self._ensure_layout(n, i, j)
        f, none = np.empty((n, 3)), np.empty((0, 3, 3))
        empty = np.empty(0)
        assembly.spring_pass(p, i, j, weight, rest, float(k_s), False, 0.0, 0.0, empty, empty, False,
                             lay.at_ij, lay.at_ji, none, np.empty((0, 6)), lay.force,
                             assembly.parts())
        assembly.row_pass(lay.indptr, lay.indices, lay.spring, lay.force, False, np.empty((0, 6)),
                          none, lay.at_diag, empty, f, none, assembly.parts())
        return f
