"""Random foam clusters, grown bubble by bubble (thesis figures 7.3 and 7.4).

Each new bubble is placed at the Plateau rest distance from a random bubble of the
cluster, and kept only if it sits no deeper in any other bubble than their own rest
distance allows. So every bubble touches the cluster (bubbles that never touch never
interact) and no spring starts compressed far past its rest length.
"""
from __future__ import annotations

import numpy as np

from .formations import rest_length

_TRIES = 60          # placements tried per bubble before the cluster is searched wider
_MIN_GAP = 0.97      # a new bubble may sit at no less than 0.97 x rest length from any other


def grow_foam(count: int, r_min: float, r_max: float, center, rng: np.random.Generator):
    """Positions (count, 3) and radii (count,) of a connected cluster centred on ``center``."""
    radii = rng.uniform(r_min, r_max, count)
    pos = np.zeros((count, 3))
    cell = 2.0 * r_max                      # hash-grid cell: no two touching bubbles are > 1 cell apart
    grid: dict = {}

    def key(x):
        return tuple(np.floor(x / cell).astype(int))

    def near(x):
        kx, ky, kz = key(x)
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dz in (-1, 0, 1):
                    yield from grid.get((kx + dx, ky + dy, kz + dz), ())

    grid.setdefault(key(pos[0]), []).append(0)
    for i in range(1, count):
        r = radii[i]
        placed = False
        while not placed:
            anchors = rng.integers(0, i, _TRIES)
            dirs = rng.normal(size=(_TRIES, 3))
            dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
            for a, d in zip(anchors, dirs):
                x = pos[a] + d * rest_length(radii[a], r)
                ok = True
                for j in near(x):
                    if np.sum((pos[j] - x) ** 2) < (_MIN_GAP * rest_length(radii[j], r)) ** 2:
                        ok = False
                        break
                if ok:
                    pos[i] = x
                    grid.setdefault(key(x), []).append(i)
                    placed = True
                    break
    pos -= pos.mean(axis=0)
    return pos + np.asarray(center, dtype=float), radii
