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


def monte_carlo_cells(p: np.ndarray, R: np.ndarray, samples: int, rng, caps=None):
    """Cell volumes (n,) and their standard errors by sampling points, independent of the
    exact formulas (walls/cells.py): a point belongs to the bubble of least power
    |x - p|² - R² (flat walls: the power diagram cut by the spheres); with ``caps``
    ((i, j, kappa, rim2) for each curved wall: its curvature, > 0 bulging into j, and the
    squared radius of the circle in its plane that its sphere passes through), a point of
    the bubble it bulges into that lies inside the wall's sphere, over the wall's face,
    goes to the other (and one of the other's between the plane and the sphere where it
    dips below the plane, beyond the circle, to the first). Each ball is sampled uniformly and a point counts 1 / (the balls
    holding it), so that overlaps are not counted twice."""
    n = len(R)
    vol = np.zeros(n)
    sq = np.zeros(n)
    for b in range(n):
        x = rng.normal(size=(samples, 3))
        x /= np.linalg.norm(x, axis=1, keepdims=True)
        x = p[b] + x * R[b] * rng.uniform(0.0, 1.0, (samples, 1)) ** (1.0 / 3.0)
        power = np.sum((x[:, None, :] - p[None]) ** 2, axis=2) - R[None] ** 2
        owner = np.argmin(power, axis=1)
        if caps is not None:
            owner = _lens_owner(x, owner, p, R, caps)
        holders = np.sum(power <= 0.0, axis=1)
        weight = 4.0 / 3.0 * np.pi * R[b] ** 3 / samples / holders
        vol += np.bincount(owner, weight, n)
        sq += np.bincount(owner, weight ** 2, n)
    # standard error of the sum of per-sample contributions (a crude, safe bound)
    return vol, np.sqrt(sq)


def _lens_owner(x, owner, p, R, caps):
    """The owners after the curved walls take their lenses (see monte_carlo_cells)."""
    owner = owner.copy()
    for a, b, kappa, rim2 in caps:
        a, b = int(a), int(b)
        if kappa == 0.0:
            continue
        high, low = (a, b) if kappa > 0 else (b, a)       # the wall bulges into low
        d = np.linalg.norm(p[high] - p[low])
        nrm = (p[high] - p[low]) / d
        c = (R[low] ** 2 - R[high] ** 2 + d * d) / (2 * d)
        centre = p[low] + c * nrm
        wall_r = 1.0 / abs(kappa)
        wall_c = centre + nrm * np.sqrt(wall_r ** 2 - rim2)      # on the high side
        depth = np.sqrt(wall_r ** 2 - rim2)
        flips = []
        for this, to in ((low, high), (high, low)):
            mine = np.flatnonzero(owner == this)
            side = (x[mine] - centre) @ nrm
            inside = np.sum((x[mine] - wall_c) ** 2, axis=1) < wall_r ** 2
            y = x[mine] - side[:, None] * nrm                      # onto the plane
            py = np.sum((y[:, None, :] - p[None]) ** 2, axis=2) - R[None] ** 2
            on_face = (py.min(axis=1) >= py[:, low] - 1e-15) & (py[:, low] <= 0.0)
            # low's side, inside the sphere (the cap within its circle); high's side,
            # outside it short of its centre (the sphere beyond the circle dips below)
            moved = (side < 0) & inside if this == low else (side > 0) & ~inside & (side < depth)
            flips.append((mine[moved & on_face], to))
        for at, to in flips:
            owner[at] = to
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


def numpy_caps(R, weight, rim_weight, P, i, j, f):
    """walls/cellpass.cap_pass in numpy, for the faces (i, j) of FaceGeometry f (faces
    with area only): their curvatures, rims² and lenses, (b,) each (the test's oracle)."""
    from foamcli.walls.cells import MAX_BEND
    from foamcli.walls.measure import lens_series

    rho2 = np.maximum(R[i] ** 2 - f.h_i ** 2, 0.0)
    rim = np.minimum(rim_weight[i], rim_weight[j])
    rim2 = rim * rho2 + (1.0 - rim) * f.area / np.pi
    laplace = (R[j] - R[i]) / (R[i] * R[j])            # signed like kappa
    # a free wall keeps its Laplace cap (|κ_L| rho < 1 always); others bend at most MAX_BEND
    bound = np.maximum(MAX_BEND / np.maximum(np.sqrt(np.maximum(rho2, rim2)), 1e-300), np.abs(laplace))
    kappa = np.clip(P[i] - P[j], -bound, bound)
    t = np.minimum(weight[i], weight[j])
    lens = (lens_series(kappa, rho2, f.area, f.polar, f.quartic)
            + t * (np.sign(laplace) * f.lens - lens_series(laplace, rho2, f.area, f.polar, f.quartic)))
    k2 = kappa * kappa
    shift = (rim2 - rho2) * kappa / (np.sqrt(np.maximum(1.0 - k2 * rho2, 0.0))
                                     + np.sqrt(np.maximum(1.0 - k2 * rim2, 0.0)))
    return kappa, rim2, lens + f.area * shift
