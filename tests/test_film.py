"""Thin-film interference (render/film.py) against known answers and an independent
reference: the characteristic (transfer) matrix of a single layer, Born & Wolf §1.6."""
import numpy as np
import pytest

from foamcli.render.film import FILM_N, cie_1931, film_reflectance, reflectance_table


def transfer_matrix_reflectance(d_nm, cos_i, lam_nm, n=FILM_N):
    """|r|² of air | film | air from the layer's characteristic matrix, per polarisation."""
    sin_i = np.sqrt(1 - cos_i ** 2)
    cos_t = np.sqrt(1 - (sin_i / n) ** 2 + 0j)
    beta = 2 * np.pi * n * d_nm * cos_t / lam_nm
    out = []
    for eta0, eta1 in ((cos_i, n * cos_t), (1 / cos_i, n / cos_t)):     # s, p admittances
        m = np.array([[np.cos(beta), 1j * np.sin(beta) / eta1], [1j * eta1 * np.sin(beta), np.cos(beta)]])
        b, c = m @ np.array([1.0, eta0])
        r = (eta0 * b - c) / (eta0 * b + c)
        out.append(abs(r) ** 2)
    return np.mean(out)


@pytest.mark.parametrize("d, cos_i, lam", [(0, 1, 500), (12, 1, 450), (95, 0.9, 550), (300, 1, 620),
                                           (480, 0.5, 400), (1200, 0.2, 700), (700, 0.05, 510)])
def test_airy_formula_equals_the_transfer_matrix(d, cos_i, lam):
    assert film_reflectance(d, cos_i, lam) == pytest.approx(transfer_matrix_reflectance(d, cos_i, lam),
                                                            rel=1e-9, abs=1e-12)


def test_known_answers():
    r0 = ((FILM_N - 1) / (FILM_N + 1)) ** 2
    # a film much thicker than a wavelength reflects on average 2 R0 / (1 + R0) (incoherent sum)
    period = 550 / (2 * FILM_N)                     # cos δ repeats every λ / 2n of thickness
    d = 20000 + np.arange(20000) * (20 * period / 20000)
    assert film_reflectance(d, 1.0, 550).mean() == pytest.approx(2 * r0 / (1 + r0), rel=1e-3)
    # a quarter-wave film is the brightest at that wavelength: 4 R0 / (1 + R0)²
    quarter = 550 / (4 * FILM_N)
    assert film_reflectance(quarter, 1.0, 550) == pytest.approx(4 * r0 / (1 + r0) ** 2, rel=1e-9)
    assert film_reflectance(0.0, 1.0, 550) == 0.0                 # no film, no reflection
    assert film_reflectance(300, 1e-9, 550) == pytest.approx(1.0, abs=1e-5)   # grazing: a mirror


def test_cie_observer_fit_peaks_where_the_tables_do():
    cmf = cie_1931(np.arange(360.0, 831.0, 1.0))
    peaks = 360 + cmf.argmax(axis=0)
    assert abs(peaks[0] - 599) <= 3 and abs(peaks[1] - 555) <= 3 and abs(peaks[2] - 446) <= 4
    assert cmf[:, 1].max() == pytest.approx(1.0, abs=0.01)


def test_the_table_is_white_for_a_mirror_and_black_for_a_black_film():
    t = reflectance_table()
    assert np.allclose(t[0, 1:], 1.0, atol=1e-3)                 # grazing: every thickness mirrors
    assert t[-1, 0].max() == 0.0
    luminance = t[-1] @ [0.2126, 0.7152, 0.0722]               # at normal incidence
    thick = luminance[300:].mean()                              # ~2 R0 / (1 + R0) = 0.039
    assert luminance[:int(30 / 1500 * 511) + 1].max() < 0.5 * thick   # under ~30 nm: dark
    assert luminance[:int(10 / 1500 * 511) + 1].max() < 0.1 * thick   # ~10 nm: black
    # interference colours: between 200 and 700 nm the hue changes (not a grey tint)
    mid = t[-1, int(200 / 1500 * 511):int(700 / 1500 * 511)]
    chroma = mid.max(axis=1) - mid.min(axis=1)
    assert chroma.max() > 0.5 * mid.max()
    assert np.all(np.isfinite(t)) and np.all(t >= 0) and t.shape == (32, 512, 3)


# -- drawn: the films take their colour from the table --------------------------------------

def _bubble_frame(gl, film, t=0.0, alive=True):
    from foamcli.render.draw import Renderer
    p, radii = np.zeros((1, 3)), np.array([0.05])
    cam = {"position": [0.0, 0.02, 0.3], "target": [0, 0, 0], "up": [0, 1, 0], "fov": 30, "orbit": 0}
    none = (np.zeros(2, int), np.zeros((0, 4), np.float32), np.zeros((0, 4), np.float32))
    r = Renderer(gl, 96, 96, samples=1, film=film)
    return r.draw(p, radii, np.zeros(1, bool), np.full(1, alive), none, cam, t, 0.2).astype(float)


FILM = {"interference": True, "thickness": 600.0, "drainage": 30.0}


def test_interference_colours_films_where_a_colourless_fresnel_does_not(gl):
    plain = _bubble_frame(gl, None)
    coloured = _bubble_frame(gl, FILM)
    empty = _bubble_frame(gl, {**FILM, "thickness": 0.0})    # a black film: nothing reflected
    rim = np.abs(plain - empty).sum(axis=2) > 6               # where the plain film shows
    assert rim.mean() > 0.05
    # a colourless film reflects the room in its own colours (a grey factor); interference
    # shifts them: the chromaticity of the reflection moves
    def chromaticity(img):
        return img / np.maximum(img.sum(axis=2, keepdims=True), 1.0)
    shift = np.abs(chromaticity(coloured) - chromaticity(plain)).sum(axis=2)[rim]
    assert shift.mean() > 0.05, shift.mean()
    # a black film (0 nm) reflects nothing: the bubble all but vanishes (its highlight
    # and the 2% the renderer keeps so that a film never disappears aside)
    nothing = _bubble_frame(gl, FILM, alive=False)
    assert np.abs(empty - nothing)[rim].mean() < 3
    assert np.abs(coloured - nothing)[rim].mean() > 8


def test_a_draining_film_changes_colour_with_time(gl):
    early, late = _bubble_frame(gl, FILM, 0.0), _bubble_frame(gl, FILM, 120.0)
    assert np.abs(early - late).mean() > 1.0


def test_interference_off_compiles_no_film_code(gl, tmp_path):
    from foamcli.render.draw import Renderer
    assert "FILM" not in Renderer(gl, 16, 16, samples=1).features
    assert "FILM" in Renderer(gl, 16, 16, samples=1, film=FILM).features


def test_each_bubble_drains_from_its_own_thickness(gl, tmp_path):
    from conftest import foamsim
    from foamcli.render.draw import Renderer
    from foamcli.sim.trajectory import Trajectory
    p, radii = np.array([[0.0, 0.0, 0.0], [0.12, 0.0, 0.0]]), np.array([0.05, 0.05])
    cam = {"position": [0.06, 0.02, 0.35], "target": [0.06, 0, 0], "up": [0, 1, 0], "fov": 40, "orbit": 0}
    none = (np.zeros(3, int), np.zeros((0, 4), np.float32), np.zeros((0, 4), np.float32))
    for surfaces in ("exact", "mesh"):
        r = Renderer(gl, 160, 80, samples=1, film=FILM, walls=False, surfaces=surfaces)
        frames = [r.draw(p, radii, np.zeros(2, bool), np.ones(2, bool), none, cam, 0.0, 0.3,
                         film_thickness=f).astype(float)
                  for f in ([np.nan, np.nan], [150.0, np.nan], [600.0, 600.0])]
        changed = np.abs(frames[0][:, :80] - frames[1][:, :80]).sum(axis=2)          # the first's film
        assert (changed > 6).mean() > 0.05 and changed.max() > 20, surfaces
        assert np.array_equal(frames[0][:, 80:], frames[1][:, 80:]), surfaces        # not the other's
        assert np.array_equal(frames[0], frames[2]), surfaces                         # NaN: the default
    path = tmp_path / "s.yaml"
    path.write_text("simulation: {steps: 2}\nbubbles:\n"
                    "  - {position: [0, 0, 0], radius: 0.05, film_thickness: 150}\n"
                    "  - {position: [0.12, 0, 0], radius: 0.05}\n")
    res = foamsim("simulate", path, "-o", tmp_path / "t.npz")
    assert res.returncode == 0, res.stderr
    films = Trajectory.load(tmp_path / "t.npz").film_thickness
    assert films[0] == 150.0 and np.isnan(films[1])
