"""Random foam clusters, grown bubble by bubble (thesis figures 7.3 and 7.4).

Each new bubble is placed at the Plateau rest distance from a random bubble of the
cluster, and kept only if it sits no deeper in any other bubble than their own rest
distance allows. So every bubble touches the cluster (bubbles that never touch never
interact) and no spring starts compressed far past its rest length.

The bubbles are then numbered along a space-filling curve (spatial_order): grown around
random anchors, neighbours in the foam would get numbers far apart, and every pass over
the springs (the matrix product above all) would fetch them from all over memory.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .forces import rest_length

_TRIES = 24          # candidate places per bubble and batch
_NEIGHBOURS = 24     # nearest cluster bubbles checked for each candidate
_MIN_GAP = 0.97      # a new bubble may sit at no less than 0.97 x rest length from any other
_ORDER_BITS = 10     # spatial_order: 1024 cells a side (far more than a foam has bubbles a side)


def grow_foam(count: int, r_min: float, r_max: float, center, rng: np.random.Generator):
    """Positions (count, 3) and radii (count,) of a connected cluster centred on ``center``,
    numbered in spatial_order.

    Bubbles are placed in batches of slots: each slot (with its radius drawn up front)
    gets _TRIES candidate places around random bubbles of the cluster, checked against
    the cluster with a cKDTree and against the batch's earlier slots; a slot whose
    tries all fail waits for the next batch.
    """
    radii = rng.uniform(r_min, r_max, count)
    pos = np.zeros((count, 3))
    placed = 1
    while placed < count:
        tree = cKDTree(pos[:placed])
        batch = min(count - placed, max(1, placed // 2), 2048)
        slots = np.arange(placed, placed + batch)
        r_new = radii[slots]
        anchors = rng.integers(0, placed, (batch, _TRIES))
        dirs = rng.normal(size=(batch, _TRIES, 3))
        dirs /= np.linalg.norm(dirs, axis=2, keepdims=True)
        cand = pos[anchors] + dirs * rest_length(radii[anchors], r_new[:, None])[..., None]
        flat = cand.reshape(-1, 3)
        r_flat = np.repeat(r_new, _TRIES)
        k = min(_NEIGHBOURS, placed)
        dist, idx = tree.query(flat, k=k, distance_upper_bound=r_max + r_flat.max())
        dist, idx = dist.reshape(len(flat), k), idx.reshape(len(flat), k)
        valid = idx < placed
        r_near = np.where(valid, radii[np.minimum(idx, placed - 1)], 0.0)
        too_close = valid & (dist < _MIN_GAP * rest_length(r_near, r_flat[:, None]))
        ok = ~too_close.any(axis=1).reshape(batch, _TRIES)
        # the first good try of each slot, then keep slots that do not clash with earlier ones
        first = np.argmax(ok, axis=1)
        has = ok[np.arange(batch), first]
        choice = cand[np.arange(batch), first]
        accepted = []
        for s_ in np.flatnonzero(has):
            x, r = choice[s_], r_new[s_]
            if accepted:
                prev = np.array(accepted)
                d = np.linalg.norm(choice[prev] - x, axis=1)
                if np.any(d < _MIN_GAP * rest_length(r_new[prev], r)):
                    continue
            accepted.append(s_)
        if not accepted:
            continue
        acc = np.array(accepted)
        # accepted slots take the next places in order; their radii come along
        order = np.concatenate([acc, np.setdiff1d(np.arange(batch), acc)])
        radii[slots] = r_new[order]
        pos[placed:placed + len(acc)] = choice[acc]
        placed += len(acc)
    pos -= pos.mean(axis=0)
    order = spatial_order(pos)
    return pos[order] + np.asarray(center, dtype=float), radii[order]


def inflate(p: np.ndarray, r: np.ndarray):
    """A grown foam spread to the density at which its bubbles hold their air (volume:
    preserve): (positions (n, 3), sphere radii (n,)), both the grown ones scaled by
    beta about the foam's centre, where beta³ = Σ 4/3 π r³ / Σ V_cell (the cells of the
    grown foam at its free radii). Grown at the thesis's rest lengths, a dense foam's cells
    hold a fraction of their air; started like that, the sphere radii would leap and the
    springs throw the foam apart. The scaled foam holds its air on the whole; the solver
    then finds each bubble's own radius."""
    from ..walls.cells import FaceGeometry, cells
    from ..walls.kernels import decide, no_hiders
    from ..walls.pairs import overlap_graph
    from .neighbours import NeighbourList
    if len(r) < 2:
        return p, r
    # the cells at the free radii, decided by the compiled face kernel (the numpy
    # reference of walls/faces.py holds every candidate's lines at once: 24 kB a bubble)
    alive = np.ones(len(r), bool)
    i, j = NeighbourList(r).overlapping(p, alive)
    geometry, weight = FaceGeometry.empty(len(i)), np.empty(len(i))
    decide(p, r, i, j, *overlap_graph(i, j, len(r)), np.arange(len(i)), no_hiders(len(i)), weight, geometry)
    held = float(cells(r, alive, i, j, geometry).volume.sum())
    beta = float(np.cbrt(np.sum(4.0 / 3.0 * np.pi * r ** 3) / held)) if held > 0 else 1.0
    centre = p.mean(axis=0)
    return centre + (p - centre) * beta, r * beta


def spatial_order(p: np.ndarray, bits: int = _ORDER_BITS) -> np.ndarray:
    """The permutation (n,) that numbers points (n, 3) along a Z-order (Morton) curve of
    their bounding box: points near each other mostly get numbers near each other, so
    that the passes over the springs read memory nearly in order."""
    lo, span = p.min(axis=0), np.ptp(p, axis=0)
    cells = np.floor((p - lo) / np.where(span > 0, span, 1.0) * ((1 << bits) - 1)).astype(np.int64)
    key = np.zeros(len(p), np.int64)
    for b in range(bits):                      # interleave the coordinates' bits: x y z x y z ...
        for c in range(3):
            key |= ((cells[:, c] >> b) & 1) << (3 * b + c)
    return np.argsort(key, kind="stable")
