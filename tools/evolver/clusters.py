"""Surface Evolver input files for the clusters foamsim's volume preservation is checked
against (issue 17): each bubble a body of prescribed volume, started as a convex polyhedron
of the cluster's topology, so that Evolver's minimisation of the film area finds the
cluster's shape. Run by run_evolver.py; the results are stored as data in
tests/references/evolver.json, so the tests need no Evolver.

The bubbles' free radius is 1 (volume 4/3 π), the 1:0.6 double's small one 0.6.
"""
from __future__ import annotations

import itertools
import math

import numpy as np

V1 = 4.0 / 3.0 * math.pi


def box(lo, hi):
    """The six faces of an axis-aligned box, each a list of corner points."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    c = [(x, y, z) for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)]
    faces = [[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4], [1, 3, 7, 5]]
    return [[c[k] for k in f] for f in faces]


def double(v0: float, v1: float):
    """Two boxes of volumes v0, v1 sharing a unit-square-ish face at x = 0."""
    s = v0 ** (1 / 3)
    a0, a1 = v0 / s ** 2, v1 / s ** 2
    return [box((-a0, 0, 0), (0, s, s)), box((0, 0, 0), (a1, s, s))], [v0, v1]


def triple(v: float):
    """Three prisms of volume v around a vertical axis, each a 120° wedge of a hexagon."""
    h = v ** (1 / 3)
    area = v / h                                      # each wedge: a rhombus of this area
    rim = math.sqrt(2 * area / (3 * math.sqrt(3) / 2) * 1.0)   # hexagon of side rim, in 3 rhombi
    pts = [(rim * math.cos(math.pi / 3 * k), rim * math.sin(math.pi / 3 * k)) for k in range(6)]
    bodies = []
    for k in range(3):
        poly = [(0.0, 0.0), pts[2 * k], pts[2 * k + 1], pts[(2 * k + 2) % 6]]
        bodies.append(prism(poly, 0.0, h))
    return bodies, [v, v, v]


def prism(poly, z0, z1):
    """The faces of a vertical prism over a convex polygon (list of (x, y))."""
    bottom = [(x, y, z0) for x, y in poly]
    top = [(x, y, z1) for x, y in poly]
    sides = [[bottom[k], bottom[(k + 1) % len(poly)], top[(k + 1) % len(poly)], top[k]]
             for k in range(len(poly))]
    return [bottom, top] + sides


def cube_show(v: float):
    """1 + 6 bubbles: a centre cube of volume v and six frustums between its faces and
    those of a larger cube, each of volume v (the outer bubbles touch each other along the
    12 diagonal walls from the centre's edges)."""
    a = v ** (1 / 3) / 2                              # centre cube [-a, a]³
    b = (7 * v) ** (1 / 3) / 2                        # outer cube [-b, b]³
    inner = [np.array(p) for p in itertools.product((-a, a), repeat=3)]
    bodies = [box((-a, -a, -a), (a, a, a))]
    for axis in range(3):
        for sign in (-1, 1):
            near = [p for p in inner if p[axis] * sign > 0]
            far = [p * (b / a) for p in near]
            # the square faces, ordered around their axis
            def ring(points):
                c = np.mean(points, axis=0)
                u, w = [k for k in range(3) if k != axis]
                return sorted(points, key=lambda p: math.atan2(p[w] - c[w], p[u] - c[u]))
            near, far = ring(near), ring(far)
            faces = [[tuple(p) for p in near], [tuple(p) for p in far]]
            for k in range(4):
                faces.append([tuple(near[k]), tuple(near[(k + 1) % 4]), tuple(far[(k + 1) % 4]),
                              tuple(far[k])])
            bodies.append(faces)
    return bodies, [v] * 7


def datafile(bodies, volumes) -> str:
    """An Evolver datafile for bodies given as lists of faces (corner points): shared
    vertices, edges and faces found by their coordinates, each face oriented outwards
    from the first body that has it."""
    verts, edges, faces = {}, {}, {}
    face_rows, body_rows = [], []

    def vid(p):
        key = tuple(round(float(c), 9) for c in p)
        if key not in verts:
            verts[key] = len(verts) + 1
        return verts[key]
    for body, faces_of in enumerate(bodies):
        centroid = np.mean([np.mean(f, axis=0) for f in faces_of], axis=0)
        signed = []
        for f in faces_of:
            pts = np.array(f, float)
            normal = np.cross(pts[1] - pts[0], pts[2] - pts[0])
            ids = [vid(p) for p in f]
            if normal @ (pts.mean(axis=0) - centroid) < 0:
                ids = ids[::-1]
            key = frozenset(ids)
            if key not in faces:
                loop = []
                for a_, b_ in zip(ids, ids[1:] + ids[:1]):
                    ek = (min(a_, b_), max(a_, b_))
                    if ek not in edges:
                        edges[ek] = len(edges) + 1
                    loop.append(edges[ek] if a_ < b_ else -edges[ek])
                faces[key] = (len(faces) + 1, ids)
                face_rows.append(" ".join(map(str, loop)))
                signed.append(faces[key][0])
            else:
                fid, first = faces[key]
                same = first[(first.index(ids[0]) + 1) % len(first)] == ids[1]
                signed.append(fid if same else -fid)
        body_rows.append(" ".join(map(str, signed)) + f" volume {volumes[body]:.12g}")
    out = ["// made by tools/evolver/clusters.py", "", "vertices"]
    out += [f"{k} {x:.9g} {y:.9g} {z:.9g}" for (x, y, z), k in verts.items()]
    out += ["", "edges"] + [f"{k} {a} {b}" for (a, b), k in edges.items()]
    out += ["", "faces"] + [f"{k + 1} {row}" for k, row in enumerate(face_rows)]
    out += ["", "bodies"] + [f"{k + 1} {row}" for k, row in enumerate(body_rows)]
    return "\n".join(out) + "\n"


CLUSTERS = {
    "double": double(V1, V1),
    "triple": triple(V1),
    "double-1-0.6": double(V1, V1 * 0.6 ** 3),
    "cube-show": cube_show(V1),
}
