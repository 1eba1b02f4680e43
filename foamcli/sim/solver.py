"""The foam's time step: contacts, forces and the implicit system, advanced by one of
the integrators (integrators.py), chosen once.

Linearised backward Euler (Baraff & Witkin 1998; model.md §4), solved for v⁺:

    (M - h ∂f/∂v - h² ∂f/∂p) v⁺ = M v + h (f_spring + f_grav + f_frame)     (5.13, corrected)
    p⁺ = p + h v⁺                                                             (5.17)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SimulationError
from .contacts import ContactFinder
from .forces import Springs, anchor_forces, damping_forces, degrees, laplacian_weights, rest_length
from .integrators import integrator
from .linear import PastSolutions, linear_solver
from .model import Model, State
from .precompile import ensure as ensure_compiled
from .system import BlockAssembler
from .volume import VolumeSolver

RUNAWAY = 100.0     # a bubble that moves this many radii in one step has diverged
JACOBIANS = ("clamped", "exact")
VOLUMES = ("preserve", "free-radius")


@dataclass
class StepReport:
    contacts: int
    cg_iterations: int
    residual: float


@dataclass
class PairTerms:
    """What depends on the spring pairs alone, (m,) or (n,), kept while the finder hands
    back the same pair arrays (it does while the springs are the same)."""
    i: np.ndarray
    j: np.ndarray
    deg: np.ndarray              # |O_i|, (n,)
    lap: np.ndarray              # the normalised Laplacian's weights 1/sqrt(|O_i||O_j|) (5.8)
    lap_sum: np.ndarray          # their sums per bubble, (n,)
    rest: np.ndarray             # Plateau rest lengths L_ij (5.2)


class FoamSolver:
    """Advances a State by one step of the model; keeps counters of its work.

    Counters: ``steps``, ``cg_iterations`` (total), ``matrix_builds``, and the
    contact finder's ``visibility_evaluations``.
    """

    def __init__(self, model: Model):
        ensure_compiled()        # a machine's first run: the kernels compiled on every core
        self.model = model
        prm = model.params
        if prm.jacobian not in JACOBIANS:
            raise ValueError(f"unknown jacobian {prm.jacobian!r}")
        if prm.volume not in VOLUMES:
            raise ValueError(f"unknown volume rule {prm.volume!r}")
        self.method = integrator(prm.integrator)     # the strategy, chosen once
        self.clamped = prm.jacobian == "clamped"
        self.linear = linear_solver(prm)
        # volume: preserve finds each state's sphere radii (volume.py) from the cells,
        # whose faces the finder measures as it decides them
        self.volumes = VolumeSolver(model.radii) if prm.volume == "preserve" else None
        self._started = False
        self.finder = ContactFinder(model.radii, prm.contacts, with_geometry=self.volumes is not None)
        self.assembler = BlockAssembler()
        self.past = PastSolutions()   # CG's starting guesses
        self.steps = 0
        self.cg_iterations = 0
        self.matrix_builds = 0
        self.last = StepReport(0, 0, 0.0)
        self.pairs = (np.zeros(0, int), np.zeros(0, int))
        self._terms: PairTerms | None = None

    def radii(self, state: State) -> np.ndarray:
        """The sphere radii of ``state`` (n,), m: the free radii under free-radius."""
        return self.model.radii if self.volumes is None or state.radii is None else state.radii

    def _rest(self, i, j, radii) -> np.ndarray:
        """Plateau rest lengths of the springs (5.2) at these sphere radii."""
        if self.volumes is None:
            return self._pair_terms(i, j).rest          # the free radii: kept with the pairs
        return rest_length(radii[i], radii[j])

    def _pair_terms(self, i: np.ndarray, j: np.ndarray) -> PairTerms:
        cached = self._terms
        if cached is not None and cached.i is i and cached.j is j:
            return cached
        n = self.model.n
        deg = degrees(i, j, n)
        lap = laplacian_weights(i, j, deg) if len(i) else np.zeros(0)
        lap_sum = np.bincount(i, weights=lap, minlength=n) + np.bincount(j, weights=lap, minlength=n)
        self._terms = PairTerms(i, j, deg, lap, lap_sum,
                                rest_length(self.model.radii[i], self.model.radii[j]))
        return self._terms

    # -- forces ----------------------------------------------------------------------
    def active_anchors(self, alive: np.ndarray, t: float, radii: np.ndarray | None = None):
        """The frame springs holding now: (bubbles, their slots (k, 3), stiffness). With
        sphere radii that keep the air, the slots move out with them: each at the
        formation's centre + its face normal x the rest length to the centre bubble."""
        m = self.model
        on = alive[m.anchor_index] & (t < m.anchor_release)
        if self.volumes is None or radii is None:
            return m.anchor_index[on], m.anchor_point[on], m.anchor_k[on]
        idx, centre = m.anchor_index[on], m.anchor_centre[on]
        slots = m.anchor_origin[on] + m.anchor_normal[on] * rest_length(radii[centre], radii[idx])[:, None]
        return idx, slots, m.anchor_k[on]

    def energy(self, state: State) -> float:
        """Kinetic + spring + gravity + frame energy, J, of the alive bubbles."""
        m, prm = self.model, self.model.params
        alive, radii = state.alive, self.radii(state)
        i, j, w = self.finder.springs(state.p, alive, radii)
        e = 0.5 * float(np.sum(m.masses[alive] * np.sum(state.v[alive] ** 2, axis=1)))
        e += Springs(state.p, radii, i, j, w).energy(prm.stiffness)
        e -= float(np.sum(m.masses[alive] * (state.p[alive] @ prm.gravity)))
        idx, pt, k = self.active_anchors(alive, state.t, radii)
        e += 0.5 * float(np.sum(k * np.sum((state.p[idx] - pt) ** 2, axis=1)))
        return e

    def forces(self, state: State, alive: np.ndarray):
        """Contacts and the non-damping forces at ``state``: ((i, j), f (n, 3))."""
        radii = self.radii(state)
        i, j, w = self.finder.springs(state.p, alive, radii)
        self.pairs = (i, j)
        f = self.assembler.forces(state.p, i, j, w, self._rest(i, j, radii), self.model.params.stiffness)
        return (i, j), self._external(state, alive, radii, f)

    def _external(self, state: State, alive: np.ndarray, radii, f_springs) -> np.ndarray:
        """The spring forces plus the frame's and gravity, (n, 3), zero where not alive."""
        m, prm = self.model, self.model.params
        a_idx, a_pt, a_k = self.active_anchors(alive, state.t, radii)
        f = f_springs + anchor_forces(state.p, a_idx, a_pt, a_k, m.n)
        f += m.masses[:, None] * prm.gravity[None, :]
        return f * alive[:, None]

    def damping(self, state: State, alive: np.ndarray, i, j) -> np.ndarray:
        """The damping forces (5.6) at ``state``, (n, 3)."""
        prm = self.model.params
        return damping_forces(state.v, i, j, self._pair_terms(i, j).deg, prm.c_vis, prm.c_lap, alive)

    def build_system(self, state: State, alive: np.ndarray | None = None, matrix: bool = True):
        """The implicit system at ``state``: A (BSR, 3n x 3n; with ``matrix=False`` only its
        symmetric form, blockcg.SymmetricBlocks), rhs (3n,), diagonal blocks (n, 3, 3); the
        right-hand side as the integrator wants it."""
        m, prm = self.model, self.model.params
        h, n = prm.dt, m.n
        alive = m.alive_at(state.t) if alive is None else alive
        radii = self.radii(state)
        i, j, w = self.finder.springs(state.p, alive, radii)
        self.pairs = (i, j)
        terms = self._pair_terms(i, j)
        damp = (prm.c_vis + prm.c_lap * (terms.deg > 0)) * alive
        a_idx, _, a_k = self.active_anchors(alive, state.t)
        k_frame = np.bincount(a_idx, weights=a_k, minlength=n)
        # A = M - h ∂f/∂v - h² ∂f/∂p: off-diagonal -h c_lap / sqrt(|O_i||O_j|) I - h² K_ij,
        # diagonal (m + h c_i + h² k_frame) I + h² Σ_j K_ij   (5.14-5.16), the spring terms
        # in one compiled pass (assembly.py)
        own = m.masses + h * damp + h * h * k_frame - h * prm.c_lap * terms.lap_sum
        A, diag, f = self.assembler.system(state.p, i, j, w, self._rest(i, j, radii), prm.stiffness,
                                           self.clamped, h, prm.c_lap, terms.lap, own, matrix,
                                           self.finder.stiffening)
        f = self._external(state, alive, radii, f)
        self.matrix_builds += 1
        rhs = m.masses[:, None] * state.v + h * f
        if self.method.damping_on_rhs:      # the thesis's literal (5.13): damping counted again
            rhs += h * self.damping(state, alive, i, j)
        return A, rhs.ravel(), diag

    def solve(self, state: State, A, rhs, diag) -> np.ndarray:
        """v⁺ (3n,) from the system; raises SimulationError where the solve fails."""
        x, info = self.linear.solve(A, rhs, state.v.ravel(), diag, self.past,
                                    self.assembler.symmetric_of(A))
        self.last = StepReport(len(self.pairs[0]), info.iterations, info.residual)
        self.cg_iterations += info.iterations
        if not info.converged:
            r = (rhs - A @ np.nan_to_num(x)).reshape(self.model.n, 3)
            worst = np.argsort(-np.linalg.norm(r, axis=1))[:5]
            raise SimulationError(f"{self.linear.failure()} (relative residual {info.residual:.3g}); "
                                  "try a smaller dt, jacobian: clamped, or more max_iter",
                                  state.step, state.t, [int(b) for b in worst])
        return x

    # -- sphere radii that keep the air -------------------------------------------------
    def start(self, state: State) -> State:
        """``state`` with the sphere radii that give every cell its air (volume: preserve),
        before the first step; unchanged under free-radius."""
        self._started = True
        if self.volumes is None:
            return state
        alive = self.model.alive_at(state.t)
        self.finder.springs(state.p, alive, self.radii(state))
        radii = self._solve_volumes(state, alive)
        return State(state.p, state.v, state.alive, state.t, state.step, radii)

    def _solve_volumes(self, state: State, alive: np.ndarray, p_next=None) -> np.ndarray:
        """The sphere radii for the state after ``state``, from its cells (whose faces the
        finder decided last) carried on to the positions ``p_next`` the step reaches; at
        the start (no p_next), for ``state`` itself (volume.py)."""
        radii = self.radii(state)
        if p_next is None:
            def cells_at(r):
                if r is not radii:                      # faces decided again for new radii
                    self.finder.springs(state.p, alive, r)
                return self.finder.cells(r, alive)
            return self.volumes.start(radii, cells_at, alive, state)
        cells = self.finder.cells(radii, alive, p_next)
        return self.volumes.step(radii, cells, alive, self.model.params.dt, state)

    # -- the step --------------------------------------------------------------------
    def step(self, state: State) -> State:
        """The state one step of dt later; raises SimulationError on divergence."""
        m, h = self.model, self.model.params.dt
        if self.volumes is not None and not self._started:
            state = self.start(state)                   # the radii of the start, if not yet
        alive = m.alive_at(state.t)
        self.last = StepReport(0, 0, 0.0)
        try:
            v_new = self.method.velocities(self, state, alive)
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            # what the scene's ranges let through and still overflows (a foam pushed
            # far past anything physical): a numerical fault, not a crash
            raise SimulationError(f"a numerical fault ({type(exc).__name__}: {exc}); try a "
                                  "smaller dt or milder values", state.step, state.t,
                                  self._suspects(state)) from None
        v_new = np.where(alive[:, None], v_new, state.v)
        p_new = state.p + h * v_new * alive[:, None]
        self._check(state, p_new, v_new)
        self.steps += 1
        self.last.contacts = len(self.pairs[0])
        # the radii for the next state, from this one's cells (one step behind the motion)
        radii = self._solve_volumes(state, alive, p_new) if self.volumes is not None else state.radii
        t_new = (state.step + 1) * h
        return State(p_new, v_new, m.alive_at(t_new), t_new, state.step + 1, radii)

    def _suspects(self, state: State) -> list[int]:
        """The bubbles most likely behind a fault: non-finite ones, else the fastest."""
        bad = ~(np.all(np.isfinite(state.p), axis=1) & np.all(np.isfinite(state.v), axis=1))
        if bad.any():
            return np.flatnonzero(bad).tolist()
        speed = np.linalg.norm(state.v, axis=1) / self.model.radii
        return np.argsort(-speed, kind="stable")[:5].tolist()

    def _check(self, state: State, p_new, v_new):
        bad = ~(np.all(np.isfinite(p_new), axis=1) & np.all(np.isfinite(v_new), axis=1))
        if bad.any():
            raise SimulationError("a position or velocity became NaN or infinite",
                                  state.step, state.t, np.flatnonzero(bad).tolist())
        jump = np.linalg.norm(p_new - state.p, axis=1) > RUNAWAY * self.model.radii
        if jump.any():
            raise SimulationError(f"it diverged: bubbles moved more than {RUNAWAY:g} radii in one "
                                  f"step; try a smaller dt or {self.method.divergence_hint}",
                                  state.step, state.t, np.flatnonzero(jump).tolist())
