"""Bubbles that keep their air (simulation.volume: preserve; issue 17): the cells' exact
volumes, free areas and derivatives against independent estimates, the clusters against
Surface Evolver (tests/references/evolver.json, made by tools/evolver/run_evolver.py with
Debian's evolver-nox: the tests need no Evolver), and failing well."""
import copy
import json
import os
import re

import numpy as np
import pytest

from foamcli import simulate
from foamcli.sim.contacts import ContactFinder
from foamcli.walls.cells import cells, curvature
from foamcli.sim.neighbours import NeighbourList
from foamcli.walls.disk import boundary, face_fraction, lens_volume, moments, solid_angle
from foamcli.walls.faces import face_geometry
from foamcli.walls.frame import frame_walls
from conftest import ROOT, foamsim, scene
from shapes import film_angles, monte_carlo_cells, numpy_caps

with open(os.path.join(ROOT, "tests", "references", "evolver.json")) as fh:
    EVOLVER = json.load(fh)
R = 0.05                 # the free radius of the clusters (Evolver's is 1)


def random_cluster(n, seed, spread=0.05):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-spread, spread, (n, 3))
    r = rng.uniform(0.025, 0.05, n)
    i, j = np.triu_indices(n, 1)
    keep = np.linalg.norm(p[j] - p[i], axis=1) < r[i] + r[j]
    return p, r, i[keep], j[keep]


# --- the exact cell, against independent estimates -------------------------------------
def test_disk_kernels_match_a_polar_grid():
    """Area share, solid angle, lens volume and moments of disks cut by lines: the closed
    forms and Green's theorem against a fine polar grid over the disk."""
    rng = np.random.default_rng(1)
    b, w = 6, 5
    ang = rng.uniform(0, 2 * np.pi, (b, w))
    G = np.stack([np.cos(ang), np.sin(ang)], -1)
    rho = rng.uniform(0.5, 1.5, b)
    S = rng.uniform(-0.6, 1.2, (b, w)) * rho[:, None]
    S[0], S[1, 1:] = np.inf, np.inf                               # a whole disk, one cut
    order = np.argsort(S, axis=1)
    S, G = np.take_along_axis(S, order, 1), np.take_along_axis(G, order[..., None], 1)
    edge = boundary(G, S, rho, 1e-9 * rho)
    h = rng.uniform(-1, 1, b) * rho
    kappa = rng.uniform(0, 1, b) / rho
    kappa[3] = 1e-9 / rho[3]                                      # nearly flat: the series
    omega = solid_angle(edge, h, np.sqrt(rho ** 2 + h ** 2))
    lens = lens_volume(edge, rho, kappa)
    share = face_fraction(G, S, rho, 1e-9 * rho)
    polar, quartic, sextic = moments(edge, rho)
    n = 1500
    for k in range(b):
        rr = (np.arange(n) + 0.5) / n * rho[k]
        tt = (np.arange(n) + 0.5) / n * 2 * np.pi
        Rg, Tg = np.meshgrid(rr, tt, indexing="ij")
        y = np.stack([Rg * np.cos(Tg), Rg * np.sin(Tg)], -1)
        inside = np.all(y @ G[k].T <= np.where(np.isfinite(S[k]), S[k], 1e9), axis=-1)
        dA = Rg * (rho[k] / n) * (2 * np.pi / n)
        height = kappa[k] * (rho[k] ** 2 - Rg ** 2) / (
            np.sqrt(1 - kappa[k] ** 2 * Rg ** 2) + np.sqrt(1 - kappa[k] ** 2 * rho[k] ** 2))
        assert share[k] == pytest.approx(np.sum(inside * dA) / (np.pi * rho[k] ** 2), abs=1e-4)
        assert omega[k] == pytest.approx(np.sum(inside * h[k] / (Rg ** 2 + h[k] ** 2) ** 1.5 * dA),
                                         abs=2e-4 * abs(omega).max())
        assert lens[k] == pytest.approx(np.sum(inside * height * dA), rel=1e-3, abs=1e-12)
        assert polar[k] == pytest.approx(np.sum(inside * Rg ** 2 * dA), rel=1e-3, abs=1e-9 * rho[k] ** 4)
        assert quartic[k] == pytest.approx(np.sum(inside * Rg ** 4 * dA), rel=1e-3, abs=1e-9 * rho[k] ** 6)
        assert sextic[k] == pytest.approx(np.sum(inside * Rg ** 6 * dA), rel=1e-3, abs=1e-9 * rho[k] ** 8)
    assert 0.0 < share.min() and share.max() == 1.0               # cut disks, and a whole one


def test_the_kernels_atan2_is_the_library_s_to_an_ulp_or_two():
    """measure._atan2 (Cephes' atan, reduced on (y, |x|)) against numpy's arctan2 for
    y >= 0, over angles in every branch of its reduction, tiny and huge magnitudes, the
    axes and 0."""
    import numba as nb
    from foamcli.walls.measure import _atan2
    each = nb.njit(lambda ys, xs: [_atan2(y, x) for y, x in zip(ys, xs)])
    rng = np.random.default_rng(6)
    angle = rng.uniform(0.0, np.pi, 20000)
    size = 10.0 ** rng.uniform(-200, 200, 20000)
    ys = np.r_[size * np.sin(angle), 0.0, 0.0, 1.0, 1e-300, 1.0, 2.0, 1.0]
    xs = np.r_[size * np.cos(angle), 1.0, -1.0, 0.0, 1.0, 1e-300, -2.0, 0.0]
    got, want = np.array(each(ys, xs)), np.arctan2(ys, xs)
    np.testing.assert_allclose(got, want, rtol=5e-16, atol=0.0)


def test_compiled_solid_angles_are_numpy_s_for_many_sided_faces_at_any_scale():
    """measure._solid_angles adds a face's line pieces' angles as a product of complex
    numbers with one atan at the end: against disk.solid_angle (an atan per piece) for
    faces of up to 16 sides around their centre (the pieces' angles add past π: wraps)
    and off it, seen from either side, at lengths of 1 and of 1e-12 (the product of
    sixteen factors of length⁴ leaves the floats unless rescaled)."""
    from foamcli.walls.measure import _angle, _solid_angles, _turn
    rng = np.random.default_rng(5)
    b, w = 40, 16
    ang = np.sort(rng.uniform(0, 2 * np.pi, (b, w)), axis=1)
    ang[:10] = np.linspace(0, 2 * np.pi, w, endpoint=False) + rng.uniform(0, 1, (10, 1))
    G = np.stack([np.cos(ang), np.sin(ang)], -1)
    rho = rng.uniform(0.5, 1.5, b)
    S = rng.uniform(-0.3, 1.0, (b, w)) * rho[:, None]
    S[:10] = rng.uniform(0.7, 0.95, (10, 1)) * rho[:10, None]     # regular, centre inside
    edge = boundary(G, S, rho, 1e-9 * rho)
    h_i, h_j = rng.uniform(-1, 1, b) * rho, rng.uniform(-1, 1, b) * rho
    r_i, r_j = np.hypot(rho, h_i), np.hypot(rho, h_j)
    want_i, want_j = solid_angle(edge, h_i, r_i), solid_angle(edge, h_j, r_j)
    assert edge.inside[:10].all() and (np.abs(want_i[:10]) > 0.1).all()
    for scale in (1.0, 1e-12):
        for k in range(b):
            got = _solid_angles(edge.S[k] * scale, edge.lo[k] * scale, edge.hi[k] * scale, w,
                                edge.arc[k], h_i[k] * scale, h_j[k] * scale, r_i[k] * scale,
                                r_j[k] * scale)
            assert got == pytest.approx((want_i[k], want_j[k]), abs=1e-12), (scale, k)
    # a piece's angle that rounding left just below 0 turns z = 1 by nothing, not by 2π
    zx, zy, wraps = _turn(1.0, 0.0, 1.0, -1e-30, 1.0, 0)
    assert _angle(zx, zy, wraps) == pytest.approx(0.0, abs=1e-15)
    zx, zy, wraps = _turn(1.0, -1e-20, 1.0, -1e-30, -1.0, 0)
    assert _angle(zx, zy, wraps) == pytest.approx(0.0, abs=1e-15)


def test_gently_curved_lenses_come_from_the_moments_within_their_bound():
    """Below κ rho = LENS_SERIES a lens is the three-term series from the face's moments
    (measure.lens_three_terms), not the Gauss-Legendre sum: on both sides of the switch,
    a cut disk's lens against a fine polar grid of the cap's height, within the series'
    bound 0.25 (κ rho)⁶ below it and 1e-4 above; the two meet at the switch."""
    from foamcli.walls.measure import LENS_SERIES
    rho = np.ones(4)
    G = np.array([[[1.0, 0.0], [0.0, 1.0]]] * 4)
    S = np.array([[0.3, 0.5]] * 4)                                # a disk cut twice
    edge = boundary(G, S, rho, 1e-9 * rho)
    kr = np.array([0.5, 1.0 - 1e-9, 1.0 + 1e-9, 1.5]) * LENS_SERIES
    lens = lens_volume(edge, rho, kr / rho)
    n = 3000
    rr = (np.arange(n) + 0.5) / n
    tt = (np.arange(n) + 0.5) / n * 2 * np.pi
    Rg, Tg = np.meshgrid(rr, tt, indexing="ij")
    inside = (Rg * np.cos(Tg) <= 0.3) & (Rg * np.sin(Tg) <= 0.5)
    dA = Rg * (1.0 / n) * (2 * np.pi / n)
    for k, x in enumerate(kr):
        height = x * (1 - Rg ** 2) / (np.sqrt(1 - x ** 2 * Rg ** 2) + np.sqrt(1 - x ** 2))
        want = np.sum(inside * height * dA)
        bound = 0.25 * x ** 6 if x < LENS_SERIES else 1e-4
        assert lens[k] == pytest.approx(want, rel=bound + 2e-6), x
    assert lens[1] == pytest.approx(lens[2], rel=0.25 * LENS_SERIES ** 6)    # the switch


def test_an_enclosed_cube_cell_s_pressure_turns_its_edges_to_120_degrees():
    """Seven unit bubbles 1.1 apart on the axes: the centre's cell is a cube of half-width
    a = 0.55 inside its sphere, enclosed by six free bubbles (pressure 1/R = 1). Its
    12 edges of 90° ask for the curvature κ = π / 12a of its faces (walls/cells.py,
    pressures), within 1% of the sin 15° / a that turns each face by 15° at its edges,
    and its caps pass through the circle of the face's area, A/π = 4a²/π."""
    p = np.array([[0, 0, 0], [1.1, 0, 0], [-1.1, 0, 0], [0, 1.1, 0], [0, -1.1, 0],
                  [0, 0, 1.1], [0, 0, -1.1]], float)
    r = np.ones(7)
    i, j = NeighbourList(r).overlapping(p, np.ones(7, bool))
    _, geo = face_geometry(p, r, i, j)
    got = cells(r, np.ones(7, bool), i, j, geo)
    assert got.free_area[0] == 0.0 and np.all(got.free_area[1:] > 0.3 * 4 * np.pi)
    np.testing.assert_allclose(got.pressure[1:], 1.0)
    a = 0.55
    assert got.pressure[0] - 1.0 == pytest.approx(np.pi / (12 * a), rel=1e-6)
    assert np.pi / 12 == pytest.approx(np.sin(np.pi / 12), rel=0.012)
    centre = (i == 0) & (geo.area > 0)
    assert np.count_nonzero(centre) == 6
    np.testing.assert_allclose(got.caps[centre, 0], np.pi / (12 * a), rtol=1e-6)   # bulging out
    np.testing.assert_allclose(got.caps[centre, 1], 4 * a * a / np.pi, rtol=1e-9)
    np.testing.assert_allclose(geo.area[centre], 4 * a * a, rtol=1e-9)


def test_the_compiled_cell_passes_are_numpy_s():
    """walls/cellpass.py (the faces' sums, caps and Jacobian layout) against the same
    formulas in numpy (tests/shapes.numpy_caps, bincounts, a COO matrix), on a crowded
    cluster with enclosed cells: to 1e-12, and the Jacobian's rows sorted."""
    import scipy.sparse as sp
    from foamcli.walls.cells import NEAR_COINCIDENT, RIM_SHARE, free_weight
    p, r, i, j = random_cluster(80, 2, spread=0.07)
    n = len(r)
    _, geo = face_geometry(p, r, i, j)
    got = cells(r, np.ones(n, bool), i, j, geo)
    on = np.flatnonzero(geo.area > 0)
    f, a, b = copy.deepcopy(geo).take_in_place(on), i[on], j[on]
    outside = np.zeros(n, bool)
    outside[a[f.h_i <= 0]] = outside[b[f.h_j <= 0]] = True
    free = np.clip(r ** 2 * (4 * np.pi * ~outside - np.bincount(a, f.omega_i, n)
                             - np.bincount(b, f.omega_j, n)), 0, 4 * np.pi * r ** 2)
    cut_away = np.isin(np.arange(n), np.r_[i, j]) & ~np.isin(np.arange(n), np.r_[a, b])
    assert cut_away.any()                                         # a cell cut away among them
    free[cut_away] = 0.0
    np.testing.assert_allclose(got.free_area, free, rtol=1e-12, atol=1e-18)
    share = free / (4 * np.pi * r ** 2)
    assert np.count_nonzero(share < 0.1) >= 5                     # enclosed cells among them
    kappa, rim2, gain = numpy_caps(r, free_weight(share), free_weight(share, RIM_SHARE),
                                   got.pressure, a, b, f)
    np.testing.assert_allclose(got.caps[on], np.c_[kappa, rim2], rtol=1e-12, atol=1e-15)
    assert not got.caps[np.setdiff1d(np.arange(len(i)), on)].any()
    cones = np.bincount(a, f.h_i * f.area, n) + np.bincount(b, f.h_j * f.area, n)
    volume = np.where(cut_away, 0.0, (r * free + cones) / 3 + np.bincount(a, gain, n) - np.bincount(b, gain, n))
    np.testing.assert_allclose(got.volume, volume, rtol=1e-12)
    off = f.area / (2 * np.maximum(f.d, NEAR_COINCIDENT * (r[a] + r[b])))
    diag = free / (2 * r) + np.bincount(a, off, n) + np.bincount(b, off, n)
    J = sp.coo_matrix((np.r_[-off, -off, diag], (np.r_[a, b, np.arange(n)], np.r_[b, a, np.arange(n)])),
                      (n, n)).toarray()
    np.testing.assert_allclose(got.jacobian.toarray(), J, rtol=1e-12, atol=1e-18)
    assert got.jacobian.has_sorted_indices


def test_the_cells_carried_to_the_next_positions_are_numpy_s():
    """walls/cellpass.moved_volume (each step's first-order carry of the volumes, as the
    walls move with their pairs' distances) against its formula in numpy, bit for bit."""
    from foamcli.walls.cellpass import moved_volume
    p, r, i, j = random_cluster(80, 3, spread=0.07)
    n = len(r)
    rng = np.random.default_rng(1)
    p_next = p + rng.normal(scale=1e-3, size=p.shape)
    m = len(i)
    area, d = rng.uniform(0.0, 1e-3, m), rng.uniform(0.05, 0.1, m)
    h_i = d * rng.uniform(-0.2, 1.2, m)                   # walls beyond a centre clip to 0, 1
    on = np.flatnonzero(rng.uniform(size=m) < 0.7)        # the pairs with a face
    a, b = i[on], j[on]
    share = np.clip(h_i[on] / np.maximum(d[on], 1e-300), 0.0, 1.0)
    grow = area[on] * (np.sqrt(np.sum((p_next[b] - p_next[a]) ** 2, axis=1))
                       - np.sqrt(np.sum((p[b] - p[a]) ** 2, axis=1)))
    want = np.bincount(a, grow * (1.0 - share), n) + np.bincount(b, grow * share, n)
    got = moved_volume(n, p, p_next, a, b, on, area, h_i, d)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-15 * np.abs(want).max())
    assert np.count_nonzero(want) > n // 2 and 0.0 < np.mean(share) < 1.0


def test_the_pressure_system_s_faces_are_numpy_s():
    """walls/cellpass.pressure_faces (the enclosed cells' system's faces and the pull of
    known pressures on its right-hand side) against the same in numpy, bit for bit."""
    from foamcli.walls.cellpass import pressure_faces
    p, r, i, j = random_cluster(80, 4, spread=0.07)
    n = len(r)
    rng = np.random.default_rng(2)
    unknown = rng.uniform(size=n) < 0.6
    u = np.flatnonzero(unknown)
    where = np.full(n, -1)
    where[u] = np.arange(len(u))
    area, P = rng.uniform(0.0, 1e-3, len(i)), 1.0 / r
    inner = unknown[i] & unknown[j]
    i_only, j_only = unknown[i] & ~unknown[j], unknown[j] & ~unknown[i]
    want = (np.bincount(where[i[i_only]], (area * P[j])[i_only], len(u))
            + np.bincount(where[j[j_only]], (area * P[i])[j_only], len(u)))
    a, b, w, known = pressure_faces(where, i, j, area, P, len(u))
    assert np.array_equal(a, where[i[inner]]) and np.array_equal(b, where[j[inner]])
    assert np.array_equal(w, area[inner]) and np.array_equal(known, want)
    assert np.count_nonzero(inner) > 10 and np.count_nonzero(i_only | j_only) > 10


def test_enclosed_pressures_by_cg_from_any_start_are_the_direct_solve_s(monkeypatch):
    """The enclosed cells' pressures (walls/cells.pressures) by conjugate gradients — as
    large foams solve them — from 1/R and from the last step's pressures (a warm start,
    here the answer disturbed by 1e-3), against the direct solve of small foams, to CG's
    tolerance."""
    import foamcli.walls.cells as wc
    p, r, i, j = random_cluster(80, 2, spread=0.07)
    _, geo = face_geometry(p, r, i, j)
    alive = np.ones(len(r), bool)
    direct = cells(r, alive, i, j, geo).pressure
    enclosed = direct != 1.0 / r
    assert np.count_nonzero(enclosed) >= 5
    monkeypatch.setattr(wc, "DIRECT_PRESSURES", 0)
    cold = cells(r, alive, i, j, geo).pressure
    near = direct * (1.0 + 1e-3 * np.random.default_rng(0).uniform(-1, 1, len(r)))
    warm = cells(r, alive, i, j, geo, pressure_start=near).pressure
    for got in (cold, warm):                # CG's tolerance, times the system's condition
        np.testing.assert_allclose(got, direct, rtol=100 * wc.PRESSURE_RTOL)
        assert np.array_equal(got[~enclosed], direct[~enclosed])


def test_the_cells_compiled_cg_solves_a_shifted_subsystem_as_scipy_does():
    """walls/cellcg.jacobi_cg on a graph Laplacian plus free areas (the volume Jacobian's
    form), shifted and restricted to some rows, against a direct solve of that
    subsystem, the same bits on one thread as on all; a zero right-hand side gives 0, an
    indefinite system and too few iterations say they did not converge."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla
    from foamcli.walls.cellcg import csr_diagonal, jacobi_cg
    from foamcli.walls.cellpass import symmetric_csr
    rng = np.random.default_rng(5)
    n, m = 300, 1200
    a, b = rng.integers(0, n, m), rng.integers(0, n, m)
    a, b = np.minimum(a, b)[a != b], np.maximum(a, b)[a != b]
    key = np.unique(a * n + b)
    a, b = key // n, key % n
    w = rng.uniform(0.1, 1.0, len(a))
    diag = np.bincount(a, w, n) + np.bincount(b, w, n) + rng.uniform(0.0, 0.05, n)
    indptr, indices, data = symmetric_csr(n, a, b, -w, diag)
    A = sp.csr_matrix((data, indices, indptr), shape=(n, n))
    assert np.array_equal(csr_diagonal(indptr, indices, data), A.diagonal())
    # int64 index arrays (a scipy matrix past 2**31 entries) are read as such, not viewed
    assert np.array_equal(csr_diagonal(indptr.astype(np.int64), indices.astype(np.int64), data),
                          A.diagonal())
    shift = rng.uniform(0.0, 0.1, n)
    active = rng.uniform(size=n) < 0.8
    rhs = rng.normal(size=n)
    x, iterations, converged = jacobi_cg(indptr, indices, data, shift, active, rhs,
                                         rng.normal(size=n), 1e-12, 10 * n)
    on = np.flatnonzero(active)
    sub = (A + sp.diags(shift)).tocsr()[on][:, on]
    want = spla.spsolve(sub.tocsc(), rhs[on])
    assert converged and 5 < iterations < 10 * n
    np.testing.assert_allclose(x[on], want, rtol=1e-8, atol=1e-10 * np.abs(want).max())
    assert np.all(x[~active] == 0.0)
    import numba
    threads = numba.get_num_threads()
    try:                                       # its product is parallel over rows: same bits
        numba.set_num_threads(1)
        one, _, _ = jacobi_cg(indptr, indices, data, shift, active, rhs, np.zeros(n), 1e-12, 10 * n)
    finally:
        numba.set_num_threads(threads)
    again, _, _ = jacobi_cg(indptr, indices, data, shift, active, rhs, np.zeros(n), 1e-12, 10 * n)
    assert np.array_equal(one, again)
    zero, its, ok = jacobi_cg(indptr, indices, data, shift, active, np.zeros(n), rhs, 1e-9, 100)
    assert ok and its == 0 and not zero.any()
    _, _, ok = jacobi_cg(indptr, indices, data, shift, active, rhs, np.zeros(n), 1e-12, 3)
    assert not ok
    _, _, ok = jacobi_cg(indptr, indices, -data, shift * 0, active, rhs, np.zeros(n), 1e-12, 10 * n)
    assert not ok                              # negative definite: no curvature to follow


@pytest.mark.parametrize("curved", [False, True], ids=["flat", "curved"])
@pytest.mark.parametrize("seed", range(2))
def test_cell_volumes_match_monte_carlo(seed, curved):
    """Every cell of a crowded cluster against a Monte Carlo estimate that knows only
    which bubble a point belongs to (tests/shapes.py), its walls flat or the cells' caps
    (free cells' Laplace caps, enclosed cells' from their pressures)."""
    p, r, i, j = random_cluster(12, seed)
    _, geo = face_geometry(p, r, i, j)
    result = cells(r, np.ones(len(r), bool), i, j, geo, curved=curved)
    got = result.volume
    caps = np.c_[i, j, result.caps] if curved else None
    want, se = monte_carlo_cells(p, r, 100_000, np.random.default_rng(seed + 7), caps)
    assert np.all(np.abs(got - want) <= 4.0 * se + 1e-12), np.c_[got, want, se]
    full = want > 0
    assert np.abs(got[full] / want[full] - 1.0).max() < 0.02
    assert got.min() < 0.6 * (4 / 3 * np.pi * r ** 3).max()      # the cells are really cut
    if curved:
        flat = cells(r, np.ones(len(r), bool), i, j, geo, curved=False).volume
        assert np.abs(got - flat).sum() > 0.005 * got.sum()      # and the lenses matter


def test_free_areas_match_sampled_spheres():
    """A point of sphere b is free where no other bubble's power there is below 0."""
    p, r, i, j = random_cluster(12, 3)
    _, geo = face_geometry(p, r, i, j)
    free = cells(r, np.ones(len(r), bool), i, j, geo).free_area / (4 * np.pi * r ** 2)
    rng = np.random.default_rng(4)
    for b in range(len(r)):
        u = rng.normal(size=(40_000, 3))
        x = p[b] + r[b] * u / np.linalg.norm(u, axis=1, keepdims=True)
        power = np.sum((x[:, None] - p[None]) ** 2, axis=2) - r[None] ** 2
        power[:, b] = np.inf
        assert free[b] == pytest.approx(np.mean(power.min(axis=1) >= 0.0), abs=0.012)
    assert free.min() < 0.5 and free.max() > 0.5


def test_volume_jacobian_matches_finite_differences():
    """∂V/∂w of the flat cells (walls/cells.py), symmetric, against central differences;
    the lenses' own change, left out of it, is a small part."""
    p, r, i, j = random_cluster(12, 5)
    alive = np.ones(len(r), bool)

    def volumes(radii, lens):
        _, geo = face_geometry(p, radii, i, j)
        return cells(radii, alive, i, j, geo, curved=lens)
    J = volumes(r, False).jacobian.toarray()
    w = r ** 2
    fd = np.zeros_like(J)
    for k in range(len(r)):
        e = np.zeros(len(r))
        e[k] = 1e-7 * w[k]
        fd[:, k] = (volumes(np.sqrt(w + e), False).volume - volumes(np.sqrt(w - e), False).volume) / (2 * e[k])
    assert np.abs(J - fd).max() <= 1e-6 * np.abs(J).max()
    np.testing.assert_array_equal(J, J.T)
    assert np.count_nonzero(J - np.diag(np.diag(J))) > 2 * len(r)   # neighbours couple


def test_a_nearly_enclosed_cell_follows_its_own_radius_as_the_jacobian_says():
    """A small cell nearly enclosed by larger ones (its sphere 2.2x its free radius, 0.7%
    of it free: the bench's 10,000-bubble foam's cell 9318 and the 38 bubbles around it,
    tests/references/nearly-enclosed-cell.npz) has its caps in the ramp between passing
    through the spheres' circle and through the face's own (cells.RIM_SHARE). Its curved
    volume's change with its own weight w = R² (fresh cells at R(1 ± ε)) is within 25% of
    the Jacobian's, which leaves the caps' own change out (1.15x here). With the ramp
    over 1% of a sphere free it was 4x: the volumes carried by the Jacobian drifted from
    the truth, and a settled foam took a Newton step of every radius in every step."""
    data = np.load(os.path.join(ROOT, "tests", "references", "nearly-enclosed-cell.npz"))
    p, R, r = data["p"], data["sphere_radii"], data["free_radii"]
    alive = np.ones(len(r), bool)

    def cells_at(radii):
        finder = ContactFinder(r, with_geometry=True)
        finder.springs(p, alive, radii)
        return finder.cells(radii, alive)
    base = cells_at(R)
    assert 0.002 < base.free_area[0] / (4 * np.pi * R[0] ** 2) < 0.02   # nearly enclosed
    assert R[0] > 2 * r[0]
    for eps in (1e-5, 1e-4):
        up, down = R.copy(), R.copy()
        up[0] *= 1 + eps
        down[0] *= 1 - eps
        exact = cells_at(up).volume[0] - cells_at(down).volume[0]
        predicted = (base.jacobian @ (up ** 2 - down ** 2))[0]
        assert 0.9 < exact / predicted < 1.25, (eps, exact / predicted)


# --- against Surface Evolver -------------------------------------------------------------
def settled(text, steps=1500):
    tr = simulate(scene(text), every=steps // 10)
    assert np.abs(tr.positions[-1] - tr.positions[-2]).max() < 1e-6 * R      # at rest
    return tr


def test_equal_double_and_triple_bubbles_are_surface_evolver_s():
    """The model's own geometry at the right radius: spheres and centre distances within
    0.5% of Evolver's (its films fitted with spheres)."""
    double = settled(f"""
        simulation: {{steps: 1500, gravity: false}}
        bubbles: [{{position: [0, 0, 0], radius: {R}}}, {{position: [{R}, 0, 0], radius: {R}}}]
    """)
    triple = settled(f"""
        simulation: {{steps: 1500, gravity: false}}
        bubbles: [{{position: [0, 0, 0], radius: {R}}}, {{position: [{R}, 0, 0], radius: {R}}},
                  {{position: [{R / 2}, {0.87 * R}, 0], radius: {R}}}]
    """)
    for tr, name in ((double, "double"), (triple, "triple")):
        ev = EVOLVER[name]
        p, radii = tr.positions[-1], tr.sphere_radii[-1] / R
        for sphere in ev["spheres"].values():
            np.testing.assert_allclose(radii, sphere["radius"], rtol=5e-3)
        for key, wall in ev["walls"].items():
            a, b = (int(x) - 1 for x in key.split("-"))
            assert np.linalg.norm(p[a] - p[b]) / R == pytest.approx(wall["centre_distance"], rel=5e-3)
    assert double.sphere_radii[-1, 0] / R == pytest.approx(1.0583, rel=1e-3)   # the figures
    assert triple.sphere_radii[-1, 0] / R == pytest.approx(1.1051, rel=1e-3)


def test_unequal_double_is_surface_evolver_s_with_films_at_120_degrees_as_drawn():
    """Free radii 1 : 0.6: the centre distance within 1% of Evolver's and the wall, curved
    as the renderer is handed it, meeting both spheres at 120° ± 2°."""
    tr = settled(f"""
        simulation: {{steps: 1500, gravity: false}}
        bubbles: [{{position: [0, 0, 0], radius: {R}}}, {{position: [{0.87 * R}, 0, 0], radius: {0.6 * R}}}]
    """)
    ev = EVOLVER["double-1-0.6"]
    p, radii = tr.positions[-1], tr.sphere_radii[-1]
    d = np.linalg.norm(p[1] - p[0])
    assert d / R == pytest.approx(ev["walls"]["1-2"]["centre_distance"], rel=0.01)
    np.testing.assert_allclose(radii / R, [ev["spheres"]["1"]["radius"], ev["spheres"]["2"]["radius"]], rtol=5e-3)
    finder = ContactFinder(radii, with_geometry=True)
    i, j, _ = finder.springs(p, tr.alive[-1], radii)
    caps = finder.wall_caps(radii, tr.alive[-1], i, j)
    _, _, infos = frame_walls(p, radii, np.zeros(2, bool), i, j, caps)
    drawn = abs(infos[0, 1])
    assert drawn == pytest.approx(curvature(radii[0], radii[1]))          # the full Laplace cap
    assert 1.0 / drawn / R == pytest.approx(ev["walls"]["1-2"]["radius"], rel=0.01)
    angles = film_angles(p[0], radii[0], p[1], radii[1], drawn)
    np.testing.assert_allclose(angles, 120.0, atol=2.0)
    flat = film_angles(p[0], radii[0], p[1], radii[1], 0.0)              # what a flat wall gives
    assert abs(flat[0] - 120.0) > 10.0


def test_a_small_bubble_on_a_large_one_keeps_its_full_laplace_cap():
    """Free radii 1 and 0.2: the wall bends by κ_L rho ≈ 0.8, more than an enclosed
    cell's cap may (MAX_BEND), and keeps its Laplace curvature, bulging into the large one."""
    p = np.array([[0.0, 0, 0], [0.98, 0, 0]])
    r = np.array([1.0, 0.2])
    i, j = np.array([0]), np.array([1])
    _, geo = face_geometry(p, r, i, j)
    got = cells(r, np.ones(2, bool), i, j, geo)
    rho2 = r[0] ** 2 - geo.h_i[0] ** 2
    from foamcli.walls.cells import MAX_BEND
    assert curvature(r[0], r[1]) * np.sqrt(rho2) > MAX_BEND + 0.05
    assert got.caps[0, 0] == pytest.approx(-curvature(r[0], r[1]), rel=1e-12)
    assert got.caps[0, 1] == pytest.approx(rho2, rel=1e-12)


def test_cube_show_centre_faces_are_surface_evolver_s():
    """The cube Bubble Show's centre holds its air and its faces (the distance from the
    centre to the middle of each face, on its cap) are within 3% of Evolver's, their
    walls' radii within 3% too. The enclosed centre's pressure comes from its edges
    (walls/cells.py, pressures): flat, its faces would sit 7% short."""
    tr = simulate(scene(f"""
        simulation: {{steps: 400}}
        formations: [{{kind: cube, radius: {R}, interval: 0.05}}]
    """), every=400)
    p, radii, alive = tr.positions[-1], tr.sphere_radii[-1], tr.alive[-1]
    finder = ContactFinder(radii, with_geometry=True)
    i, j, _ = finder.springs(p, alive, radii)
    c = len(p) - 1
    mine = (i == c) | (j == c)
    kappa, rim2 = finder.wall_caps(radii, alive, i, j)[mine].T
    other = np.where(i[mine] == c, j[mine], i[mine])
    assert len(other) == 6 and np.all(np.where(j[mine] == c, kappa, -kappa) < 0)   # bulging out
    d = np.linalg.norm(p[other] - p[c], axis=1)
    plane = (radii[c] ** 2 - radii[other] ** 2 + d ** 2) / (2 * d)     # the flat wall's distance
    wall_r = 1.0 / np.abs(kappa)
    middle = plane + wall_r - np.sqrt(wall_r ** 2 - rim2)              # + the cap's sagitta
    evolver = np.array(EVOLVER["cube-show"]["centre_face_distances"])
    np.testing.assert_allclose(middle / R, evolver, rtol=0.03)
    assert np.all(plane / R < 0.95 * evolver)                          # the caps made the difference
    np.testing.assert_allclose(wall_r / R, EVOLVER["cube-show"]["walls"]["1-2"]["radius"], rtol=0.03)
    volumes = ContactFinder(radii, with_geometry=True)
    volumes.springs(p, alive, radii)
    held = volumes.cells(radii, alive).volume / (4 / 3 * np.pi * tr.radii ** 3)
    np.testing.assert_allclose(held, 1.0, atol=0.01)


@pytest.mark.parametrize("text", [
    "foam: [{count: 10, radius: [0.03, 0.05], seed: 1}]",
    "foam: [{count: 30, radius: [0.025, 0.05], seed: 2}]",
    "foam: [{count: 50, radius: [0.025, 0.05], seed: 3}]",
    "formations: [{kind: hexagonal-prism, interval: 0.05}]",
    "formations: [{kind: dodecahedron, radius: 0.04, center_radius: 0.05, interval: 0.05}]",
    "formations: [{kind: tetrahedron, interval: 0.05}]",
], ids=["foam-10", "foam-30", "foam-50", "hexagonal-prism", "dodecahedron", "tetrahedron"])
def test_every_cell_holds_its_air(text):
    """Settled clusters up to 50 bubbles and Bubble Show formations: every cell within 1%
    of 4/3 π r³, its volume from a fresh finder (not the run's own cached faces)."""
    tr = simulate(scene("simulation: {steps: 600, gravity: false}\n" + text), every=600)
    p, radii, alive = tr.positions[-1], tr.sphere_radii[-1], tr.alive[-1]
    finder = ContactFinder(radii, with_geometry=True)
    finder.springs(p, alive, radii)
    held = finder.cells(radii, alive).volume / (4 / 3 * np.pi * tr.radii ** 3)
    np.testing.assert_allclose(held, 1.0, atol=0.01)
    assert np.abs(radii / tr.radii - 1).max() > 0.05            # the spheres grew to do it


# --- failing well ---------------------------------------------------------------------
def test_a_foam_too_crowded_for_its_air_stops_with_exit_4(tmp_path):
    """A tiny centre held between six large bubbles on a wire frame: no sphere up to 4x
    its free radius gives it its air."""
    path = tmp_path / "crowded.yaml"
    path.write_text("simulation: {steps: 100, gravity: false}\n"
                    "formations: [{kind: cube, radius: 0.05, center_radius: 0.001, interval: 0}]\n")
    res = foamsim("simulate", path, "-o", tmp_path / "t.npz")
    assert res.returncode == 4
    assert re.search(r"too crowded: no sphere radius up to 4x .* bubbles 6\b", res.stderr), res.stderr
    assert "Traceback" not in res.stderr and not (tmp_path / "t.npz").exists()


def test_a_volume_solve_that_does_not_converge_names_its_bubbles():
    """Cells that stay 5% off their air for 3 s of simulated time stop the run."""
    from foamcli.errors import SimulationError
    from foamcli.sim.model import State
    from foamcli.sim.volume import STALL_SECONDS, VolumeSolver
    from foamcli.walls.cells import Cells
    import scipy.sparse as sp
    r = np.array([0.05, 0.04, 0.03])
    solver = VolumeSolver(r)
    stuck = Cells(solver.v0 * np.array([1.0, 0.5, 1.0]), 4 * np.pi * r ** 2,
                  sp.diags(np.ones(3) * 1e-12).tocsr(), 1.0 / r, np.zeros((0, 2)))
    alive = np.ones(3, bool)
    with pytest.raises(SimulationError, match=r"did not converge.*bubbles 1$") as info:
        for k in range(10_000):
            state = State(np.zeros((3, 3)), np.zeros((3, 3)), alive, k * 0.01, k, r)
            solver.step(r, stuck, alive, 0.01, state)
    assert info.value.time == pytest.approx(STALL_SECONDS, abs=0.011)
