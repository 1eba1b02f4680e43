"""The trajectory file of ``foamsim simulate``: a NumPy .npz (README, "Trajectory file").

F records of N bubbles, every bubble of the scene in its fixed order:

    t           (F,)       float64  simulated time of each record, s
    step        (F,)       int64    step index of each record
    positions   (F, N, 3)  float64  bubble centres, m
    velocities  (F, N, 3)  float64  m/s
    radii       (N,)       float64  each bubble's (free) radius, m
    masses      (N,)       float64  kg
    smoky       (N,)       bool
    alive       (F, N)     bool     whether bubble i has entered the scene at record f
    sphere_radii (F, N)    float64  each record's sphere radii, m: with volume: preserve they
                                    grow in a cluster until every cell holds 4/3 π radii³;
                                    equal to radii under free-radius
    smoke_density (N,)     float64  the smoke of each smoky bubble: extinction, 1/m (0: clear)
    smoke_colour (N, 3)    float64  its albedo, linear RGB in [0, 1]
    film_thickness (N,)    float64  each film's thickness at its bottom at t = 0, nm (NaN:
                                    the scene's render.film.thickness)
    complete    ()         bool     False when a numerical fault stopped the run (message)

A file without sphere_radii (from before volume preservation) reads as radii throughout;
one without smoke_density and smoke_colour draws its smoky bubbles with the default smoke,
one without film_thickness every film at the scene's thickness.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..errors import SceneError
from ..atomic import atomic_path

# key -> (number of dimensions, dtype kind) of the table above
_KEYS = {"t": (1, "f"), "step": (1, "i"), "positions": (3, "f"), "velocities": (3, "f"),
         "radii": (1, "f"), "masses": (1, "f"), "smoky": (1, "b"), "alive": (2, "b")}


@dataclass
class Trajectory:
    """Records of a run. F records of N bubbles; shapes as in the module's table."""
    t: np.ndarray            # (F,) s
    step: np.ndarray         # (F,) int64
    positions: np.ndarray    # (F, N, 3) m
    velocities: np.ndarray   # (F, N, 3) m/s
    radii: np.ndarray        # (N,) m
    masses: np.ndarray       # (N,) kg
    smoky: np.ndarray        # (N,) bool
    alive: np.ndarray        # (F, N) bool
    sphere_radii: np.ndarray | None = None   # (F, N) m; None: radii throughout
    smoke_density: np.ndarray | None = None  # (N,) 1/m; None: the default smoke
    smoke_colour: np.ndarray | None = None   # (N, 3)
    film_thickness: np.ndarray | None = None  # (N,) nm, NaN: the default; None: all default
    complete: bool = True    # False when the run stopped early (see message)
    message: str = ""

    def __post_init__(self):
        if self.sphere_radii is None:
            self.sphere_radii = np.broadcast_to(self.radii, self.positions.shape[:2]).copy()

    @property
    def frames(self) -> int:
        return len(self.t)

    def save(self, path: str | os.PathLike) -> None:
        """Write the .npz under a temporary name, then rename it into place."""
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez_compressed(
                    fh, t=self.t.astype(np.float64), step=self.step.astype(np.int64),
                    positions=self.positions.astype(np.float64),
                    velocities=self.velocities.astype(np.float64),
                    radii=self.radii.astype(np.float64), masses=self.masses.astype(np.float64),
                    smoky=self.smoky.astype(bool), alive=self.alive.astype(bool),
                    sphere_radii=self.sphere_radii.astype(np.float64),
                    **({} if self.smoke_density is None else
                       {"smoke_density": self.smoke_density.astype(np.float64),
                        "smoke_colour": self.smoke_colour.astype(np.float64)}),
                    **({} if self.film_thickness is None else
                       {"film_thickness": self.film_thickness.astype(np.float64)}),
                    complete=np.array(self.complete), message=np.array(self.message))
                fh.flush()
                os.fsync(fh.fileno())

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Trajectory":
        """Read and check a trajectory file; a bad one is a SceneError (exit 2)."""
        path = os.fspath(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise SceneError("no such trajectory file", path) from None
        except (OSError, ValueError) as exc:
            raise SceneError(f"not a trajectory file (.npz): {exc}", path) from None
        for key, (ndim, kind) in _KEYS.items():
            if key not in arrays:
                raise SceneError(f"trajectory has no '{key}' array", path, key=key)
            a = arrays[key]
            if a.ndim != ndim or a.dtype.kind != kind:
                raise SceneError(f"expected {ndim}-d {kind} array, got {a.ndim}-d {a.dtype}",
                                 path, key=key)
        f, n = arrays["positions"].shape[:2]
        if arrays["positions"].shape[2] != 3 or arrays["velocities"].shape != (f, n, 3) \
                or arrays["alive"].shape != (f, n) or len(arrays["t"]) != f \
                or len(arrays["radii"]) != n:
            raise SceneError("trajectory arrays disagree in shape", path)
        sphere = arrays.get("sphere_radii")
        if sphere is not None and (sphere.shape != (f, n) or sphere.dtype.kind != "f"):
            raise SceneError(f"expected a ({f}, {n}) float array, got {sphere.shape} {sphere.dtype}",
                             path, key="sphere_radii")
        density, colour = arrays.get("smoke_density"), arrays.get("smoke_colour")
        if (density is None) != (colour is None) or (density is not None and (
                density.shape != (n,) or colour.shape != (n, 3) or density.dtype.kind != "f"
                or colour.dtype.kind != "f")):
            raise SceneError(f"expected smoke_density ({n},) and smoke_colour ({n}, 3) float "
                             "arrays together", path, key="smoke_density")
        films = arrays.get("film_thickness")
        if films is not None and (films.shape != (n,) or films.dtype.kind != "f"):
            raise SceneError(f"expected a ({n},) float array, got {films.shape} {films.dtype}",
                             path, key="film_thickness")
        return cls(arrays["t"], arrays["step"], arrays["positions"], arrays["velocities"],
                   arrays["radii"], arrays["masses"], arrays["smoky"], arrays["alive"], sphere,
                   density, colour, films, bool(arrays.get("complete", np.array(True))),
                   str(arrays.get("message", np.array(""))))
