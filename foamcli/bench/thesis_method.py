"""A faithful re-implementation of the thesis's own method, for the speed-up column.

As in the thesis's code: all-pairs contact search (O(n²), every overlapping pair is a
spring), the system assembled as dense 3n x 3n matrices, and a dense Cholesky solve
(the thesis used TNT). The model itself (forces, Jacobians, corrected right-hand side)
is the same as foamsim's, so only the method differs.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from ..sim.forces import Springs, degrees, laplacian_weights
from ..sim.model import Model, State


def thesis_step(model: Model, state: State) -> State:
    prm = model.params
    h, n = prm.dt, model.n
    p, v = state.p, state.v
    alive = model.alive_at(state.t)
    # all pairs, as the thesis's code did
    i, j = np.triu_indices(n, 1)
    both = alive[i] & alive[j]
    i, j = i[both], j[both]
    keep = np.linalg.norm(p[j] - p[i], axis=1) < model.radii[i] + model.radii[j]
    i, j = i[keep], j[keep]
    springs = Springs(p, model.radii, i, j)
    deg = degrees(i, j, n)
    K = springs.stiffness_blocks(prm.stiffness, clamped=prm.jacobian == "clamped")
    A = np.zeros((3 * n, 3 * n))
    diag_m = model.masses + h * (prm.c_vis + prm.c_lap * (deg > 0)) * alive
    A[np.arange(3 * n), np.arange(3 * n)] = np.repeat(diag_m, 3)
    w = laplacian_weights(i, j, deg) if len(i) else np.zeros(0)
    for a, (ii, jj) in enumerate(zip(i, j)):
        blk = h * h * K[a]
        si, sj = slice(3 * ii, 3 * ii + 3), slice(3 * jj, 3 * jj + 3)
        A[si, si] += blk
        A[sj, sj] += blk
        off = -h * prm.c_lap * w[a] * np.eye(3) - blk
        A[si, sj] += off
        A[sj, si] += off
    f = springs.forces(prm.stiffness, n) + model.masses[:, None] * prm.gravity
    rhs = (model.masses[:, None] * v + h * f * alive[:, None]).ravel()
    x = sla.cho_solve(sla.cho_factor(A), rhs)
    v_new = np.where(alive[:, None], x.reshape(n, 3), v)
    t_new = (state.step + 1) * h
    return State(p + h * v_new * alive[:, None], v_new, model.alive_at(t_new), t_new, state.step + 1)
