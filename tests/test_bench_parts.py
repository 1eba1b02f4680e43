"""The bench's parts, each against something it must equal or produce."""
import numpy as np
from foamcli.bench.thesis_method import all_pairs_overlapping, thesis_step
from foamcli.scene.loader import load_scene_text
from foamcli.sim.model import build_model, initial_state
from foamcli.sim.solver import FoamSolver

OVERLAP_FOAM = """
name: a moving foam under the thesis's contact rule
simulation: {{contacts: overlap, volume: free-radius, jacobian: {jacobian},
              solver: {{method: direct}}, dt: 0.01}}
foam: [{{count: 60, radius: [0.03, 0.05], seed: 3}}]
"""


def test_the_thesis_method_takes_foamsims_step():
    """Dense assembly + dense Cholesky against FoamSolver (sparse, direct) on the same
    model and the same contacts (the overlap rule: every overlapping pair, weight 1):
    the same velocities to rounding, over steps in which the foam moves and its
    contacts change. (With the exact Jacobian the matrix of a crowded foam is indefinite
    and a Cholesky fails, as the thesis's would: model.md §4.)"""
    model = build_model(load_scene_text(OVERLAP_FOAM.format(jacobian="clamped")).data)
    solver = FoamSolver(model)
    ours = theirs = initial_state(model)
    changed = 0
    for _ in range(8):
        before = len(all_pairs_overlapping(ours.p, model.radii, ours.alive)[0])
        ours, theirs = solver.step(ours), thesis_step(model, ours)
        scale = np.abs(ours.v).max()
        assert scale > 1e-3                                  # it moves
        assert np.abs(theirs.v - ours.v).max() < 1e-9 * scale
        assert np.abs(theirs.p - ours.p).max() < 1e-12
        changed += before != len(all_pairs_overlapping(ours.p, model.radii, ours.alive)[0])
        theirs = ours                                        # both step on from the same state
    assert changed                                           # the contact set changed on the way


def test_all_pairs_are_the_overlapping_ones():
    rng = np.random.default_rng(1)
    p, radii = rng.uniform(0, 1, (300, 3)), rng.uniform(0.02, 0.1, 300)
    alive = rng.uniform(size=300) < 0.9
    i, j = all_pairs_overlapping(p, radii, alive)
    brute = {(a, b) for a in range(300) for b in range(a + 1, 300)
             if alive[a] and alive[b] and np.linalg.norm(p[a] - p[b]) < radii[a] + radii[b]}
    assert set(zip(i.tolist(), j.tolist())) == brute and len(brute) > 100


# -- stability verdicts: one case that produces each --------------------------------

def _verdict(count=8, crowd=0.6, ratio=1.0, k_s=40.0, h=0.01, steps=100, v0=None, **variant):
    from foamcli.bench import stability as st
    from foamcli.scene.schema import defaults
    pos, radii = st.cluster(count, crowd, ratio)
    damping = defaults()["simulation"]["damping"]
    model = st.make_model(pos, radii, k_s, h, steps, damping=damping, **variant)
    if v0 is not None:
        model.v0[:] = v0
    refs = {rule: st.reference(pos, radii, k_s, h, steps, rule, damping) for rule in ("walls", "overlap")}
    return st.judge(st.run_case(model, steps), refs[variant.get("contacts", "walls")])


def test_a_crowded_cluster_under_backward_euler_is_stable():
    assert _verdict() == ("stable", "")


def test_symplectic_euler_past_its_limit_blows_apart():
    m = float(__import__("foamcli.sim.model", fromlist=["default_mass"]).default_mass(0.05))
    verdict, why = _verdict(k_s=100 * m / 0.01 ** 2, integrator="symplectic-euler")
    assert verdict == "blew apart" and "diverged" in why


def test_symplectic_euler_at_its_edge_tears_the_cluster_where_the_reference_holds():
    verdict, why = _verdict(integrator="symplectic-euler")       # k h²/m = 6, h·omega ~ 2.5
    assert verdict == "blew apart"
    assert "piece" in why or "speed the start" in why


def test_the_exact_jacobian_of_a_crowded_cluster_fails_the_solver():
    verdict, why = _verdict(jacobian="exact")
    assert verdict == "solver failed" and "CG" in why


def test_backward_euler_damps_out_a_cluster_from_one_point_that_a_finer_step_keeps_moving():
    verdict, why = _verdict(crowd=0.0)
    assert verdict == "over-damped" and "e-folds" in why


def test_a_non_finite_start_is_nan():
    """(The implicit solve reports such a start as a failed solve, with reason: CG cannot
    converge on an infinite right-hand side. The explicit step has no solve to fail.)"""
    verdict, why = _verdict(v0=np.array([np.inf, 0.0, 0.0]), steps=3, integrator="symplectic-euler")
    assert verdict == "NaN" and "NaN or infinite" in why


def test_pieces_count_the_components_of_overlapping_spheres():
    from foamcli.bench.stability import pieces
    radii = np.full(5, 0.05)
    p = np.array([[0, 0, 0], [0.09, 0, 0], [0.18, 0, 0], [1, 0, 0], [5, 5, 5]], float)
    assert pieces(p, radii) == 3
    assert pieces(p * 1.2, radii) == 5          # 0.108 apart: no longer overlapping


def test_the_bench_warms_every_kernel_before_it_times_a_row():
    """bench.timing.warm_kernels, run before the rows: in a fresh interpreter it leaves the
    large foams' parallel CG compiled or loaded (else the first large row's moving phase
    paid its compiling, and its peak memory LLVM's)."""
    import os
    import subprocess
    import sys
    probe = ("from foamcli.sim import blockcg\n"
             "assert not blockcg._cg_parallel.signatures\n"
             "from foamcli.bench.timing import warm_kernels\n"
             "warm_kernels()\n"
             "assert blockcg._cg_parallel.signatures and blockcg._cg_serial.signatures\n"
             "import numba; print(numba.threading_layer())")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[-1] == "omp"


def test_a_bubble_alone_is_left_out_of_the_foam_s_calm():
    """The bench's calm is judged inside the foam (bench/timing.py): a bubble touching
    none (fallen away: here placed a metre below, and larger than the foam's, so that it
    falls faster than the foam) falls on its own at its own speed for ever, and a foam
    with one was never judged settled. It is left out and counted."""
    from foamcli.bench.timing import SETTLED_FOR, Stepper
    model = build_model(load_scene_text("""
        foam: [{count: 30, radius: [0.02, 0.05], seed: 11}]
        bubbles: [{position: [0, -1, 0], radius: 0.06}]
    """, "lone"))
    lone = 0                                       # the scene's bubbles come before its foams'
    assert model.radii[lone] == 0.06 and model.n == 31
    stepper = Stepper(model)
    y0 = stepper.state.p[lone, 1]
    for _ in range(2000):
        stepper.step()
        if stepper.calm >= SETTLED_FOR:
            break
    assert stepper.calm >= SETTLED_FOR and stepper.alone == 1
    i, j = stepper.solver.pairs
    assert lone not in set(i.tolist()) | set(j.tolist())               # it touches none
    assert stepper.state.p[lone, 1] - y0 < -0.05                        # and it fell on
