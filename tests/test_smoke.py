"""Smoke as a medium (shaders/cell.frag, SMOKE on the ray-cast path): Beer-Lambert
extinction along the path through the cell, light scattered in from the room and the
key light, per-bubble density and colour from the scene to the trajectory."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import foamsim, scene

from foamcli.render.draw import SMOKE_COLOUR, SMOKE_DENSITY, Renderer
from foamcli.walls.frame import frame_walls

R = 0.05
CAM = {"position": [0.0, 0.0, 0.4], "target": [0.0, 0.0, 0.0], "up": [0, 1, 0], "fov": 30, "orbit": 0}
SIZE = 129                     # odd: the middle pixel's ray goes through the centre


def _linear(img):
    c = img.astype(float) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _draw(gl, density, colour=(0.0, 0.0, 0.0), smoky=True):
    p, radii = np.zeros((1, 3)), np.array([R])
    walls = frame_walls(p, radii, np.array([smoky]), np.zeros(0, int), np.zeros(0, int),
                        smoke_medium=True)
    r = Renderer(gl, SIZE, SIZE, samples=1, smoke=True)
    return _linear(r.draw(p, radii, np.array([smoky]), np.ones(1, bool), walls, CAM, 0.0, 0.2,
                          smoke=(np.array([density]), np.array([colour]))))


def _chord(px, py):
    """Length of the ray through pixel (px, py) inside the sphere, m (pinhole camera)."""
    half = np.tan(np.radians(CAM["fov"]) / 2)
    x = (2 * (px + 0.5) / SIZE - 1) * half
    y = (1 - 2 * (py + 0.5) / SIZE) * half
    d = np.array([x, y, -1.0]) / np.linalg.norm([x, y, -1.0])
    eye = np.array(CAM["position"])
    b = eye @ d
    miss2 = eye @ eye - b * b
    return 2 * np.sqrt(max(R * R - miss2, 0.0))


def test_black_smoke_dims_what_lies_behind_by_beer_lambert(gl):
    """With an albedo of 0 the smoke only absorbs: what its films let through is dimmed by
    exp(-density L), L the ray's path through the cell. (opaque - smoky) / (opaque - clear)
    at each pixel, in linear light, is that transmittance."""
    sigma = 12.0                                    # the middle: exp(-1.2) = 0.30
    clear = _draw(gl, 0.0, smoky=False)
    opaque = _draw(gl, 1e5)
    smoky = _draw(gl, sigma)
    mid = SIZE // 2
    checked = 0
    for dx in (0, 8, 16, 24, 30):
        px, py = mid + dx, mid
        signal = clear[py, px] - opaque[py, px]
        lit = signal > 0.05                         # channels with enough light behind
        if not lit.any():
            continue
        measured = ((smoky[py, px] - opaque[py, px])[lit] / signal[lit]).mean()
        assert measured == pytest.approx(np.exp(-sigma * _chord(px, py)), abs=0.03), (dx, measured)
        checked += 1
    assert checked >= 4


def test_white_smoke_scatters_light_and_is_lit_from_above(gl):
    black, white = _draw(gl, 40.0), _draw(gl, 40.0, colour=(0.92, 0.92, 0.94))
    yy, xx = np.mgrid[:SIZE, :SIZE]
    # the ball spans ~30 pixels from the middle (tan 15° against R / 0.4 m): well inside it
    inside = (xx - SIZE // 2) ** 2 + (yy - SIZE // 2) ** 2 < 24 ** 2
    lum_w = white @ [0.2126, 0.7152, 0.0722]
    lum_b = black @ [0.2126, 0.7152, 0.0722]
    assert (lum_w - lum_b)[inside].mean() > 0.2       # scattered light, not only dimming
    # the key light comes from above: the top of the ball is lit through less smoke
    top = inside & (yy < SIZE // 2 - 5)
    bottom = inside & (yy > SIZE // 2 + 5)
    assert lum_w[top].mean() > 1.15 * lum_w[bottom].mean()


def test_a_barely_smoky_bubble_looks_like_a_clear_one(gl):
    clear = _draw(gl, 0.0, smoky=False)
    faint = _draw(gl, 1e-6, colour=(0.9, 0.9, 0.9))
    assert np.abs(clear - faint).max() < 2.5 / 255


def test_the_cube_show_centre_shows_faces_and_edges(tmp_path):
    """The issue's frame: the cube show's last frame. Its smoky centre used to lie between
    luminance 196 and 204 everywhere; with depth, faces and edges differ."""
    from PIL import Image
    res = foamsim("render", "--frames", "135", "--size", "640x360", "-o", tmp_path / "f_###.png")
    assert res.returncode == 0, res.stderr
    lum = np.asarray(Image.open(tmp_path / "f_135.png").convert("L"), float)
    cube = lum[125:245, 260:380]                        # inside the centre's outline
    lo, hi = np.percentile(cube, [5, 95])
    assert hi - lo > 40, (lo, hi)


def test_smoke_is_read_per_bubble_and_kept_in_the_trajectory(tmp_path):
    from foamcli import build_model
    from foamcli.sim.trajectory import Trajectory
    text = """
        simulation: {steps: 4}
        bubbles:
          - {position: [0, 0, 0], radius: 0.05, smoky: true, smoke: {density: 55, colour: [1, 0.5, 0]}}
          - {position: [0.08, 0, 0], radius: 0.04, smoky: true}
          - {position: [0, 0.08, 0], radius: 0.04, smoke: {density: 9}}
    """
    m = build_model(scene(text))
    assert m.smoke_density.tolist() == [55.0, SMOKE_DENSITY, 0.0]   # not smoky: no smoke
    assert m.smoke_colour[0].tolist() == [1.0, 0.5, 0.0]
    assert m.smoke_colour[1].tolist() == list(SMOKE_COLOUR)        # the schema's default
    path = tmp_path / "s.yaml"
    import textwrap
    path.write_text(textwrap.dedent(text))
    res = foamsim("simulate", path, "-o", tmp_path / "t.npz")
    assert res.returncode == 0, res.stderr
    tr = Trajectory.load(tmp_path / "t.npz")
    assert np.array_equal(tr.smoke_density, m.smoke_density)
    assert np.array_equal(tr.smoke_colour, m.smoke_colour)


@pytest.mark.parametrize("bad, key", [("{density: -1}", "smoke.density"),
                                      ("{colour: [2, 0, 0]}", "smoke.colour"),
                                      ("{thickness: 3}", "smoke.thickness")])
def test_bad_smoke_is_exit_2_naming_the_key(tmp_path, bad, key):
    path = tmp_path / "s.yaml"
    path.write_text("bubbles:\n  - {position: [0, 0, 0], radius: 0.05, smoky: true, smoke: %s}\n" % bad)
    res = foamsim("validate", path)
    assert res.returncode == 2 and key in res.stderr and "Traceback" not in res.stderr
