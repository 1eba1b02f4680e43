"""The squeeze rule's springs (sim/springs.py) in the implicit step: their Jacobian has
the squeeze weight's own change with length, and a light bubble held by squeezes alone
comes to rest instead of hopping to and fro every step."""
import numpy as np
import pytest

from foamcli.sim.forces import Springs, degrees, laplacian_weights, rest_length
from foamcli.sim.model import default_mass
from foamcli.sim.springs import SQUEEZE, SpringSet
from foamcli.sim.system import BlockAssembler


def squeezed_cluster(seed):
    """A chain of bubbles, each squeezed part way onto the last (x in (0.1, 0.9), l =
    (1 - SQUEEZE x) L), in random directions; every pair a candidate, face weights 0,
    0.4 or 1 (the chain's pairs 0 or 0.4, so that their squeeze weights move)."""
    rng = np.random.default_rng(seed)
    n = 7
    r = rng.uniform(0.02, 0.05, n)
    p = np.zeros((n, 3))
    for b in range(1, n):
        u = rng.normal(size=3)
        p[b] = p[b - 1] + u / np.linalg.norm(u) * (1.0 - SQUEEZE * rng.uniform(0.1, 0.9)) \
            * rest_length(r[b - 1], r[b])
    i, j = np.triu_indices(n, 1)
    face = rng.choice([0.0, 0.4, 1.0], len(i))
    face[j == i + 1] = rng.choice([0.0, 0.4], n - 1)
    return p, r, i, j, face


def squeeze_of(p, r, i, j):
    """Each pair's x = (L - l) / (SQUEEZE L), unclipped."""
    length = np.linalg.norm(p[j] - p[i], axis=1)
    rest = rest_length(r[i], r[j])
    return (rest - length) / (SQUEEZE * rest)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_squeezed_springs_jacobian_matches_finite_differences(seed):
    """∂f/∂p of the springs at(p) gives, squeeze weights changing with p, against central
    differences: the assembled blocks with ``stiffening`` (jacobian exact), to 1e-6 of
    the largest entry; held fixed (no stiffening) they miss by far more."""
    p, r, i, j, face = squeezed_cluster(seed)
    x = squeeze_of(p, r, i, j)
    partway = (x > 0.05) & (x < 0.95) & (face < 1.0)
    assert partway.sum() >= 6                      # pairs where the squeeze weight moves
    n, k_s, eps = len(p), 40.0, 1e-7
    springs = SpringSet(r, i, j, face)
    a, b, w = springs.at(p)
    stiffening = springs.stiffening

    def force(q):
        a, b, w = SpringSet(r, i, j, face).at(q)
        return Springs(q, r, a, b, w).forces(k_s, n).ravel()

    def jacobian(sigma):
        K = Springs(p, r, a, b, w).stiffness_blocks(k_s, clamped=False, stiffening=sigma)
        J = np.zeros((3 * n, 3 * n))
        for s, (ii, jj) in enumerate(zip(a, b)):
            for row, col in ((ii, jj), (jj, ii)):
                J[3 * row:3 * row + 3, 3 * col:3 * col + 3] += K[s]
                J[3 * row:3 * row + 3, 3 * row:3 * row + 3] -= K[s]
        return J

    fd = np.zeros((3 * n, 3 * n))
    for c in range(3 * n):
        dp = np.zeros(3 * n)
        dp[c] = eps
        fd[:, c] = (force(p + dp.reshape(n, 3)) - force(p - dp.reshape(n, 3))) / (2 * eps)
    J = jacobian(stiffening)
    assert stiffening is not None and np.count_nonzero(stiffening) == partway.sum()
    scale = np.max(np.abs(fd))
    assert np.max(np.abs(J - fd)) <= 1e-6 * scale
    assert np.max(np.abs(jacobian(None) - fd)) > 0.05 * scale


def hop(stiffen: bool, squeeze: float, steps: int = 300):
    """A light bubble (r = 0.021, the scene defaults' mass, k_s, dt and damping) between
    two bubbles of r = 0.05 that do not move (heavy), both pairs with no face, squeezed by
    ``squeeze`` x SQUEEZE L, started off centre; the implicit step (the assembler's
    system, solved exactly) with or without the squeeze stiffening. Returns its largest
    move over the last 20 steps, in radii."""
    r = np.array([0.05, 0.021, 0.05])
    rest = rest_length(r[0], r[1])
    d = (1.0 - SQUEEZE * squeeze) * rest
    p = np.array([[-d, 0, 0], [0.3 * SQUEEZE * rest, 0, 0], [d, 0, 0]])
    v = np.zeros((3, 3))
    m = default_mass(r)
    m[[0, 2]] = 1e6
    h, k_s, c_vis, c_lap = 0.01, 40.0, 0.02, 0.05
    springs = SpringSet(r, np.array([0, 1]), np.array([1, 2]), np.zeros(2))
    assembler = BlockAssembler()
    x = []
    for _ in range(steps):
        i, j, w = springs.at(p)
        deg = degrees(i, j, 3)
        lap = laplacian_weights(i, j, deg)
        lap_sum = np.bincount(i, weights=lap, minlength=3) + np.bincount(j, weights=lap, minlength=3)
        own = m + h * (c_vis + c_lap * (deg > 0)) - h * c_lap * lap_sum
        A, _, f = assembler.system(p, i, j, w, rest_length(r[i], r[j]), k_s, True, h, c_lap, lap,
                                   own, True, springs.stiffening if stiffen else None)
        v = np.linalg.solve(A.toarray(), (m[:, None] * v + h * f).ravel()).reshape(3, 3)
        p = p + h * v
        x.append(p[1, 0])
    return np.max(np.abs(np.diff(x[-20:]))) / r[1]


@pytest.mark.parametrize("squeeze", [0.4, 0.6])
def test_a_bubble_held_by_squeezes_alone_comes_to_rest(squeeze):
    """The free-radius 10,000-bubble foam never settled: light bubbles with no face, held
    by squeezed pairs alone, hopped to and fro every step (0.17 radii) while the step held
    the squeeze weight fixed in its Jacobian. With the weight's change in it, the same
    bubble comes to rest; without, it still hops (the check can fail)."""
    assert hop(True, squeeze) < 1e-9
    assert hop(False, squeeze) > 0.05
