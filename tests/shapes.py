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


def monte_carlo_cells(p: np.ndarray, R: np.ndarray, samples: int, rng, curved: bool = True,
                      flat_pairs=()):
    """Cell volumes (n,) and their standard errors by sampling points, independent of the
    exact formulas (walls/cells.py): a point belongs to the bubble of least power
    |x - p|² - R² (flat walls: the power diagram cut by the spheres); with ``curved``, a
    point of the larger bubble's side that lies inside the Laplace cap of a wall, over
    that wall's face, goes to the smaller bubble. Each ball is sampled uniformly and a
    point counts 1 / (the balls holding it), so that overlaps are not counted twice.
    ``flat_pairs``: (i, j) whose wall stays flat however curved the others are."""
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
            owner = _lens_owner(x, owner, p, R, power, {tuple(sorted(f)) for f in flat_pairs})
        holders = np.sum(power <= 0.0, axis=1)
        weight = 4.0 / 3.0 * np.pi * R[b] ** 3 / samples / holders
        vol += np.bincount(owner, weight, n)
        sq += np.bincount(owner, weight ** 2, n)
    # standard error of the sum of per-sample contributions (a crude, safe bound)
    return vol, np.sqrt(sq)


def _lens_owner(x, owner, p, R, power, flat):
    """The owners after the curved walls take their lenses (see monte_carlo_cells)."""
    owner = owner.copy()
    n = len(R)
    for b in range(n):
        for k in range(n):
            if k == b or not R[k] < R[b] or (min(b, k), max(b, k)) in flat:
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


def film_angles(c1, r1, c2, r2, wall_kappa):
    """The angles (degrees) where two spheres (centres, radii) cross, between the films:
    inside bubble 1 (its outer film and the wall), inside bubble 2, and outside (the two
    outer films). The wall passes through the circle, flat (kappa 0) or a sphere of
    curvature kappa bulging into the larger bubble; all in the plane through both
    centres."""
    c1, c2 = np.asarray(c1, float), np.asarray(c2, float)
    d = np.linalg.norm(c2 - c1)
    e = (c2 - c1) / d
    a = (r1 ** 2 - r2 ** 2 + d ** 2) / (2 * d)
    rho = np.sqrt(r1 ** 2 - a ** 2)
    u = np.cross(e, [0.0, 0.0, 1.0] if abs(e[2]) < 0.9 else [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    x = c1 + a * e + rho * u                           # a point of the circle
    w = np.cross(e, u)

    def tangent(normal, towards):                      # the film's direction in the e-u plane
        t = np.cross(w, normal)
        t /= np.linalg.norm(t)
        return t if t @ towards > 0 else -t
    t1 = tangent((x - c1) / r1, -e + u)
    t2 = tangent((x - c2) / r2, e + u)
    if abs(wall_kappa) * rho < 1e-9:
        nw = e
    else:
        big = c1 if r1 > r2 else c2                    # the wall bulges into the larger bubble
        towards_big = (big - (c1 + a * e)) / np.linalg.norm(big - (c1 + a * e))
        centre = c1 + a * e - towards_big * np.sqrt(1.0 / wall_kappa ** 2 - rho ** 2)
        nw = (x - centre) * abs(wall_kappa)
    tw = tangent(nw, -u)

    def angle(p, q):
        return float(np.degrees(np.arccos(np.clip(p @ q, -1.0, 1.0))))
    return angle(t1, tw), angle(t2, tw), angle(t1, t2)
