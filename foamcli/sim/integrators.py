"""One time step of the foam: backward Euler, the thesis's variant, symplectic Euler.

Linearised backward Euler (Baraff & Witkin 1998; model.md §4), solved for v⁺:

    (M - h ∂f/∂v - h² ∂f/∂p) v⁺ = M v + h (f_spring + f_grav + f_frame)     (5.13, corrected)
    p⁺ = p + h v⁺                                                             (5.17)

Damping is linear in v, so it belongs on the left only. ``thesis`` keeps the thesis's
literal right-hand side M v + h f, which counts damping a second time. ``symplectic-euler``
is the explicit baseline v⁺ = v + h M⁻¹ f(p, v), p⁺ = p + h v⁺.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SimulationError
from .contacts import ContactFinder
from .forces import Springs, rest_length, anchor_forces, damping_forces, degrees, laplacian_weights
from .model import Model, State
from ..parallel import in_parts
from .system import BlockAssembler, PastSolutions, solve

INTEGRATORS = ("backward-euler", "thesis", "symplectic-euler")
RUNAWAY = 100.0     # a bubble that moves this many radii in one step has diverged


@dataclass
class StepReport:
    contacts: int
    cg_iterations: int
    residual: float


class FoamSolver:
    """Advances a State by one step of the model; keeps counters of its work.

    Counters: ``steps``, ``cg_iterations`` (total), ``matrix_builds``, and the
    contact finder's ``list_builds`` / ``visibility_evaluations``.
    """

    def __init__(self, model: Model):
        self.model = model
        prm = model.params
        if prm.integrator not in INTEGRATORS:
            raise ValueError(f"unknown integrator {prm.integrator!r}")
        self.finder = ContactFinder(model.radii, prm.contacts)
        self.assembler = BlockAssembler()
        self.steps = 0
        self.cg_iterations = 0
        self.matrix_builds = 0
        self.last = StepReport(0, 0, 0.0)
        self.pairs = (np.zeros(0, int), np.zeros(0, int))
        self._scratch = None          # (m, 3, 3) spring blocks, see _blocks
        self.past = PastSolutions()   # CG's starting guesses
        self._terms = None            # see _pair_terms

    def _blocks(self, m: int) -> np.ndarray:
        """A (m, 3, 3) scratch array, reused while the spring count stays: a fresh 50 MB
        array each step (100k bubbles) costs its page faults again."""
        if self._scratch is None or len(self._scratch) != m:
            self._scratch = np.empty((m, 3, 3))
        return self._scratch

    def _pair_terms(self, i: np.ndarray, j: np.ndarray) -> dict:
        """What depends on the spring pairs alone, (m,) or (n,): rest lengths, degrees |O_i|,
        the normalised Laplacian's weights and their sums per bubble. Kept while the finder
        hands back the same pair arrays (it does while the springs are the same)."""
        cached = self._terms
        if cached is not None and cached["i"] is i and cached["j"] is j:
            return cached
        n = self.model.n
        deg = degrees(i, j, n)
        lap = laplacian_weights(i, j, deg) if len(i) else np.zeros(0)
        lap_sum = np.bincount(i, weights=lap, minlength=n) + np.bincount(j, weights=lap, minlength=n)
        self._terms = {"i": i, "j": j, "deg": deg, "lap": lap, "lap_sum": lap_sum,
                       "rest": rest_length(self.model.radii[i], self.model.radii[j])}
        return self._terms

    # -- forces ----------------------------------------------------------------------
    def active_anchors(self, alive: np.ndarray, t: float):
        m = self.model
        on = alive[m.anchor_index] & (t < m.anchor_release)
        return m.anchor_index[on], m.anchor_point[on], m.anchor_k[on]

    def energy(self, state: State) -> float:
        """Kinetic + spring + gravity + frame energy, J, of the alive bubbles."""
        m, prm = self.model, self.model.params
        alive = state.alive
        i, j, w = self.finder.springs(state.p, alive)
        e = 0.5 * float(np.sum(m.masses[alive] * np.sum(state.v[alive] ** 2, axis=1)))
        e += Springs(state.p, m.radii, i, j, w).energy(prm.stiffness)
        e -= float(np.sum(m.masses[alive] * (state.p[alive] @ prm.gravity)))
        idx, pt, k = self.active_anchors(alive, state.t)
        e += 0.5 * float(np.sum(k * np.sum((state.p[idx] - pt) ** 2, axis=1)))
        return e

    # -- the step --------------------------------------------------------------------
    def forces(self, state: State):
        """Contacts and the non-damping forces at ``state``: (alive, (i, j), springs, f)."""
        m, prm = self.model, self.model.params
        n = m.n
        alive = m.spawn <= state.t + 1e-9 * prm.dt
        i, j, w = self.finder.springs(state.p, alive)
        self.pairs = (i, j)
        springs = Springs(state.p, m.radii, i, j, w, rest=self._pair_terms(i, j)["rest"])
        a_idx, a_pt, a_k = self.active_anchors(alive, state.t)
        f = springs.forces(prm.stiffness, n) + anchor_forces(state.p, a_idx, a_pt, a_k, n)
        f += m.masses[:, None] * prm.gravity[None, :]
        return alive, (i, j), springs, f * alive[:, None]

    def build_system(self, state: State):
        """The implicit system at ``state``: A (BSR, 3n x 3n), rhs (3n,), diagonal blocks (n, 3, 3)."""
        m, prm = self.model, self.model.params
        h, n = prm.dt, m.n
        alive, (i, j), springs, f = self.forces(state)
        terms = self._pair_terms(i, j)
        deg, w, lap_sum = terms["deg"], terms["lap"], terms["lap_sum"]
        damp = (prm.c_vis + prm.c_lap * (deg > 0)) * alive
        a_idx, _, a_k = self.active_anchors(alive, state.t)
        k_frame = np.bincount(a_idx, weights=a_k, minlength=n)
        # A = M - h ∂f/∂v - h² ∂f/∂p: off-diagonal -h c_lap / sqrt(|O_i||O_j|) I - h² K_ij,
        # diagonal (m + h c_i + h² k_frame) I + h² Σ_j K_ij   (5.14-5.16), built from
        # K = a I + b n nᵀ without (m, 3, 3) temporaries: a 100k foam has 660k springs
        iso, along = springs.stiffness_parts(prm.stiffness, clamped=prm.jacobian == "clamped")
        off = self._blocks(len(i))                       # into a reused buffer
        unit, scale, off_iso = springs.n, -h * h * along, h * prm.c_lap * w + h * h * iso

        def fill(sl):                                    # -h² b n nᵀ - (h c_lap w + h² a) I
            np.multiply(unit[sl, :, None], unit[sl, None, :], out=off[sl])
            off[sl] *= scale[sl, None, None]
            off[sl].reshape(-1, 9)[:, ::4] -= off_iso[sl, None]
        in_parts(fill, len(i))
        # h² Σ_j K_ij = -Σ_j off_ij - h c_lap Σ_j w_ij I
        diag = -self.assembler.spring_sums(n, i, j, off)
        diag.reshape(-1, 9)[:, ::4] += (m.masses + h * damp + h * h * k_frame
                                        - h * prm.c_lap * lap_sum)[:, None]
        A = self.assembler.assemble(n, i, j, diag, off)
        self.matrix_builds += 1
        rhs = m.masses[:, None] * state.v + h * f
        if prm.integrator == "thesis":      # the thesis's literal (5.13): damping counted again
            rhs += h * damping_forces(state.v, i, j, deg, prm.c_vis, prm.c_lap, alive)
        return A, rhs.ravel(), diag

    def step(self, state: State) -> State:
        """The state one step of dt later; raises SimulationError on divergence."""
        m, prm = self.model, self.model.params
        h, n = prm.dt, m.n
        p, v = state.p, state.v
        iterations, residual = 0, 0.0
        if prm.integrator == "symplectic-euler":
            alive, (i, j), _, f = self.forces(state)
            f = f + damping_forces(v, i, j, degrees(i, j, n), prm.c_vis, prm.c_lap, alive)
            v_new = v + h * f / m.masses[:, None] * alive[:, None]
        else:
            A, rhs, diag = self.build_system(state)
            alive = m.spawn <= state.t + 1e-9 * h
            x, info = solve(A, rhs, v.ravel(), prm.solver, prm.rtol, prm.max_iter,
                            prm.preconditioner, diag, self.past)
            iterations, residual = info.iterations, info.residual
            self.cg_iterations += iterations
            if not info.converged:
                r = (rhs - A @ np.nan_to_num(x)).reshape(n, 3)
                worst = np.argsort(-np.linalg.norm(r, axis=1))[:5]
                what = (f"CG did not converge in {prm.max_iter} iterations" if prm.solver == "cg"
                        else "the direct solve failed")
                raise SimulationError(f"{what} (relative residual {residual:.3g}); "
                                      "try a smaller dt, jacobian: clamped, or more max_iter",
                                      state.step, state.t, [int(b) for b in worst])
            v_new = np.where(alive[:, None], x.reshape(n, 3), v)

        p_new = p + h * v_new * alive[:, None]
        self._check(state, p_new, v_new, alive)
        self.steps += 1
        self.last = StepReport(len(self.pairs[0]), iterations, residual)
        t_new = (state.step + 1) * h
        return State(p_new, v_new, m.spawn <= t_new + 1e-9 * h, t_new, state.step + 1)

    def _check(self, state: State, p_new, v_new, alive):
        bad = ~(np.all(np.isfinite(p_new), axis=1) & np.all(np.isfinite(v_new), axis=1))
        if bad.any():
            raise SimulationError("a position or velocity became NaN or infinite",
                                  state.step, state.t, np.flatnonzero(bad).tolist())
        jump = np.linalg.norm(p_new - state.p, axis=1) > RUNAWAY * self.model.radii
        if jump.any():
            prm = self.model.params
            hint = ("integrator: backward-euler (explicit Euler is unstable this stiff)"
                    if prm.integrator == "symplectic-euler" else "jacobian: clamped")
            raise SimulationError(f"it diverged: bubbles moved more than {RUNAWAY:g} radii in one "
                                  f"step; try a smaller dt or {hint}",
                                  state.step, state.t, np.flatnonzero(jump).tolist())

