"""Run Surface Evolver (Debian's evolver-nox) on the clusters of clusters.py and store
what the tests compare foamsim against in tests/references/evolver.json:

- each bubble's outer surface fitted with a sphere (centre, radius: least squares over its
  free facets' vertices), their centres' distances;
- each wall between two bubbles fitted with a sphere (radius; a flat wall fits a huge one);
- the angles between the films where they meet (from the fitted spheres, at the circle
  where the two bubbles' spheres cross);
- for the cube show, the distance from the cluster's centre to the middle of each face of
  the centre cell (the vertex of the face nearest its axis).

    apt-get install evolver-nox && python tools/evolver/run_evolver.py

The relaxation (relax.cmd): refine and evolve, equiangulate and average vertices, then
conjugate gradients, five refinements in all (each film some thousands of facets).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
from clusters import CLUSTERS, datafile  # noqa: E402

OUT = os.path.join(ROOT, "tests", "references", "evolver.json")


def run(name: str, work: str) -> dict:
    bodies, volumes = CLUSTERS[name]
    fe = os.path.join(work, name + ".fe")
    with open(fe, "w") as fh:
        fh.write(datafile(bodies, volumes))
    res = subprocess.run(["evolver", "-x", "-f", os.path.join(HERE, "relax.cmd"), fe],
                         capture_output=True, text=True, timeout=3600)
    facets, bodies_out = [], {}
    for line in res.stdout.splitlines():
        if line.startswith("F "):
            v = line.split()
            facets.append((int(v[1]), int(v[2]), np.array(v[3:], float).reshape(3, 3)))
        elif line.startswith("B "):
            _, b, vol, pressure = line.split()
            bodies_out[int(b)] = {"volume": float(vol), "pressure": float(pressure)}
    if not facets:
        raise RuntimeError(f"evolver gave no facets for {name}:\n{res.stdout[-2000:]}\n{res.stderr}")
    return analyse(name, facets, bodies_out, volumes)


def fit_sphere(points: np.ndarray):
    """Least-squares sphere through points (k, 3): (centre (3,), radius)."""
    A = np.c_[2 * points, np.ones(len(points))]
    b = np.sum(points ** 2, axis=1)
    x, *_ = np.linalg.lstsq(A, b, rcond=None)
    centre = x[:3]
    return centre, float(np.sqrt(x[3] + centre @ centre))


def analyse(name, facets, bodies, volumes) -> dict:
    n = len(volumes)
    free = {b: [] for b in range(1, n + 1)}
    walls = {}
    for front, back, tri in facets:
        if front == 0 or back == 0:
            free[front or back].append(tri)
        else:
            walls.setdefault((min(front, back), max(front, back)), []).append(tri)
    spheres = {}
    for b, tris in free.items():
        if tris:
            centre, radius = fit_sphere(np.unique(np.concatenate(tris), axis=0))
            spheres[b] = (centre, radius)
    out = {"bodies": {str(b): {**bodies[b], "target_volume": volumes[b - 1]} for b in bodies},
           "spheres": {str(b): {"centre": c.tolist(), "radius": r} for b, (c, r) in spheres.items()},
           "walls": {}}
    for (a, b), tris in walls.items():
        pts = np.unique(np.concatenate(tris), axis=0)
        centre, radius = fit_sphere(pts)
        entry = {"radius": radius, "points": len(pts)}
        if a in spheres and b in spheres:
            entry["centre_distance"] = float(np.linalg.norm(spheres[a][0] - spheres[b][0]))
            entry["angles"] = film_angles(spheres[a], spheres[b], (centre, radius))
        out["walls"][f"{a}-{b}"] = entry
    if name == "cube-show":
        out["centre_face_distances"] = centre_faces(walls)
    return out


def film_angles(s1, s2, wall):
    """The angles (degrees) inside bubble 1, bubble 2 and between their outer films, where
    the two spheres cross: each between the two films bounding that region."""
    (c1, r1), (c2, r2), (cw, rw) = s1, s2, wall
    d = np.linalg.norm(c2 - c1)
    e = (c2 - c1) / d
    a = (r1 ** 2 - r2 ** 2 + d ** 2) / (2 * d)
    helper = np.array([0.0, 0.0, 1.0]) if abs(e[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(e, helper)
    u /= np.linalg.norm(u)
    x = c1 + a * e + np.sqrt(max(r1 ** 2 - a ** 2, 0.0)) * u      # a point of the circle
    n1, n2, nw = (x - c1) / r1, (x - c2) / r2, (x - cw) / rw
    nw = nw if nw @ e > 0 else -nw                               # wall normal: from 1 to 2
    # each region's angle: between the tangent directions (in the plane spanned by e, u)
    # of its two bounding films, pointing away from the circle
    def tangent(n, towards):
        t = np.cross(np.cross(e, u), n)        # a tangent of the film in the e-u plane
        t /= np.linalg.norm(t)
        return t if t @ towards > 0 else -t
    t1 = tangent(n1, -e + u)                   # bubble 1's outer film, going round bubble 1
    t2 = tangent(n2, e + u)
    tw = tangent(nw, -u)                       # the wall, going into the cluster
    angle = lambda p, q: float(np.degrees(np.arccos(np.clip(p @ q, -1.0, 1.0))))
    return {"inside_1": angle(t1, tw), "inside_2": angle(t2, tw), "outside": angle(t1, t2)}


def centre_faces(walls) -> list:
    """Distances from the cluster's centre to the middle of each face of the centre cell
    (body 1): the face's vertex nearest the axis through its mean."""
    out = []
    for (a, b), tris in sorted(walls.items()):
        if a != 1:
            continue
        pts = np.unique(np.concatenate(tris), axis=0)
        axis = pts.mean(axis=0)
        axis /= np.linalg.norm(axis)
        off_axis = np.linalg.norm(pts - np.outer(pts @ axis, axis), axis=1)
        out.append(float(pts[np.argmin(off_axis)] @ axis))
    return out


def main():
    results = {}
    with tempfile.TemporaryDirectory() as work:
        for name in CLUSTERS:
            print(f"evolver: {name} ...", flush=True)
            results[name] = run(name, work)
    results["_about"] = ("Surface Evolver 2.70 (Debian evolver-nox) on tools/evolver/clusters.py with "
                         "tools/evolver/relax.cmd; free radius 1; made by tools/evolver/run_evolver.py")
    with open(OUT, "w") as fh:
        json.dump(results, fh, indent=1)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
