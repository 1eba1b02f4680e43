"""Sphere radii that keep each bubble's air (simulation.volume: preserve; issue 17).

A bubble's scene radius r defines its air, V0 = 4/3 π r³. Clustered, its cell (the ball
of its sphere radius R cut by its walls, walls/cells.py) holds less than its ball; so R
is found such that every cell holds V0. Newton on the cells' volumes in the power
weights w = R², whose Jacobian is symmetric positive definite (a graph Laplacian over the
faces plus the free areas), solved by conjugate gradients:

    (∂V/∂w) Δw = V0 - V(w),     R⁺ = sqrt(w + Δw)

with every radius kept within MAX_CHANGE of its last value. Walls depend only on
the differences of w, so the cells deep inside a foam are held by the free surfaces of
the outer ones through the whole foam: the Laplacian is why the solve is a global one.

At the start the solver takes Newton steps at fixed positions while they help. In a run
it takes one Newton step per time step from the cells of the state it steps from (the
faces are decided there anyway), carried on to the positions the step reaches, with the
radii's change limited to MAX_RATE a second: a cell inside a foam gets its air only as
its neighbours move away (the walls of interior cells depend on the differences of w, not
on their level), which takes the springs some steps.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SimulationError
from ..walls.cellcg import csr_diagonal, jacobi_cg

VOLUME_RTOL = 1e-4          # a cell within this share of its air needs no Newton step
START_RTOL = 1e-4           # ... and at the start, until every cell is this close
MAX_START_ITERATIONS = 60   # ... and at the start
FAIL_RTOL = 0.05            # a cell this far off its air ...
STALL_SECONDS = 3.0         # ... for this long (simulated) has not converged: the run stops
MAX_CHANGE = 0.15           # a Newton step changes no radius by more than this share,
MAX_RATE = 2.0              # ... and in a run no more than this share a second
RELAX = 0.5                 # in a run, a step goes this share of the Newton step (see step)
DAMPING = 0.25              # x a free bubble's ∂V/∂w, added to every cell's (see newton_step)
MAX_GROWTH = 4.0            # no sphere radius above this x the free radius: too crowded
CG_RTOL = 1e-6              # the linear solve of each Newton step


@dataclass
class VolumeReport:
    iterations: int          # Newton steps taken in the last solve
    error: float             # the largest |V - V0| / V0 after it (alive bubbles)


class VolumeSolver:
    """Finds sphere radii for one model's free radii r (n,), m."""

    def __init__(self, free_radii: np.ndarray):
        self.r = np.asarray(free_radii, dtype=float)
        self.v0 = 4.0 / 3.0 * np.pi * self.r ** 3
        self.last = VolumeReport(0, 0.0)
        self.newton_steps = 0
        self.fallbacks = 0          # Newton steps whose linear solve fell back to Jacobi
        self._off_since = np.full(len(self.r), np.inf)   # when each cell went FAIL_RTOL off

    def error(self, volume: np.ndarray, alive: np.ndarray) -> np.ndarray:
        """|V - V0| / V0 of each bubble, 0 for those not alive, (n,)."""
        return np.where(alive, np.abs(volume - self.v0) / self.v0, 0.0)

    def newton_step(self, radii: np.ndarray, cells, alive: np.ndarray,
                    max_change: float = MAX_CHANGE, relax: float = 1.0) -> np.ndarray:
        """Sphere radii one Newton step on from ``radii`` (n,), given their cells, each
        changed by at most ``max_change`` of itself."""
        R = radii
        w = R * R
        on = alive.copy()
        jac = cells.jacobian
        # a bubble with no cell at all (every wall of it cut away) has no derivative:
        # it grows until it has a face
        diag = csr_diagonal(jac.indptr, jac.indices, jac.data)
        empty = on & (diag <= 1e-12 * self.r ** 2)
        on &= ~empty
        dw = np.zeros(len(R))
        if on.any():
            # the cells inside a foam depend on the differences of w alone: a shift of all
            # of them moves only the outer bubbles' free surfaces, so Newton's step there is
            # huge and wrong (the bubbles would have to move first). Each cell is made as
            # stiff as if DAMPING of its sphere were free (Levenberg-Marquardt): the
            # differences are solved, the level follows as the foam moves
            shift = DAMPING * 2.0 * np.pi * R
            b = np.where(on, self.v0 - cells.volume, 0.0)
            with np.errstate(all="ignore"):
                x, _, converged = jacobi_cg(jac.indptr, jac.indices, jac.data, shift, on, b, dw,
                                            CG_RTOL, 10 * int(np.count_nonzero(on)) + 100)
            if not converged or not np.all(np.isfinite(x)):
                # CG broke down (a near-singular cell): a Jacobi step
                x = np.where(on, b / np.maximum(diag + shift, 1e-300), 0.0)
                self.fallbacks += 1
            dw = x
        # each radius within MAX_CHANGE of its last value: a bubble far off (one nearly cut
        # away) must not hold the others back
        target = np.sqrt(np.maximum(w + relax * dw, 0.0))
        out = np.where(on, np.clip(target, R * (1.0 - max_change), R * (1.0 + max_change)), R)
        out[empty] = R[empty] * (1.0 + max_change)
        self.newton_steps += 1
        return np.minimum(out, MAX_GROWTH * self.r)

    def start(self, radii, cells_at, alive, state=None):
        """Radii for a state at rest in time (the start of a run): Newton steps at fixed
        positions while they bring the cells nearer their air (a foam's inner cells may
        need the bubbles to move before they can: that is left to the run)."""
        R = radii
        cells = cells_at(R)
        worst = float(self.error(cells.volume, alive).max(initial=0.0))
        taken = 0
        while worst > START_RTOL and taken < MAX_START_ITERATIONS:
            trial = self.newton_step(R, cells, alive)
            trial_cells = cells_at(trial)
            trial_worst = float(self.error(trial_cells.volume, alive).max(initial=0.0))
            taken += 1
            if trial_worst > 0.9 * worst and taken > 3:
                break                              # no longer getting nearer
            R, cells, worst = trial, trial_cells, trial_worst
        self.last = VolumeReport(taken, worst)
        self._check(R, cells, alive, state)
        return R

    def step(self, radii, cells, alive, dt: float, state=None):
        """Radii one time step dt on: one Newton step from the cells of the state the step
        starts from (carried on to where it ends), each radius changed by at most
        MAX_RATE dt of itself. Within a step positions are fixed, and a foam's inner cells
        get their air as the bubbles move apart, over some steps: a faster change would
        outrun the motion and throw the foam apart."""
        err = self.error(cells.volume, alive)
        self.last = VolumeReport(0, float(err.max(initial=0.0)))
        self._stalled(err, state)
        if self.last.error <= VOLUME_RTOL:
            return radii
        R = self.newton_step(radii, cells, alive, min(MAX_CHANGE, MAX_RATE * dt), RELAX)
        self.last.iterations = 1
        self._check(R, cells, alive, state)
        return R

    def _stalled(self, err, state):
        """Raise SimulationError where a cell has been FAIL_RTOL off its air for
        STALL_SECONDS: the volume solve does not converge."""
        if state is None:
            return
        off = err > FAIL_RTOL
        self._off_since = np.where(off, np.minimum(self._off_since, state.t), np.inf)
        stuck = np.flatnonzero(state.t - self._off_since >= STALL_SECONDS)
        if len(stuck):
            worst = stuck[np.argsort(-err[stuck], kind="stable")][:8]
            raise SimulationError(f"the volume solve did not converge: cells {FAIL_RTOL:.0%} or more "
                                  f"off their air for {STALL_SECONDS:g} s (up to {err.max():.0%}); "
                                  "try a smaller dt or a looser foam", state.step, state.t,
                                  [int(b) for b in worst])

    def _check(self, R, cells, alive, state):
        """Raise SimulationError where radii ran away (too crowded) or became NaN."""
        step, t = (state.step, state.t) if state is not None else (0, 0.0)
        if not np.all(np.isfinite(R)):
            raise SimulationError("the volume solve failed: a sphere radius became NaN or "
                                  "infinite", step, t, np.flatnonzero(~np.isfinite(R)).tolist())
        capped = alive & (R >= MAX_GROWTH * self.r * (1 - 1e-12)) & (cells.volume < self.v0 * (1 - FAIL_RTOL))
        if capped.any():
            raise SimulationError(f"the foam is too crowded: no sphere radius up to {MAX_GROWTH:g}x "
                                  "the free radius gives these bubbles their air",
                                  step, t, np.flatnonzero(capped).tolist())
