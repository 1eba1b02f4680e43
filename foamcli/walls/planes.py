"""Shared walls of touching bubbles: the radical plane of two spheres (thesis 4.8-4.10).

The simulator decides which walls are visible on them (faces.py), the renderer flattens
bubbles onto them (frame.py).
"""
from __future__ import annotations

import numpy as np

_EPS = 1e-12


def wall_planes(p: np.ndarray, r: np.ndarray, i: np.ndarray, j: np.ndarray):
    """Walls of pairs (i, j).

    p : (n, 3) centres, m;  r : (n,) radii, m;  i, j : (m,) int.
    Returns n_ij (m, 3), the unit normal from i to j; c_i (m,), the wall's distance
    from p_i along n_ij, ``c_i = (r_i² - r_j² + d²) / 2d`` (4.10), so the wall is
    ``n_ij · (x - p_i) = c_i`` and, seen from j, ``-n_ij · (x - p_j) = d - c_i``;
    and rho2 (m,), the squared radius of the wall's disk ``r_i² - c_i²`` (negative
    when one sphere holds the other and there is no circle of contact).
    """
    d = p[j] - p[i]
    dist = np.linalg.norm(d, axis=1)
    safe = np.maximum(dist, _EPS)
    n = d / safe[:, None]
    n[dist < _EPS] = (1.0, 0.0, 0.0)     # coincident centres: any fixed direction
    c = (r[i] ** 2 - r[j] ** 2 + dist ** 2) / (2.0 * safe)
    return n, c, r[i] ** 2 - c ** 2


def plane_basis(n: np.ndarray):
    """Two unit vectors (m, 3) spanning each plane of normals n (m, 3)."""
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    u1 = np.cross(n, helper)
    u1 /= np.linalg.norm(u1, axis=1, keepdims=True)
    return u1, np.cross(n, u1)
