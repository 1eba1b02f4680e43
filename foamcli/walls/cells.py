"""The cells of a foam: each bubble's sphere cut by its walls, their volumes and free
areas, and how the volumes change with the sphere radii (issue 17, model.md §7).

A cell is the ball of radius R_i cut by its faces (faces.py). Its volume follows from the
divergence theorem about the bubble's centre: the free sphere contributes R_i S_i / 3,
a face at distance h from the centre h F / 3. The free area comes from the solid angles
the faces subtend at the centre: a closed surface subtends 4π from a point inside it and
0 from one outside, so S_i / R_i² + Σ_j Ω_ij = 4π [the centre is inside the cell].

Walls are curved: a wall is a spherical cap whose curvature is the difference of its
cells' pressures, in curvature units P = Δp / 4γ (Laplace), bulging into the cell of
the lower one, whose lens over the face goes to the other. A cell with a free surface
has its sphere's pressure, P = 1/R: between two such the cap has radius
R_i R_j / |R_i - R_j| and passes through the circle where the two spheres cross,
meeting both at Plateau's angles. A cell enclosed by others has no free sphere, and its
sphere radius (a weight of the power diagram) says nothing of its pressure: that comes
from its edges (pressures: Plateau's 120° where its flat faces meet at their dihedral
angles, through the cell's mean width), and its caps pass through the circle of each
face's own area (cellpass.cap_pass). Cells between the two are mixed by their free share
(free_weight). The cube Bubble Show's enclosed centre then has the walls of Surface
Evolver's, radius 3.09 free radii, and its face middles within 0.3% of Evolver's
(flat, they sat 7% short; tests/test_volume.py).

Where only a few walls changed (a settled foam whose creeping bubbles pass the reuse
distance), patch_cells makes again only the cells of those walls and their neighbours'
lenses and Jacobian rows, the pressures held: the same bits as the whole pass with those
pressures given.

Derivatives, in the power weights w = R² (the walls depend on the differences of w only):

    ∂V_i/∂w_i = S_i / (2 R_i) + Σ_j F_ij / (2 d_ij)      ∂V_i/∂w_j = -F_ij / (2 d_ij)

(the sphere grows by dR = dw / 2R over its free area; a wall moves by dw / 2d over its
face), a symmetric matrix: a weighted graph Laplacian plus the free areas. The lenses'
own change is left out of it (they are a small part of a cell).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .cellcg import jacobi_cg
from .cellpass import cap_pass, csr_slots, face_sums, pressure_faces, symmetric_csr
from .disk import CHUNK, Boundary, _area_share, boundary, lens_volume, moments, solid_angle


NEAR_COINCIDENT = 1e-3      # x (R_i + R_j): below this distance a wall's derivative is capped
FREE_SHARE = 0.1            # a cell's pressure is its sphere's from this share of free sphere on
RIM_SHARE = 0.05            # its walls' caps pass through the spheres' circle from this share on
# (a ramp down to the face's own circle at 0: over 1% it was so steep that a nearly
# enclosed cell's volume changed 4x as fast with its radius as the Jacobian says, and a
# settled foam took a Newton step every step; tests/test_volume.py)
DIRECT_PRESSURES = 2000     # up to this many enclosed cells, their pressures by a direct solve
PRESSURE_RTOL = 1e-9       # the enclosed cells' pressures (CG from the last ones: a cell at rest keeps its own)
MAX_BEND = 0.7              # no cap but a Laplace one bends more than κ x (its circles' radius)


@dataclass
class FaceGeometry:
    """What the cells need of each pair's wall, (m,) each, for pairs (i, j)."""
    area: np.ndarray         # F_ij, the face's area, m² (0: no face)
    h_i: np.ndarray          # the wall's signed distance from p_i (c_ij), m
    omega_i: np.ndarray      # the face's signed solid angle seen from p_i, sr
    omega_j: np.ndarray      # ... from p_j
    lens: np.ndarray         # the Laplace cap's lens over the face, m³ (the smaller bubble's)
    d: np.ndarray            # |p_j - p_i|, m
    polar: np.ndarray        # ∫∫ r² dA over the face about the axis p_i p_j, m⁴
    quartic: np.ndarray      # ∫∫ r⁴ dA, m⁶
    edge_i: np.ndarray       # Σ over the face's edges of length x (angle at i - 60°), m (plateau_edges)
    edge_j: np.ndarray       # ... at j

    @staticmethod
    def empty(m: int) -> "FaceGeometry":
        return FaceGeometry(*(np.zeros(m) for _ in range(10)))

    @staticmethod
    def unset(m: int) -> "FaceGeometry":
        """Fields left as malloc gives them, for pairs that are all decided next (the
        kernel writes every field of a pair it decides): a moving foam's 10 x 8 bytes a
        pair, zeroed, were ~1.4 ms of its 10,000-bubble step."""
        return FaceGeometry(*(np.empty(m) for _ in range(10)))

    @property
    def h_j(self) -> np.ndarray:
        """The wall's signed distance from p_j, d - c_ij, m: made when asked, not kept (a
        field of ~230 bytes a bubble at 10,000), the same bits as the kernel's."""
        return self.d - self.h_i

    def take_in_place(self, at) -> "FaceGeometry":
        """Only the pairs ``at`` (indices), in that order; returns self. Field by field,
        so that one old field at a time lives beside its new one: a moving foam's pairs
        change every step, and the whole old geometry beside the new was ~2.3 kB a
        bubble of its peak memory."""
        for f in self.__dataclass_fields__:
            setattr(self, f, getattr(self, f).take(at))
        return self

    def put(self, at, other: "FaceGeometry") -> None:
        for f in self.__dataclass_fields__:
            getattr(self, f)[at] = getattr(other, f)


def curvature(r_i, r_j):
    """The curvature of the wall between spheres r_i, r_j: |1/r_i - 1/r_j| (Laplace), 1/m."""
    return np.abs(r_i - r_j) / (r_i * r_j)


def cut_face_geometry(r_i, r_j, c, d, rho, G, S, count, tol, angles) -> FaceGeometry:
    """FaceGeometry of walls whose disks (radius rho, at c from p_i along p_j - p_i, d
    apart) are cut by the lines G, S (padded, ``count`` each; see disk.py); (b,) each;
    ``angles`` (2, b, w): the angles at i and at j of the triangle (i, j, k) of each
    line's third bubble k."""
    b = len(rho)
    out = FaceGeometry.empty(b)
    out.h_i[:], out.d[:] = c, d
    kappa = curvature(r_i, r_j)
    # O(lines²) per face: batch faces with similar numbers of lines, not all padded to
    # the most crowded one
    order = np.argsort(count, kind="stable")
    for lo in range(0, b, CHUNK):
        idx = order[lo:lo + CHUNK]
        wide = int(count[idx].max()) if len(idx) else 0
        edge = boundary(G[idx, :wide], S[idx, :wide], rho[idx], tol[idx])
        _fill(out, idx, edge, rho[idx], r_i[idx], r_j[idx], kappa[idx])
        length = edge.hi - edge.lo
        out.edge_i[idx] = plateau_edges(length, angles[0, idx, :wide])
        out.edge_j[idx] = plateau_edges(length, angles[1, idx, :wide])
    return out


def whole_face_geometry(r_i, r_j, c, d, rho) -> FaceGeometry:
    """FaceGeometry of walls that no third bubble cuts: whole disks."""
    b = len(rho)
    out = FaceGeometry.empty(b)
    out.h_i[:], out.d[:] = c, d
    edge = Boundary(np.zeros((b, 0)), np.zeros((b, 0)), np.zeros((b, 0)), np.full(b, 2.0 * np.pi))
    _fill(out, np.arange(b), edge, rho, r_i, r_j, curvature(r_i, r_j))
    return out


def _fill(out: FaceGeometry, idx, edge: Boundary, rho, r_i, r_j, kappa) -> None:
    out.area[idx] = _area_share(edge, rho) * np.pi * rho ** 2
    out.omega_i[idx] = solid_angle(edge, out.h_i[idx], r_i)
    out.omega_j[idx] = solid_angle(edge, out.h_j[idx], r_j)
    out.lens[idx] = lens_volume(edge, rho, kappa)
    out.polar[idx], out.quartic[idx], _ = moments(edge, rho)


def free_weight(free_share: np.ndarray, full: float = FREE_SHARE) -> np.ndarray:
    """How far each cell's pressure is its sphere's, 4γ/R, (n,) in [0, 1]: a smoothstep of
    its free share over ``full`` (the rest comes from its edges: pressures)."""
    x = np.clip(free_share / full, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def plateau_edges(length, angle):
    """A face's edges' pull on a cell's pressure: Σ length x (angle - 60°) over its edges,
    where ``angle`` is the angle at the cell of the triangle of the three bubbles meeting
    at the edge (the cell's dihedral angle there is 180° less it: Plateau's 120° at 60°)."""
    return np.sum(length * (angle - np.pi / 3.0), axis=-1)


def pressures(R, weight, i, j, area, total, edges, start=None) -> np.ndarray:
    """Each cell's pressure in curvature units P = Δp / 4γ, (n,) 1/m, for cells with
    sphere radii R (n,), free weights ``weight`` (free_weight) and faces (i, j) of areas
    ``area`` (faces with area only); each cell's faces' total area and plateau_edges sum,
    (n,) (cellpass.face_sums).

    A free cell's is its sphere's, 1/R. An enclosed cell's comes from its edges, by the
    mean width of a convex body: a polyhedron's, ½ Σ_e L_e (π - φ_e), is kept by the
    curved cell whose faces meet at Plateau's 120° instead of at their dihedral angles
    φ_e, so its faces' curvatures κ_f = P_i - P_j (mean curvature) take up the angles:

        Σ_f A_f (P_i - P_j) = ½ Σ_e L_e (2π/3 - φ_e) = ¼ Σ_f edge_f      (every edge in two faces)

    (the cube Bubble Show's centre: κ = π / 12a over faces of half-width a, within 1% of
    the 15° that each face turns at its edges). A cell between is tied to 1/R by its
    free weight s: the rows s/(1 - s) Ā_i (P_i - 1/R_i) join its equation, a symmetric
    positive definite system (a graph Laplacian over the enclosed cells). ``start`` (n,):
    pressures to start the iteration from (the last step's: where few walls changed, CG
    has little left to do), else 1/R."""
    n = len(R)
    P = 1.0 / R
    unknown = (weight < 1.0) & (total > 0.0)
    if not unknown.any():
        return P
    u = np.flatnonzero(unknown)
    where = np.full(n, -1)
    where[u] = np.arange(len(u))
    tie = (weight[u] / (1.0 - weight[u]) + 1e-9) * total[u]
    rhs = 0.25 * edges[u] + tie * P[u]
    # the faces to known pressures move to the right-hand side
    a, b, w, known = pressure_faces(where, i, j, area, P, len(u))
    rhs += known
    k = len(u)
    indptr, indices, data = symmetric_csr(k, a, b, -w, total[u] + tie)
    if k <= DIRECT_PRESSURES:
        P[u] = spla.spsolve(sp.csc_matrix((data, indices, indptr), shape=(k, k)), rhs)   # symmetric
        return P
    # conjugate gradients, Jacobi-preconditioned (a direct solve fills in: ~1 s at 10,000)
    x0 = P[u] if start is None or len(start) != n else np.where(np.isfinite(start[u]), start[u], P[u])
    P[u], _, _ = jacobi_cg(indptr, indices, data, np.zeros(k), np.ones(k, np.bool_), rhs, x0,
                           PRESSURE_RTOL, 10 * k)
    return P


@dataclass
class CellSums:
    """What cells() keeps of its pass to patch it (patch_cells): per cell (n,) ...
    its face sums (cellpass.face_sums), its free weights and its lens; per face, in the
    order of the faced pairs (``on``), its lens and Jacobian coupling, and where the
    Jacobian's data holds each (cellpass.csr_slots)."""
    has_face: np.ndarray     # bool
    outside: np.ndarray      # bool: the centre beyond one of its faces
    omega: np.ndarray        # Σ solid angles of its faces, sr
    cones: np.ndarray        # Σ h A, m³
    total: np.ndarray        # Σ A, m²
    edges: np.ndarray        # Σ plateau_edges, m
    weight: np.ndarray = None    # free_weight
    rim: np.ndarray = None       # free_weight over RIM_SHARE
    lens: np.ndarray = None      # the lens each cell gains, m³
    on: np.ndarray = None        # the faced pairs (indices) ...
    gains: np.ndarray = None     # ... each face's lens, m³
    off: np.ndarray = None       # ... its coupling F / 2d
    slots: tuple = None          # ... (upper, lower) slots and the rows' diagonal ones


@dataclass
class Cells:
    """The cells of n bubbles: volumes, free areas and the volume Jacobian in w = R²."""
    volume: np.ndarray       # (n,) m³
    free_area: np.ndarray    # (n,) m², the sphere not cut away
    jacobian: sp.csr_matrix  # (n, n) ∂V/∂w, symmetric positive semi-definite
    pressure: np.ndarray     # (n,) 1/m, Δp / 4γ (pressures)
    caps: np.ndarray         # (m, 2) each pair's wall: curvature, > 0 bulging into j, 1/m,
                             # and the squared radius of the circle its sphere passes through, m²
    sums: CellSums | None = None     # where made to be patched (cells(keep_sums=True))


def cells(radii: np.ndarray, alive: np.ndarray, i: np.ndarray, j: np.ndarray,
          faces: FaceGeometry, overlapping: np.ndarray | None = None, curved: bool = True,
          pressure_start: np.ndarray | None = None, on: np.ndarray | None = None,
          ends: tuple | None = None, pressure: np.ndarray | None = None,
          keep_sums: bool = False) -> Cells:
    """The cells of bubbles with sphere radii ``radii`` (n,), from the FaceGeometry of
    every wall of theirs (pairs i, j). ``overlapping`` (n,) bool: bubbles that overlap
    some other (default: those with a pair); one with no face among them has its whole
    cell cut away. ``curved=False``: every wall flat. ``pressure_start``: where the
    enclosed cells' pressures start from (pressures); ``pressure`` (n,): the enclosed
    cells' pressures given, not solved for (a free cell's is still 1/R). ``on``: the
    pairs with a face (indices, sorted), and ``ends``: their (i, j), where the caller
    has them. ``keep_sums``: keep what patch_cells needs (Cells.sums)."""
    n = len(radii)
    R = np.asarray(radii, float)
    if overlapping is None:
        overlapping = np.zeros(n, bool)
        overlapping[i] = overlapping[j] = True
    if on is None:
        on = np.flatnonzero(faces.area > 0.0)    # indices: cheaper to gather than a mask
    f = faces
    i_on, j_on = (i.take(on), j.take(on)) if ends is None else ends
    sums = CellSums(*face_sums(n, i_on, j_on, on, f.area, f.h_i, f.d, f.omega_i, f.omega_j,
                               f.edge_i, f.edge_j))
    free = _free(sums, R, overlapping, np.arange(n))
    P = 1.0 / R
    if curved and pressure is not None:
        P = np.where(_enclosed(sums.weight, sums.total), pressure, P)
    elif curved:
        P = pressures(R, sums.weight, i_on, j_on, f.area.take(on), sums.total, sums.edges,
                      pressure_start)
    caps = np.zeros((len(i), 2))
    # each face's cap and lens, and its coupling in the Jacobian
    sums.on, sums.gains = on, np.empty(len(on))
    sums.lens, sums.off = cap_pass(R, sums.weight, sums.rim, P, i_on, j_on, on, f.area, f.h_i,
                                   f.d, f.lens, f.polar, f.quartic, curved, NEAR_COINCIDENT,
                                   MAX_BEND, caps, sums.gains)
    volume = _volume(sums, R, free, overlapping) * alive
    jac = _jacobian(R, free, i_on, j_on, sums.off)
    if keep_sums:
        sums.slots = csr_slots(jac.indptr, i_on, j_on)
    return Cells(volume, free, jac, P, caps, sums if keep_sums else None)


def patch_cells(old: Cells, radii: np.ndarray, alive: np.ndarray, faces: FaceGeometry,
                touched: np.ndarray, overlapping: np.ndarray, ends: tuple) -> Cells:
    """The cells ``old`` (made with keep_sums, walls curved: the finder's) after the faces
    of some walls and some radii changed, the faced pairs the same (old.sums.on; ``ends``: their (i, j)):
    ``touched`` (n,) bool, the cells of those walls and radii. Their face sums, free
    areas and weights are made again, their faces' caps, lenses and couplings, and the
    volumes and the Jacobian's rows of every cell next to one, with the enclosed cells'
    pressures held at old's (a free cell's 1/R): a few thousand faces instead of all,
    the same bits as cells(..., pressure=old.pressure). old is used up: its caps are
    patched in place."""
    R = np.asarray(radii, float)
    f = faces
    i_on, j_on = ends
    on = old.sums.on
    s = dataclasses.replace(old.sums)
    # each touched cell's faces, in their order (sums over a subsequence of the faces
    # are the same bits as over all, for the cells whose every face is in it)
    near = np.flatnonzero(touched.take(i_on) | touched.take(j_on))
    i_near, j_near, on_near = i_on.take(near), j_on.take(near), on.take(near)
    got = face_sums(len(R), i_near, j_near, on_near, f.area, f.h_i, f.d, f.omega_i, f.omega_j,
                    f.edge_i, f.edge_j)
    t = np.flatnonzero(touched)
    for name, value in zip(("has_face", "outside", "omega", "cones", "total", "edges"), got):
        field = getattr(s, name).copy()
        field[t] = value[t]
        setattr(s, name, field)
    s.weight, s.rim = s.weight.copy(), s.rim.copy()
    free = old.free_area.copy()
    free[t] = _free(s, R, overlapping, t)
    P = np.where(_enclosed(s.weight, s.total), old.pressure, 1.0 / R)
    # the touched cells' faces' caps (those of the others keep their inputs) ...
    gains = np.empty(len(near))
    _, off = cap_pass(R, s.weight, s.rim, P, i_near, j_near, on_near, f.area, f.h_i, f.d,
                      f.lens, f.polar, f.quartic, True, NEAR_COINCIDENT, MAX_BEND, old.caps, gains)
    s.gains, s.off = s.gains.copy(), s.off.copy()
    s.gains[near], s.off[near] = gains, off
    # ... and the lens and the Jacobian's row of every cell with one of them
    ring = touched.copy()
    ring[i_near] = True
    ring[j_near] = True
    around = np.flatnonzero(ring.take(i_on) | ring.take(j_on))
    i_around, j_around = i_on.take(around), j_on.take(around)
    n = len(R)
    g, o = s.gains.take(around), s.off.take(around)
    r_ = np.flatnonzero(ring)
    s.lens = s.lens.copy()
    s.lens[r_] = (np.bincount(i_around, g, n) - np.bincount(j_around, g, n))[r_]
    volume = old.volume.copy()
    volume[r_] = (_volume(s, R, free, overlapping) * alive)[r_]
    upper, lower, diagonal = s.slots
    data = old.jacobian.data.copy()
    data[upper.take(near)] = -off
    data[lower.take(near)] = -off
    diag = free / (2.0 * R) + np.bincount(i_around, o, n) + np.bincount(j_around, o, n)
    data[diagonal.take(r_)] = diag.take(r_)
    jac = sp.csr_matrix((data, old.jacobian.indices, old.jacobian.indptr), shape=(n, n))
    return Cells(volume, free, jac, P, old.caps, s)


def _enclosed(weight, total):
    """The cells whose pressure comes from their edges (pressures' unknowns), (n,) bool."""
    return (weight < 1.0) & (total > 0.0)


def _free(sums: CellSums, R, overlapping, at) -> np.ndarray:
    """The free areas of cells ``at`` (indices), m²; sets their weights into sums."""
    R = R[at]
    # the centre is inside the cell when it is on its own side of every face
    free = R ** 2 * (4.0 * np.pi * ~sums.outside[at] - sums.omega[at])
    cut_away = overlapping[at] & ~sums.has_face[at]       # every wall hidden: no cell at all
    free = np.where(cut_away, 0.0, np.clip(free, 0.0, 4.0 * np.pi * R ** 2))
    share = free / (4.0 * np.pi * R ** 2)
    if sums.weight is None:
        sums.weight, sums.rim = np.empty(len(sums.total)), np.empty(len(sums.total))
    sums.weight[at] = free_weight(share)
    sums.rim[at] = free_weight(share, RIM_SHARE)
    return free


def _volume(sums: CellSums, R, free, overlapping) -> np.ndarray:
    cut_away = overlapping & ~sums.has_face
    return np.where(cut_away, 0.0, (R * free + sums.cones) / 3.0 + sums.lens)


def _jacobian(R, free, i_on, j_on, off) -> sp.csr_matrix:
    """∂V/∂w: the faces' couplings ``off`` off the diagonal, the free areas on it."""
    n = len(R)
    diag = free / (2.0 * R) + np.bincount(i_on, off, n) + np.bincount(j_on, off, n)
    indptr, indices, data = symmetric_csr(n, i_on, j_on, -off, diag)
    return sp.csr_matrix((data, indices, indptr), shape=(n, n))
