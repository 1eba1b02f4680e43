"""Simulated time and frames: the one rule that says which state a frame shows.

Frames are taken at ``fps`` of simulated time: frame f is at t = f / fps, for every
f with t within the run (both ends included), and shows the recorded state nearest that
time (the earlier of two equally near). A render that simulates uses every step's
state; one drawn from a trajectory file, its records.
"""
from __future__ import annotations

import math

import numpy as np

_EDGE = 1e-9           # a frame this near (x 1/fps) past the end still counts


def frame_count(duration: float, fps: float) -> int:
    """Frames of a run lasting ``duration`` s at ``fps``, both ends included."""
    return int(math.floor(duration * fps + _EDGE)) + 1


def frame_time(frame: int, fps: float) -> float:
    return frame / fps


def nearest_records(times: np.ndarray, frames, fps: float) -> np.ndarray:
    """The index into the sorted record ``times`` (s) of the state each frame shows."""
    t = np.asarray(frames, dtype=float) / fps
    times = np.asarray(times, dtype=float)
    if len(times) == 1:
        return np.zeros(len(t), int)
    k = np.clip(np.searchsorted(times, t), 1, len(times) - 1)
    earlier = t - times[k - 1] <= times[k] - t
    return np.where(earlier, k - 1, k)


def step_times(steps: int, dt: float) -> np.ndarray:
    """The time of every state of a run, s: step k at k dt (as the solver counts it)."""
    return np.arange(steps + 1) * dt
