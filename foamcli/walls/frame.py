"""A frame's walls, packed for the shaders (shaders/walls.glsl): plain arrays.

The renderer takes these arrays and nothing else of the walls: every bubble's list of
planes, and for each plane whether that bubble draws the film there.
"""
from __future__ import annotations

import numpy as np

from .planes import wall_planes


def per_bubble_walls(p: np.ndarray, r: np.ndarray, i: np.ndarray, j: np.ndarray, n_bubbles: int):
    """Walls grouped by bubble, as the renderer wants them.

    Returns offsets (n+1,), planes (2m, 4) with rows (nx, ny, nz, delta) such that a
    point x of bubble b lies on its side of the wall when ``n · x <= delta``, the other
    bubble of each wall (2m,) and the pair it is (2m,). Bubble b's walls are rows
    offsets[b]:offsets[b+1].
    """
    n, c, _ = wall_planes(p, r, i, j)
    owner = np.concatenate([i, j])
    other = np.concatenate([j, i])
    normal = np.concatenate([n, -n])
    # n·x = n·p_i + c_i for i; for j the same plane with -n: -n·x = -(n·p_i + c_i)
    delta_i = np.einsum("ij,ij->i", n, p[i]) + c
    delta = np.concatenate([delta_i, -delta_i])
    order = np.argsort(owner, kind="stable")
    counts = np.bincount(owner, minlength=n_bubbles)
    offsets = np.concatenate([[0], np.cumsum(counts)])
    planes = np.concatenate([normal, delta[:, None]], axis=1)[order]
    pair = np.tile(np.arange(len(i)), 2)[order]
    return offsets, planes, other[order], pair


def frame_walls(p, r, smoky, i, j, caps=None, smoke_medium=False):
    """Walls of one frame for the shaders: (offsets (n+1,), planes (w, 4) float32,
    infos (w, 4) float32), for the shared walls of pairs (i, j) (the springs at p).

    infos[:, 0]: 1 where this bubble draws the wall's film: a clear bubble draws a shared
    film only if it has the lower index (a wall is one film, not two), or if the other
    bubble is smoky (whose milky face is drawn by the smoky bubble itself). With
    ``smoke_medium`` (the ray-cast path: smoke is a medium inside an ordinary film) every
    wall is one film, drawn by its lower-indexed bubble.
    infos[:, 1]: the wall's curvature, 1/m, signed for the bubble: > 0 where the wall
    bulges into it, < 0 where it bulges away; infos[:, 2]: the squared radius of the
    circle in the wall's plane that its sphere passes through, m² (``caps`` (m, 2) of
    the pairs, walls/cells.py: the curvature > 0 bulging into j); 0 without: flat.
    """
    offsets, planes, other, pair = per_bubble_walls(p, r, i, j, len(p))
    owner = np.repeat(np.arange(len(p)), np.diff(offsets))
    infos = np.zeros((len(owner), 4), np.float32)
    infos[:, 0] = (owner < other) if smoke_medium else smoky[owner] | smoky[other] | (owner < other)
    if caps is not None and len(i):
        caps = np.asarray(caps, float)[pair]
        infos[:, 1] = np.where(owner == j[pair], caps[:, 0], -caps[:, 0])
        infos[:, 2] = caps[:, 1]
    return offsets, planes.astype(np.float32), infos
