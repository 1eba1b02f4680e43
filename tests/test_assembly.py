"""The compiled spring terms of the implicit system (foamcli/sim/assembly.py) against the
model's formulas (5.4, 5.14-5.16) evaluated in numpy from forces.Springs."""
import numpy as np
import pytest

from foamcli import build_model
from foamcli.sim import assembly
from foamcli.sim.forces import Springs, anchor_forces, degrees, laplacian_weights
from foamcli.sim.model import initial_state
from foamcli.sim.solver import FoamSolver
from conftest import scene


def formula_system(solver, state):
    """(A dense, rhs, diag blocks) from the model's equations, in numpy, block by block:
    A_ij = -h² K_ij - h c_lap / sqrt(|O_i||O_j|) I,
    A_ii = (m_i + h (c_vis + c_lap [|O_i| > 0]) + h² k_frame) I + h² Σ_j K_ij."""
    model, prm = solver.model, solver.model.params
    h, n = prm.dt, model.n
    alive = model.alive_at(state.t)
    radii = solver.radii(state)
    i, j, w = solver.finder.springs(state.p, alive, radii)
    springs = Springs(state.p, radii, i, j, w)
    K = springs.stiffness_blocks(prm.stiffness, clamped=prm.jacobian == "clamped",
                                 stiffening=solver.finder.stiffening)
    deg = degrees(i, j, n)
    lap = laplacian_weights(i, j, deg)
    A = np.zeros((n, 3, n, 3))
    for s, (a, b) in enumerate(zip(i, j)):
        block = -h * h * K[s] - h * prm.c_lap * lap[s] * np.eye(3)
        A[a, :, b] = A[b, :, a] = block
        A[a, :, a] += h * h * K[s]
        A[b, :, b] += h * h * K[s]
    a_idx, a_pt, a_k = solver.active_anchors(alive, state.t, radii)
    k_frame = np.bincount(a_idx, weights=a_k, minlength=n)
    own = model.masses + h * (prm.c_vis + prm.c_lap * (deg > 0)) * alive + h * h * k_frame
    for b in range(n):
        A[b, :, b] += own[b] * np.eye(3)
    f = springs.forces(prm.stiffness, n) + anchor_forces(state.p, a_idx, a_pt, a_k, n)
    f = (f + model.masses[:, None] * prm.gravity) * alive[:, None]
    diag = np.stack([A[b, :, b] for b in range(n)])
    return A.reshape(3 * n, 3 * n), (model.masses[:, None] * state.v + h * f).ravel(), diag


CASES = {      # scene, steps before the system is built
    "foam, gravity, walls": ("foam: [{count: 120, radius: [0.02, 0.05], seed: 4}]", 3),
    "foam, exact jacobian (compressed springs)": ("""
        simulation: {jacobian: exact, dt: 0.002}
        foam: [{count: 80, radius: [0.03, 0.05], seed: 9}]""", 3),
    "bubble show entering (frame springs)": ("""
        formations: [{kind: cube, center: [0, 0, 0], radius: 0.05, start: 0.0, interval: 0.02}]""", 9),
    "coincident centres": ("""
        simulation: {gravity: false, contacts: overlap}
        bubbles: [{position: [0, 0, 0], radius: 0.05}, {position: [0, 0, 0], radius: 0.04},
                  {position: [0.06, 0, 0], radius: 0.05}]""", 0),
}


def stepped(text, steps=3):
    """A solver and its state after a few steps (springs of weight < 1 among them)."""
    model = build_model(scene(text))
    solver = FoamSolver(model)
    state = initial_state(model)
    for _ in range(steps):
        state = solver.step(state)
    return solver, state


@pytest.mark.parametrize("case", CASES)
def test_compiled_system_is_the_models_equations(case):
    solver, state = stepped(*CASES[case])
    A, rhs, diag = solver.build_system(state)
    A_ref, rhs_ref, diag_ref = formula_system(solver, state)
    assert solver.pairs[0].size > 0 and np.abs(A_ref).max() > 0
    if "exact" in case:                 # compressed springs: the transverse term is negative
        i, j = solver.pairs
        assert np.any(np.linalg.norm(state.p[j] - state.p[i], axis=1) < solver._rest(i, j, solver.radii(state)))
    if "walls" in case:                 # squeezed springs: their stiffening is in the blocks
        assert solver.finder.stiffening is not None and np.count_nonzero(solver.finder.stiffening)
    if "frame" in case:
        assert len(solver.active_anchors(solver.model.alive_at(state.t), state.t)[0]) > 0
    scale = np.abs(A_ref).max()
    np.testing.assert_allclose(A.toarray(), A_ref, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(diag, diag_ref, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(rhs, rhs_ref, rtol=0, atol=1e-12 * np.abs(rhs_ref).max())
    # the forces-only pass (the explicit integrator's) gives the same forces
    alive = solver.model.alive_at(state.t)
    _, f = solver.forces(state, alive)
    np.testing.assert_allclose(solver.model.masses[:, None] * state.v + solver.model.params.dt * f,
                               rhs.reshape(-1, 3), rtol=0, atol=1e-12 * np.abs(rhs).max())


def test_the_system_is_the_same_bits_however_the_work_is_split(monkeypatch):
    """Each spring and each row is computed on its own: any split over threads gives the
    very same matrix, diagonal and forces."""
    import numba
    solver, state = stepped("foam: [{count: 300, radius: [0.04, 0.06], seed: 3}]", steps=1)
    A1, b1, d1 = solver.build_system(state)
    A1, b1, d1 = A1.toarray(), b1.copy(), d1.copy()
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        monkeypatch.setattr(assembly, "parts", lambda: 1)
        A2, b2, d2 = solver.build_system(state)
        A2 = A2.toarray()
    finally:
        numba.set_num_threads(before)
    monkeypatch.setattr(assembly, "parts", lambda: 7)                 # uneven parts
    A3, b3, d3 = solver.build_system(state)
    assert A1.shape[0] == 900 and np.count_nonzero(A1) > 9 * 300
    for A, b, d in ((A2, b2, d2), (A3.toarray(), b3, d3)):
        np.testing.assert_array_equal(A1, A)
        np.testing.assert_array_equal(b1, b)
        np.testing.assert_array_equal(d1, d)


def test_the_default_solver_makes_no_bsr_matrix():
    """The scene default's CG reads the system's symmetric form alone (system.py): a step
    makes no BSR matrix, and the form made without one is the one made with it, to the
    bit, with the same right-hand side and diagonal."""
    from foamcli.sim import blockcg
    solver, state = stepped("foam: [{count: 300, radius: [0.04, 0.06], seed: 3}]", steps=2)
    assert solver.assembler._layout.matrix is None
    S, b1, d1 = solver.build_system(state, matrix=False)
    assert isinstance(S, blockcg.SymmetricBlocks) and solver.assembler.symmetric_of(S) is S
    coef = S.coef.copy()
    A, b2, d2 = solver.build_system(state)
    assert solver.assembler.symmetric_of(A) is S
    np.testing.assert_array_equal(S.coef, coef)
    np.testing.assert_array_equal(b1, b2)
    np.testing.assert_array_equal(d1, d2)
    x = np.random.default_rng(1).normal(size=A.shape[0])
    np.testing.assert_allclose(S @ x, A @ x, rtol=0, atol=1e-14 * np.abs(A @ x).max())


def test_layout_places_each_block_once_in_sorted_rows():
    rng = np.random.default_rng(2)
    n = 40
    keys = np.unique(rng.integers(0, n * n, 300))
    i, j = keys // n, keys % n
    keep = i < j
    i, j = i[keep], j[keep]
    indptr, indices, at_diag, at_ij, at_ji, spring = assembly.layout(n, i, j)
    assert len(indices) == n + 2 * len(i)
    rows = np.repeat(np.arange(n), np.diff(indptr))
    assert np.all(np.diff(rows * n + indices) > 0)                    # sorted, no duplicates
    assert np.array_equal(rows[at_diag], np.arange(n)) and np.array_equal(indices[at_diag], np.arange(n))
    assert np.array_equal(rows[at_ij], i) and np.array_equal(indices[at_ij], j)
    assert np.array_equal(rows[at_ji], j) and np.array_equal(indices[at_ji], i)
    assert np.array_equal(spring[at_ij], np.arange(len(i))) and np.all(spring[at_diag] == -1)
    with pytest.raises(ValueError, match="sorted"):
        assembly.layout(n, i[::-1], j[::-1])
