"""Bubble Show formations: outer bubbles on the face normals of a polyhedron (thesis ch. 7).

The smoky centre's cell is the intersection of the half-spaces of its walls, so a bubble
placed along each face normal presses the centre into that polyhedron. The y axis is up.
"""
from __future__ import annotations

import numpy as np

_PHI = (1.0 + 5.0 ** 0.5) / 2.0


def _ring(count: int, caps: bool) -> np.ndarray:
    """``count`` normals in the horizontal (x-z) plane, then +y and -y if ``caps``."""
    a = 2.0 * np.pi * np.arange(count) / count
    ring = np.stack([np.cos(a), np.zeros(count), np.sin(a)], axis=1)
    return np.vstack([ring, [[0, 1, 0], [0, -1, 0]]]) if caps else ring


def _unit(rows) -> np.ndarray:
    v = np.asarray(rows, dtype=float)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


_NORMALS = {
    # six around the centre, thesis figure 7.1: ring of four, then top and bottom
    "cube": _ring(4, caps=True),
    # six in a ring, one above, one below, thesis figure 7.2
    "hexagonal-prism": _ring(6, caps=True),
    "triangular-prism": _ring(3, caps=True),
    "pentagonal-prism": _ring(5, caps=True),
    "tetrahedron": _unit([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]),
    "octahedron": _unit([[x, y, z] for x in (1, -1) for y in (1, -1) for z in (1, -1)]),
    # the dodecahedron's face normals are the icosahedron's vertices
    "dodecahedron": _unit([[0, s1, s2 * _PHI] for s1 in (1, -1) for s2 in (1, -1)]
                          + [[s1, s2 * _PHI, 0] for s1 in (1, -1) for s2 in (1, -1)]
                          + [[s2 * _PHI, 0, s1] for s1 in (1, -1) for s2 in (1, -1)]),
}


def formation_normals(kind: str) -> np.ndarray:
    """Unit face normals of the formation's polyhedron, (k, 3), in spawn order."""
    return _NORMALS[kind].copy()
