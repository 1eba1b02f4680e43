"""The finder's incremental decisions and its compiled face kernel (walls/kernels.py):
both must equal what a fresh numpy computation gives (walls/faces.py)."""
import numpy as np
import pytest

from foamcli import build_model
from foamcli.sim.contacts import PATCH_SHARE, REUSE_DISTANCE, ContactFinder
from foamcli.sim.solver import FoamSolver
from foamcli.sim.model import initial_state
from foamcli.sim.springs import SpringSet
from foamcli.walls.cellpass import moved_volume
from foamcli.walls.cells import cells
from foamcli.walls.faces import face_geometry, face_weights
from conftest import scene


@pytest.fixture(scope="module")
def settling_foam():
    """Positions of a 400-bubble foam over steps 40-100 of settling (it still rearranges)."""
    model = build_model(scene("""
        simulation: {gravity: false, stiffness: 50, volume: free-radius}
        foam: [{count: 400, radius: [0.04, 0.06], seed: 2}]
    """))
    state, solver = initial_state(model), FoamSolver(model)
    frames = []
    for step in range(100):
        state = solver.step(state)
        if step >= 40:
            frames.append(state.p.copy())
    return model.radii, frames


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


def test_springs_with_new_radii_keep_their_scan_and_equal_fresh_ones(settling_foam):
    """Sphere radii change every step under volume: preserve; the spring set keeps its
    scan for squeezed pairs across them (SpringSet.with_radii, bounded by how far the
    radii moved the rest lengths). What it hands out must equal a fresh set's, as radii
    grow until pairs are squeezed."""
    r, frames = settling_foam
    p = frames[-1]
    alive = np.ones(len(r), bool)
    finder = ContactFinder(r)
    finder.springs(p, alive)
    springs = finder._springs_of
    rng = np.random.default_rng(5)
    radii, carried, squeezed = r.copy(), 0, 0
    for _ in range(40):
        radii = radii + rng.uniform(0.0, 2e-3 * r.min(), len(r))
        scan = springs._near_p
        springs = springs.with_radii(radii)
        got = springs.at(p)
        carried += springs._near_p is scan
        fresh = SpringSet(radii, springs.i, springs.j, springs.face).at(p)
        squeezed += len(got[0]) > np.count_nonzero(springs.face > 0)
        for a, b in zip(got, fresh):
            np.testing.assert_array_equal(a, b)
    assert carried > 10 and squeezed > 10


def test_a_bubble_in_no_pair_does_not_make_the_squeeze_scan_again(settling_foam):
    """A bubble that fell away from the foam touches none, and falls past it on its own
    (the bench's settled free-radius foam has one): its moves change no pair's slack, so
    the spring set keeps its scan for squeezed pairs (SpringSet._near) however far it
    falls, and hands out what a fresh set does. Moves of the foam's own bubbles still
    count: past half the margin, it scans again."""
    r, frames = settling_foam
    p = np.vstack([frames[-1], [[0.0, -5.0, 0.0]]])           # one more bubble, far below
    r = np.append(r, r.max())
    finder = ContactFinder(r)
    finder.springs(p, np.ones(len(r), bool))
    springs = finder._springs_of
    assert len(springs.i) and not np.any(springs.i == len(r) - 1) and not np.any(springs.j == len(r) - 1)
    springs.at(p)
    scan = springs._near_p
    q = p.copy()
    for _ in range(20):
        q[-1, 1] -= 10 * r.max()                              # falls 10 radii a step
        got = springs.at(q)
        assert springs._near_p is scan
        for a, b in zip(got, SpringSet(r, springs.i, springs.j, springs.face).at(q)):
            np.testing.assert_array_equal(a, b)
    q[0] += springs.margin                                    # a bubble of the foam moves
    springs.at(q)
    assert springs._near_p is not scan


def test_cells_kept_at_the_references_are_not_changed_by_their_use(settling_foam):
    """ContactFinder.cells keeps the cells at its references while no wall is decided
    again: asked for other radii and positions in between, it gives the same cells again,
    and they equal a fresh finder's."""
    r, frames = settling_foam
    p, alive = frames[-1], np.ones(len(r), bool)
    finder = ContactFinder(r, with_geometry=True)
    finder.springs(p, alive)
    first = finder.cells(r * 1.001, alive).volume.copy()
    finder.cells(r * 1.01, alive, p * 1.01)
    assert finder._at_ref is not None
    again = finder.cells(r * 1.001, alive)
    np.testing.assert_array_equal(again.volume, first)
    fresh = ContactFinder(r, with_geometry=True)
    fresh.springs(p, alive)
    np.testing.assert_allclose(fresh.cells(r * 1.001, alive).volume, first, rtol=1e-12)


KERNEL_CASES = {
    "settling foam": None,                                        # the fixture's foam
    "crowded random": (14, 0.06, 0.03, 0.05),                     # (n, spread, r_min, r_max)
    "unequal random": (200, 0.2, 0.015, 0.06),
}


@pytest.mark.parametrize("case", sorted(KERNEL_CASES))
def test_the_compiled_face_kernel_is_the_numpy_reference(case, settling_foam):
    """walls/kernels.decide_faces against walls/faces.py (the same computation in numpy
    batches) on random foams: the same visible walls, weights and face geometry to 1e-12
    relative; on one thread and on two, bit for bit."""
    import numba
    from foamcli.walls.faces import FACE_RAMP, VISIBILITY_SLACK
    from foamcli.walls.kernels import FIELDS, LENS_NODES, LENS_WEIGHTS, decide_faces, no_hiders
    from foamcli.walls.pairs import overlap_graph
    from foamcli.sim.neighbours import NeighbourList
    if KERNEL_CASES[case] is None:
        r, frames = settling_foam
        p = frames[-1]
    else:
        n, spread, lo, hi = KERNEL_CASES[case]
        rng = np.random.default_rng(len(case))
        p, r = rng.uniform(-spread, spread, (n, 3)), rng.uniform(lo, hi, n)
    i, j = NeighbourList(r).overlapping(p, np.ones(len(r), bool))
    indptr, indices = overlap_graph(i, j, len(r))
    results = []
    for threads in (1, 2):
        numba.set_num_threads(threads)
        out = [np.full(len(i), np.nan) for _ in range(1 + len(FIELDS))]
        decide_faces(p, r, i, j, np.arange(len(i)), indptr, indices, VISIBILITY_SLACK, FACE_RAMP,
                     True, no_hiders(len(i)), *out, LENS_NODES, LENS_WEIGHTS, 8)
        results.append(out)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    for a, b in zip(*results):
        np.testing.assert_array_equal(a, b)
    weight, *fields = results[0]
    ref_weight, geo = face_geometry(p, r, i, j)
    np.testing.assert_array_equal(weight > 0, face_weights(p, r, i, j) > 0)     # the decisions
    np.testing.assert_allclose(weight, ref_weight, rtol=1e-12, atol=1e-12)
    for name, got in zip(FIELDS, fields):
        want = getattr(geo, name)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max(), err_msg=name)
    assert 0 < np.count_nonzero(weight) < len(i) and 0 < np.count_nonzero((weight > 0) & (weight < 1))


def test_the_kernel_measures_walls_whose_edges_meet_on_their_circle():
    """Four equal spheres whose power-diagram vertex lies on all four (a regular
    tetrahedron of circumradius R): each wall's two edges meet on its circle, the case
    where the kernel's arc left (_boundary: from the chords' ends no line cuts off) hangs
    on rounding. Nudged by 0 and by ±1e-15 to ±1e-6 of the size, turned at random: the
    kernel's walls are the numpy reference's to 1e-9."""
    from foamcli.walls.faces import FACE_RAMP, VISIBILITY_SLACK
    from foamcli.walls.kernels import FIELDS, LENS_NODES, LENS_WEIGHTS, decide_faces, no_hiders
    from foamcli.walls.pairs import overlap_graph
    from foamcli.sim.neighbours import NeighbourList
    rng = np.random.default_rng(4)
    R = 0.05
    tetra = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / np.sqrt(3.0) * R
    clusters = []
    for k, nudge in enumerate([0.0, 1e-15, -1e-15, 1e-12, -1e-12, 1e-9, -1e-9, 1e-6, -1e-6] * 3):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        clusters.append((tetra * (1.0 + nudge) + rng.normal(scale=abs(nudge) * R, size=(4, 3))) @ q.T
                        + [k * 4 * R, 0.0, 0.0])
    p = np.concatenate(clusters)
    r = np.full(len(p), R)
    i, j = NeighbourList(r).overlapping(p, np.ones(len(r), bool))
    assert len(i) == 6 * len(clusters)
    out = [np.full(len(i), np.nan) for _ in range(1 + len(FIELDS))]
    decide_faces(p, r, i, j, np.arange(len(i)), *overlap_graph(i, j, len(r)), VISIBILITY_SLACK,
                 FACE_RAMP, True, no_hiders(len(i)), *out, LENS_NODES, LENS_WEIGHTS, 8)
    weight, *fields = out
    ref_weight, geo = face_geometry(p, r, i, j)
    assert np.all(weight == 1.0) and np.all(ref_weight == 1.0)
    for name, got in zip(FIELDS, fields):
        want = getattr(geo, name)
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * np.abs(want).max(), err_msg=name)
    # each wall is its disk less two caps that meet on its circle
    rho2 = R * R - (np.linalg.norm(p[j] - p[i], axis=1) / 2) ** 2
    assert np.all(geo.area < 0.95 * np.pi * rho2) and np.all(geo.area > 0.85 * np.pi * rho2)


@pytest.mark.parametrize("before", [0, -2], ids=["far-off", "the-step-before"])
def test_the_kernel_s_cached_hiders_change_no_decision(settling_foam, before):
    """Each pair's last hiding bubbles are tried first (one that hides the wall alone, or
    up to HIDERS that hide it together), and a wall visible then takes first only the
    lines within its face's reach then (VISIBLE): deciding again with the hiders of a
    decision at other positions (far off, where most reaches are wrong, or the step
    before, where most hold) gives what deciding afresh gives, to the bit, weights and
    geometry alike."""
    from foamcli.walls.faces import FACE_RAMP, VISIBILITY_SLACK
    from foamcli.walls.kernels import (FIELDS, LENS_NODES, LENS_WEIGHTS, VISIBLE, decide_faces,
                                       no_hiders)
    from foamcli.walls.pairs import overlap_graph
    from foamcli.sim.neighbours import NeighbourList
    r, frames = settling_foam
    i, j = NeighbourList(r).overlapping(frames[-1], np.ones(len(r), bool))
    indptr, indices = overlap_graph(i, j, len(r))

    def decide(p, hiders):
        out = [np.empty(len(i)) for _ in range(1 + len(FIELDS))]
        decide_faces(p, r, i, j, np.arange(len(i)), indptr, indices, VISIBILITY_SLACK, FACE_RAMP,
                     True, hiders, *out, LENS_NODES, LENS_WEIGHTS, 8)
        return out
    hiders = no_hiders(len(i))
    decide(frames[before], hiders)                  # hiders of another state
    assert np.count_nonzero(hiders[:, 0] >= 0) > len(i) // 4
    assert np.count_nonzero((hiders[:, 0] >= 0) & (hiders[:, 1] >= 0)) > 0   # hidden by several
    assert np.count_nonzero(hiders[:, 0] == VISIBLE) > len(i) // 10       # visible, with a reach
    fresh = decide(frames[-1], no_hiders(len(i)))
    for got, want in zip(decide(frames[-1], hiders), fresh):
        np.testing.assert_array_equal(got.view(np.int64), want.view(np.int64))


def test_walls_beyond_a_creeping_bubble_s_reach_are_not_decided_again(settling_foam, monkeypatch):
    """A few bubbles creeping past the reuse distance: only the walls they may change are
    decided again (kernels.changed_walls: not the visible walls of two unmoved bubbles
    whose moved third bubbles lie beyond their face's last reach), and every weight and
    every field of the faces' geometry is, to the bit, what deciding all walls afresh at
    the same references gives."""
    import foamcli.sim.contacts as contacts
    from foamcli.walls.kernels import FIELDS, VISIBLE, decide, no_hiders
    from foamcli.walls.pairs import overlap_graph
    r, frames = settling_foam
    p = frames[-1].copy()
    alive = np.ones(len(r), bool)
    finder = ContactFinder(r, with_geometry=True)
    finder.springs(p, alive)
    sifted = []

    def counted(p_, r_, i_, j_, need, graph, hiders, moved, *was):
        kept = real(p_, r_, i_, j_, need, graph, hiders, moved, *was)
        clean_visible = need[(hiders[need, 0] == VISIBLE) & ~moved[i_[need]] & ~moved[j_[need]]]
        sifted.append((len(clean_visible), len(np.intersect1d(kept, clean_visible))))
        return kept
    real = contacts.changed_walls
    monkeypatch.setattr(contacts, "changed_walls", counted)
    rng = np.random.default_rng(11)
    tau = REUSE_DISTANCE * r.min()
    for _ in range(12):
        moved = rng.choice(len(r), 4, replace=False)          # creeping: 2-3x the reuse distance
        p[moved] += rng.normal(0.0, 1.5 * tau, (4, 3))
        finder.springs(p, alive)
        i, j = finder._vis_source
        indptr, indices = overlap_graph(i, j, len(r))
        weight = np.empty(len(i))
        geometry = type(finder._geometry).unset(len(i))
        decide(finder._vis_p, finder._vis_r, i, j, indptr, indices, np.arange(len(i)),
               no_hiders(len(i)), weight, geometry)
        np.testing.assert_array_equal(finder._weights.view(np.int64), weight.view(np.int64))
        for field in FIELDS:
            np.testing.assert_array_equal(getattr(finder._geometry, field).view(np.int64),
                                          getattr(geometry, field).view(np.int64), err_msg=field)
    clean, kept = np.sum(sifted, axis=0)
    assert len(sifted) >= 10
    assert kept < clean // 2            # most such walls left as they are ...
    assert kept > 0                     # ... but not those a moved bubble reaches


def test_a_foam_moved_as_a_whole_decides_no_wall_again(settling_foam):
    """Reuse is judged in the foam's own frame: translated by metres and turned by a large
    angle, a foam gives the same springs and weights and decides no wall again."""
    r, frames = settling_foam
    p = frames[-1]
    alive = np.ones(len(r), bool)
    finder = ContactFinder(r)
    i0, j0, w0 = finder.springs(p, alive)
    decided = finder.visibility_evaluations
    scan = finder._springs_of._near_p                 # the squeeze rule's scan of soft pairs
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    for k, angle in enumerate(np.linspace(0.3, 2.5, 6)):
        # Rodrigues' rotation about axis, then a shift of several metres
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        rotation = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
        moved = p @ rotation.T + np.array([3.0, -7.5, 1.25]) * (k + 1)
        i, j, w = finder.springs(moved, alive)
        np.testing.assert_array_equal(i, i0)
        np.testing.assert_array_equal(j, j0)
        # the squeezed springs' weights are smoothsteps of their lengths (~100 per metre
        # here), and positions shifted by up to ~40 m carry ~40 x 2.2e-16 m of rounding
        np.testing.assert_allclose(w, w0, rtol=0, atol=1e-11)
        np.testing.assert_allclose(finder.frame[0], rotation, atol=1e-9)
    assert finder.visibility_evaluations == decided
    assert finder.neighbours.list_builds == 1 and finder.neighbours.relists == 0
    assert finder._springs_of._near_p is scan         # ... not made again either
    # and a deformation is still seen: one bubble moved within the foam is decided again
    bent = moved.copy()
    bent[0] += 0.01 * r.min()
    finder.springs(bent, alive)
    assert finder.visibility_evaluations == decided + 1


def test_a_pair_that_comes_and_goes_keeps_the_finder_s_pairs(settling_foam):
    """A pair at the edge of touching that stops overlapping and then overlaps again (a
    settled foam's creep, in every fourth step at 100,000 bubbles) stays among the
    walls rule's pairs (ContactFinder._kept_pairs): no pair array is laid out again, the
    walls around it are decided again, and the springs, their weights and the cells are a
    fresh finder's. The thesis's rule springs every overlapping pair: its pairs are the
    overlapping ones, exactly."""
    from foamcli.sim.neighbours import NeighbourList
    r, frames = settling_foam
    p, alive = frames[-1], np.ones(len(r), bool)
    i, j = NeighbourList(r).overlapping(p, alive)
    gap = np.linalg.norm(p[j] - p[i], axis=1) - r[i] - r[j]
    q = np.argmax(np.where(gap < 0, gap, -np.inf))         # the shallowest overlap
    assert -0.01 * r.min() < gap[q] < 0                    # within the neighbours' margin
    a, b = i[q], j[q]
    apart = p.copy()
    apart[b] += 1.5 * abs(gap[q]) * (p[b] - p[a]) / np.linalg.norm(p[b] - p[a])
    finder = ContactFinder(r, with_geometry=True)
    finder.springs(p, alive)
    key, decided = finder._vis_pairs, finder.visibility_evaluations
    thesis = ContactFinder(r, rule="overlap")
    for at, overlapping in ((apart, False), (p, True)):
        got = finder.springs(at, alive)
        assert finder._vis_pairs is key                     # kept, not laid out again
        fresh = ContactFinder(r, with_geometry=True)
        for x, y in zip(got, fresh.springs(at, alive)):
            np.testing.assert_array_equal(x, y)
        if not overlapping:                                 # kept, but no spring
            assert a * len(r) + b not in set(got[0] * len(r) + got[1])
        # apart: the first cells, made whole; back: patched, the enclosed cells' pressures
        # held (test_cells_are_patched_where_a_few_walls_changed), a fresh solve's within
        # a small share of a cell
        got_v, want_v = finder.cells(r, alive).volume, fresh.cells(r, alive).volume
        if overlapping:
            assert np.abs(got_v - want_v).max() < 1e-4 * (4 / 3 * np.pi * r.min() ** 3)
        else:
            np.testing.assert_array_equal(got_v, want_v)
        ti, tj, _ = thesis.springs(at, alive)
        assert (a * len(r) + b in ti * len(r) + tj) == overlapping
        assert set(zip(ti, tj)) == set(zip(*NeighbourList(r).overlapping(at, alive)))
    assert finder.visibility_evaluations == decided + 2
    assert finder.neighbours.list_builds == 1


def test_a_bubble_falling_away_does_not_move_the_foam_s_frame(settling_foam):
    """A bubble that fell away from the foam falls on its own, faster than the foam. A
    least-squares fit of the motion over every bubble was dragged by it (by 1/n of its
    extra fall), so every bubble of the foam seemed to move off its reference and every
    wall was decided again in each step (the bench's 10,000-bubble foam under
    free-radius). The fit leaves it out (rigid.fit_foam_motion): nothing is decided again."""
    r, frames = settling_foam
    p = frames[-1]
    lone = p[np.argmin(p[:, 1])] - [0.0, 1.0, 0.0]          # a metre below: touching none
    pos, radii = np.vstack([p, lone]), np.append(r, r.min())
    alive = np.ones(len(radii), bool)
    finder = ContactFinder(radii)
    i0, j0, w0 = finder.springs(pos, alive)
    decided = finder.visibility_evaluations
    for k in range(1, 11):
        moved = pos + [0.0, -1e-3 * k, 0.0]                 # the foam falls ...
        moved[-1, 1] -= 2e-3 * k                            # ... the lone bubble 3x as fast
        i, j, w = finder.springs(moved, alive)
        np.testing.assert_array_equal(i, i0)
        np.testing.assert_array_equal(j, j0)
        np.testing.assert_allclose(w, w0, rtol=0, atol=1e-12)
    assert finder.visibility_evaluations == decided
    np.testing.assert_allclose(finder.frame[1], [0.0, -1e-2, 0.0], atol=1e-12)


def test_the_foam_s_motion_leaves_out_the_bubbles_far_off_it():
    """rigid.fit_foam_motion: a known turn and shift of 2,000 bubbles (with noise), five
    of them moved far on their own: recovered as from the rest alone, while the plain fit
    is dragged; its residuals kernel is numpy's; a foam at rest gives no motion."""
    from foamcli.sim.rigid import fit_foam_motion, fit_rigid, residuals
    rng = np.random.default_rng(3)
    before = rng.uniform(-0.5, 0.5, (2000, 3)) + [4.0, 1.0, -2.0]
    angle = 0.4
    turn = np.array([[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]])
    now = before @ turn.T + [0.5, -3.0, 0.25] + rng.normal(0, 1e-6, before.shape)
    far = [7, 300, 1200, 1500, 1999]
    now[far] += rng.normal(0, 0.2, (len(far), 3))
    rest = np.setdiff1d(np.arange(len(before)), far)
    want = fit_rigid(before[rest], now[rest])
    got = fit_foam_motion(before, now)
    for a, b in zip(got, want):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-14)
    assert np.abs(fit_rigid(before, now)[0] - turn).max() > 1e-4       # the plain fit is dragged
    t, cb, cn = got
    np.testing.assert_allclose(residuals(before, now, t, cb, cn),
                               np.sum((now - cn - (before - cb) @ t.T) ** 2, axis=1), rtol=1e-9, atol=1e-24)
    still = fit_foam_motion(before, before)
    np.testing.assert_allclose(still[0], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(still[2] - still[1], 0.0, atol=1e-12)


def test_sorted_keys_are_matched_as_searchsorted_matches_them():
    """walls/kernels.match_sorted (the finder's one-pass match of its old and new pairs)
    against numpy's searchsorted, on random sorted keys with some kept, some new, some
    gone, and on empty sides."""
    from foamcli.walls.pairs import match_sorted
    rng = np.random.default_rng(11)
    for old_n, new_n in ((0, 5), (5, 0), (1000, 1200), (3000, 800)):
        old = np.unique(rng.integers(0, 4000, old_n)).astype(np.int64)
        new = np.unique(np.concatenate([rng.choice(old, len(old) // 2, replace=False) if len(old) else [],
                                        rng.integers(0, 4000, new_n)])).astype(np.int64)
        at, gone = match_sorted(old, new)
        pos = np.minimum(np.searchsorted(old, new), max(len(old) - 1, 0))
        found = old[pos] == new if len(old) else np.zeros(len(new), bool)
        np.testing.assert_array_equal(at, np.where(found, pos, -1))
        np.testing.assert_array_equal(gone, ~np.isin(old, new))
        assert found.any() == (len(old) > 0 and len(new) > 0)


def test_the_overlap_graph_rows_are_the_sorted_neighbours(settling_foam):
    """walls/pairs.overlap_graph (the kernel's third bubbles) against scipy's adjacency of
    the same pairs: every row the bubble's overlapping neighbours, in increasing order."""
    import scipy.sparse as sp
    from foamcli.sim.neighbours import NeighbourList
    from foamcli.walls.pairs import overlap_graph
    r, frames = settling_foam
    n = len(r)
    i, j = NeighbourList(r).overlapping(frames[-1], np.ones(n, bool))
    indptr, indices = overlap_graph(i, j, n)
    ref = sp.coo_matrix((np.ones(2 * len(i)), (np.concatenate([i, j]), np.concatenate([j, i]))),
                        shape=(n, n)).tocsr()
    ref.sort_indices()
    np.testing.assert_array_equal(indptr, ref.indptr)
    np.testing.assert_array_equal(indices, ref.indices)
    assert len(i) > n                                  # a foam, not a few scattered pairs


def test_the_pairs_around_moved_bubbles_are_those_the_walls_depend_on(settling_foam):
    """walls/pairs.pairs_around (the walls the finder decides again) against its rule in
    numpy: a pair whose bubble moved, or whose bubbles both overlap one that moved; and
    each graph entry's pair is the pair of its two bubbles."""
    import scipy.sparse as sp
    from foamcli.sim.neighbours import NeighbourList
    from foamcli.walls.pairs import overlap_graph, pairs_around
    r, frames = settling_foam
    n = len(r)
    i, j = NeighbourList(r).overlapping(frames[-1], np.ones(n, bool))
    indptr, indices, pair = overlap_graph(i, j, n, with_pairs=True)
    rows = np.repeat(np.arange(n), np.diff(indptr))
    np.testing.assert_array_equal(np.minimum(rows, indices), i[pair])
    np.testing.assert_array_equal(np.maximum(rows, indices), j[pair])
    graph = sp.csr_matrix((np.ones(len(indices)), indices, indptr), shape=(n, n))
    rng = np.random.default_rng(5)
    for count in (0, 1, 7, n // 3, n):
        moved = np.zeros(n, bool)
        moved[rng.choice(n, count, replace=False)] = True
        near = graph @ moved > 0
        expected = np.flatnonzero(moved[i] | moved[j] | (near[i] & near[j]))
        got = pairs_around(indptr, indices, pair, moved, len(i))
        np.testing.assert_array_equal(got, expected)
        assert (len(got) > 0) == (count > 0)


def test_the_frame_offsets_are_numpy_s():
    """sim/rigid.frame_offsets (each bubble's squared distance from its reference in two
    frames, the finder's test of a fitted rigid motion) against the numpy statement."""
    from foamcli.sim.rigid import fit_rigid, frame_offsets
    rng = np.random.default_rng(5)
    ref = rng.uniform(-0.3, 0.3, (500, 3))
    angle = 0.3
    turn = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    now = ref @ turn.T + [0.1, -2.0, 0.5] + rng.normal(0, 1e-4, ref.shape)
    fitted, c_ref, c_now = fit_rigid(ref, now)
    frames = [(fitted, c_now - c_ref @ fitted.T), (np.eye(3), np.zeros(3))]
    got = frame_offsets(now, ref, *frames[0], *frames[1])
    for (rotation, shift), offsets in zip(frames, got):
        want = np.sum(((now - shift) @ rotation - ref) ** 2, axis=1)
        # atol: the rounding of coordinates of ~0.3 m in offsets of ~1e-4 m, squared
        np.testing.assert_allclose(offsets, want, rtol=1e-12, atol=1e-18)
    assert np.median(got[0]) < 1e-6 < np.median(got[1])        # the fit carries them home


def test_the_rigid_fit_s_cross_covariance_is_numpy_s():
    """sim/rigid.centred_products (the centroids and Kabsch's cross-covariance, compiled)
    against the numpy statement, on a foam far from the origin (the centring matters), and
    the fit recovers a known turn and shift."""
    from foamcli.sim.rigid import centred_products, fit_rigid
    rng = np.random.default_rng(8)
    before = rng.uniform(-0.5, 0.5, (2000, 3)) + [40.0, -7.0, 3.0]
    angle = 0.7
    turn = np.array([[1, 0, 0], [0, np.cos(angle), -np.sin(angle)], [0, np.sin(angle), np.cos(angle)]])
    now = (before - before.mean(axis=0)) @ turn.T + [-3.0, 2.0, 11.0]
    c_b, c_n, cross = centred_products(before, now)
    np.testing.assert_allclose(c_b, before.mean(axis=0), rtol=1e-13)
    np.testing.assert_allclose(c_n, now.mean(axis=0), rtol=1e-13, atol=1e-13)
    want = (before - before.mean(axis=0)).T @ (now - now.mean(axis=0))
    np.testing.assert_allclose(cross, want, rtol=1e-10, atol=1e-10 * np.abs(want).max())
    fitted, _, c_now = fit_rigid(before[::3], now[::3])        # rows taken: not contiguous
    np.testing.assert_allclose(fitted, turn, atol=1e-12)
    np.testing.assert_allclose(c_now, now[::3].mean(axis=0), rtol=1e-12)


def test_cells_are_carried_from_the_references(settling_foam):
    """ContactFinder.cells carries the volumes from where the faces were decided (the
    references), not from the state's positions: a foam stretched by less than the reuse
    distance decides no wall again, and its cells carried to the stretched positions are
    nearer a fresh finder's there than the cells held at the references. The carry is
    first order in the walls' distances: with flat walls (each wall moves with its pair's
    distance alone under a stretch) it leaves only second-order terms; the caps' change is
    not carried, so the curved cells only come nearer."""
    r, frames = settling_foam
    p, alive = frames[-1], np.ones(len(r), bool)
    centre = p.mean(axis=0)
    tau = REUSE_DISTANCE * r.min()
    stretch = 0.9 * tau / np.linalg.norm(p - centre, axis=1).max()
    q = centre + (p - centre) * (1.0 + stretch)
    finder = ContactFinder(r, with_geometry=True)
    finder.springs(p, alive)
    finder.springs(q, alive)
    assert finder.visibility_evaluations == 1
    fresh = ContactFinder(r, with_geometry=True)
    fresh.springs(q, alive)
    truth = fresh.cells(r, alive).volume
    held = finder.cells(r, alive).volume
    carried = finder.cells(r, alive, q).volume
    assert np.abs(held - truth).max() > 1e-7 * (4 / 3 * np.pi * r.min() ** 3)    # a change to carry
    assert np.abs(carried - truth).max() < 0.75 * np.abs(held - truth).max()

    def flat(f):
        i, j = f._vis_source
        return cells(r, alive, i, j, f._geometry, curved=False).volume
    i, j = finder._vis_source
    g = finder._geometry
    on = np.flatnonzero(g.area > 0)
    flat_held = flat(finder)
    flat_carried = flat_held + moved_volume(len(r), finder._vis_p, q, i[on], j[on], on, g.area, g.h_i, g.d)
    assert np.abs(flat_carried - flat(fresh)).max() < 0.01 * np.abs(flat_held - flat(fresh)).max()


def test_cells_are_patched_where_a_few_walls_changed(settling_foam):
    """Where a few bubbles crept past the reuse distance, ContactFinder.cells patches its
    cells (walls/cells.patch_cells) instead of making them again: every field the same
    bits as cells made whole with the enclosed cells' pressures held, and within a small
    share of the volumes that a solve of the pressures gives; once half the cells have
    changed, they are made whole again."""
    r, frames = settling_foam
    p, alive = frames[-1].copy(), np.ones(len(r), bool)
    tau = REUSE_DISTANCE * r.min()
    v0 = 4 / 3 * np.pi * r ** 3
    finder = ContactFinder(r, with_geometry=True)
    finder.springs(p, alive)
    first = finder.cells(r, alive)
    rng = np.random.default_rng(3)
    patched = 0
    for _ in range(6):
        moved = rng.choice(len(r), 2, replace=False)
        p[moved] += rng.normal(size=(2, 3)) * 1.2 * tau
        keys = finder._vis_pairs
        finder.springs(p, alive)
        assert np.array_equal(finder._vis_pairs, keys)
        held = finder._at_ref.cells.pressure
        changed = finder._patched + np.count_nonzero(finder._touched)
        got = finder.cells(r, alive)
        i, j = finder._vis_source
        overlapping = finder._bubbles_in_pairs()
        if finder._patched == 0:                      # made whole again
            assert changed > PATCH_SHARE * len(r)
            break
        patched += 1
        whole = cells(finder._vis_r, alive, i, j, finder._geometry, overlapping, pressure=held)
        for name in ("volume", "free_area", "pressure", "caps"):
            np.testing.assert_array_equal(getattr(got, name), getattr(whole, name))
        for name in ("data", "indices", "indptr"):
            np.testing.assert_array_equal(getattr(got.jacobian, name), getattr(whole.jacobian, name))
        solved = cells(finder._vis_r, alive, i, j, finder._geometry, overlapping, pressure_start=held)
        change = np.abs(solved.volume - first.volume).max()
        assert change > 1e-5 * v0.min()
        assert np.abs(got.volume - solved.volume).max() < 0.1 * change
    assert patched >= 2
    assert finder._patched == 0                       # half the cells changed: made whole
