"""The rigid motion that best carries one set of positions onto another (Kabsch)."""
from __future__ import annotations

import numpy as np


def fit_rigid(before: np.ndarray, now: np.ndarray):
    """(turn (3, 3), c_before (3,), c_now (3,)) with now - c_now ≈ turn (before - c_before),
    least squares over the rows of ``before`` and ``now`` (k, 3)."""
    c_before, c_now = before.mean(axis=0), now.mean(axis=0)
    u, _, vt = np.linalg.svd((before - c_before).T @ (now - c_now))
    flip = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    return vt.T @ np.diag([1.0, 1.0, flip]) @ u.T, c_before, c_now


def internal_moves(before: np.ndarray, now: np.ndarray) -> np.ndarray:
    """How far each bubble moved, (k,), less the motion of the whole (the best rigid one):
    what a foam that falls or turns as a whole does inside."""
    if len(before) < 3:
        return np.linalg.norm((now - now.mean(axis=0)) - (before - before.mean(axis=0)), axis=1)
    turn, c_before, c_now = fit_rigid(before, now)
    return np.linalg.norm((now - c_now) - (before - c_before) @ turn.T, axis=1)
