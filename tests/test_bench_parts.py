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
