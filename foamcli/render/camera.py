"""Camera matrices (column vectors, OpenGL clip space), from the scene's camera block."""
from __future__ import annotations

import math

import numpy as np


def look_at(eye, target, up) -> np.ndarray:
    eye, target, up = (np.asarray(a, float) for a in (eye, target, up))
    f = target - eye
    f /= np.linalg.norm(f)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def perspective(fov_y_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    t = 1.0 / math.tan(math.radians(fov_y_deg) / 2)
    m = np.zeros((4, 4))
    m[0, 0], m[1, 1] = t / aspect, t
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def orbit_eye(camera: dict, t: float) -> np.ndarray:
    """Eye position at time t: the scene's position turned about ``up`` through the target."""
    eye = np.asarray(camera["position"], float)
    deg = camera.get("orbit", 0.0) * t
    if not deg:
        return eye
    target = np.asarray(camera["target"], float)
    k = np.asarray(camera["up"], float)
    k /= np.linalg.norm(k)
    v = eye - target
    a = math.radians(deg)
    rotated = v * math.cos(a) + np.cross(k, v) * math.sin(a) + k * (k @ v) * (1 - math.cos(a))
    return target + rotated


def view_projection(camera: dict, t: float, aspect: float, extent: float):
    """(eye (3,), view-projection (4, 4)) at time t; near/far from the scene's extent, m."""
    eye = orbit_eye(camera, t)
    dist = float(np.linalg.norm(np.asarray(camera["target"], float) - eye))
    near = max(1e-4, 0.02 * min(dist, max(extent, 1e-6)))
    far = dist + 4.0 * max(extent, dist) + 1.0
    return eye, perspective(camera["fov"], aspect, near, far) @ look_at(eye, camera["target"], camera["up"])
