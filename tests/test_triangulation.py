"""The regular triangulation kept across steps (walls/triangulation.py) and the finder's
incremental decisions built on it: both must equal what a fresh computation gives."""
import numpy as np
import pytest

from foamcli import build_model
from foamcli.sim.contacts import ContactFinder
from foamcli.sim.solver import FoamSolver
from foamcli.sim.model import initial_state
from foamcli.sim.springs import SpringSet
from foamcli.walls.faces import face_weights
from foamcli.walls.triangulation import RegularTriangulation
from conftest import scene


def ring_set(tri):
    e0, e1, third = tri.rings()
    return set(zip(e0.tolist(), e1.tolist(), third.tolist()))


@pytest.fixture(scope="module")
def settling_foam():
    """Positions of a 400-bubble foam over steps 40-100 of settling (it still rearranges)."""
    model = build_model(scene("""
        simulation: {gravity: false, stiffness: 50}
        foam: [{count: 400, radius: [0.04, 0.06], seed: 2}]
    """))
    state, solver = initial_state(model), FoamSolver(model)
    frames = []
    for step in range(100):
        state = solver.step(state)
        if step >= 40:
            frames.append(state.p.copy())
    return model.radii, frames


def test_flipped_triangulation_is_the_one_qhull_builds(settling_foam):
    """Step by step, the triangulation repaired by flips has the same edges and rings as
    one built from scratch with the same ghosts, and it was repaired (flips), not just
    built again. (Ghosts elsewhere may change triangles whose power vertex lies outside
    the spheres, which bound no face.)"""
    r, frames = settling_foam
    points = np.arange(len(r))
    kept = RegularTriangulation(r)
    for p in frames:
        assert kept.update(p, points)
        fresh = RegularTriangulation(r)
        assert fresh.build(p, points, ghosts=kept.ghosts)
        assert ring_set(kept) == ring_set(fresh)
    assert kept.flips > 20
    assert kept.builds < len(frames) // 4, kept.why


def test_a_bubble_without_a_power_cell_is_tracked():
    """A small bubble deep between large ones has no cell (no vertex of the triangulation);
    moved out from between them it gets one, and the kept triangulation notices."""
    rng = np.random.default_rng(1)
    p = rng.uniform(-0.2, 0.2, (200, 3))
    r = np.full(200, 0.05)
    p[0], r[0] = (p[1] + p[2]) / 2, 0.005                 # between two others, tiny
    points = np.arange(200)
    tri = RegularTriangulation(r)
    tri.build(p, points)
    assert 0 in tri.redundant
    for step in range(1, 30):
        p[0] = (p[1] + p[2]) / 2 + step * 0.004 * np.array([1.0, 0.5, 0.2])
        assert tri.update(p, points)
        fresh = RegularTriangulation(r)
        assert fresh.build(p, points, ghosts=tri.ghosts)
        assert ring_set(tri) == ring_set(fresh)
        assert (0 in tri.redundant) == (0 in fresh.redundant)
    assert 0 not in tri.redundant


def test_incremental_face_weights_equal_fresh_ones(settling_foam):
    """The finder decides again only pairs whose bubbles or ring moved: with a tenth of the
    bubbles moved each step (far beyond the reuse distance) and the rest exactly still,
    every kept weight must be the one a fresh computation gives."""
    r, frames = settling_foam
    p = frames[-1].copy()
    alive = np.ones(len(r), bool)
    finder = ContactFinder(r)
    rng = np.random.default_rng(7)
    for _ in range(25):
        moved = rng.choice(len(r), len(r) // 10, replace=False)
        p[moved] += rng.normal(0.0, 0.004, (len(moved), 3))
        finder.springs(p, alive)
        i, j = finder.neighbours.overlapping(p, alive)
        fresh = face_weights(p, r, i, j)
        np.testing.assert_allclose(finder._weights, fresh, rtol=0, atol=1e-12)
    assert finder._triangulation.flips > 0
    assert finder.visibility_evaluations == 25


def test_springs_with_carried_near_scan_equal_fresh_ones(settling_foam):
    """When only weights change, the spring set keeps its scan for squeezed pairs
    (SpringSet.with_faces): what it hands out must equal a freshly built set's."""
    r, frames = settling_foam
    p = frames[-1].copy()
    alive = np.ones(len(r), bool)
    finder = ContactFinder(r)
    finder.springs(p, alive)
    rng = np.random.default_rng(3)
    carried = 0
    for _ in range(20):
        # a few bubbles moved past the reuse distance, too little to change which overlap
        moved = rng.choice(len(r), 8, replace=False)
        p[moved] += rng.normal(0.0, 2e-3 * r.min(), (8, 3))
        before = (finder._springs_of, finder._vis_pairs)
        i, j, w = finder.springs(p, alive)
        kept = finder._springs_of
        if before[0] is not None and kept is not before[0] and finder._vis_pairs is before[1]:
            carried += 1
        fresh = SpringSet(r, kept.i, kept.j, finder._weights).at(p)
        for got, want in zip((i, j, w), fresh):
            np.testing.assert_array_equal(got, want)
    assert carried > 5


def test_walls_decided_in_parts_equal_one_pass(settling_foam, monkeypatch):
    """From VISIBILITY_PARALLEL_MIN walls on, the finder decides them in one part per core
    (walls/faces.face_weights_in_parts): every weight must be the one a single pass gives
    (to rounding: a batch is padded to its own widest face, so sums run another way)."""
    from foamcli import parallel
    from foamcli.walls import faces
    r, frames = settling_foam
    p = frames[-1]
    alive = np.ones(len(r), bool)
    monkeypatch.setattr(parallel, "threads", lambda: 3)          # uneven parts, any machine
    monkeypatch.setattr(faces, "VISIBILITY_PARALLEL_MIN", 10)
    finder = ContactFinder(r)
    finder.springs(p, alive)
    i, j = finder.neighbours.overlapping(p, alive)
    assert len(i) > 1000
    np.testing.assert_allclose(finder._weights, face_weights(p, r, i, j), rtol=0, atol=1e-12)


def test_a_foam_moved_as_a_whole_decides_no_wall_again(settling_foam):
    """Reuse is judged in the foam's own frame: translated by metres and turned by a large
    angle, a foam gives the same springs and weights and decides no wall again."""
    r, frames = settling_foam
    p = frames[-1]
    alive = np.ones(len(r), bool)
    finder = ContactFinder(r)
    i0, j0, w0 = finder.springs(p, alive)
    decided = finder.visibility_evaluations
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    for k, angle in enumerate(np.linspace(0.3, 2.5, 6)):
        # Rodrigues' rotation about axis, then a shift of several metres
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        rotation = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
        moved = p @ rotation.T + np.array([3.0, -7.5, 1.25]) * (k + 1)
        i, j, w = finder.springs(moved, alive)
        np.testing.assert_array_equal(i, i0)
        np.testing.assert_array_equal(j, j0)
        np.testing.assert_allclose(w, w0, rtol=0, atol=1e-12)
        np.testing.assert_allclose(finder.frame[0], rotation, atol=1e-9)
    assert finder.visibility_evaluations == decided
    assert finder.neighbours.list_builds == 1 and finder.neighbours.relists == 0
    # and a deformation is still seen: one bubble moved within the foam is decided again
    bent = moved.copy()
    bent[0] += 0.01 * r.min()
    finder.springs(bent, alive)
    assert finder.visibility_evaluations == decided + 1
