"""Draw bubbles into an off-screen framebuffer (model.md §5, after Sunkel, Kautz & Seidel 2004).

The renderer takes plain arrays and assumes a moderngl context; it never makes one.
Two ways to draw a bubble (``surfaces``): ``exact`` (default) ray-casts the cell,
sphere ∩ wall half-spaces, on a camera-facing quad, anti-aliased analytically; ``mesh``
is the thesis's way, an icosphere whose vertices the vertex shader moves onto the
walls (4.11-4.12), multisampled. Shaders are compiled with only the features the scene
uses (#defines WALLS, WALL_BUFFER, SMOKE, ENVIRONMENT, WIREFRAME). Colours are linear in a half-float
buffer; a last pass puts the environment behind and turns them into sRGB.
"""
from __future__ import annotations

import math
import os

import numpy as np

from ..resources import resource_dir
from .context import storage_buffers_usable
from .camera import view_projection
from .mesh import icosphere, level_for

WALL_TEXTURE_WIDTH = 1024
GL_SRGB8 = 0x8C41                  # internal format: 8-bit sRGB, decoded by the sampler
LIGHT_DIR = (0.35, 1.0, 0.55)      # key light, world space (smoke shading, highlights)


def shader_source(name: str, defines: dict[str, object], include_common: bool) -> str:
    """GLSL source of shaders/NAME after the version line, its #defines, walls.glsl (with
    WALLS) and common.glsl (with include_common). WALL_BUFFER needs GLSL 4.30."""
    folder = resource_dir("shaders")

    def read(file):
        with open(os.path.join(folder, file)) as fh:
            return fh.read() + "\n"
    version = "430" if "WALL_BUFFER" in defines else "330"
    head = f"#version {version} core\n" + "".join(f"#define {k} {v}\n" for k, v in sorted(defines.items()))
    if "WALLS" in defines:
        head += read("walls.glsl")
    if include_common:
        head += read("common.glsl")
    return head + read(name)


SMOKE_DENSITY = 20.0                    # 1/m: a 10 cm smoky cell lets e^-2 = 14% through its middle
SMOKE_COLOUR = (0.92, 0.92, 0.94)       # the smoke's albedo: a faintly cool white


def smoke_arrays(smoky, smoke=None):
    """(density (n,), colour (n, 3)) of every bubble: 0 for a clear one."""
    smoky = np.asarray(smoky, bool)
    if smoke is None:
        density = np.full(len(smoky), SMOKE_DENSITY)
        colour = np.tile(SMOKE_COLOUR, (len(smoky), 1))
    else:
        density, colour = (np.asarray(a, float) for a in smoke)
    return np.where(smoky, density, 0.0), colour


class Renderer:
    """Draws frames of one size and feature set; reuse it for every frame of a render."""

    def __init__(self, ctx, width: int, height: int, *, samples: int = 4,
                 environment: str | tuple | None = None, smoke: bool = False, walls: bool = True,
                 wireframe: bool = False, surfaces: str = "exact", wall_buffer: bool | None = None,
                 curved: bool = False, film: dict | None = None, liquid_fraction: float = 0.0):
        import moderngl
        self.mgl = moderngl
        self.ctx, self.width, self.height = ctx, width, height
        self.wireframe = wireframe
        # exact: ray-cast cells, anti-aliased analytically, so no multisampling is needed;
        # mesh: the thesis's flattened icospheres, anti-aliased by multisampling
        self.surfaces = "mesh" if wireframe else surfaces
        if self.surfaces not in ("exact", "mesh"):
            raise ValueError(f"unknown surfaces {surfaces!r}")
        self.samples = 1 if self.surfaces == "exact" else max(1, min(samples, ctx.max_samples or 1))
        # walls in storage buffers where GL has them (4.3, and the vertex stage may read
        # them), else in textures; wall_buffer=False forces textures (tests compare the two)
        if wall_buffer is None:
            wall_buffer = storage_buffers_usable(ctx)
        wall_buffer = walls and wall_buffer
        # curved walls (volume: preserve) on the ray-cast path only: the mesh stays flat
        curved = curved and walls and self.surfaces == "exact"
        # film: {thickness nm, drainage s} colours films by interference (render/film.py)
        self.film = None if wireframe else film
        self.features = {k: 1 for k, on in (("WALLS", walls), ("WALL_BUFFER", wall_buffer),
                                              ("CURVED", curved), ("SMOKE", smoke),
                                              ("FILM", self.film is not None),
                                              ("PLATEAU", liquid_fraction > 0 and walls
                                               and self.surfaces == "exact" and not wireframe),
                                              ("ENVIRONMENT", environment is not None),
                                              ("WIREFRAME", wireframe)) if on}
        self._programs: dict = {}
        self.env_texture = None
        if environment is not None:
            # a cube-map folder, or its faces already read (a farm's workers get them so)
            from .environment import load_faces
            size, faces = load_faces(environment) if isinstance(environment, str) else environment
            # an sRGB texture: the sampler decodes to linear (a per-sample pow in the shader
            # cost more than the rest of the lookup), and filters and mip-maps in linear light
            self.env_texture = ctx.texture_cube((size, size), 3, b"".join(faces),
                                                internal_format=GL_SRGB8)
            self.env_texture.build_mipmaps()
            self.env_texture.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
        # a dry foam's Plateau borders: liquid fraction ≈ 0.33 (r / ℓ)² (Weaire & Hutzler,
        # The Physics of Foams, §3), r the border's radius, ℓ an edge's length ~ a radius
        self.border = math.sqrt(liquid_fraction / 0.33)
        self.film_texture = None
        if self.film is not None:
            from .film import reflectance_table
            table = reflectance_table()                     # (angles, thicknesses, 3)
            self.film_texture = ctx.texture((table.shape[1], table.shape[0]), 3,
                                            np.ascontiguousarray(table, np.float32).tobytes(),
                                            dtype="f4")
            self.film_texture.repeat_x = self.film_texture.repeat_y = False
            self.film_texture.filter = (moderngl.LINEAR, moderngl.LINEAR)
        self.bubble = (self.program("bubble.vert", "bubble.frag", self.features)
                       if self.surfaces == "mesh" else self.program("cell.vert", "cell.frag", self.features))
        self._cells = None
        self.post = self.program("fullscreen.vert", "post.frag",
                                 {k: 1 for k in self.features if k == "ENVIRONMENT"})
        self._post_vao = ctx.vertex_array(self.post, [])
        self._meshes: dict = {}
        self._wall_store = None
        # framebuffers: multisampled linear colour -> resolved -> 8-bit sRGB
        self.color_tex = ctx.texture((width, height), 4, dtype="f2")
        self.resolved = ctx.framebuffer([self.color_tex])
        if self.samples > 1:
            self.msaa = ctx.framebuffer([ctx.renderbuffer((width, height), 4, samples=self.samples,
                                                          dtype="f2")])
        else:
            self.msaa = self.resolved
        self.out = ctx.framebuffer([ctx.renderbuffer((width, height), 4)])
        self._id = None
        self._time = 0.0                         # the frame being drawn, s (the film drains)

    # -- GL resources -----------------------------------------------------------------
    def program(self, vert: str, frag: str, defines: dict):
        key = (vert, frag, tuple(sorted(defines)))
        if key not in self._programs:
            self._programs[key] = self.ctx.program(
                vertex_shader=shader_source(vert, defines, include_common=False),
                fragment_shader=shader_source(frag, defines, include_common=True))
        return self._programs[key]

    def _mesh(self, program, level: int):
        key = (id(program), level)
        if key not in self._meshes:
            verts, tris = icosphere(level)
            vbo = self.ctx.buffer(verts.tobytes())
            ibo = self.ctx.buffer(tris.tobytes())
            self._meshes[key] = self.ctx.vertex_array(program, [(vbo, "3f", "in_unit")], ibo)
        return self._meshes[key]

    def _bind_walls(self, prog, planes: np.ndarray, infos: np.ndarray, id_pass: bool = False):
        """The frame's walls where the shaders read them (walls.glsl); the id pass reads no
        flags (it draws every wall), only the curvatures of curved walls."""
        if "WALL_BUFFER" in self.features:
            data = (np.ascontiguousarray(planes, np.float32).tobytes() or bytes(16),
                    np.ascontiguousarray(infos, np.float32).tobytes() or bytes(16))
            if self._wall_store is None:
                self._wall_store = tuple(self.ctx.buffer(reserve=len(d), dynamic=True) for d in data)
            for binding, (buf, raw) in enumerate(zip(self._wall_store, data)):
                if buf.size != len(raw):
                    buf.orphan(len(raw))
                buf.write(raw)
                buf.bind_to_storage_buffer(binding)
            return
        self._upload_wall_textures(planes, infos)
        self._wall_store[0].use(1)
        self._wall_store[1].use(2)
        self._set(prog, "u_walls", 1)
        if not id_pass or "CURVED" in self.features:
            self._set(prog, "u_wall_infos", 2)
        self._set(prog, "u_walls_width", WALL_TEXTURE_WIDTH)

    def _upload_wall_textures(self, planes: np.ndarray, infos: np.ndarray):
        count = max(len(planes), 1)
        rows = math.ceil(count / WALL_TEXTURE_WIDTH)
        texels = np.zeros((rows * WALL_TEXTURE_WIDTH, 4), np.float32)
        texels[:len(planes)] = planes
        info_texels = np.zeros((rows * WALL_TEXTURE_WIDTH, 4), np.float32)
        info_texels[:len(infos)] = infos
        size = (WALL_TEXTURE_WIDTH, rows)
        if self._wall_store is None or self._wall_store[0].size != size:
            if self._wall_store is not None:
                for t in self._wall_store:
                    t.release()
            self._wall_store = (self.ctx.texture(size, 4, dtype="f4"), self.ctx.texture(size, 4, dtype="f4"))
            for t in self._wall_store:
                t.filter = (self.mgl.NEAREST, self.mgl.NEAREST)
        self._wall_store[0].write(texels.tobytes())
        self._wall_store[1].write(info_texels.tobytes())

    # -- frames ---------------------------------------------------------------------------
    @staticmethod
    def _set(prog, name, value):
        """Set a uniform the program must have: a missing one means the shaders and the
        renderer disagree, which must fail loudly (the calls below set only what the
        program's #defines use)."""
        if name not in prog:
            raise RuntimeError(f"the shader program has no uniform {name!r}: shaders/ and "
                               "render/draw.py disagree")
        prog[name].value = value

    def _bind_common(self, prog, eye, vp, walls, id_pass: bool = False):
        """The uniforms of a bubble pass; a shading pass (not the wireframe's or the id
        pass's) also lights and reflects."""
        shading = not (self.wireframe or id_pass)
        self._set(prog, "u_viewproj", tuple(vp.T.ravel()))
        if shading or self.surfaces == "exact":          # the ray-cast cells need the eye
            self._set(prog, "u_eye", tuple(eye))
        if shading:
            self._set(prog, "u_light_dir", LIGHT_DIR)
        if shading and "PLATEAU" in self.features:
            self._set(prog, "u_border", float(self.border))
        if shading and self.film_texture is not None:
            self.film_texture.use(4)
            self._set(prog, "u_film", 4)
            self._set(prog, "u_film_drainage", float(self.film["drainage"]))
            self._set(prog, "u_time", float(self._time))
        if "WALLS" in self.features:
            offsets, planes, infos = walls
            self._bind_walls(prog, planes, infos, id_pass)
        if self.env_texture is not None and shading:
            self.env_texture.use(0)
            self._set(prog, "u_env", 0)

    def _draw_order(self, p, r, alive, eye, vp):
        idx = np.flatnonzero(alive)
        dist = np.linalg.norm(p[idx] - eye, axis=1)
        order = idx[np.argsort(-dist, kind="stable")]        # far to near (thesis: sorted by distance)
        tan_half = 1.0 / vp[1, 1] if vp[1, 1] else 1.0
        px = r[order] / np.maximum(np.linalg.norm(p[order] - eye, axis=1), 1e-9) / tan_half \
            * self.height / 2
        return order, px

    def draw(self, p, r, smoky, alive, walls, camera: dict, t: float, extent: float,
             smoke=None, film_thickness=None) -> np.ndarray:
        """One frame as (height, width, 3) uint8 sRGB.

        p (n, 3), r (n,), smoky, alive (n,) bool; walls = (offsets (n+1,), planes (w, 4),
        infos (w, 4)) from ``frame_walls``; camera: the scene's camera block; t: time, s;
        smoke: (density (n,) 1/m, colour (n, 3) in [0, 1]) of the smoky bubbles' medium
        (ray-cast path), or None for SMOKE_DENSITY and SMOKE_COLOUR; film_thickness: (n,)
        each film's thickness at its bottom at t = 0, nm (NaN or None: the film's default).
        """
        films = np.full(len(r), np.nan) if film_thickness is None else np.asarray(film_thickness, float)
        if self.film is not None:
            films = np.where(np.isnan(films), float(self.film["thickness"]), films)
        ctx, mgl = self.ctx, self.mgl
        eye, vp = view_projection(camera, t, self.width / self.height, extent)
        self._time = t
        self.msaa.use()
        ctx.viewport = (0, 0, self.width, self.height)
        ctx.disable(mgl.DEPTH_TEST)
        ctx.disable(mgl.BLEND)
        ctx.wireframe = False
        self.msaa.clear(0.0, 0.0, 0.0, 0.0)      # the environment goes behind in the last pass

        prog = self.bubble
        self._bind_common(prog, eye, vp, walls)
        ctx.enable(mgl.BLEND)
        ctx.blend_func = mgl.ONE, mgl.ONE_MINUS_SRC_ALPHA      # premultiplied alpha
        ctx.front_face = "ccw"
        ctx.wireframe = self.wireframe
        if not self.wireframe:
            ctx.enable(mgl.CULL_FACE)
        order, px = self._draw_order(p, r, alive, eye, vp)
        if self.surfaces == "exact":
            ctx.disable(mgl.CULL_FACE)
            self._set(prog, "u_pixel_angle", 2.0 / vp[1, 1] / self.height)
            self._draw_cells(prog, order, p, r, smoke_arrays(smoky, smoke), walls[0],
                             up=camera["up"], films=films)
        else:
            self._draw_meshes(prog, order, px, p, r, smoky, walls[0], films)
        ctx.disable(mgl.CULL_FACE)
        ctx.wireframe = False
        ctx.disable(mgl.BLEND)
        if self.msaa is not self.resolved:
            ctx.copy_framebuffer(self.resolved, self.msaa)
        self.out.use()
        self.color_tex.use(3)
        self._set(self.post, "u_image", 3)
        self._set(self.post, "u_inv_viewproj", tuple(np.linalg.inv(vp).T.ravel()))
        if self.env_texture is not None:
            self.env_texture.use(0)
            self._set(self.post, "u_env", 0)
        self._post_vao.render(mgl.TRIANGLES, vertices=3)
        raw = self.out.read(components=3, alignment=1)
        return np.frombuffer(raw, np.uint8).reshape(self.height, self.width, 3)[::-1]

    def _draw_meshes(self, prog, order, px, p, r, smoky, offsets, films):
        """The thesis's way: one flattened icosphere per bubble, back faces then front faces."""
        ctx, mgl = self.ctx, self.mgl
        # the film's colour reads the flag only where smoke or the wireframe tell them apart
        flag_smoke = "SMOKE" in self.features or self.wireframe
        for b, size in zip(order, px):
            # a wireframe shows the mesh itself: keep it coarse enough to read
            vao = self._mesh(prog, min(level_for(size), 3) if self.wireframe else level_for(size))
            self._bubble_uniforms(prog, b, p, r, offsets)
            if flag_smoke:
                self._set(prog, "u_smoky", bool(smoky[b]))
            if self.film is not None:
                self._set(prog, "u_film_thickness", float(films[b]))
            if self.wireframe:
                vao.render(mgl.TRIANGLES)
                continue
            if not smoky[b]:
                ctx.cull_face = "front"            # back faces first, ...
                vao.render(mgl.TRIANGLES)
            ctx.cull_face = "back"                 # ... then front faces
            vao.render(mgl.TRIANGLES)

    def _bubble_uniforms(self, prog, b, p, r, offsets):
        """One bubble's uniforms on the mesh path."""
        self._set(prog, "u_center", tuple(p[b]))
        self._set(prog, "u_radius", float(r[b]))
        if "WALLS" in self.features:
            self._set(prog, "u_wall_first", int(offsets[b]))
            self._set(prog, "u_wall_count", int(offsets[b + 1] - offsets[b]))

    def _cell_vao(self, prog):
        if self._cells is None or self._cells[0] is not prog:
            # an octagon around the unit circle: 5% more area than the disk, a square 27%
            angles = (np.arange(8) + 0.5) * (np.pi / 4)
            corners = (np.stack([np.cos(angles), np.sin(angles)], 1) / np.cos(np.pi / 8)).astype(np.float32)
            faces = np.array([[0, k, k + 1] for k in range(1, 7)], np.uint32)
            vbo = self.ctx.buffer(corners.tobytes())
            ibo = self.ctx.buffer(faces.tobytes())
            inst = self.ctx.buffer(reserve=1024 * 10 * 4, dynamic=True)
            # one instance layout for every variant; an attribute a variant does not read
            # (the id outside the id pass, the wall range without walls) is skipped
            vao = self.ctx.vertex_array(prog, [(vbo, "2f", "in_corner"),
                                               (inst, "3f 1f 4f 1f 1f/i", "in_center", "in_radius",
                                                "in_info", "in_id", "in_film")], ibo, skip_errors=True)
            self._cells = (prog, vao, inst)
        return self._cells

    def _draw_cells(self, prog, order, p, r, smoke, offsets, up=(0.0, 1.0, 0.0), films=None):
        """All bubbles in one instanced draw, far to near; each fragment composites the back
        and the front of its bubble's film (and the smoke between them). smoke: (density
        (n,), colour (n, 3)), density 0 for a clear bubble."""
        if not len(order):
            return
        self._set(prog, "u_up", tuple(float(c) for c in up))
        _, vao, inst = self._cell_vao(prog)
        idx = np.asarray(order)
        data = np.zeros((len(idx), 10), np.float32)
        data[:, :3] = p[idx]
        data[:, 3] = r[idx]
        data[:, 4] = offsets[idx]
        data[:, 5] = offsets[idx + 1] - offsets[idx]
        density, colour = smoke
        data[:, 6] = density[idx]
        # the colour in one float, 8 bits a channel (exact in float32's 24-bit mantissa)
        rgb = np.clip(np.round(np.asarray(colour, float)[idx] * 255), 0, 255)
        data[:, 7] = rgb[:, 0] * 65536 + rgb[:, 1] * 256 + rgb[:, 2]
        data[:, 8] = idx
        if films is not None:
            data[:, 9] = films[idx]
        raw = data.tobytes()
        if inst.size < len(raw):
            inst.orphan(len(raw))
        inst.write(raw)
        vao.render(self.mgl.TRIANGLES, instances=len(idx))

    def id_buffer(self, p, r, alive, walls, camera: dict, t: float, extent: float):
        """What is drawn where: world positions (h, w, 3) float32 and bubble ids (h, w), -1 = none.

        The same vertex shader and wall clipping as ``draw``, with a depth test and no
        blending; for tests that check the drawing against the geometry.
        """
        ctx, mgl = self.ctx, self.mgl
        names = ("bubble.vert", "bubble.frag") if self.surfaces == "mesh" else ("cell.vert", "cell.frag")
        prog = self.program(*names, {**{k: 1 for k in self.features
                                        if k.startswith("WALL") or k == "CURVED"}, "ID_PASS": 1})
        if self._id is None:
            tex = ctx.texture((self.width, self.height), 4, dtype="f4")
            self._id = (tex, ctx.framebuffer([tex], ctx.depth_renderbuffer((self.width, self.height))))
        tex, fbo = self._id
        eye, vp = view_projection(camera, t, self.width / self.height, extent)
        fbo.use()
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        ctx.enable(mgl.DEPTH_TEST)
        ctx.disable(mgl.BLEND)
        ctx.disable(mgl.CULL_FACE)
        self._bind_common(prog, eye, vp, walls, id_pass=True)
        offsets = walls[0]
        if self.surfaces == "exact":
            self._set(prog, "u_pixel_angle", 2.0 / vp[1, 1] / self.height)
            self._draw_cells(prog, np.flatnonzero(alive), p, r,
                             (np.zeros(len(r)), np.zeros((len(r), 3))), offsets, up=camera["up"])
        for b in (np.flatnonzero(alive) if self.surfaces == "mesh" else []):
            self._bubble_uniforms(prog, b, p, r, offsets)
            self._set(prog, "u_id", int(b))
            self._mesh(prog, 4).render(mgl.TRIANGLES)
        ctx.disable(mgl.DEPTH_TEST)
        data = np.frombuffer(tex.read(), np.float32).reshape(self.height, self.width, 4)[::-1]
        return data[..., :3].copy(), data[..., 3].astype(np.int64) - 1
