"""Unit icospheres at several tessellation levels (level k has 20·4^k triangles)."""
from __future__ import annotations

from functools import lru_cache

import numpy as np

MAX_LEVEL = 5


@lru_cache(maxsize=None)
def icosphere(level: int):
    """Vertices (v, 3) float32 on the unit sphere and triangles (t, 3) uint32, outward CCW."""
    phi = (1 + 5 ** 0.5) / 2
    verts = [(-1, phi, 0), (1, phi, 0), (-1, -phi, 0), (1, -phi, 0), (0, -1, phi), (0, 1, phi),
             (0, -1, -phi), (0, 1, -phi), (phi, 0, -1), (phi, 0, 1), (-phi, 0, -1), (-phi, 0, 1)]
    faces = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
             (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
             (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    v = [np.array(p, float) / np.linalg.norm(p) for p in verts]
    f = faces
    for _ in range(level):
        cache: dict = {}

        def mid(a, b):
            key = (min(a, b), max(a, b))
            if key not in cache:
                m = v[a] + v[b]
                v.append(m / np.linalg.norm(m))
                cache[key] = len(v) - 1
            return cache[key]
        f = [t for a, b, c in f for t in
             ((a, mid(a, b), mid(c, a)), (b, mid(b, c), mid(a, b)), (c, mid(c, a), mid(b, c)),
              (mid(a, b), mid(b, c), mid(c, a)))]
    return np.array(v, np.float32), np.array(f, np.uint32)


def level_for(pixels_radius: float) -> int:
    """Tessellation that keeps triangle edges a few pixels long on screen."""
    for level, limit in enumerate((6, 14, 32, 80, 200)):
        if pixels_radius < limit:
            return level + 1 if level < MAX_LEVEL else MAX_LEVEL
    return MAX_LEVEL
