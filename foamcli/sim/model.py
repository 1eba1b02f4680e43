"""Static description of a foam (``Model``) apart from its time-varying ``State``.

Bubble order (README, "Scenes"): explicit ``bubbles`` in file order, then each formation's
bubbles in spawn order, then each foam's.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .forces import rest_length
from .formations import formation_normals
from .foam import grow_foam, inflate
from .precompile import ensure as ensure_compiled

AIR_DENSITY = 1.2          # kg/m³ at room temperature
FILM_DENSITY = 1000.0      # kg/m³, soapy water
FILM_THICKNESS = 1.0e-6    # m, a typical soap film (interference colours: 0.1-2 µm)
FRAME_STIFFNESS_FACTOR = 100.0  # default wire-frame spring = 100 x k_s: holds slots to ~1%
SPAWN_SLACK = 1e-9         # x dt: a bubble spawning this near a step's time is alive in it


def default_mass(radius):
    """Mass of a bubble of this radius, kg: the air it encloses plus its soap film.

    The thesis gives no rule. A bubble's inertia is that of the air it carries along
    (ρ_air 4/3 π r³) plus the film (ρ_water 4π r² t, t = 1 µm); for r = 5 cm that is
    0.63 g + 0.03 g. Scale-aware: a small bubble is lighter and so reacts faster.
    """
    r = np.asarray(radius, dtype=float)
    return AIR_DENSITY * 4.0 / 3.0 * np.pi * r ** 3 + FILM_DENSITY * 4.0 * np.pi * r ** 2 * FILM_THICKNESS


@dataclass(frozen=True)
class Params:
    """Simulation settings (scene ``simulation:``)."""
    dt: float
    steps: int
    stiffness: float
    c_vis: float
    c_lap: float
    gravity: np.ndarray          # (3,) m/s², zeros when the scene leaves gravity out
    integrator: str = "backward-euler"
    jacobian: str = "clamped"
    contacts: str = "walls"
    solver: str = "cg"
    rtol: float = 1e-6
    max_iter: int = 500
    preconditioner: str = "jacobi"
    volume: str = "free-radius"    # preserve | free-radius (the scene's default: preserve)


@dataclass
class Model:
    """What does not change during a run. Arrays are (n,) or (n, 3), SI units.

    ``radii`` are the bubbles' free radii: their air, V0 = 4/3 π r³. The sphere radii
    used for contacts and drawing are the State's (equal to these under
    ``volume: free-radius``).
    """
    radii: np.ndarray
    masses: np.ndarray
    smoky: np.ndarray
    spawn: np.ndarray
    p0: np.ndarray
    v0: np.ndarray
    params: Params
    # wire-frame springs holding formation bubbles to their slots
    anchor_index: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    anchor_point: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    anchor_k: np.ndarray = field(default_factory=lambda: np.zeros(0))
    anchor_release: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # where each slot is: at the formation's centre + normal x rest length(centre, bubble)
    anchor_origin: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    anchor_normal: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    anchor_centre: np.ndarray = field(default_factory=lambda: np.zeros(0, int))   # the centre bubble
    sphere_radii0: np.ndarray | None = None   # the sphere radii at t = 0 (None: the free radii)
    name: str = "untitled"
    # the smoke of each bubble, drawn where smoky: extinction 1/m (0 for clear), albedo RGB
    smoke_density: np.ndarray | None = None   # (n,)
    smoke_colour: np.ndarray | None = None    # (n, 3)
    film_thickness: np.ndarray | None = None  # (n,) nm; NaN: the scene's default

    @property
    def n(self) -> int:
        return len(self.radii)

    def alive_at(self, t: float) -> np.ndarray:
        """Which bubbles have entered the scene at time t, s: (n,) bool (the one rule)."""
        return self.spawn <= t + SPAWN_SLACK * self.params.dt


@dataclass
class State:
    """Time-varying data: positions, velocities (n, 3), who has entered the scene, and the
    sphere radii (n,), m (None: the free radii)."""
    p: np.ndarray
    v: np.ndarray
    alive: np.ndarray
    t: float = 0.0
    step: int = 0
    radii: np.ndarray | None = None

    def copy(self) -> "State":
        return State(self.p.copy(), self.v.copy(), self.alive.copy(), self.t, self.step,
                     None if self.radii is None else self.radii.copy())


def params_from_scene(sim: dict) -> Params:
    g = sim["gravity"]
    return Params(
        dt=sim["dt"], steps=sim["steps"], stiffness=sim["stiffness"],
        c_vis=sim["damping"]["viscous"], c_lap=sim["damping"]["laplacian"],
        gravity=np.zeros(3) if g is False else np.asarray(g, dtype=float),
        integrator=sim["integrator"], jacobian=sim["jacobian"], contacts=sim["contacts"],
        solver=sim["solver"]["method"], rtol=sim["solver"]["rtol"],
        max_iter=sim["solver"]["max_iter"], preconditioner=sim["solver"]["preconditioner"],
        volume=sim["volume"],
    )


def build_model(scene) -> Model:
    """Expand a validated scene (``Scene`` or its ``data`` dict) into a Model."""
    ensure_compiled()        # a machine's first run: the kernels compiled on every core
    data = scene.data if hasattr(scene, "data") else scene
    sim = data["simulation"]
    params = params_from_scene(sim)
    pos, vel, rad, mass, smoky, spawn = [], [], [], [], [], []
    smoke = []      # (density, colour) of every bubble's smoke (drawn only where smoky)
    films = []      # each bubble's film thickness, nm (NaN: the scene's render.film default)
    sphere = []     # (index, sphere radii) of inflated foams
    anchors = []    # (index, point, k, release, origin, normal, centre index)

    def add(p, r, v=(0.0, 0.0, 0.0), m=None, s=False, t=0.0, look=None, film=None):
        pos.append(np.asarray(p, float)); vel.append(np.asarray(v, float)); rad.append(float(r))
        mass.append(float(default_mass(r)) if m is None else float(m))
        smoky.append(bool(s)); spawn.append(float(t))
        smoke.append((look["density"], look["colour"]) if s and look else (0.0, [0.0, 0.0, 0.0]))
        films.append(np.nan if film is None else float(film))
        return len(pos) - 1

    for b in data["bubbles"]:
        add(b["position"], b["radius"], b["velocity"], b["mass"], b["smoky"], b["spawn"],
            b["smoke"], b["film_thickness"])

    seed = sim["seed"]
    for fi, f in enumerate(data["formations"]):
        rng = np.random.default_rng([seed, 1, fi])
        r_out = f["radius"]
        r_in = f["center_radius"] or r_out
        center = np.asarray(f["center"], float)
        normals = formation_normals(f["kind"])
        slots = center + normals * rest_length(r_in, r_out)
        k_frame = f["frame"]["stiffness"]
        k_frame = FRAME_STIFFNESS_FACTOR * sim["stiffness"] if k_frame is None else k_frame
        release = np.inf if f["frame"]["release"] is None else f["frame"]["release"]
        centre_index = len(pos) + len(slots)
        for j, slot in enumerate(slots):
            start = slot + f["jitter"] * r_out * rng.uniform(-1.0, 1.0, 3)
            i = add(start, r_out, t=f["start"] + j * f["interval"])
            if k_frame > 0:
                anchors.append((i, slot, k_frame, release, center, normals[j], centre_index))
        start = center + f["jitter"] * r_out * rng.uniform(-1.0, 1.0, 3)
        add(start, r_in, s=f["smoky"], t=f["start"] + len(slots) * f["interval"], look=f["smoke"])

    for fi, f in enumerate(data["foam"]):
        fseed = f["seed"] if f["seed"] is not None else [seed, 2, fi]
        p, r = grow_foam(f["count"], f["radius"][0], f["radius"][1], f["center"],
                         np.random.default_rng(fseed))
        if params.volume == "preserve":
            p, spheres = inflate(p, r)
            sphere.append((len(pos), spheres))
        for x, rr in zip(p, r):
            add(x, rr, t=f["spawn"])

    n = len(pos)
    model = Model(
        radii=np.array(rad), masses=np.array(mass), smoky=np.array(smoky, bool),
        spawn=np.array(spawn), p0=np.array(pos).reshape(n, 3), v0=np.array(vel).reshape(n, 3),
        params=params, name=data["name"],
        smoke_density=np.array([d for d, _ in smoke], float),
        smoke_colour=np.array([c for _, c in smoke], float).reshape(n, 3),
        film_thickness=np.array(films, float),
    )
    if sphere:
        model.sphere_radii0 = model.radii.copy()
        for start, spheres in sphere:
            model.sphere_radii0[start:start + len(spheres)] = spheres
    if anchors:
        model.anchor_index = np.array([a[0] for a in anchors], int)
        model.anchor_point = np.array([a[1] for a in anchors], float)
        model.anchor_k = np.array([a[2] for a in anchors], float)
        model.anchor_release = np.array([a[3] for a in anchors], float)
        model.anchor_origin = np.array([a[4] for a in anchors], float)
        model.anchor_normal = np.array([a[5] for a in anchors], float)
        model.anchor_centre = np.array([a[6] for a in anchors], int)
    return model


def initial_state(model: Model) -> State:
    """The state at t = 0; its sphere radii are the free radii (a solver that preserves
    volume finds the right ones before its first step)."""
    radii = model.radii if model.sphere_radii0 is None else model.sphere_radii0
    return State(model.p0.copy(), model.v0.copy(), model.alive_at(0.0), 0.0, 0, radii.copy())
