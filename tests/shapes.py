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
