"""The cells as drawn, one mesh per frame: ``DIR/cells_####.ply``.

Each bubble is the glTF's unit icosphere at its centre and sphere radius, its vertices
moved onto its walls as the renderer's mesh path does (shaders/bubble.vert, thesis
4.11-4.12): for every wall n·x = delta of the bubble, a vertex with n·x > delta is
projected onto it, in two sweeps. Walls are flat here, as on the mesh path (the ray-cast
path curves walls between unequal bubbles).

Why PLY: binary and compact (a 120-bubble frame is ~1 MB, text OBJ several times that),
one self-describing file per frame, read by Blender (File > Import > Stanford PLY, or a
mesh-sequence add-on for the animation), Houdini, MeshLab and trimesh. Every vertex
carries a colour (milky white for smoke, pale blue for film) and its bubble's number.
"""
from __future__ import annotations

import os

import numpy as np

from ..atomic import atomic_path
from ..walls.frame import per_bubble_walls
from .gltf import SPHERE_LEVEL

FILM_RGB = (176, 200, 232)
SMOKE_RGB = (236, 236, 240)
SWEEPS = 2          # projecting onto one wall can push a vertex past an earlier one


def cell_vertices(p, radii, alive, pairs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices (k, 3) float32, triangles (t, 3) int32, bubble of each vertex (k,)) of
    every living bubble's cell."""
    from ..render.mesh import icosphere
    unit, tris = icosphere(SPHERE_LEVEL)
    i, j = pairs
    offsets, planes, _, _ = per_bubble_walls(p, radii, i, j, len(p))
    verts, faces, owner = [], [], []
    for b in np.flatnonzero(alive):
        x = p[b] + radii[b] * unit.astype(np.float64)
        walls = planes[offsets[b]:offsets[b + 1]]
        for _ in range(SWEEPS):
            for nx, ny, nz, delta in walls:
                n = np.array([nx, ny, nz])
                lam = delta - x @ n
                out = lam < 0
                x[out] += lam[out, None] * n
        faces.append(tris.astype(np.int64) + sum(len(v) for v in verts))
        verts.append(x)
        owner.append(np.full(len(x), b, np.int32))
    if not verts:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32), np.zeros(0, np.int32)
    return (np.concatenate(verts).astype(np.float32), np.concatenate(faces).astype(np.int32),
            np.concatenate(owner))


def ply_bytes(vertices: np.ndarray, triangles: np.ndarray, owner: np.ndarray,
              smoky: np.ndarray) -> bytes:
    """A binary little-endian PLY of the cells."""
    head = ("ply\nformat binary_little_endian 1.0\ncomment foamsim cells: metres, y up\n"
            f"element vertex {len(vertices)}\nproperty float x\nproperty float y\nproperty float z\n"
            "property uchar red\nproperty uchar green\nproperty uchar blue\nproperty int bubble\n"
            f"element face {len(triangles)}\nproperty list uchar int vertex_indices\nend_header\n")
    vtype = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "u1"), ("g", "u1"),
                      ("b", "u1"), ("bubble", "<i4")])
    v = np.empty(len(vertices), vtype)
    v["x"], v["y"], v["z"] = vertices.T
    rgb = np.where(smoky[owner][:, None], SMOKE_RGB, FILM_RGB) if len(owner) else np.zeros((0, 3))
    v["r"], v["g"], v["b"] = np.asarray(rgb, np.uint8).T
    v["bubble"] = owner
    f = np.empty(len(triangles), np.dtype([("n", "u1"), ("idx", "<i4", (3,))]))
    f["n"], f["idx"] = 3, triangles
    return head.encode() + v.tobytes() + f.tobytes()


class CellWriter:
    """Writes ``cells_####.ply`` for each frame into a folder (made if missing), each file
    whole under a temporary name first."""

    def __init__(self, folder: str):
        self.folder = folder
        os.makedirs(folder, exist_ok=True)

    def path(self, index: int) -> str:
        return os.path.join(self.folder, f"cells_{index:04d}.ply")

    def write(self, frame) -> None:
        verts, tris, owner = cell_vertices(frame.p, frame.radii, frame.alive, frame.pairs)
        with atomic_path(self.path(frame.index)) as tmp:
            with open(tmp, "wb") as fh:
                fh.write(ply_bytes(verts, tris, owner, np.asarray(frame.smoky, bool)))
