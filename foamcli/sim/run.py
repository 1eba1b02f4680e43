"""The simulation driver: owns the loop, records states, packages the trajectory."""
from __future__ import annotations

from typing import Callable, Iterator

import numpy as np

from ..errors import SimulationError
from .solver import FoamSolver
from .model import Model, State, build_model, initial_state
from .trajectory import Trajectory


def iter_states(model: Model, solver: FoamSolver | None = None) -> Iterator[State]:
    """Yield the state at step 0, 1, ..., params.steps (raises SimulationError)."""
    solver = solver or FoamSolver(model)
    state = solver.start(initial_state(model))
    yield state
    for _ in range(model.params.steps):
        state = solver.step(state)
        yield state


def simulate(scene, every: int = 1, progress: Callable[[int, int], None] | None = None,
             solver: FoamSolver | None = None) -> Trajectory:
    """Run a scene (a Scene, its data dict or a Model); record every K-th step and the last.

    On a numerical fault the SimulationError carries ``partial``: the records made so
    far, as an incomplete Trajectory.
    """
    model = scene if isinstance(scene, Model) else build_model(scene)
    if every < 1:
        raise ValueError("every must be >= 1")
    steps = model.params.steps
    records: list[State] = []
    try:
        for state in iter_states(model, solver):
            if state.step % every == 0 or state.step == steps:
                records.append(state)
            if progress:
                progress(state.step, steps)
    except SimulationError as exc:
        exc.partial = _package(model, records, complete=False, message=str(exc))
        raise
    return _package(model, records)


def _package(model: Model, records: list[State], complete: bool = True, message: str = ""):
    n = model.n
    f = len(records)
    return Trajectory(
        t=np.array([s.t for s in records], dtype=np.float64),
        step=np.array([s.step for s in records], dtype=np.int64),
        positions=np.array([s.p for s in records]).reshape(f, n, 3),
        velocities=np.array([s.v for s in records]).reshape(f, n, 3),
        radii=model.radii.copy(), masses=model.masses.copy(), smoky=model.smoky.copy(),
        alive=np.array([s.alive for s in records], dtype=bool).reshape(f, n),
        sphere_radii=np.array([model.radii if s.radii is None else s.radii
                               for s in records], dtype=np.float64).reshape(f, n),
        smoke_density=None if model.smoke_density is None else model.smoke_density.copy(),
        smoke_colour=None if model.smoke_colour is None else model.smoke_colour.copy(),
        film_thickness=None if model.film_thickness is None else model.film_thickness.copy(),
        complete=complete, message=message)
