"""Forces of the spring foam and their Jacobians (thesis 5.2-5.16, model.md §3-4).

All functions take plain arrays: p, v (n, 3) in m and m/s, radii (n,) in m, and the
spring pairs i, j (m,) with i < j. Blocks are (m, 3, 3).
"""
from __future__ import annotations

import numpy as np

from ..parallel import in_parts

COINCIDENT = 1e-9     # centres closer than this x rest length are treated as coincident


def rest_length(r1, r2):
    """Plateau rest length of a spring between radii r1, r2: L² = r1² + r2² - r1 r2 (thesis 5.2)."""
    return np.sqrt(r1 * r1 + r2 * r2 - r1 * r2)


def scatter(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Sum rows of ``values`` (m, 3) into (n, 3) by ``index`` (faster than np.add.at)."""
    out = np.empty((n, values.shape[1]))
    for c in range(values.shape[1]):
        out[:, c] = np.bincount(index, weights=values[:, c], minlength=n)
    return out


class Springs:
    """Geometry of the springs at one configuration: directions, lengths, rest lengths."""

    def __init__(self, p: np.ndarray, radii: np.ndarray, i: np.ndarray, j: np.ndarray,
                 weight: np.ndarray | None = None, rest: np.ndarray | None = None):
        # weight (m,): each spring's share of k_s (contacts.face_weights; 1 = the thesis);
        # rest: the rest lengths where the caller has them
        self.i, self.j = i, j
        self.weight = np.ones(len(i)) if weight is None else np.asarray(weight, float)
        self.rest = rest_length(radii[i], radii[j]) if rest is None else rest   # L_ij (5.2)
        m = len(i)
        d, length, unit = np.empty((m, 3)), np.empty(m), np.empty((m, 3))

        def geometry(sl):
            np.subtract(p[j[sl]], p[i[sl]], out=d[sl])
            length[sl] = np.sqrt(np.einsum("ij,ij->i", d[sl], d[sl]))
            with np.errstate(divide="ignore", invalid="ignore"):
                np.divide(d[sl], length[sl, None], out=unit[sl])
        in_parts(geometry, m)
        tiny = length < COINCIDENT * self.rest
        # coincident centres: the direction is undefined; pick a fixed one per pair so that
        # the pair is pushed apart along a reproducible axis instead of producing NaN
        if tiny.any():
            a, b = i[tiny], j[tiny]
            d[tiny] = np.stack([np.ones(len(a)), 0.5 * np.sin(a + 2.0 * b), 0.5 * np.cos(a - b)], 1)
            unit[tiny] = d[tiny] / np.linalg.norm(d[tiny], axis=1, keepdims=True)
        self.length = np.where(tiny, COINCIDENT * self.rest, length)
        self.n = unit
        self.coincident = tiny

    def energy(self, k_s: float) -> float:
        """Spring energy, J: sum of 1/2 w k_s (l - L)² (5.3)."""
        return 0.5 * k_s * float(np.sum(self.weight * (self.length - self.rest) ** 2))

    def forces(self, k_s: float, n_bubbles: int) -> np.ndarray:
        """Spring forces (n, 3), N: f_i = +w k_s (l - L) n_ij (5.4 with its sign typo fixed)."""
        f = (k_s * self.weight * (self.length - self.rest))[:, None] * self.n
        return scatter(self.i, f, n_bubbles) - scatter(self.j, f, n_bubbles)

    def stiffness_blocks(self, k_s: float, clamped: bool, stiffening=None) -> np.ndarray:
        """K_ij = w k_s [n nᵀ + (1 - L/l)(I - n nᵀ)] + σ k_s n nᵀ = ∂f_i/∂p_j (5.16), (m, 3, 3).

        The face weight is held fixed within a step, as the contact set is; the squeeze
        weight's change with length is σ (m,) (springs.SpringSet; None: 0).

        ``clamped`` drops the negative transverse term of compressed springs (Choi & Ko
        2002), so every K_ij is positive semi-definite and the system matrix definite.
        """
        iso, along = self.stiffness_parts(k_s, clamped, stiffening)
        K = along[:, None, None] * (self.n[:, :, None] * self.n[:, None, :])
        K.reshape(-1, 9)[:, ::4] += iso[:, None]
        return K

    def stiffness_parts(self, k_s: float, clamped: bool, stiffening=None):
        """(a, b), (m,) each, with K_ij = a I + b n nᵀ (the same K as stiffness_blocks):
        a = w k_s (1 - L/l), b = (w L/l + σ) k_s."""
        transverse = 1.0 - self.rest / self.length
        if clamped:
            transverse = np.maximum(transverse, 0.0)
        kw = k_s * self.weight
        along = kw * (1.0 - transverse)
        if stiffening is not None:
            along = along + k_s * stiffening
        return kw * transverse, along


def degrees(i: np.ndarray, j: np.ndarray, n: int) -> np.ndarray:
    """|O_i|, the number of springs of each bubble, (n,)."""
    return np.bincount(i, minlength=n) + np.bincount(j, minlength=n)


def laplacian_weights(i, j, deg) -> np.ndarray:
    """Off-diagonal magnitudes of the normalised Laplacian, 1/sqrt(|O_i||O_j|) (5.8), (m,)."""
    return 1.0 / np.sqrt(deg[i] * deg[j])


def damping_forces(v: np.ndarray, i, j, deg, c_vis: float, c_lap: float,
                   active: np.ndarray) -> np.ndarray:
    """f_damp = -c_vis v - c_lap (L_norm ⊗ I₃) v (5.6), (n, 3); zero for inactive bubbles."""
    n = len(v)
    w = c_lap * laplacian_weights(i, j, deg)[:, None]
    diag = c_vis + c_lap * (deg > 0)
    f = -diag[:, None] * v + scatter(i, w * v[j], n) + scatter(j, w * v[i], n)
    return f * active[:, None]


def anchor_forces(p: np.ndarray, index, point, k, n: int) -> np.ndarray:
    """Wire-frame springs of rest length 0: f = -k (p - slot), (n, 3)."""
    if len(index) == 0:
        return np.zeros((n, 3))
    return scatter(index, -k[:, None] * (p[index] - point), n)
