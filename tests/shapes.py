"""Shapes for the tests: a bubble's cell walls, and how far a cell is from a polyhedron."""
import numpy as np

from foamcli.sim.contacts import ContactFinder
from foamcli.sim.formations import formation_normals
from foamcli.walls.planes import wall_planes


def cell_walls(p: np.ndarray, radii: np.ndarray, alive: np.ndarray, index: int):
    """Visible walls of bubble ``index``: unit normals (k, 3) and distances from its centre (k,)."""
    i, j = ContactFinder(radii, "walls").find(p, alive)
    mine = (i == index) | (j == index)
    other = np.where(i[mine] == index, j[mine], i[mine])
    me = np.full(len(other), index)
    n, c, _ = wall_planes(p, radii, me, other)
    return n, c


def shape_error(kind: str, normals: np.ndarray, distances: np.ndarray):
    """How far a cell is from the formation's polyhedron.

    Returns (wall count - face count, largest angle in degrees between a face normal
    and its nearest wall normal, spread of wall distances max/min - 1).
    """
    faces = formation_normals(kind)
    if len(normals) == 0:
        return -len(faces), 180.0, np.inf
    cos = np.clip(faces @ normals.T, -1.0, 1.0)
    worst = float(np.degrees(np.arccos(cos.max(axis=1))).max())
    spread = float(distances.max() / distances.min() - 1.0)
    return len(normals) - len(faces), worst, spread


def monte_carlo_cells(p: np.ndarray, R: np.ndarray, samples: int, rng, curved: bool = True):
    """Cell volumes (n,) and their standard errors by sampling points, independent of the
    exact formulas (walls/cells.py): a point belongs to the bubble of least power
    |x - p|² - R² (flat walls: the power diagram cut by the spheres); with ``curved``, a
    point of the larger bubble's side that lies inside the Laplace cap of a wall, over
    that wall's face, goes to the smaller bubble. Each ball is sampled uniformly and a
    point counts 1 / (the balls holding it), so that overlaps are not counted twice."""
    n = len(R)
    vol = np.zeros(n)
    sq = np.zeros(n)
    for b in range(n):
        x = rng.normal(size=(samples, 3))
        x /= np.linalg.norm(x, axis=1, keepdims=True)
        x = p[b] + x * R[b] * rng.uniform(0.0, 1.0, (samples, 1)) ** (1.0 / 3.0)
        power = np.sum((x[:, None, :] - p[None]) ** 2, axis=2) - R[None] ** 2
        owner = np.argmin(power, axis=1)
        if curved:
            owner = _lens_owner(x, owner, p, R, power)
        holders = np.sum(power <= 0.0, axis=1)
        weight = 4.0 / 3.0 * np.pi * R[b] ** 3 / samples / holders
        vol += np.bincount(owner, weight, n)
        sq += np.bincount(owner, weight ** 2, n)
    # standard error of the sum of per-sample contributions (a crude, safe bound)
    return vol, np.sqrt(sq)


def _lens_owner(x, owner, p, R, power):
    """The owners after the curved walls take their lenses (see monte_carlo_cells)."""
    owner = owner.copy()
    n = len(R)
    for b in range(n):
        for k in range(n):
            if k == b or not R[k] < R[b]:
                continue
            d = np.linalg.norm(p[k] - p[b])
            if d >= R[b] + R[k] or d <= R[b] - R[k]:
                continue
            nrm = (p[k] - p[b]) / d
            c = (R[b] ** 2 - R[k] ** 2 + d * d) / (2 * d)
            rho2 = R[b] ** 2 - c * c
            centre = p[b] + c * nrm
            kappa = (R[b] - R[k]) / (R[b] * R[k])
            wall_r = 1.0 / kappa
            wall_c = centre + nrm * np.sqrt(wall_r ** 2 - rho2)       # on the smaller side
            mine = owner == b
            side = (x[mine] - centre) @ nrm
            inside = np.sum((x[mine] - wall_c) ** 2, axis=1) < wall_r ** 2
            y = x[mine] - side[:, None] * nrm                          # onto the plane
            py = np.sum((y[:, None, :] - p[None]) ** 2, axis=2) - R[None] ** 2
            on_face = (py.min(axis=1) >= py[:, b] - 1e-15) & (np.sum((y - centre) ** 2, axis=1) <= rho2)
            flip = np.flatnonzero(mine)[(side < 0) & inside & on_face]
            owner[flip] = k
    return owner
