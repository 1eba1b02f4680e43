"""The scene schema: the one source of truth for scene keys, types and defaults.

Validation (``loader.py``), ``foamsim schema`` (JSON Schema) and ``validate --show``
all come from the tree below. Units are SI: metres, seconds, kilograms.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

FORMATION_KINDS = (
    "cube", "hexagonal-prism", "tetrahedron", "triangular-prism",
    "pentagonal-prism", "octahedron", "dodecahedron",
)
REQUIRED = object()   # marks a key that has no default

# Physical ranges: a value outside them describes no foam foamsim can simulate or draw,
# and would end in overflows deep inside a run. Generous on purpose.
MAX_COORDINATE = 1.0e3           # m: bubbles and clusters within a kilometre of the origin
MAX_CAMERA_COORDINATE = 1.0e4    # m: the camera may stand further out
MIN_RADIUS, MAX_RADIUS = 1.0e-5, 10.0   # m: from micro-foam (10 µm) to giant bubbles
MAX_SPEED = 1.0e3                # m/s, each component of a start velocity
MAX_TIME = 1.0e6                 # s: spawn and release times, intervals (11 days)
MAX_MASS = 1.0e3                 # kg
MAX_STIFFNESS = 1.0e9            # N/m: spring and frame stiffness
MAX_DAMPING = 1.0e6              # kg/s
MAX_GRAVITY = 1.0e4              # m/s², each component (a thousand g)
MAX_ORBIT = 1.0e5                # degrees per second
MAX_SMOKE_DENSITY = 1.0e5        # 1/m: opaque within 10 µm


def _smoke(doc):
    return _obj(doc,
                density=_num("extinction coefficient of the smoke, 1/m: light crossing L metres "
                             "of it keeps exp(-density L) (Beer-Lambert)", 20.0, minimum=0.0,
                             maximum=MAX_SMOKE_DENSITY),
                colour=Field("vec3", "the smoke's albedo, linear RGB in [0, 1]: the share of "
                             "each colour it scatters", [0.92, 0.92, 0.94], minimum=0.0,
                             maximum=1.0))


@dataclass(frozen=True)
class Field:
    """One scene key.

    kind: number | integer | boolean | string | enum | vec3 | range | gravity | object | list
    """
    kind: str
    doc: str
    default: Any = None
    minimum: float | None = None          # inclusive
    exclusive_minimum: float | None = None
    maximum: float | None = None          # inclusive
    exclusive_maximum: float | None = None
    choices: tuple = ()
    nullable: bool = False                # null is allowed (and is then the default)
    fields: dict = field(default_factory=dict)   # for object, and list items
    item: "Field | None" = None           # for list


def _num(doc, default=REQUIRED, **kw):
    return Field("number", doc, default, **kw)


def _vec(doc, default=REQUIRED, bound=None):
    """Three numbers, each within [-bound, bound] where a bound is given."""
    return Field("vec3", doc, default, minimum=None if bound is None else -bound, maximum=bound)


def _obj(doc, **fields):
    return Field("object", doc, None, fields=fields)


SCENE = _obj(
    "A foamsim scene.",
    name=Field("string", "free text shown in logs and reports", "untitled"),
    simulation=_obj(
        "the spring-foam simulation (model.md §2-4)",
        dt=_num("time step h, s", 0.01, exclusive_minimum=0.0, maximum=1.0),
        steps=Field("integer", "fixed number of steps", 600, minimum=0),
        stiffness=_num("spring constant k_s, N/m (thesis 5.3)", 40.0, exclusive_minimum=0.0,
                       maximum=MAX_STIFFNESS),
        damping=_obj(
            "damping coefficients (thesis 5.6)",
            viscous=_num("c_vis, kg/s", 0.02, minimum=0.0, maximum=MAX_DAMPING),
            laplacian=_num("c_lap, kg/s, on the normalised graph Laplacian", 0.05, minimum=0.0,
                           maximum=MAX_DAMPING),
        ),
        gravity=Field("gravity", "m/s^2, or false to leave gravity out", [0.0, -9.78, 0.0],
                      minimum=-MAX_GRAVITY, maximum=MAX_GRAVITY),
        integrator=Field("enum", "time integration: backward-euler (correct right-hand side), "
                         "thesis (its literal right-hand side, damping counted twice), "
                         "symplectic-euler (explicit baseline)", "backward-euler",
                         choices=("backward-euler", "thesis", "symplectic-euler")),
        jacobian=Field("enum", "position Jacobian: clamped (Choi & Ko: compressed springs keep "
                       "it positive semi-definite) or exact (thesis 5.16)", "clamped",
                       choices=("clamped", "exact")),
        contacts=Field("enum", "which pairs are springs: walls (pairs sharing a visible wall, "
                       "model.md §7) or overlap (every overlapping pair, the thesis's rule)",
                       "walls", choices=("walls", "overlap")),
        solver=_obj(
            "linear solver of each implicit step",
            method=Field("enum", "cg (conjugate gradients) or direct (sparse LU)", "cg",
                         choices=("cg", "direct")),
            rtol=_num("relative residual at which CG stops", 1.0e-6,
                      exclusive_minimum=0.0, exclusive_maximum=1.0),
            max_iter=Field("integer", "CG iteration limit; reaching it stops the run", 500,
                           minimum=1, maximum=1_000_000),
            preconditioner=Field("enum", "CG preconditioner", "jacobi",
                                 choices=("none", "jacobi", "block-jacobi")),
        ),
        seed=Field("integer", "every random choice in the scene derives from it", 0, minimum=0),
        volume=Field("enum", "preserve: each bubble keeps the air of its scene radius (its "
                     "sphere radius grows in a cluster until its cell holds 4/3 π r³); "
                     "free-radius: the thesis's spheres keep their scene radius",
                     "preserve", choices=("preserve", "free-radius")),
    ),
    bubbles=Field("list", "explicit bubbles", [], item=_obj(
        "one bubble",
        position=_vec("centre, m", bound=MAX_COORDINATE),
        radius=_num("radius, m", minimum=MIN_RADIUS, maximum=MAX_RADIUS),
        velocity=_vec("initial velocity, m/s", [0.0, 0.0, 0.0], bound=MAX_SPEED),
        mass=_num("kg; default: soap film plus the air it holds (foamcli.sim.model.default_mass)",
                  None, exclusive_minimum=0.0, maximum=MAX_MASS, nullable=True),
        smoky=Field("boolean", "filled with smoke (its look: smoke)", False),
        smoke=_smoke("the smoke inside a smoky bubble: a medium the exact surfaces draw "
                     "(the mesh path draws it milky white)"),
        film_thickness=_num("nm: this bubble's film at its bottom at t = 0 (default: "
                            "render.film.thickness)", None, minimum=0.0, maximum=5000.0,
                            nullable=True),
        spawn=_num("s: the bubble enters the scene at this time", 0.0, minimum=0.0,
                   maximum=MAX_TIME),
    )),
    formations=Field("list", "Bubble Show formations, expanded into bubbles", [], item=_obj(
        "one formation: outer bubbles on the face normals of a polyhedron, smoky centre last",
        kind=Field("enum", "the polyhedron the centre is pressed into", REQUIRED,
                   choices=FORMATION_KINDS),
        center=_vec("centre of the formation, m", [0.0, 0.0, 0.0], bound=MAX_COORDINATE),
        radius=_num("radius of the outer bubbles, m", 0.05, minimum=MIN_RADIUS, maximum=MAX_RADIUS),
        center_radius=_num("radius of the smoky centre, m (default: radius)", None,
                           minimum=MIN_RADIUS, maximum=MAX_RADIUS, nullable=True),
        start=_num("s: first bubble's spawn time", 0.0, minimum=0.0, maximum=MAX_TIME),
        interval=_num("s between consecutive bubbles; the smoky centre comes last", 0.4,
                      minimum=0.0, maximum=MAX_TIME),
        smoky=Field("boolean", "whether the centre is filled with smoke", True),
        smoke=_smoke("the smoke inside the centre"),
        jitter=_num("random displacement of each start position, in outer radii", 0.0,
                    minimum=0.0, maximum=0.5),
        frame=_obj(
            "the performer's wire frame: a spring holding each outer bubble to its slot",
            stiffness=_num("N/m; default 100 x simulation.stiffness; 0 leaves the formation "
                           "free (it buckles, model.md §7)", None, minimum=0.0,
                           maximum=1000 * MAX_STIFFNESS, nullable=True),
            release=_num("s: the frame lets go at this time (default: never)", None,
                         minimum=0.0, maximum=MAX_TIME, nullable=True),
        ),
    )),
    foam=Field("list", "random foam clusters, grown bubble by bubble", [], item=_obj(
        "one foam cluster",
        count=Field("integer", "number of bubbles", REQUIRED, minimum=1),
        radius=Field("range", "radii drawn uniformly from [min, max], m", [0.02, 0.05],
                     minimum=MIN_RADIUS, maximum=MAX_RADIUS),
        center=_vec("centre of the cluster, m", [0.0, 0.0, 0.0], bound=MAX_COORDINATE),
        spawn=_num("s: the cluster enters the scene at this time", 0.0, minimum=0.0,
                   maximum=MAX_TIME),
        seed=Field("integer", "random seed (default: simulation.seed + index)", None,
                   minimum=0, nullable=True),
    )),
    camera=_obj(
        "the camera",
        position=_vec("eye, m", [0.4, 0.25, 0.6], bound=MAX_CAMERA_COORDINATE),
        target=_vec("point looked at, m", [0.0, 0.0, 0.0], bound=MAX_CAMERA_COORDINATE),
        up=_vec("up direction (any length but zero)", [0.0, 1.0, 0.0], bound=1.0e6),
        fov=_num("vertical field of view, degrees", 40.0, minimum=0.1, exclusive_maximum=180.0),
        orbit=_num("degrees per second the camera circles the target about up", 0.0,
                   minimum=-MAX_ORBIT, maximum=MAX_ORBIT),
    ),
    render=_obj(
        "drawing and output",
        width=Field("integer", "pixels", 1280, minimum=16),
        height=Field("integer", "pixels", 720, minimum=16),
        fps=_num("frames per second of simulated time", 30.0, exclusive_minimum=0.0,
                 maximum=1000.0),
        environment=Field("string", "cube map: a name in cubemaps/, a folder of six faces "
                          "(px nx py ny pz nz), or none", "default"),
        surfaces=Field("enum", "exact: each bubble's cell (sphere cut by its walls) ray-cast per "
                       "pixel; mesh: the thesis's icospheres with vertices moved onto the walls "
                       "in the vertex shader (4.11-4.12)", "exact", choices=("exact", "mesh")),
        wireframe=Field("boolean", "draw the bubbles' meshes as lines (thesis figure 7.5; "
                        "implies surfaces: mesh)", False),
        samples=Field("integer", "multisample anti-aliasing samples for surfaces: mesh (exact "
                      "surfaces are anti-aliased analytically)", 4,
                      minimum=1, maximum=16),
        crf=Field("integer", "H.264 quality for .mp4 (0 best .. 51 worst)", 20,
                  minimum=0, maximum=51),
        liquid_fraction=_num("the share of the foam's volume that is liquid: it sets the "
                             "width of the Plateau borders where films meet (0: none, and "
                             "no border code is compiled)", 0.001, minimum=0.0, maximum=0.3),
        film=_obj(
            "the soap film's colour: thin-film interference from its thickness, which drains "
            "with height and time (README, 'The film')",
            interference=Field("boolean", "colour films by interference (false: a colourless "
                               "Fresnel reflection, and no interference code is compiled)", True),
            thickness=_num("nm: a film's thickness at the bottom of a bubble at t = 0", 600.0,
                           minimum=0.0, maximum=5000.0),
            drainage=_num("s: the drainage time: the film thins as 1 / sqrt(1 + t / drainage)",
                          30.0, exclusive_minimum=0.0, maximum=MAX_TIME),
        ),
    ),
)


def defaults(spec: Field = SCENE) -> Any:
    """The fully defaulted value of a schema node (lists default to empty)."""
    if spec.kind == "object":
        return {k: defaults(f) for k, f in spec.fields.items()}
    if spec.default is REQUIRED:
        return None
    if isinstance(spec.default, list):
        return list(spec.default)
    return spec.default


def json_schema() -> dict:
    """JSON Schema (draft 2020-12) of a scene file, for yaml-language-server."""
    def conv(spec: Field) -> dict:
        out: dict = {"description": spec.doc}
        if spec.kind == "object":
            out.update(type="object", additionalProperties=False,
                       properties={k: conv(f) for k, f in spec.fields.items()})
            req = [k for k, f in spec.fields.items() if f.default is REQUIRED]
            if req:
                out["required"] = req
            return out
        if spec.kind == "list":
            out.update(type="array", items=conv(spec.item))
            return out
        simple = {"number": "number", "integer": "integer", "boolean": "boolean",
                  "string": "string", "enum": "string"}
        bounds = {name: getattr(spec, key) for key, name in (
            ("minimum", "minimum"), ("exclusive_minimum", "exclusiveMinimum"),
            ("maximum", "maximum"), ("exclusive_maximum", "exclusiveMaximum"))
            if getattr(spec, key) is not None}
        component = {"type": "number", **bounds}      # a vector's or range's numbers
        if spec.kind in simple:
            out["type"] = [simple[spec.kind], "null"] if spec.nullable else simple[spec.kind]
            out.update(bounds)
        elif spec.kind == "vec3":
            out.update(type="array", items=component, minItems=3, maxItems=3)
        elif spec.kind == "range":
            out.update(type="array", items=component, minItems=2, maxItems=2)
        elif spec.kind == "gravity":
            out["oneOf"] = [{"type": "array", "items": component, "minItems": 3, "maxItems": 3},
                            {"const": False}]
        if spec.choices:
            out["enum"] = list(spec.choices)
        if spec.default is not REQUIRED and spec.default is not None:
            out["default"] = spec.default
        return out

    schema = conv(SCENE)
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "foamsim scene"
    return schema
