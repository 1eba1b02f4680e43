"""The renderer, through the real EGL context (llvmpipe in CI) and the real bundled ffmpeg."""
import os

import imageio_ffmpeg
import numpy as np
import pytest
from PIL import Image

from foamcli.render.draw import WALL_TEXTURE_WIDTH, Renderer, storage_buffers_usable
from foamcli.render.environment import resolve_environment
from foamcli.sim.contacts import ContactFinder
from foamcli.walls.frame import frame_walls
from foamcli.sim.foam import grow_foam
from conftest import ROOT, foamsim

REFERENCES = os.path.join(ROOT, "tests", "references")
# golden-image tolerance: at most 1% of pixels may differ by more than 4/255 in any channel
PIXEL_TOLERANCE = 4
MAX_BAD_FRACTION = 0.01

SMALL = """
simulation: {{steps: {steps}, dt: 0.01}}
bubbles:
  - {{position: [0, 0, 0], radius: 0.05}}
  - {{position: [0.07, 0.01, 0], radius: 0.04, smoky: true}}
camera: {{position: [0.1, 0.05, 0.3], target: [0.03, 0, 0]}}
render: {{width: 64, height: 48, fps: 10, samples: 1}}
"""


def write_scene(tmp_path, text, name="s.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_context_is_real_egl(gl):
    from foamcli.render.context import describe
    info = describe(gl)
    assert info["version"] and info["renderer"]
    assert gl.error == "GL_NO_ERROR"
    # Mesa's llvmpipe (every machine here, and CI) has GL 4.5: the wall-buffer tests below
    # skip only on a GL without storage buffers, never on the machines that run make test
    if "llvmpipe" in info["renderer"]:
        assert info["wall_storage"] == "storage buffers"


def test_single_bubble_matches_reference(tmp_path):
    res = foamsim("render", os.path.join(REFERENCES, "single-bubble.yaml"), "--frames", "0",
                  "-o", tmp_path / "f_#.png")
    assert res.returncode == 0, res.stderr
    got = np.asarray(Image.open(tmp_path / "f_0.png").convert("RGB"), np.int16)
    want = np.asarray(Image.open(os.path.join(REFERENCES, "single-bubble.png")).convert("RGB"), np.int16)
    assert got.shape == want.shape
    bad = np.any(np.abs(got - want) > PIXEL_TOLERANCE, axis=2).mean()
    assert bad <= MAX_BAD_FRACTION, f"{bad:.2%} of pixels off by more than {PIXEL_TOLERANCE}/255 " \
                                    "(make references regenerates them after an intended change)"
    # and the image is a bubble, not a blank: the rim is brighter than the middle of the film
    assert got.std() > 5


WALL_STORES = [pytest.param(False, id="wall-textures"), pytest.param(True, id="wall-buffers")]


def need_wall_buffers(gl, wall_buffer):
    # honest only off llvmpipe: test_context_is_real_egl fails if llvmpipe lacks them
    if wall_buffer and not storage_buffers_usable(gl):
        pytest.skip(f"this GL ({gl.info['GL_VERSION']}) has no storage buffers in the vertex stage")


@pytest.mark.parametrize("wall_buffer", WALL_STORES)
@pytest.mark.parametrize("surfaces", ["exact", "mesh"])
def test_no_fragment_lies_beyond_a_wall(gl, surfaces, wall_buffer):
    """Wall clipping (4.11-4.12), checked on the read-back world positions of every pixel."""
    r1, r2 = 0.05, 0.04
    p = np.array([[0.0, 0.0, 0.0], [0.06, 0.0, 0.0]])
    radii = np.array([r1, r2])
    smoky = np.zeros(2, bool)
    alive = np.ones(2, bool)
    walls = frame_walls(p, radii, smoky, *ContactFinder(radii).find(p, alive))
    offsets, planes, _ = walls
    assert offsets.tolist() == [0, 1, 2]
    cam = {"position": [0.03, 0.12, 0.18], "target": [0.03, 0, 0], "up": [0, 1, 0], "fov": 50, "orbit": 0}
    need_wall_buffers(gl, wall_buffer)
    renderer = Renderer(gl, 200, 150, samples=1, surfaces=surfaces, wall_buffer=wall_buffer)
    assert ("WALL_BUFFER" in renderer.features) == wall_buffer
    for b in (0, 1):
        # draw each bubble alone (with both bubbles' walls), so that no other surface hides any
        # of its fragments, the flat wall included
        only = np.arange(2) == b
        # look from the far side of the wall, where the flat face is in view
        view = dict(cam, position=[0.2 if b == 0 else -0.15, 0.08, 0.12])
        pos, ids = renderer.id_buffer(p, radii, only, walls, view, 0.0, 0.1)
        assert gl.error == "GL_NO_ERROR"
        mine = ids == b
        assert mine.sum() > 500 and not (ids == 1 - b).any()
        n, delta = planes[offsets[b], :3], planes[offsets[b], 3]
        side = pos[mine] @ n - delta
        assert side.max() <= 1e-4 * radii[b]               # nothing beyond the wall
        assert (np.abs(side) < 1e-3 * radii[b]).sum() > 200  # and the flat wall itself is drawn
    # without the walls, bubble 0 would reach past the wall into bubble 1
    no_walls = (np.array([0, 0, 0]), np.zeros((0, 4), np.float32), np.zeros((0, 4), np.float32))
    pos0, ids0 = renderer.id_buffer(p, radii, np.array([True, False]), no_walls, cam, 0.0, 0.1)
    n, delta = planes[0, :3], planes[0, 3]
    assert (pos0[ids0 == 0] @ n - delta).max() > 0.1 * r1


def test_mp4_decodes_to_expected_frames_size_fps(tmp_path):
    sc = write_scene(tmp_path, SMALL.format(steps=50))
    out = tmp_path / "show.mp4"
    res = foamsim("render", sc, "-o", out)
    assert res.returncode == 0, res.stderr
    reader = imageio_ffmpeg.read_frames(str(out))
    meta = next(reader)
    frames = sum(1 for _ in reader)
    assert frames == 6                                     # t = 0, 0.1, ..., 0.5
    assert tuple(meta["size"]) == (64, 48)
    assert meta["fps"] == pytest.approx(10)
    assert meta["codec"].startswith("h264")
    assert "yuv420p" in meta["pix_fmt"]
    assert not [f for f in os.listdir(tmp_path) if ".part-" in f]


def test_odd_size_mp4_is_refused_at_load(tmp_path):
    sc = write_scene(tmp_path, SMALL.format(steps=5).replace("width: 64", "width: 65"))
    res = foamsim("render", sc, "-o", tmp_path / "x.mp4")
    assert res.returncode == 2
    assert "render.width: H.264 (yuv420p) needs an even width and height (got 65x48)" in res.stderr
    assert not os.path.exists(tmp_path / "x.mp4")
    # a PNG sequence can take it
    res = foamsim("render", sc, "-o", tmp_path / "f_##.png", "--frames", "0")
    assert res.returncode == 0 and Image.open(tmp_path / "f_00.png").size == (65, 48)


def test_gif_and_png_sequence_with_frame_range(tmp_path):
    sc = write_scene(tmp_path, SMALL.format(steps=50))
    res = foamsim("render", sc, "-o", tmp_path / "a.gif", "--frames", "1-3")
    assert res.returncode == 0, res.stderr
    with Image.open(tmp_path / "a.gif") as im:
        assert im.n_frames == 3 and im.size == (64, 48)
    res = foamsim("render", sc, "-o", tmp_path / "seq" / "f_####.png", "--frames", "2-4")
    assert res.returncode == 0, res.stderr
    assert sorted(os.listdir(tmp_path / "seq")) == ["f_0002.png", "f_0003.png", "f_0004.png"]
    res = foamsim("render", sc, "-o", tmp_path / "x.mp4", "--frames", "4-9")
    assert res.returncode == 2 and "frames 0-5" in res.stderr


def test_a_frame_is_the_same_whichever_range_draws_it(tmp_path):
    """A farm splits a render with --frames; the pieces must equal the whole, byte for byte
    (the camera's near and far planes once came from the first frame drawn)."""
    sc = write_scene(tmp_path, SMALL.format(steps=80))
    assert foamsim("render", sc, "-o", tmp_path / "all" / "f_##.png").returncode == 0
    for part in ("3-5", "6"):
        res = foamsim("render", sc, "-o", tmp_path / part / "f_##.png", "--frames", part)
        assert res.returncode == 0, res.stderr
        for name in os.listdir(tmp_path / part):
            assert (tmp_path / part / name).read_bytes() == (tmp_path / "all" / name).read_bytes(), name
    # the frames differ from each other, so equality above is not trivial
    assert (tmp_path / "all" / "f_03.png").read_bytes() != (tmp_path / "all" / "f_06.png").read_bytes()


def test_rendering_twice_gives_identical_pngs(tmp_path):
    sc = write_scene(tmp_path, SMALL.format(steps=30))
    for name in ("one", "two"):
        res = foamsim("render", sc, "-o", tmp_path / name / "f_##.png")
        assert res.returncode == 0, res.stderr
    names = sorted(os.listdir(tmp_path / "one"))
    assert names == [f"f_{k:02d}.png" for k in range(4)]
    for n in names:
        assert (tmp_path / "one" / n).read_bytes() == (tmp_path / "two" / n).read_bytes()


# a render from a trajectory decides each frame's walls with a contact finder of its own
# (pipeline._trajectory_frames), the simulating one with the simulator's: each decides
# them on reference positions within the reuse distance (1e-4 r_min) of the frame's, so
# a curved wall's cap may differ by that much; drawn, at most one level in a few pixels
# (on an AMD EPYC: one pixel of 3,072 by one level in frames 2 and 3; on a Xeon none)
TRAJECTORY_LEVELS = 1
TRAJECTORY_PIXELS = 0.005


def test_render_from_saved_trajectory_matches_simulating(tmp_path):
    sc = write_scene(tmp_path, SMALL.format(steps=30))
    res = foamsim("simulate", sc, "-o", tmp_path / "t.npz")
    assert res.returncode == 0, res.stderr
    res = foamsim("render", sc, "--trajectory", tmp_path / "t.npz", "-o", tmp_path / "a" / "f_#.png")
    assert res.returncode == 0, res.stderr
    res = foamsim("render", sc, "-o", tmp_path / "b" / "f_#.png")
    assert res.returncode == 0, res.stderr
    def frame(folder, k):
        return np.asarray(Image.open(tmp_path / folder / f"f_{k}.png"), dtype=int)
    for k in range(4):
        diff = np.abs(frame("a", k) - frame("b", k)).max(axis=-1)
        assert diff.max() <= TRAJECTORY_LEVELS
        assert np.count_nonzero(diff) <= TRAJECTORY_PIXELS * diff.size
    # the frames are of a scene that moves: the tolerance is far below their differences
    moved = np.abs(frame("b", 0) - frame("b", 3)).max(axis=-1)
    assert moved.max() > 10 * TRAJECTORY_LEVELS and np.count_nonzero(moved) > 10 * TRAJECTORY_PIXELS * moved.size


def test_default_show_renders_end_to_end_at_low_quality(tmp_path):
    out = tmp_path / "show.mp4"
    res = foamsim("render", "-q", "l", "-o", out, cwd=tmp_path)        # any folder: packaged scene
    assert res.returncode == 0, res.stderr
    count, secs = imageio_ffmpeg.count_frames_and_secs(str(out))
    assert count == 68 and secs == pytest.approx(4.5, abs=0.1)         # 4.5 s at 15 fps, + frame 0
    reader = imageio_ffmpeg.read_frames(str(out))
    meta = next(reader)
    assert tuple(meta["size"]) == (854, 480)


def test_smoky_bubble_is_milky_and_visible_through_clear_ones(gl):
    """A smoky centre behind a clear bubble still shows: the pixels there are bright."""
    p = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.09]])
    radii = np.array([0.04, 0.05])
    alive = np.ones(2, bool)
    cam = {"position": [0.0, 0.3, 0.3], "target": [0, 0, 0], "up": [0, 1, 0], "fov": 30, "orbit": 0}
    walls = frame_walls(p, radii, np.array([True, False]), *ContactFinder(radii).find(p, alive))
    r = Renderer(gl, 96, 96, samples=1, smoke=True)
    smoky_img = r.draw(p, radii, np.array([True, False]), alive, walls, cam, 0.0, 0.2).astype(int)
    clear_img = r.draw(p, radii, np.array([False, False]), alive, walls, cam, 0.0, 0.2).astype(int)
    centre = (slice(40, 56), slice(40, 56))
    assert smoky_img[centre].mean() > clear_img[centre].mean() + 60


def test_exact_and_mesh_surfaces_draw_the_same_bubbles(gl):
    """The ray-cast cells and the thesis's flattened meshes agree, up to tessellation."""
    p = np.array([[0.0, 0.0, 0.0], [0.06, 0.01, 0.0], [0.02, 0.06, 0.01]])
    radii = np.array([0.05, 0.04, 0.045])
    alive = np.ones(3, bool)
    cam = {"position": [0.05, 0.1, 0.25], "target": [0.03, 0.02, 0], "up": [0, 1, 0], "fov": 45, "orbit": 0}
    walls = frame_walls(p, radii, np.zeros(3, bool), *ContactFinder(radii).find(p, alive))
    ids = {}
    for surfaces in ("exact", "mesh"):
        _, ids[surfaces] = Renderer(gl, 160, 120, samples=1, surfaces=surfaces).id_buffer(
            p, radii, alive, walls, cam, 0.0, 0.1)
    drawn = (ids["exact"] >= 0) | (ids["mesh"] >= 0)
    assert drawn.sum() > 3000
    # they differ only along outlines: the mesh is inscribed, the exact fringe is anti-aliased
    assert (ids["exact"] == ids["mesh"])[drawn].mean() > 0.95


@pytest.mark.parametrize("surfaces", ["exact", "mesh"])
def test_wall_buffers_and_wall_textures_draw_the_same_frame(gl, surfaces):
    """The two ways walls reach the shaders (walls.glsl) give the same picture, with more
    walls than one texture row holds (so the texture path wraps rows)."""
    need_wall_buffers(gl, True)
    p, radii = grow_foam(300, 0.03, 0.05, (0, 0, 0), np.random.default_rng(4))
    alive = np.ones(len(radii), bool)
    smoky = np.arange(len(radii)) % 7 == 0
    walls = frame_walls(p, radii, smoky, *ContactFinder(radii).find(p, alive))
    assert len(walls[1]) > WALL_TEXTURE_WIDTH
    cam = {"position": [0.9, 0.5, 0.9], "target": [0, 0, 0], "up": [0, 1, 0], "fov": 40, "orbit": 0}
    frames = [Renderer(gl, 160, 120, samples=2, smoke=True, surfaces=surfaces, wall_buffer=b)
              .draw(p, radii, smoky, alive, walls, cam, 0.0, 0.5) for b in (False, True)]
    assert frames[0].std() > 5
    assert np.array_equal(frames[0], frames[1])


def test_shader_features_follow_the_scene(gl):
    walls = {"WALLS", "WALL_BUFFER"} if storage_buffers_usable(gl) else {"WALLS"}
    plain = Renderer(gl, 32, 32, samples=1)
    assert set(plain.features) == walls
    assert set(Renderer(gl, 32, 32, samples=1, wall_buffer=False).features) == {"WALLS"}
    full = Renderer(gl, 32, 32, samples=1, smoke=True, environment=resolve_environment("default"))
    assert set(full.features) == walls | {"SMOKE", "ENVIRONMENT"}
    single = Renderer(gl, 32, 32, samples=1, walls=False)
    assert single.features == {}


def test_png_render_never_starts_ffmpeg(tmp_path):
    sc = write_scene(tmp_path, SMALL.format(steps=10))
    # a broken ffmpeg path: an MP4 render must fail on it, a PNG render must not care
    env = {"IMAGEIO_FFMPEG_EXE": str(tmp_path / "no-ffmpeg")}
    res = foamsim("render", sc, "-o", tmp_path / "f_#.png", env=env)
    assert res.returncode == 0, res.stderr
    res = foamsim("render", sc, "-o", tmp_path / "x.mp4", env=env)
    assert res.returncode == 1 and "ffmpeg" in res.stderr and "Traceback" not in res.stderr
    assert not os.path.exists(tmp_path / "x.mp4")


FEATURE_SETS = [(surfaces, smoke, env, walls, buffer, wire, film)
                for surfaces in ("exact", "mesh") for smoke in (False, True) for env in (False, True)
                for walls in (False, True) for buffer in ((False, True) if walls else (False,))
                for wire in (False, True) for film in (False, True)]
FILM = {"interference": True, "thickness": 600.0, "drainage": 30.0}


def test_every_feature_set_sets_exactly_the_uniforms_its_shaders_use(gl):
    """The renderer sets a uniform only where the compiled variant uses it, and a uniform
    it sets that the program lacks is an error (not skipped): every variant draws, and
    its id pass too."""
    p = np.array([[0.0, 0.0, 0.0], [0.06, 0.01, 0.0], [0.02, 0.06, 0.01]])
    radii = np.array([0.05, 0.04, 0.045])
    alive, smoky = np.ones(3, bool), np.array([False, True, False])
    cam = {"position": [0.05, 0.1, 0.25], "target": [0.03, 0.02, 0], "up": [0, 1, 0], "fov": 45, "orbit": 0}
    shared = frame_walls(p, radii, smoky, *ContactFinder(radii).find(p, alive))
    none = (np.zeros(4, int), np.zeros((0, 4), np.float32), np.zeros((0, 4), np.float32))
    env = resolve_environment("default")
    for surfaces, smoke, with_env, walls, buffer, wire, film in FEATURE_SETS:
        if buffer:
            need_wall_buffers(gl, True)
        r = Renderer(gl, 24, 16, samples=1, smoke=smoke, environment=env if with_env else None,
                     walls=walls, wall_buffer=buffer, surfaces=surfaces, wireframe=wire,
                     film=FILM if film else None)
        assert ("FILM" in r.features) == (film and not wire)
        w = shared if walls else none
        image = r.draw(p, radii, smoky, alive, w, cam, 0.0, 0.2)
        _, ids = r.id_buffer(p, radii, alive, w, cam, 0.0, 0.2)
        assert gl.error == "GL_NO_ERROR"
        assert image.std() > 0 and (ids >= 0).any()
    with pytest.raises(RuntimeError, match="no uniform 'u_missing'"):
        r._set(r.post, "u_missing", 1.0)


def test_an_in_process_render_decides_each_frame_s_walls_once(gl, tmp_path, monkeypatch):
    """The frames' walls are the simulator's springs at those states: one contact finder
    for the whole render, and the same frames as a render that decides them apart."""
    from foamcli import pipeline
    from foamcli.sim import contacts
    made = []
    real = contacts.ContactFinder.__init__

    def counted(self, *args, **kwargs):
        made.append(self)
        real(self, *args, **kwargs)
    monkeypatch.setattr(contacts.ContactFinder, "__init__", counted)
    sc = write_scene(tmp_path, """
simulation: {steps: 30, gravity: false}
foam: [{count: 80, radius: [0.03, 0.05], seed: 2}]
camera: {position: [0.3, 0.2, 0.4], target: [0, 0, 0]}
render: {width: 64, height: 48, fps: 50}
""")
    job = pipeline.plan_render(sc, str(tmp_path / "f_##.png"))
    assert pipeline.run_render(job, ctx=gl) == list(range(16))
    assert len(made) == 1
    for frame in pipeline.frame_states(job, [0, 9, 15]):       # fresh decisions, apart
        i, j = ContactFinder(frame.radii).find(frame.p, frame.alive)
        assert set(zip(i.tolist(), j.tolist())) == set(zip(*(a.tolist() for a in frame.pairs)))
