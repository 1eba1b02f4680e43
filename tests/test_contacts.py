"""Contact rules (model.md §2, §7): the neighbour list, the visible-wall test, the 500-bubble foam."""
import numpy as np
import pytest

from foamcli import build_model, simulate
from foamcli.sim.contacts import ContactFinder
from foamcli.sim.forces import rest_length
from foamcli.sim.grid import pairs_within
from foamcli.sim.neighbours import NeighbourList
from foamcli.sim.springs import SpringSet
from foamcli.walls.disk import face_fraction
from foamcli.walls.faces import FACE_RAMP, face_shares, face_weights, visible_walls
from foamcli.walls.planes import plane_basis, wall_planes
from conftest import radius_of_gyration, scene


def brute_force_overlaps(p, r):
    i, j = np.triu_indices(len(p), 1)
    keep = np.linalg.norm(p[j] - p[i], axis=1) < r[i] + r[j]
    return i[keep], j[keep]


def sampled_visibility(p, r, i, j, samples=40000, seed=0):
    """Independent check: dense random points on each wall's disk, tested against every bubble."""
    return sampled_shares(p, r, i, j, samples, seed) > 0


def sampled_shares(p, r, i, j, samples=40000, seed=0):
    """The share of each wall's disk where no third bubble has a smaller power (sampled)."""
    rng = np.random.default_rng(seed)
    n, c, rho2 = wall_planes(p, r, i, j)
    u1, u2 = plane_basis(n)
    out = []
    for q in range(len(i)):
        rad = np.sqrt(max(rho2[q], 0)) * np.sqrt(rng.uniform(0, 1, samples))
        ang = rng.uniform(0, 2 * np.pi, samples)
        x = p[i[q]] + c[q] * n[q] + (rad * np.cos(ang))[:, None] * u1[q] + (rad * np.sin(ang))[:, None] * u2[q]
        power_i = np.sum((x - p[i[q]]) ** 2, 1) - r[i[q]] ** 2
        power_all = np.sum((x[:, None, :] - p[None]) ** 2, 2) - r[None] ** 2
        power_all[:, [i[q], j[q]]] = np.inf
        out.append(np.mean(power_all.min(1) >= power_i) if rho2[q] > 0 else 1.0)
    return np.array(out)


def test_neighbour_list_finds_exactly_the_overlapping_pairs():
    rng = np.random.default_rng(3)
    p = rng.uniform(-0.3, 0.3, (300, 3))
    r = rng.uniform(0.02, 0.06, 300)
    finder = NeighbourList(r)
    alive = np.ones(300, bool)
    for step in range(5):     # moving a little: the list is reused, the answer stays exact
        got = finder.overlapping(p, alive)
        want = brute_force_overlaps(p, r)
        assert set(zip(*got)) == set(zip(*want))
        p = p + rng.normal(0, 0.002, p.shape)
    assert finder.list_builds < 5


def brute_force_within(p, r, skin, alive):
    """Every pair i < j of alive bubbles with |p_j - p_i|² < (r_i + r_j + skin)², by (i, j)."""
    i, j = np.triu_indices(len(p), 1)
    d2 = np.zeros(len(i))
    for c in range(3):
        d2 += (p[j, c] - p[i, c]) ** 2
    keep = (d2 < (r[i] + r[j] + skin) ** 2) & alive[i] & alive[j]
    return i[keep], j[keep]


@pytest.mark.parametrize("spread", ["foam", "outliers"])
def test_the_grid_search_finds_exactly_the_pairs_within_reach(spread):
    """grid.pairs_within against all pairs: the same pairs in (i, j) order, for radii of
    three to one, some bubbles not alive, one with a NaN position and (outliers) bubbles
    far off the foam; and the rows of chosen bubbles, each with all its partners, sorted."""
    rng = np.random.default_rng(21)
    n = 700
    p = rng.uniform(-0.3, 0.3, (n, 3))
    r = rng.uniform(0.02, 0.06, n)
    if spread == "outliers":
        p[:5] *= 1e4                                 # a grid by extent would be 1e12 cells
        p[5] = p[6] + 1e-12                          # near-coincident centres
    alive = rng.uniform(size=n) > 0.05
    p[7] = np.nan
    skin = 0.3 * r.max()
    got = pairs_within(p, r, skin, alive)
    ok = alive & np.all(np.isfinite(p), axis=1)
    want = brute_force_within(p, r, skin, ok)
    assert len(want[0]) > 5 * n
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
    rows = np.sort(rng.choice(np.flatnonzero(ok), 40, replace=False))
    a, b = pairs_within(p, r, skin, alive, rows=rows)
    both = np.concatenate([want[0] * n + want[1], want[1] * n + want[0]])
    mine = np.isin(both // n, rows)
    expect = np.sort(both[mine])
    assert np.array_equal(a * n + b, expect)         # by row, each row sorted


def test_the_grid_search_writes_in_one_pass_what_it_expects_and_again_what_it_did_not():
    """grid.search_shares with each share's pairs from the last search (one pass), with
    too little room for some shares (written again, exact) and with far too much: the
    same pairs as without an estimate, the brute force's, and the shares' counts add up."""
    from foamcli.sim.grid import search_shares
    rng = np.random.default_rng(5)
    n = 900
    p = rng.uniform(-0.2, 0.2, (n, 3))
    r = rng.uniform(0.02, 0.05, n)
    alive = np.ones(n, bool)
    skin = 0.3 * r.max()
    want = brute_force_within(p, r, skin, alive)
    first = search_shares(p, r, skin, alive)
    assert first.shares is not None and len(first.shares) > 1
    assert first.shares.sum() == len(want[0]) > 5 * n
    short = first.shares.copy()
    short[::2] //= 3                                   # a third of the pairs: no room
    for expect in (first.shares, short, first.shares * 4 + 1000):
        got = search_shares(p, r, skin, alive, expect=expect)
        assert np.array_equal(got.pairs[0], want[0]) and np.array_equal(got.pairs[1], want[1])
        assert np.array_equal(got.shares, first.shares)
    moved = p + rng.normal(0, 0.01, p.shape)           # the next list, from the last's shares
    got = search_shares(moved, r, skin, alive, expect=first.shares)
    want = brute_force_within(moved, r, skin, alive)
    assert np.array_equal(got.pairs[0] * n + got.pairs[1], want[0] * n + want[1])


def test_rows_longer_than_the_rank_sort_takes_come_out_sorted_too():
    """A clump so dense that every row holds more partners than grid._sort_row sorts by
    rank (numpy's sort takes those), beside a sparse foam whose rows it sorts by rank:
    the brute force's pairs, in order."""
    from foamcli.sim.grid import RANK_SORT_MAX
    rng = np.random.default_rng(8)
    clump = rng.uniform(-0.01, 0.01, (RANK_SORT_MAX + 60, 3))
    sparse = rng.uniform(0.5, 1.0, (500, 3))
    p = np.concatenate([clump, sparse])
    r = rng.uniform(0.02, 0.04, len(p))
    alive = np.ones(len(p), bool)
    skin = 0.3 * r.max()
    want = brute_force_within(p, r, skin, alive)
    got = pairs_within(p, r, skin, alive)
    assert np.bincount(got[0], minlength=len(p))[0] > RANK_SORT_MAX
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])


def test_a_third_bubble_on_the_axis_of_a_wall_is_decided_without_a_fault():
    """Three overlapping bubbles exactly in a row: the end one lies on the axis of the
    first wall (its line in that wall's plane has no direction, |g| = 0). The middle
    bubble hides the ends' wall; the two walls beside it are whole faces."""
    from foamcli.walls.cells import FaceGeometry
    from foamcli.walls.kernels import decide, no_hiders
    from foamcli.walls.pairs import overlap_graph
    p = np.array([[0.0, 0.0, 0.0], [0.03, 0.0, 0.0], [0.06, 0.0, 0.0]])
    r = np.full(3, 0.05)
    i, j = np.array([0, 0, 1]), np.array([1, 2, 2])
    indptr, indices = overlap_graph(i, j, 3)
    weight = np.full(3, np.nan)
    decide(p, r, i, j, indptr, indices, np.arange(3), no_hiders(3), weight, FaceGeometry.empty(3))
    assert np.array_equal(weight, [1.0, 0.0, 1.0])


def test_a_few_fast_bubbles_have_their_own_pairs_listed_again():
    """Bubbles that moved a third of the skin get their pairs listed again, the rest keep
    theirs: the overlaps stay exact, and the whole list is made only once."""
    rng = np.random.default_rng(4)
    n = 400
    p = rng.uniform(-0.3, 0.3, (n, 3))
    r = rng.uniform(0.03, 0.06, n)
    finder = NeighbourList(r)
    alive = np.ones(n, bool)
    fast = rng.choice(n, 6, replace=False)
    heading = rng.normal(size=(6, 3))
    heading /= np.linalg.norm(heading, axis=1, keepdims=True)
    for step in range(40):
        got = finder.overlapping(p, alive)
        assert set(zip(*got)) == set(zip(*brute_force_overlaps(p, r)))
        i, j = finder.candidates(p, alive)
        assert np.all(i < j) and np.all(np.diff(i * n + j) > 0)      # sorted, each pair once
        p = p + rng.normal(0, 1e-5, p.shape)
        p[fast] += 0.004 * heading                   # 0.16 m in all: through many neighbours
    assert finder.list_builds == 1 and finder.relists >= 10


def test_relisting_merges_the_fast_bubbles_pairs_as_numpy_would():
    """sim/grid.relisted (a relist's merge, compiled) against the same in numpy: the old
    pairs of no fast bubble and the fast bubbles' fresh rows (a pair of two fast ones
    twice), as sorted unique keys."""
    from foamcli.sim.grid import pairs_within, relisted
    rng = np.random.default_rng(12)
    n = 500
    p = rng.uniform(-0.3, 0.3, (n, 3))
    r = rng.uniform(0.03, 0.06, n)
    alive = np.ones(n, bool)
    i, j = pairs_within(p, r, 0.02, alive)
    fast = np.sort(rng.choice(n, 60, replace=False))
    p[fast] += rng.normal(0, 0.03, (60, 3))
    a, b = pairs_within(p, r, 0.02, alive, rows=fast)
    is_fast = np.zeros(n, bool)
    is_fast[fast] = True
    fresh = np.minimum(a, b) * n + np.maximum(a, b)
    old = (i * n + j)[~(is_fast[i] | is_fast[j])]
    want = np.unique(np.concatenate([old, fresh]))
    got_i, got_j = relisted(n, i, j, is_fast, a, b)
    assert np.array_equal(got_i * n + got_j, want)
    assert np.count_nonzero(is_fast[a] & is_fast[b]) > 0 and len(old) > len(fresh) > 0


def test_overlaps_stay_exact_while_only_pairs_near_touching_are_rechecked():
    """A resting foam re-checks only candidates within OVERLAP_MARGIN of touching; pairs
    that cross r_i + r_j by tiny motions must still come and go exactly."""
    rng = np.random.default_rng(8)
    p = rng.uniform(-0.2, 0.2, (200, 3))
    r = rng.uniform(0.03, 0.05, 200)
    finder = NeighbourList(r)
    alive = np.ones(200, bool)
    finder.overlapping(p, alive)
    i, j = brute_force_overlaps(p, r)
    gap = np.linalg.norm(p[j] - p[i], axis=1) - r[i] - r[j]
    q = np.argmin(np.abs(gap))                       # the pair nearest to touching
    assert abs(gap[q]) < 1e-4                        # well inside the margin (1.5e-3 here)
    delta = (abs(gap[q]) + 4e-6) / 4                 # four steps take it across
    changed = 0
    for step in range(30):
        # push that pair across its touching distance and back, everything else jitters
        p = p + rng.normal(0, 2e-7, p.shape)
        unit = (p[j[q]] - p[i[q]]) / np.linalg.norm(p[j[q]] - p[i[q]])
        p[j[q]] += np.sign(gap[q]) * delta * unit * (-1 if step % 10 < 5 else 1)
        got = set(zip(*finder.overlapping(p, alive)))
        assert got == set(zip(*brute_force_overlaps(p, r)))
        changed += (i[q], j[q]) in got
    assert 0 < changed < 30                          # it really crossed, both ways
    assert finder.list_builds == 1


def test_pairs_that_came_and_went_are_moved_in_place_as_a_mask_would():
    """neighbours._changed_pairs: random candidates, a random half overlapping, then a
    few dozen of them changed both ways at once (some in the same row, the first and the
    last among them): the pairs it gives are those the mask of the new flags gives."""
    from foamcli.sim.neighbours import _changed_pairs
    rng = np.random.default_rng(5)
    i, j = np.triu_indices(60, 1)
    keep = rng.random(len(i)) < 0.5
    for _ in range(20):
        flip = np.unique(np.concatenate([rng.choice(len(i), 40), [0, len(i) - 1]]))
        new = keep.copy()
        new[flip] = ~new[flip]
        got = _changed_pairs((i[keep], j[keep]), i[flip], j[flip], new[flip])
        np.testing.assert_array_equal(got[0], i[new])
        np.testing.assert_array_equal(got[1], j[new])
        assert new[flip].any() and (~new[flip]).any()
        keep = new


def test_a_pair_that_went_is_checked_again_when_its_bubble_jumps_back():
    """A pair that stopped overlapping (its flag changed since the full pass), then its
    bubble jumps most of the way back in one call: it overlaps again, though its bubble is
    now nearer the pass than when it went. The window of pairs checked again is the
    farthest drift of any call since the pass, not the present one."""
    rng = np.random.default_rng(8)
    p = rng.uniform(-0.2, 0.2, (200, 3))
    r = rng.uniform(0.03, 0.05, 200)
    alive = np.ones(200, bool)
    i, j = brute_force_overlaps(p, r)
    gap = np.linalg.norm(p[j] - p[i], axis=1) - r[i] - r[j]
    q = np.argmax(np.where(gap < 0, gap, -np.inf))         # the shallowest overlap
    assert -1e-4 < gap[q] < 0
    finder = NeighbourList(r)
    finder.overlapping(p, alive)
    unit = (p[j[q]] - p[i[q]]) / np.linalg.norm(p[j[q]] - p[i[q]])
    for shift in (1.5 * abs(gap[q]), 0.1 * abs(gap[q])):  # apart, then back: overlapping
        moved = p.copy()
        moved[j[q]] += shift * unit
        pairs = finder.overlapping(moved, alive)
        for got, want in zip(pairs, brute_force_overlaps(moved, r)):
            np.testing.assert_array_equal(got, want)         # sorted, as a full pass gives
        assert ((i[q], j[q]) in set(zip(*pairs))) == (shift < abs(gap[q]))
        assert finder.last_change is not None and len(finder.last_change[0]) == 1
    # many at once: the foam spread out and drawn in again, each within the margin
    for scale in (1.0 + 1e-3, 1.0 - 1e-3, 1.0 + 5e-4):
        moved = p * scale
        pairs = finder.overlapping(moved, alive)
        for got, want in zip(pairs, brute_force_overlaps(moved, r)):
            np.testing.assert_array_equal(got, want)
        assert len(finder.last_change[0]) > 1
    assert finder.list_builds == 1


@pytest.mark.parametrize("seed", range(4))
def test_visible_walls_agree_with_dense_sampling(seed):
    rng = np.random.default_rng(seed)
    n = 14
    p = rng.uniform(-0.06, 0.06, (n, 3))
    r = rng.uniform(0.03, 0.05, n)
    i, j = brute_force_overlaps(p, r)
    exact = visible_walls(p, r, i, j)
    sampled = sampled_visibility(p, r, i, j, seed=seed)
    # sampling can miss a sliver of a face but never sees one that is not there
    assert not np.any(sampled & ~exact)
    assert np.mean(exact == sampled) > 0.95
    assert exact.sum() < len(exact)          # the crowd hides some walls


@pytest.mark.parametrize("seed", range(3))
def test_face_shares_agree_with_dense_sampling(seed):
    """The exact face area (Green's theorem on disk ∩ half-planes) against sampled disks."""
    rng = np.random.default_rng(10 + seed)
    p = rng.uniform(-0.06, 0.06, (14, 3))
    r = rng.uniform(0.03, 0.05, 14)
    i, j = brute_force_overlaps(p, r)
    exact = face_shares(p, r, i, j)
    sampled = sampled_shares(p, r, i, j, seed=seed)
    # 40,000 samples: standard error <= 0.0025
    assert np.max(np.abs(exact - sampled)) < 0.012
    partly = (exact > 0.05) & (exact < 0.95)
    assert partly.sum() >= 3                      # faces that are really cut, not only all or none
    # and a face has area exactly where the visible-wall test sees one (up to slivers)
    differ = (exact > 0) != visible_walls(p, r, i, j)
    assert np.all(exact[differ] < 1e-6)


# One face of a settling 1,000-bubble foam (the wall's own coordinates): a sliver between
# two deep cuts, with another line crossing the circle within 1e-7 of the sliver's corner.
# Deciding which crossings start an arc with a tolerance once counted an arc twice here
# (share 0.987 instead of 0.0055) and the spring jumped to full strength in one step.
SLIVER_G = [[-0.770716988808993, -0.637177622928802], [0.14310015593013395, 0.9897082122387241],
    [-0.06532228110545907, 0.9978642190153826], [-0.9705374718110944, 0.24095023513275354],
    [-0.9655704873270786, -0.260141565311943], [-0.488340358701143, -0.8726532496150111],
    [-0.5752904024681713, 0.8179492360947648], [-0.6569698718523829, -0.7539168306108199],
    [-0.44872432037859433, -0.8936702324128116], [0.48765461339949573, 0.8730366418600015],
    [0.9480593229708928, 0.31809357134021493], [-0.9988426910851621, 0.04809655357456857],
    [-0.9653152597799055, 0.26108705298435125], [-0.736791198947816, 0.6761203510862839]]
SLIVER_S = [-0.01841905095954375, 0.0009753975137336625, 0.010164729668000524, 0.019068848623742148,
    0.020071894989222933, 0.021791362876608718, 0.024348717109542176, 0.026394315514944755,
    0.027921449309459445, 0.029684327076607724, 0.029807015334501648, 0.03157968733278896,
    0.032300362643442534, 0.03249133997565928]
SLIVER_RHO = 0.032909035684413564


def test_face_area_of_a_sliver_with_a_line_grazing_its_corner():
    G, S = np.array(SLIVER_G), np.array(SLIVER_S)
    exact = face_fraction(G[None], S[None], np.array([SLIVER_RHO]), np.array([1.15e-7]))[0]
    rng = np.random.default_rng(0)
    samples = 400_000
    rad = SLIVER_RHO * np.sqrt(rng.uniform(0, 1, samples))
    ang = rng.uniform(0, 2 * np.pi, samples)
    y = np.stack([rad * np.cos(ang), rad * np.sin(ang)], 1)
    sampled = np.mean(np.all(y @ G.T <= S, axis=1))
    assert 0.004 < sampled < 0.007                     # a sliver indeed
    assert abs(exact - sampled) < 6e-4                 # ~5 standard errors of the sampling


def test_spring_weights_fade_with_the_face_instead_of_switching():
    """model.md §7: a spring must not switch on and off. A third bubble slides across the
    wall of two others: the visible flag flips once, the weight falls smoothly to 0."""
    r = np.array([0.05, 0.05, 0.05])
    base = np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0], [0.025, 0.0, 0.0]])
    i, j = np.array([0, 0, 1]), np.array([1, 2, 2])
    # the cut sweeps fastest at the end (the bisector runs off as y -> 0): sample finely there
    heights = np.concatenate([np.linspace(0.09, 0.012, 100), np.linspace(0.012, 0.0, 3000)])
    weights, shares, flags = [], [], []
    for y in heights:
        p = base + [[0, 0, 0], [0, 0, 0], [0, y, 0]]
        weights.append(face_weights(p, r, i, j)[0])
        shares.append(face_shares(p, r, i, j)[0])
        flags.append(visible_walls(p, r, i, j)[0])
    weights, shares, flags = np.array(weights), np.array(shares), np.array(flags)
    assert weights[0] == 1.0 and weights[-1] == 0.0 and flags[0] and not flags[-1]
    assert np.count_nonzero(np.diff(flags.astype(int))) == 1        # the flag switches once
    assert np.max(np.abs(np.diff(shares[100:]))) < 2e-3              # the face shrinks smoothly
    assert np.max(np.abs(np.diff(weights))) < 0.1                    # and so does the weight
    assert np.count_nonzero((weights > 0.01) & (weights < 0.99)) > 50
    # full springs on real faces: area from FACE_RAMP x π r_min² on (the disk is 3/4 of that)
    rho2 = wall_planes(base, r, i[:1], j[:1])[2][0]
    area = shares * rho2 / 0.05 ** 2
    assert np.all(weights[area >= FACE_RAMP] == 1.0) and np.all(weights[area < FACE_RAMP] < 1.0)


def test_spring_of_a_bubble_coming_out_of_another_does_not_jump():
    """A small sphere inside a large one has no circle of contact and no face: its face
    weight is 0, as it is just outside, where the disk is tiny (a held pair weighed 1, and
    the weight jumped to 0 as the sphere came out: a bubble of the 10k bench foam was
    thrown 0.2 radii in one step). The squeeze rule pushes it out all the while."""
    r = np.array([0.06, 0.02])
    inside = r[0] - r[1]                                    # d below this: sphere 1 held
    d = inside + np.linspace(-2e-4, 4e-4, 601)              # the ramp is ~1.5e-4 wide here
    i, j = np.array([0]), np.array([1])
    weights = np.array([face_weights(np.array([[0, 0, 0], [x, 0, 0]]), r, i, j)[0] for x in d])
    assert np.all(weights[d < inside] == 0.0)
    assert weights[-1] == 1.0 and np.max(np.abs(np.diff(weights))) < 0.02   # no jump at the surface
    for x in d[::60]:
        p = np.array([[0, 0, 0], [x, 0, 0]])
        _, _, w = SpringSet(r, i, j, face_weights(p, r, i, j)).at(p)
        assert len(w) == 1 and w[0] == 1.0                  # squeezed far below L: pushes in full


def test_the_squeeze_scan_finds_the_soft_pairs_near_their_rest_length():
    """springs._slack_below (the spring set's scan of its soft pairs) against numpy: the
    pairs whose slack |p_j - p_i| - L_ij is under the margin, and those slacks, exactly."""
    from foamcli.sim.springs import _slack_below
    rng = np.random.default_rng(8)
    n = 400
    p = rng.uniform(0.0, 0.5, (n, 3))
    r = rng.uniform(0.03, 0.06, n)
    i, j = NeighbourList(r).overlapping(p, np.ones(n, bool))
    soft = np.flatnonzero(rng.random(len(i)) < 0.7)
    slack = np.linalg.norm(p[j[soft]] - p[i[soft]], axis=1) - rest_length(r[i[soft]], r[j[soft]])
    for margin in (-0.02, 0.0, 0.003, 1.0):
        got, got_slack = _slack_below(p, r, i, j, soft, margin)
        below = slack < margin
        np.testing.assert_array_equal(got, soft[below])
        np.testing.assert_allclose(got_slack, slack[below], rtol=0, atol=1e-15)
    assert 0 < len(_slack_below(p, r, i, j, soft, 0.0)[0]) < len(soft)


def test_new_face_weights_keep_the_spring_arrays_while_no_face_comes_or_goes():
    """SpringSet.with_faces: where some weights change but no face appears or vanishes,
    the springs are the same, and so are their pair arrays (the very objects: the
    solver keeps its per-pair terms and matrix layout on identity). Where a face comes
    or goes, the springs are made anew. Either way they equal a fresh set's, squeezed
    pairs included."""
    model = build_model(scene("foam: [{count: 200, radius: [0.04, 0.06], seed: 7}]"))
    p, r = model.p0.copy(), model.radii
    i, j = brute_force_overlaps(p, r)
    face = face_weights(p, r, i, j)
    i, j = i[face > 0], j[face > 0]                           # no pair without a face yet
    face = face[face > 0]
    p[j[0]] = p[i[0]] + 0.5 * (p[j[0]] - p[i[0]])           # one pair squeezed in full
    rng = np.random.default_rng(1)
    for squeezed in (False, True):
        q = p if squeezed else model.p0
        old = SpringSet(r, i, j, face)
        before = old.at(q)
        changed = np.sort(rng.choice(len(i), 30, replace=False))
        same = face.copy()
        same[changed] = np.clip(same[changed] * rng.uniform(0.5, 1.0, 30), 1e-3, 1.0)
        kept = old.with_faces(same, changed).at(q)
        fresh = SpringSet(r, i, j, same).at(q)
        assert kept[0] is before[0] and kept[1] is before[1]
        for a, b in zip(kept, fresh):
            np.testing.assert_array_equal(a, b)
        gone = same.copy()
        gone[changed[:3]] = 0.0                                # three faces vanish
        made = old.with_faces(same, changed).with_faces(gone, changed[:3]).at(q)
        fresh = SpringSet(r, i, j, gone).at(q)
        assert made[0] is not before[0] and len(made[0]) < len(before[0])
        for a, b in zip(made, fresh):
            np.testing.assert_array_equal(a, b)
        # the same, the weights written in place, the old ones handed over (the finder's
        # way): the soft pairs are kept while none of the changed became or stopped being soft
        own = SpringSet(r, i, j, face.copy())
        own.at(q)
        soft = np.sort(rng.choice(np.flatnonzero(face < 1.0), 20, replace=False))
        was = own.face[soft].copy()
        own.face[soft] *= 0.5                                  # soft still
        kept = own.with_faces(own.face, soft, was)
        assert kept.soft is own.soft
        for a, b in zip(kept.at(q), SpringSet(r, i, j, own.face.copy()).at(q)):
            np.testing.assert_array_equal(a, b)
        was = kept.face[changed[:3]].copy()
        kept.face[changed[:3]] = 1.0                           # three faces grow in full
        made = kept.with_faces(kept.face, changed[:3], was)
        fresh_set = SpringSet(r, i, j, kept.face.copy())
        np.testing.assert_array_equal(made.soft, fresh_set.soft)
        for a, b in zip(made.at(q), fresh_set.at(q)):
            np.testing.assert_array_equal(a, b)


def test_grown_foam_comes_to_rest():
    """A switched spring has no equilibrium at its switch: under the visible-wall test alone
    a random foam kept ~800 spring changes per 25 steps forever. With springs that fade
    with their faces it comes to rest: nothing moves, no spring changes, and the finder
    stops deciding walls again (every decision is reused: the fast step of a settled foam).

    Not every grown foam does (README, known gaps): of this scene's seeds 1-9, three still
    moved at step 1,000, before and after the squeeze stiffening (sim/springs.py), not
    the same three. This one's largest move fell below 1e-7 radii a step near step 500
    before it, near step 810 since (1.2e-8 at 950)."""
    model = build_model(scene("""
        simulation: {gravity: false, stiffness: 50, damping: {viscous: 0.5, laplacian: 0.5},
                     volume: free-radius}
        foam: [{count: 300, radius: [0.04, 0.06], seed: 5}]
    """))
    from foamcli.sim.solver import FoamSolver
    from foamcli.sim.model import initial_state
    state, solver = initial_state(model), FoamSolver(model)
    sets, moves = [], []
    for step in range(1000):
        before = state.p
        state = solver.step(state)
        if step == 950:
            evaluations = solver.finder.visibility_evaluations
        if step >= 950:
            sets.append(set(zip(*(a.tolist() for a in solver.pairs))))
            moves.append(np.max(np.linalg.norm(state.p - before, axis=1) / model.radii))
    changes = sum(len(a ^ b) for a, b in zip(sets, sets[1:]))
    assert changes == 0, f"{changes} spring changes in 50 steps"
    assert max(moves) < 1e-7, f"still moving {max(moves):.1e} radii a step"
    assert solver.finder.visibility_evaluations == evaluations
    packed = packed_radius_of_gyration(model.radii)                          # and not collapsed
    assert 0.85 * packed < radius_of_gyration(state.p) < 1.25 * packed


def test_a_bubble_with_no_wall_is_squeezed_back_out():
    """A small bubble between two large ones: both its walls are cut away (no face, no
    face spring). The squeeze rule's pushing springs move it out until it has faces."""
    sc = scene("""
        simulation: {gravity: false, steps: 300, stiffness: 50, damping: {viscous: 0.5, laplacian: 0.5}}
        bubbles:
          - {position: [-0.05, 0, 0], radius: 0.06}
          - {position: [0.05, 0, 0], radius: 0.06}
          - {position: [0, 0.005, 0], radius: 0.02}
    """)
    model = build_model(sc)
    r = model.radii
    i, j = brute_force_overlaps(model.p0, r)
    assert list(face_weights(model.p0, r, i, j)) == [1.0, 0.0, 0.0]            # walls cut away
    end = simulate(sc).positions[-1]
    i, j = brute_force_overlaps(end, r)
    assert end[2, 1] > 0.025                                                  # pushed out
    assert np.all(face_weights(end, r, i, j) == 1.0)                          # with its faces


def test_wall_behind_a_neighbour_is_hidden():
    # three equal bubbles on a line: the outer two overlap, but their wall lies inside the middle one
    p = np.array([[0.0, 0, 0], [0.04, 0, 0], [0.08, 0, 0]])
    r = np.full(3, 0.05)
    i, j = brute_force_overlaps(p, r)
    vis = dict(zip(zip(i, j), visible_walls(p, r, i, j)))
    assert vis[(0, 1)] and vis[(1, 2)] and not vis[(0, 2)]


def test_cube_formation_walls_do_not_flicker_with_tiny_motion():
    """Knife-edge of model.md §7: the wall decision must not depend on 1e-12 perturbations."""
    from foamcli.sim.formations import formation_normals
    r = 0.05
    p = np.vstack([formation_normals("cube") * rest_length(r, r), [[0, 0, 0]]])
    radii = np.full(7, r)
    i, j = brute_force_overlaps(p, radii)
    base = visible_walls(p, radii, i, j)
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = p + rng.normal(0, 1e-12, p.shape)
        assert np.array_equal(visible_walls(q, radii, i, j), base)
    centre_walls = base[(i == 6) | (j == 6)]
    assert centre_walls.sum() == 6


FOAM_500 = """
    simulation: {{steps: {steps}, gravity: false, contacts: {rule}, stiffness: 50,
                  damping: {{viscous: 0.5, laplacian: 0.5}}, volume: free-radius}}
    foam: [{{count: 500, radius: [0.04, 0.06], seed: 4}}]
"""


def packed_radius_of_gyration(radii):
    """Rg of a ball holding the bubbles at the Plateau spacing of a packed foam (FCC, nn = L ≈ r)."""
    volume = np.sum(radii ** 3) / np.sqrt(2.0)
    ball = (3 * volume / (4 * np.pi)) ** (1 / 3)
    return np.sqrt(3 / 5) * ball


def test_500_bubble_foam_settles_without_collapsing():
    tr = simulate(scene(FOAM_500.format(steps=150, rule="walls")), every=50)
    packed = packed_radius_of_gyration(tr.radii)
    final = radius_of_gyration(tr.positions[-1])
    assert 0.85 * packed < final < 1.25 * packed
    # and it has settled: the size hardly changes over the last records
    assert abs(radius_of_gyration(tr.positions[-2]) - final) < 0.03 * final


def test_500_bubble_foam_with_overlap_rule_collapses():
    """Records what the thesis's rule does to the same start (model.md §7): it collapses."""
    tr = simulate(scene(FOAM_500.format(steps=150, rule="overlap")), every=50)
    packed = packed_radius_of_gyration(tr.radii)
    final = radius_of_gyration(tr.positions[-1])
    assert final < 0.4 * packed
    p = tr.positions[-1]
    finder = NeighbourList(tr.radii)
    i, _ = finder.overlapping(p, np.ones(len(p), bool))
    assert len(i) > 0.9 * len(p) * (len(p) - 1) / 2       # nearly every pair in contact


def test_grown_foam_is_connected_without_deep_overlaps():
    model = build_model(scene("foam: [{count: 200, radius: [0.02, 0.05], center: [1, 2, 3]}]"))
    p, r = model.p0, model.radii
    i, j = brute_force_overlaps(p, r)
    # connected: one component in the overlap graph
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components
    g = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(len(p), len(p)))
    assert connected_components(g, directed=False)[0] == 1
    assert np.all(np.linalg.norm(p[j] - p[i], axis=1) >= 0.96 * rest_length(r[i], r[j]))
    np.testing.assert_allclose(p.mean(axis=0), [1, 2, 3], atol=1e-12)
    assert np.all((r >= 0.02) & (r <= 0.05))


def test_a_foam_is_numbered_along_a_space_filling_curve():
    """spatial_order: the corners of a cube in Z order (x the lowest bit); a grown foam's
    touching bubbles have nearby numbers, far nearer than in a random numbering."""
    from foamcli.sim.foam import spatial_order
    corners = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], float)
    shuffled = np.random.default_rng(0).permutation(8)
    assert np.array_equal(shuffled[spatial_order(corners[shuffled])], np.arange(8))
    model = build_model(scene("foam: [{count: 2000, radius: [0.04, 0.06], seed: 2}]"))
    i, j = ContactFinder(model.radii, "overlap").find(model.p0, np.ones(2000, bool))
    gap = np.median(j - i)
    rng = np.random.default_rng(1)
    shuffled = rng.permutation(2000)[np.stack([i, j])]
    assert gap < 0.1 * np.median(np.abs(shuffled[1] - shuffled[0])), gap


def test_faces_of_some_pairs_are_those_of_the_whole_foam():
    """The finder re-decides only the pairs near bubbles that moved: the walls of some
    pairs, cut by the bubbles of all the pairs, are those of the whole foam."""
    model = build_model(scene("foam: [{count: 300, radius: [0.04, 0.06], seed: 3}]"))
    p, r = model.p0, model.radii
    i, j = brute_force_overlaps(p, r)
    full = face_shares(p, r, i, j)
    subset = np.arange(0, len(i), 3)
    part = face_shares(p, r, i, j, subset=subset)
    assert 0 < np.count_nonzero(full[subset] < 1.0)      # some of them are cut
    np.testing.assert_allclose(part, full[subset], rtol=0, atol=1e-12)
