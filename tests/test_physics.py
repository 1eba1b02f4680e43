"""The model of model.md §3-4: known answers and invariants."""
import numpy as np
import pytest
import scipy.sparse.linalg as spla

from foamcli import build_model, simulate
from foamcli.sim.forces import Springs, damping_forces, degrees, rest_length
from foamcli.sim.solver import FoamSolver
from foamcli.sim.model import initial_state
from foamcli.sim.linear import ConjugateGradients
from conftest import scene


@pytest.mark.parametrize("volume", ["preserve", "free-radius"])
def test_two_bubbles_settle_at_plateau_distance(volume):
    """Plateau's rest length with the sphere radii: the thesis's free radii, or the radii
    that keep each bubble's air (larger: each cell loses a cap to the other)."""
    r1, r2 = 0.05, 0.03
    tr = simulate(scene(f"""
        simulation: {{steps: 500, gravity: false, volume: {volume}}}
        bubbles:
          - {{position: [0, 0, 0], radius: {r1}}}
          - {{position: [0.07, 0.01, 0], radius: {r2}}}
    """))
    d = np.linalg.norm(tr.positions[-1, 1] - tr.positions[-1, 0])
    R1, R2 = tr.sphere_radii[-1]
    expected = np.sqrt(R1 ** 2 + R2 ** 2 - R1 * R2)
    assert abs(d - expected) / expected < 1e-4
    if volume == "free-radius":
        assert (R1, R2) == (r1, r2)
    else:
        assert R1 > 1.01 * r1 and R2 > 1.05 * r2


@pytest.mark.parametrize("volume", ["preserve", "free-radius"])
@pytest.mark.parametrize("rule", ["walls", "overlap"])
def test_three_equal_bubbles_end_as_equilateral_triangle(rule, volume):
    r = 0.05
    tr = simulate(scene(f"""
        simulation: {{steps: 600, gravity: false, contacts: {rule}, volume: {volume}}}
        bubbles:
          - {{position: [0, 0, 0], radius: {r}}}
          - {{position: [0.065, 0, 0], radius: {r}}}
          - {{position: [0.03, 0.06, 0.01], radius: {r}}}
    """))
    p = tr.positions[-1]
    sides = [np.linalg.norm(p[a] - p[b]) for a, b in ((0, 1), (1, 2), (0, 2))]
    R = tr.sphere_radii[-1]
    # a cell within volume.VOLUME_RTOL of its air takes no Newton step: radii to ~3e-5
    np.testing.assert_allclose(R, R[0], rtol=1e-4)
    np.testing.assert_allclose(sides, R[0], rtol=2e-4)
    # the equal triple bubble of Surface Evolver: spheres of 1.1051 free radii (issue 17)
    assert R[0] == pytest.approx(r if volume == "free-radius" else 1.1051 * r, rel=5e-4)


def random_cluster(n, seed, squeeze=1.0):
    rng = np.random.default_rng(seed)
    radii = rng.uniform(0.04, 0.06, n)
    p = rng.uniform(-0.08, 0.08, (n, 3)) * squeeze
    v = rng.normal(0, 0.05, (n, 3))
    return p, v, radii


def all_pairs(p, radii):
    n = len(p)
    i, j = np.triu_indices(n, 1)
    keep = np.linalg.norm(p[j] - p[i], axis=1) < radii[i] + radii[j]
    return i[keep], j[keep]


def test_spring_jacobian_matches_finite_differences():
    p, _, radii = random_cluster(6, 1)
    i, j = all_pairs(p, radii)
    k_s, n, eps = 40.0, len(p), 1e-6
    w = np.random.default_rng(2).uniform(0.1, 1.0, len(i))     # fading springs (face_weights)
    K = Springs(p, radii, i, j, w).stiffness_blocks(k_s, clamped=False)
    J = np.zeros((3 * n, 3 * n))
    for a, (ii, jj) in enumerate(zip(i, j)):
        for r_, c_ in ((ii, jj), (jj, ii)):
            J[3 * r_:3 * r_ + 3, 3 * c_:3 * c_ + 3] += K[a]
            J[3 * r_:3 * r_ + 3, 3 * r_:3 * r_ + 3] -= K[a]
    fd = np.zeros_like(J)
    for c in range(3 * n):
        dp = np.zeros(3 * n)
        dp[c] = eps
        fp = Springs(p + dp.reshape(n, 3), radii, i, j, w).forces(k_s, n).ravel()
        fm = Springs(p - dp.reshape(n, 3), radii, i, j, w).forces(k_s, n).ravel()
        fd[:, c] = (fp - fm) / (2 * eps)
    assert np.max(np.abs(J - fd)) <= 1e-6 * np.max(np.abs(J))


def test_damping_jacobian_matches_finite_differences():
    p, v, radii = random_cluster(6, 2)
    i, j = all_pairs(p, radii)
    n = len(p)
    deg = degrees(i, j, n)
    alive = np.ones(n, bool)
    c_vis, c_lap = 0.02, 0.05
    # analytic (5.15): ∂f_i/∂v_i = -(c_vis + c_lap) I, ∂f_i/∂v_j = c_lap / sqrt(|O_i||O_j|) I
    J = np.zeros((3 * n, 3 * n))
    for b in range(n):
        J[3 * b:3 * b + 3, 3 * b:3 * b + 3] = -(c_vis + c_lap * (deg[b] > 0)) * np.eye(3)
    for ii, jj in zip(i, j):
        w = c_lap / np.sqrt(deg[ii] * deg[jj]) * np.eye(3)
        J[3 * ii:3 * ii + 3, 3 * jj:3 * jj + 3] = w
        J[3 * jj:3 * jj + 3, 3 * ii:3 * ii + 3] = w
    fd = np.zeros_like(J)
    for c in range(3 * n):
        dv = np.zeros(3 * n)
        dv[c] = 1e-6
        fp = damping_forces(v + dv.reshape(n, 3), i, j, deg, c_vis, c_lap, alive).ravel()
        fm = damping_forces(v - dv.reshape(n, 3), i, j, deg, c_vis, c_lap, alive).ravel()
        fd[:, c] = (fp - fm) / 2e-6
    assert np.max(np.abs(J - fd)) <= 1e-6 * np.max(np.abs(J))


def system_of(p, v, radii, clamped, h=0.01, k_s=40.0):
    """The implicit system a FoamSolver builds for this configuration: (A, rhs, diag)."""
    sc = scene(f"""
        simulation: {{dt: {h}, stiffness: {k_s}, contacts: overlap, gravity: false,
                      jacobian: {'clamped' if clamped else 'exact'}, solver: {{rtol: 1.0e-12}}}}
        bubbles: [{", ".join(f"{{position: [0, 0, 0], radius: {r}}}" for r in radii)}]
    """)
    model = build_model(sc)
    model.p0[:] = p
    model.v0[:] = v
    A, b, diag = FoamSolver(model).build_system(initial_state(model))
    return A, b, diag, model


def test_system_matrix_symmetric_and_clamped_positive_definite():
    for seed in range(30):
        p, v, radii = random_cluster(8, seed, squeeze=0.5)     # crowded: compressed springs
        A, _, _, _ = system_of(p, v, radii, clamped=True, h=0.05, k_s=400.0)
        D = A.toarray()
        assert np.allclose(D, D.T, atol=1e-14 * np.abs(D).max())
        assert np.linalg.eigvalsh(D).min() > 0


def test_exact_jacobian_can_lose_definiteness_when_compressed():
    """The reason for the clamp: some crowded configuration gives an indefinite matrix."""
    lowest = []
    for seed in range(30):
        p, v, radii = random_cluster(8, seed, squeeze=0.3)
        A, _, _, _ = system_of(p, v, radii, clamped=False, h=0.05, k_s=400.0)
        lowest.append(np.linalg.eigvalsh(A.toarray()).min())
    assert min(lowest) < 0


def test_cg_step_equals_dense_direct_solve():
    p, v, radii = random_cluster(10, 5)
    A, b, diag, _ = system_of(p, v, radii, clamped=True)
    x_cg, info = ConjugateGradients(1e-12, 2000, "jacobi").solve(A, b, np.zeros_like(b), diag)
    x_dense = np.linalg.solve(A.toarray(), b)
    assert info.converged
    assert np.max(np.abs(x_cg - x_dense)) <= 1e-8 * np.max(np.abs(x_dense))


@pytest.mark.parametrize("precond", ["none", "jacobi", "block-jacobi"])
def test_preconditioners_agree(precond):
    p, v, radii = random_cluster(10, 6)
    A, b, diag, _ = system_of(p, v, radii, clamped=True)
    x, info = ConjugateGradients(1e-12, 2000, precond).solve(A, b, np.zeros_like(b), diag)
    assert info.converged and info.iterations > 0
    np.testing.assert_allclose(x, spla.spsolve(A.tocsc(), b), rtol=0, atol=1e-9)


def test_spring_forces_sum_to_zero():
    p, _, radii = random_cluster(12, 7)
    i, j = all_pairs(p, radii)
    f = Springs(p, radii, i, j).forces(40.0, len(p))
    assert np.abs(f).max() > 1e-3          # there are forces...
    assert np.abs(f.sum(axis=0)).max() < 1e-12 * np.abs(f).max() * len(p)   # ...which cancel


@pytest.mark.parametrize("integrator", ["backward-euler", "symplectic-euler"])
def test_momentum_constant_without_damping_and_gravity(integrator):
    sc = scene(f"""
        simulation:
          steps: 200
          dt: 0.002
          gravity: false
          integrator: {integrator}
          damping: {{viscous: 0, laplacian: 0}}
          solver: {{rtol: 1.0e-12}}
        bubbles:
          - {{position: [0, 0, 0], radius: 0.05, velocity: [0.1, 0, 0]}}
          - {{position: [0.08, 0.01, 0], radius: 0.04, velocity: [-0.05, 0.02, 0]}}
          - {{position: [0.03, 0.07, 0], radius: 0.045}}
    """)
    tr = simulate(sc)
    mom = np.einsum("n,fnd->fd", tr.masses, tr.velocities)
    assert np.abs(tr.velocities[-1] - tr.velocities[0]).max() > 1e-3    # they did interact
    np.testing.assert_allclose(mom, np.broadcast_to(mom[0], mom.shape), rtol=0,
                               atol=1e-9 * np.abs(mom[0]).max())


def test_energy_does_not_grow_with_damping():
    sc = scene("""
        simulation: {steps: 300, gravity: false, solver: {rtol: 1.0e-10}}
        bubbles:
          - {position: [0, 0, 0], radius: 0.05, velocity: [0.2, 0, 0]}
          - {position: [0.06, 0, 0], radius: 0.05}
          - {position: [0.03, 0.05, 0], radius: 0.05, velocity: [0, -0.1, 0.1]}
    """)
    model = build_model(sc)
    solver = FoamSolver(model)
    state = initial_state(model)
    energies = [solver.energy(state)]
    for _ in range(300):
        state = solver.step(state)
        energies.append(solver.energy(state))
    e = np.array(energies)
    assert e[-1] < 0.5 * e[0]
    assert np.all(np.diff(e) <= 1e-12 * e[0])


def test_spawn_times_freeze_bubbles_until_they_enter():
    sc = scene("""
        simulation: {steps: 100, dt: 0.01}
        bubbles:
          - {position: [0, 0, 0], radius: 0.05}
          - {position: [0, 0, 1], radius: 0.05, spawn: 0.5}
    """)
    tr = simulate(sc)
    alive = tr.alive[:, 1]
    assert not alive[tr.t < 0.5 - 1e-9].any() and alive[tr.t >= 0.5 - 1e-9].all()
    before = tr.t <= 0.5 + 1e-9
    np.testing.assert_array_equal(tr.positions[before, 1], np.broadcast_to([0, 0, 1], (before.sum(), 3)))
    assert tr.positions[-1, 1, 1] < -0.1        # then it falls under gravity
    # the first bubble falls from the start
    assert tr.positions[10, 0, 1] < 0


def test_coincident_centres_are_pushed_apart_without_nan():
    tr = simulate(scene("""
        simulation: {steps: 200, gravity: false}
        bubbles:
          - {position: [0, 0, 0], radius: 0.05}
          - {position: [0, 0, 0], radius: 0.05}
    """))
    assert np.all(np.isfinite(tr.positions))
    d = np.linalg.norm(tr.positions[-1, 1] - tr.positions[-1, 0])
    R = tr.sphere_radii[-1]
    assert abs(d - rest_length(R[0], R[1])) < 1e-3 * 0.05
    assert R[0] == pytest.approx(1.0583 * 0.05, rel=2e-3)     # and a double bubble it is


@pytest.mark.parametrize("parallel", [False, True], ids=["serial", "parallel"])
def test_compiled_products_equal_the_matrix(monkeypatch, parallel):
    """The implicit system's symmetric form (sim/blockcg.py, the compiled CG's), serial and
    shared out among threads, is its BSR matrix: the same product as scipy's, on a system
    with springs and on one with a bubble of no springs; and its product leaves its
    scratch as it found it (a second product is the first)."""
    from foamcli.sim import blockcg
    monkeypatch.setattr(blockcg, "PARALLEL_MIN_BUBBLES", 1 if parallel else 10 ** 9)
    monkeypatch.setattr(blockcg, "threads", lambda: 3)
    model = build_model(scene("foam: [{count: 300, radius: [0.04, 0.06], seed: 3}]"))
    solver = FoamSolver(model)
    A, b, diag = solver.build_system(initial_state(model))
    sym = solver.assembler.symmetric_of(A)
    assert sym is not None and sym.shape == A.shape and len(sym.i) > 300
    x = np.random.default_rng(0).normal(size=A.shape[0])
    want = A @ x
    got = blockcg.product(sym, x)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-14 * np.abs(want).max())
    assert np.array_equal(blockcg.product(sym, x), got)
    np.testing.assert_allclose(sym.diag, diag, rtol=0, atol=0)
    lone = blockcg.SymmetricBlocks(sym.i, sym.j, sym.coef,
                                   np.concatenate([sym.diag, 2.0 * np.eye(3)[None]]))
    y = np.concatenate([x, [1.0, 2.0, 3.0]])
    np.testing.assert_allclose(blockcg.product(lone, y), np.concatenate([want, [2.0, 4.0, 6.0]]),
                               rtol=0, atol=1e-14 * np.abs(want).max())
    assert solver.assembler.symmetric_of(A.copy()) is None      # another matrix: no form


@pytest.mark.parametrize("parallel", [False, True], ids=["serial", "parallel"])
def test_compiled_cg_takes_the_steps_of_plain_cg(monkeypatch, parallel):
    """The compiled Jacobi CG (sim/blockcg.py, the scene default's) against the same
    iterations in numpy (linear._conjugate_gradients over _Vectors, scipy's products of
    the BSR matrix): the same number of iterations (or one apart: the sums' order
    differs) to the same answer, the residual it reports the true one, and a system that
    is not positive definite unconverged."""
    from foamcli.sim import blockcg, linear
    monkeypatch.setattr(blockcg, "PARALLEL_MIN_BUBBLES", 1 if parallel else 10 ** 9)
    monkeypatch.setattr(blockcg, "threads", lambda: 3)
    model = build_model(scene("foam: [{count: 300, radius: [0.04, 0.06], seed: 3}]"))
    solver = FoamSolver(model)
    A, b, diag = solver.build_system(initial_state(model))
    sym = solver.assembler.symmetric_of(A)
    x0 = np.zeros_like(b)
    vectors = linear._Vectors(lambda v: A @ v, linear._jacobi(diag), b, x0, None)
    its, _, ok = linear._conjugate_gradients(vectors, float(np.linalg.norm(b)), 1e-10, 500)
    compiled, info = ConjugateGradients(1e-10, 500, "jacobi").solve(A, b, x0, diag, symmetric=sym)
    assert ok and info.converged and its > 20
    assert abs(info.iterations - its) <= 1
    np.testing.assert_allclose(compiled, vectors.x, rtol=0, atol=1e-9 * np.abs(vectors.x).max())
    true = np.linalg.norm(b - A @ compiled) / np.linalg.norm(b)
    assert true <= 1e-10 * 1.01 and info.residual == pytest.approx(true, rel=1e-2)
    negative = blockcg.SymmetricBlocks(sym.i, sym.j, -sym.coef, -sym.diag)
    _, bad = ConjugateGradients(1e-10, 500, "jacobi").solve(-A, b, x0, -diag, symmetric=negative)
    assert not bad.converged


def test_cg_start_from_past_solutions():
    """PastSolutions: the start is never further from the answer (in A's norm) than the
    base, and a change that lies in the span of the past ones is found at once."""
    from foamcli.sim.linear import PastSolutions
    model = build_model(scene("foam: [{count: 300, radius: [0.04, 0.06], seed: 3}]"))
    A, b, diag = FoamSolver(model).build_system(initial_state(model))
    answer = spla.spsolve(A.tocsc(), b)
    rng = np.random.default_rng(4)
    base = answer + rng.normal(0, 1e-3, len(b))

    def a_norm(e):
        return float(np.sqrt(e @ (A @ e)))
    for _ in range(5):                                   # any past: no worse than the base
        past = PastSolutions()
        for _ in range(2):
            past.record(rng.normal(0, 1e-3, len(b)))
        x0, r0 = past.start(lambda v: A @ v, b, base)
        assert a_norm(x0 - answer) <= a_norm(base - answer) * (1 + 1e-12)
        np.testing.assert_allclose(r0, b - A @ x0, rtol=0, atol=1e-12 * np.abs(b).max())
    past = PastSolutions()                                # the change is in the span
    past.record(2.0 * (answer - base) + rng.normal(0, 1e-3, len(b)))
    past.record(answer - base)
    x0, _ = past.start(lambda v: A @ v, b, base)
    assert a_norm(x0 - answer) < 1e-8 * a_norm(base - answer)
    x, info = ConjugateGradients(1e-6, 500, "jacobi").solve(A, b, base, diag, past)
    assert info.converged and info.iterations <= 1
