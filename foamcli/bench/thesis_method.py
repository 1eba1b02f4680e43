"""The thesis's own method, as fast as that method allows, for the speed-up column.

As in the thesis's code: all-pairs contact search (O(n²): every overlapping pair is a
spring), the backward-Euler system assembled as one dense 3n x 3n matrix, and a dense
Cholesky solve (the thesis used TNT; here LAPACK's, through scipy). The thesis's code was
compiled, so nothing here loops in Python: the pairs come from ``pdist``, the blocks are
written into the dense matrix with one fancy-indexed assignment per block kind. The model
(forces, Jacobians, the corrected right-hand side, model.md §4) is foamsim's, so only the
method differs; ``tests/test_bench_parts.py`` checks that a step equals FoamSolver's with
the overlap rule and the direct solver.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla
from scipy.spatial.distance import pdist

from ..sim.forces import Springs, degrees, laplacian_weights
from ..sim.model import Model, State


def all_pairs_overlapping(p: np.ndarray, radii: np.ndarray, alive: np.ndarray):
    """(i, j), i < j: every pair of live bubbles whose spheres overlap, |p_i - p_j| < r_i + r_j."""
    live = np.flatnonzero(alive)
    if len(live) < 2:
        return np.zeros(0, int), np.zeros(0, int)
    a, b = np.triu_indices(len(live), 1)                    # pdist's condensed order
    keep = pdist(p[live]) < radii[live[a]] + radii[live[b]]
    return live[a[keep]], live[b[keep]]


def dense_system(model: Model, p: np.ndarray, v: np.ndarray, alive: np.ndarray):
    """(A (3n, 3n), rhs (3n,)): backward Euler's M + h C + h² K, M v + h f (model.md (4.3))."""
    prm = model.params
    h, n = prm.dt, model.n
    i, j = all_pairs_overlapping(p, model.radii, alive)
    springs = Springs(p, model.radii, i, j)
    deg = degrees(i, j, n)
    K = h * h * springs.stiffness_blocks(prm.stiffness, clamped=prm.jacobian == "clamped")  # (m, 3, 3)
    A = np.zeros((n, 3, n, 3))                # A[a, :, b, :] is the 3x3 block of bubbles a, b
    diag = np.zeros((n, 3, 3))
    np.add.at(diag, i, K)
    np.add.at(diag, j, K)
    diag += (model.masses + h * (prm.c_vis + prm.c_lap * (deg > 0)) * alive)[:, None, None] * np.eye(3)
    every = np.arange(n)
    A[every, :, every, :] = diag
    off = -K - (h * prm.c_lap * laplacian_weights(i, j, deg))[:, None, None] * np.eye(3) \
        if len(i) else K
    A[i, :, j, :] = off                       # the pairs are distinct: assignment, no sums
    A[j, :, i, :] = off                       # (the blocks are symmetric)
    f = springs.forces(prm.stiffness, n) + model.masses[:, None] * prm.gravity
    rhs = model.masses[:, None] * v + h * f * alive[:, None]
    return A.reshape(3 * n, 3 * n), rhs.ravel()


def thesis_step(model: Model, state: State) -> State:
    """One step of the thesis's method: dense assembly, dense Cholesky, positions updated."""
    if len(model.anchor_index):
        raise ValueError("the thesis's method has no wire frames: time it on foams")
    h = model.params.dt
    alive = model.alive_at(state.t)
    A, rhs = dense_system(model, state.p, state.v, alive)
    x = sla.cho_solve(sla.cho_factor(A, check_finite=False), rhs, check_finite=False)
    v_new = np.where(alive[:, None], x.reshape(model.n, 3), state.v)
    t_new = (state.step + 1) * h
    return State(state.p + h * v_new * alive[:, None], v_new, model.alive_at(t_new), t_new,
                 state.step + 1)
