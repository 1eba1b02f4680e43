"""The integrators of one step, as strategies chosen once (``integrator``), as scipy's
solve_ivp picks its method: each gives the new velocities v⁺ (n, 3) of a state.

``backward-euler``: linearised backward Euler with the correct right-hand side (model.md
§4): damping is linear in v, so it belongs on the left only. ``thesis``: the thesis's
literal right-hand side M v + h f (5.13), which counts damping a second time.
``symplectic-euler``: the explicit baseline v⁺ = v + h M⁻¹ f(p, v), p⁺ = p + h v⁺.
"""
from __future__ import annotations


class BackwardEuler:
    """(M - h ∂f/∂v - h² ∂f/∂p) v⁺ = M v + h f_nondamping   (5.13 corrected, 5.14-5.17)."""
    damping_on_rhs = False
    divergence_hint = "jacobian: clamped"

    def velocities(self, solver, state, alive):
        # the BSR matrix only for a solver that reads it (the scene default's CG does not)
        A, rhs, diag = solver.build_system(state, alive, matrix=solver.linear.needs_matrix)
        return solver.solve(state, A, rhs, diag).reshape(-1, 3)


class ThesisRHS(BackwardEuler):
    """The same system with the thesis's literal right-hand side M v + h f (5.13)."""
    damping_on_rhs = True


class SymplecticEuler:
    """v⁺ = v + h M⁻¹ f(p, v), p⁺ = p + h v⁺: no system to solve."""
    damping_on_rhs = False
    divergence_hint = "integrator: backward-euler (explicit Euler is unstable this stiff)"

    def velocities(self, solver, state, alive):
        (i, j), f = solver.forces(state, alive)
        f = f + solver.damping(state, alive, i, j)
        h = solver.model.params.dt
        return state.v + h * f / solver.model.masses[:, None] * alive[:, None]


INTEGRATORS = {"backward-euler": BackwardEuler, "thesis": ThesisRHS,
               "symplectic-euler": SymplecticEuler}


def integrator(name: str):
    """The strategy for ``simulation.integrator``."""
    if name not in INTEGRATORS:
        raise ValueError(f"unknown integrator {name!r}")
    return INTEGRATORS[name]()
