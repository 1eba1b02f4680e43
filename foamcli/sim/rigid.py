"""The rigid motion that best carries one set of positions onto another (Kabsch)."""
from __future__ import annotations

import numba as nb
import numpy as np


OUTLIER = 10.0      # x the median residual: a bubble off by more is left out of the foam's motion


def fit_rigid(before: np.ndarray, now: np.ndarray):
    """(turn (3, 3), c_before (3,), c_now (3,)) with now - c_now ≈ turn (before - c_before),
    least squares over the rows of ``before`` and ``now`` (k, 3)."""
    c_before, c_now, cross = centred_products(np.ascontiguousarray(before, dtype=float),
                                              np.ascontiguousarray(now, dtype=float))
    u, _, vt = np.linalg.svd(cross)
    flip = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    return vt.T @ np.diag([1.0, 1.0, flip]) @ u.T, c_before, c_now


def fit_foam_motion(before: np.ndarray, now: np.ndarray):
    """The rigid motion of the foam as a whole, as fit_rigid: Kabsch's fit, then fitted
    again without the bubbles it leaves over OUTLIER x the median off (a bubble that fell
    away from the foam, one flying in). A least-squares fit alone is dragged by them: one
    bubble falling off a settled 10,000-bubble foam (0.04 radii a step) moved the fit by
    1/10,000 of its fall, so every bubble of the foam seemed to move 5e-6 radii a step;
    the foam never looked settled, and its walls were decided again in every step."""
    before = np.ascontiguousarray(before, dtype=float)
    now = np.ascontiguousarray(now, dtype=float)
    turn, c_before, c_now = fit_rigid(before, now)
    if len(before) < 3:
        return turn, c_before, c_now
    off = residuals(before, now, turn, c_before, c_now)
    keep = off <= OUTLIER * OUTLIER * np.median(off)
    if keep.all() or np.count_nonzero(keep) < 3:
        return turn, c_before, c_now
    return fit_rigid(before[keep], now[keep])


@nb.njit(cache=True)
def residuals(before, now, turn, c_before, c_now):
    """|now_k - c_now - turn (before_k - c_before)|² of each row k (k, 3): one pass."""
    out = np.empty(len(before))
    for k in range(len(before)):
        total = 0.0
        for c in range(3):
            y = now[k, c] - c_now[c]
            for d in range(3):
                y -= turn[c, d] * (before[k, d] - c_before[d])
            total += y * y
        out[k] = total
    return out


@nb.njit(cache=True)
def centred_products(before, now):
    """The centroids of ``before`` and ``now`` (k, 3) and (before - c_before)ᵀ (now - c_now),
    (3, 3): Kabsch's cross-covariance, a pass for the centroids and one for the products,
    with no (k, 3) temporaries (numpy's means, differences and strided matrix product took
    ~1.5 ms of every step of a 10,000-bubble foam, contacts._body)."""
    k = len(before)
    c_before = np.zeros(3)
    c_now = np.zeros(3)
    for t in range(k):
        for c in range(3):
            c_before[c] += before[t, c]
            c_now[c] += now[t, c]
    c_before /= max(k, 1)
    c_now /= max(k, 1)
    cross = np.zeros((3, 3))
    for t in range(k):
        b0, b1, b2 = before[t, 0] - c_before[0], before[t, 1] - c_before[1], before[t, 2] - c_before[2]
        for c in range(3):
            x = now[t, c] - c_now[c]
            cross[0, c] += b0 * x
            cross[1, c] += b1 * x
            cross[2, c] += b2 * x
    return c_before, c_now, cross


def internal_moves(before: np.ndarray, now: np.ndarray) -> np.ndarray:
    """How far each bubble moved, (k,), less the motion of the whole (the best rigid one):
    what a foam that falls or turns as a whole does inside (fit_foam_motion: a bubble
    that fell away does not move the foam's frame)."""
    if len(before) < 3:
        return np.linalg.norm((now - now.mean(axis=0)) - (before - before.mean(axis=0)), axis=1)
    turn, c_before, c_now = fit_foam_motion(before, now)
    return np.linalg.norm((now - c_now) - (before - c_before) @ turn.T, axis=1)


@nb.njit(cache=True, inline="always")
def _offset(now, ref, k, rot, shift):
    x0, x1, x2 = now[k, 0] - shift[0], now[k, 1] - shift[1], now[k, 2] - shift[2]
    total = 0.0
    for c in range(3):
        y = x0 * rot[0, c] + x1 * rot[1, c] + x2 * rot[2, c] - ref[k, c]
        total += y * y
    return total


@nb.njit(cache=True)
def frame_offsets(now, ref, rotation_a, shift_a, rotation_b, shift_b):
    """|(now_k - shift) rotation - ref_k|² of each row k (k, 3), for two frames (rotation
    (3, 3), shift (3,)) at once: ((k,), (k,)). One pass instead of numpy's eight
    temporaries a frame (~0.9 ms a step of a 10,000-bubble foam, contacts._body)."""
    m = len(now)
    out_a = np.empty(m)
    out_b = np.empty(m)
    for k in range(m):
        out_a[k] = _offset(now, ref, k, rotation_a, shift_a)
        out_b[k] = _offset(now, ref, k, rotation_b, shift_b)
    return out_a, out_b
