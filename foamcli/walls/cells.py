"""The cells of a foam: each bubble's sphere cut by its walls, their volumes and free
areas, and how the volumes change with the sphere radii (issue 17, model.md §7).

A cell is the ball of radius R_i cut by its faces (faces.py). Its volume follows from the
divergence theorem about the bubble's centre: the free sphere contributes R_i S_i / 3,
a face at distance h from the centre h F / 3. The free area comes from the solid angles
the faces subtend at the centre: a closed surface subtends 4π from a point inside it and
0 from one outside, so S_i / R_i² + Σ_j Ω_ij = 4π [the centre is inside the cell].

Walls are curved (Laplace: a bubble's excess pressure is 4γ/R, so the wall between
bubbles of radii R_i, R_j is a spherical cap of radius R_i R_j / |R_i - R_j| through the
circle where the two spheres cross), bulging into the larger bubble: each face's lens,
between its flat power-diagram face and the cap, over the face, is the smaller bubble's.
That pressure holds for a bubble with a free surface; a cell enclosed by others has no
free sphere, and its sphere radius (a weight of the power diagram) says nothing of its
pressure. So a wall curves in full between bubbles that both show a good share of free
surface, and fades to flat as either's free share falls below FREE_SHARE (wall_curving):
the cube Bubble Show's enclosed centre has flat walls, which put the middle of its faces
~7% nearer its centre than Surface Evolver's (whose centre, at a higher pressure, bulges
outwards: walls of radius 3.09 free radii, the curvature that turns the cube's 90° edges
into Plateau's 120°; tests/test_volume.py).

Derivatives, in the power weights w = R² (the walls depend on the differences of w only):

    ∂V_i/∂w_i = S_i / (2 R_i) + Σ_j F_ij / (2 d_ij)      ∂V_i/∂w_j = -F_ij / (2 d_ij)

(the sphere grows by dR = dw / 2R over its free area; a wall moves by dw / 2d over its
face), a symmetric matrix: a weighted graph Laplacian plus the free areas. The lenses'
own change is left out of it (they are a small part of a cell).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .disk import CHUNK, Boundary, _area_share, boundary, lens_volume, solid_angle


NEAR_COINCIDENT = 1e-3      # x (R_i + R_j): below this distance a wall's derivative is capped
FREE_SHARE = 0.1            # a wall curves in full where both bubbles show this share of free sphere


@dataclass
class FaceGeometry:
    """What the cells need of each pair's wall, (m,) each, for pairs (i, j)."""
    area: np.ndarray         # F_ij, the face's area, m² (0: no face)
    h_i: np.ndarray          # the wall's signed distance from p_i (c_ij), m
    h_j: np.ndarray          # ... and from p_j (d - c_ij), m
    omega_i: np.ndarray      # the face's signed solid angle seen from p_i, sr
    omega_j: np.ndarray      # ... from p_j
    lens: np.ndarray         # the curved wall's lens over the face, m³ (the smaller bubble's)
    d: np.ndarray            # |p_j - p_i|, m

    @staticmethod
    def empty(m: int) -> "FaceGeometry":
        z = np.zeros(m)
        return FaceGeometry(z, z.copy(), z.copy(), z.copy(), z.copy(), z.copy(), z.copy())

    def take(self, at) -> "FaceGeometry":
        """The pairs ``at`` (indices), a new FaceGeometry."""
        return FaceGeometry(*(getattr(self, f).take(at) for f in self.__dataclass_fields__))

    def put(self, at, other: "FaceGeometry") -> None:
        for f in self.__dataclass_fields__:
            getattr(self, f)[at] = getattr(other, f)


def curvature(r_i, r_j):
    """The curvature of the wall between spheres r_i, r_j: |1/r_i - 1/r_j| (Laplace), 1/m."""
    return np.abs(r_i - r_j) / (r_i * r_j)


def cut_face_geometry(r_i, r_j, c, d, rho, G, S, count, tol) -> FaceGeometry:
    """FaceGeometry of walls whose disks (radius rho, at c from p_i along p_j - p_i, d
    apart) are cut by the lines G, S (padded, ``count`` each; see disk.py); (b,) each."""
    b = len(rho)
    out = FaceGeometry.empty(b)
    out.h_i[:], out.h_j[:], out.d[:] = c, d - c, d
    kappa = curvature(r_i, r_j)
    # O(lines²) per face: batch faces with similar numbers of lines, not all padded to
    # the most crowded one
    order = np.argsort(count, kind="stable")
    for lo in range(0, b, CHUNK):
        idx = order[lo:lo + CHUNK]
        wide = int(count[idx].max()) if len(idx) else 0
        edge = boundary(G[idx, :wide], S[idx, :wide], rho[idx], tol[idx])
        _fill(out, idx, edge, rho[idx], r_i[idx], r_j[idx], kappa[idx])
    return out


def whole_face_geometry(r_i, r_j, c, d, rho) -> FaceGeometry:
    """FaceGeometry of walls that no third bubble cuts: whole disks."""
    b = len(rho)
    out = FaceGeometry.empty(b)
    out.h_i[:], out.h_j[:], out.d[:] = c, d - c, d
    edge = Boundary(np.zeros((b, 0)), np.zeros((b, 0)), np.zeros((b, 0)), np.full(b, 2.0 * np.pi))
    _fill(out, np.arange(b), edge, rho, r_i, r_j, curvature(r_i, r_j))
    return out


def _fill(out: FaceGeometry, idx, edge: Boundary, rho, r_i, r_j, kappa) -> None:
    out.area[idx] = _area_share(edge, rho) * np.pi * rho ** 2
    out.omega_i[idx] = solid_angle(edge, out.h_i[idx], r_i)
    out.omega_j[idx] = solid_angle(edge, out.h_j[idx], r_j)
    out.lens[idx] = lens_volume(edge, rho, kappa)


def wall_curving(free_share: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """How much of its Laplace curvature each wall (i, j) takes, (m,) in [0, 1]: a
    smoothstep of the smaller free share of its two bubbles over FREE_SHARE."""
    x = np.clip(np.minimum(free_share[i], free_share[j]) / FREE_SHARE, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


@dataclass
class Cells:
    """The cells of n bubbles: volumes, free areas and the volume Jacobian in w = R²."""
    volume: np.ndarray       # (n,) m³
    free_area: np.ndarray    # (n,) m², the sphere not cut away
    jacobian: sp.csr_matrix  # (n, n) ∂V/∂w, symmetric positive semi-definite
    curving: np.ndarray      # (m,) each pair's share of its wall's Laplace curvature (wall_curving)


def cells(radii: np.ndarray, alive: np.ndarray, i: np.ndarray, j: np.ndarray,
          faces: FaceGeometry, overlapping: np.ndarray | None = None) -> Cells:
    """The cells of bubbles with sphere radii ``radii`` (n,), from the FaceGeometry of
    every wall of theirs (pairs i, j). ``overlapping`` (n,) bool: bubbles that overlap
    some other (default: those with a pair); one with no face among them has its whole
    cell cut away."""
    n = len(radii)
    R = np.asarray(radii, float)
    if overlapping is None:
        overlapping = np.zeros(n, bool)
        overlapping[i] = overlapping[j] = True
    pairs = (i, j)
    on = np.flatnonzero(faces.area > 0.0)        # indices: cheaper to gather than a mask
    i, j, f = i.take(on), j.take(on), faces.take(on)
    has_face = np.zeros(n, bool)
    has_face[i] = has_face[j] = True
    # the centre is inside the cell when it is on its own side of every face
    outside = np.zeros(n, bool)
    outside[i[f.h_i <= 0.0]] = True
    outside[j[f.h_j <= 0.0]] = True
    omega = np.bincount(i, f.omega_i, n) + np.bincount(j, f.omega_j, n)
    free = R ** 2 * (4.0 * np.pi * ~outside - omega)
    cut_away = overlapping & ~has_face            # every wall hidden: no cell at all
    free = np.where(cut_away, 0.0, np.clip(free, 0.0, 4.0 * np.pi * R ** 2))
    cones = np.bincount(i, f.h_i * f.area, n) + np.bincount(j, f.h_j * f.area, n)
    # the lens goes to the smaller bubble (the wall bulges into the larger one)
    share = free / (4.0 * np.pi * R ** 2)
    gain = np.where(R[i] < R[j], 1.0, np.where(R[i] > R[j], -1.0, 0.0)) * f.lens * wall_curving(share, i, j)
    lens = np.bincount(i, gain, n) - np.bincount(j, gain, n)
    volume = np.where(cut_away, 0.0, (R * free + cones) / 3.0 + lens) * alive
    # nearly coincident centres move their wall without bound (c = Δw / 2d): cap that
    off = f.area / (2.0 * np.maximum(f.d, NEAR_COINCIDENT * (R[i] + R[j])))
    diag = free / (2.0 * R) + np.bincount(i, off, n) + np.bincount(j, off, n)
    jac = sp.csr_matrix((np.concatenate([-off, -off, diag]),
                         (np.concatenate([i, j, np.arange(n)]), np.concatenate([j, i, np.arange(n)]))),
                        shape=(n, n))
    return Cells(volume, free, jac, wall_curving(share, *pairs))
