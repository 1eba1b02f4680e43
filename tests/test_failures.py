"""Failing well: bad scenes (fuzzed), limits, environment faults, interruption, numerical faults.

FOAMSIM_FUZZ_CASES (default 1000) sets the number of generated scenes; FOAMSIM_KILL_CASES
(default 2) the random kill moments per signal.
"""
import os
import random
import re
import resource
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from foamcli import load_scene_text
from foamcli.errors import SceneError
from conftest import ROOT, default_sigint, foamsim, wait_until

SCENE_FILES = sorted(os.path.join(ROOT, "scenes", f) for f in os.listdir(os.path.join(ROOT, "scenes"))
                     if f.endswith(".yaml"))
SEEDS = [open(f).read() for f in SCENE_FILES]
FUZZ_CASES = int(os.environ.get("FOAMSIM_FUZZ_CASES", "1000"))
KILL_CASES = int(os.environ.get("FOAMSIM_KILL_CASES", "2"))
MESSAGE = re.compile(r"^fuzz\.yaml(:\d+(:\d+)?)?: ")

TOKENS = ["yes", "no", "on", "off", "~", "null", ".nan", ".inf", "-.inf", "1e999", "-1", "0",
          "0.0", "-0.01", "1e308", "99999999999999999999", "'x'", '"1"', "[]", "{}", "[1, 2]",
          "[0, 0, 0]", "&a", "*a", "!!python/object:os.system", "!!binary aGVsbG8=", "\t", ":",
          "- ", "[", "]", "{", "}", "#", "---", "...", "|", ">", "%YAML 1.1", "@", "`", "\x00",
          "\u00e9", "true", "false", "cube", "dodecahedron", "walls", "thesis", "none", "-", "?"]


def mutate(text: str, ops) -> str:
    lines = text.split("\n")
    for kind, a, b, token in ops:
        if not lines:
            lines = [""]
        k = a % len(lines)
        line = lines[k]
        if kind == "replace-value" and ":" in line:
            head = line.split(":", 1)[0]
            lines[k] = f"{head}: {token}"
        elif kind == "insert":
            pos = b % (len(line) + 1)
            lines[k] = line[:pos] + token + line[pos:]
        elif kind == "delete":
            pos = b % (len(line) + 1)
            lines[k] = line[:pos] + line[pos + 1 + b % 5:]
        elif kind == "duplicate":
            lines.insert(k, line)
        elif kind == "drop":
            lines.pop(k)
        elif kind == "swap":
            j = b % len(lines)
            lines[k], lines[j] = lines[j], lines[k]
        elif kind == "indent":
            lines[k] = " " * (b % 5) + line.lstrip()
    return "\n".join(lines)


op = st.tuples(st.sampled_from(["replace-value", "insert", "delete", "duplicate", "drop", "swap",
                                "indent"]),
               st.integers(0, 10_000), st.integers(0, 10_000), st.sampled_from(TOKENS))


@settings(max_examples=FUZZ_CASES, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(st.sampled_from(range(len(SEEDS))), st.lists(op, min_size=1, max_size=6))
def test_mutated_scenes_load_or_fail_with_a_pointed_message(seed, ops):
    text = mutate(SEEDS[seed], ops)
    try:
        load_scene_text(text.encode("utf-8", "surrogatepass"), "fuzz.yaml")
    except SceneError as exc:
        assert MESSAGE.match(str(exc)), str(exc)
        assert "Traceback" not in str(exc)


@settings(max_examples=max(50, FUZZ_CASES // 10), deadline=None, derandomize=True)
@given(st.binary(max_size=400))
def test_arbitrary_bytes_never_crash_the_loader(raw):
    try:
        load_scene_text(raw, "fuzz.yaml")
    except SceneError as exc:
        assert MESSAGE.match(str(exc)), str(exc)


def test_the_command_line_gives_exit_2_and_no_traceback_on_fuzzed_scenes(tmp_path):
    rng = random.Random(7)
    for case in range(12):
        ops = [(rng.choice(["replace-value", "insert", "delete", "drop"]), rng.randrange(10_000),
                rng.randrange(10_000), rng.choice(TOKENS)) for _ in range(rng.randint(1, 3))]
        path = tmp_path / f"case{case}.yaml"
        path.write_text(mutate(SEEDS[case % len(SEEDS)], ops), errors="surrogatepass")
        res = foamsim("validate", path)
        assert res.returncode in (0, 2), res.stderr
        assert "Traceback" not in res.stderr
        if res.returncode == 2:
            assert re.match(rf"^{re.escape(str(path))}(:\d+(:\d+)?)?: ", res.stderr), res.stderr


# --- past the loader: scenes that validate run or fail cleanly ----------------------------
EXTREMES = [0, 1e-300, 1e-12, 1e-5, 1e-3, 0.1, 1, 10, 179.9, 1e3, -1e3, 1e4, -1e4, 1e5, 1e6,
            1e9, 1e12, 1e300, -1e300, 5e-324]
ENUMS = {"integrator": ["backward-euler", "thesis", "symplectic-euler"], "jacobian": ["clamped", "exact"],
         "contacts": ["walls", "overlap"], "surfaces": ["exact", "mesh"]}


def _numeric_leaves(d, path=()):
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _numeric_leaves(v, path + (k,))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield from _numeric_leaves(v, path + (i,))
    elif isinstance(d, (int, float)) and not isinstance(d, bool):
        yield path


def _put(d, path, value):
    for k in path[:-1]:
        d = d[k]
    d[path[-1]] = value


@pytest.fixture(scope="module")
def seed_data():
    import yaml
    return [yaml.safe_load(t) for t in SEEDS]


@settings(max_examples=200, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_scenes_that_validate_simulate_and_render_or_fail_cleanly(data, seed_data, gl, tmp_path):
    """Schema-shaped values at extreme magnitudes: what the loader accepts must simulate
    (a few steps) and draw (one small frame), or stop with a foamsim error (a numerical
    fault: exit 4), never crash."""
    import copy
    import yaml
    from foamcli.errors import FoamError
    from foamcli.pipeline import plan_render, run_render
    d = copy.deepcopy(data.draw(st.sampled_from(seed_data)))
    d.setdefault("simulation", {})["steps"] = 3
    for f in d.get("foam") or []:
        f["count"] = min(f.get("count", 10), 40)
    leaves = [p for p in _numeric_leaves(d) if p != ("simulation", "steps")]
    for path in data.draw(st.lists(st.sampled_from(leaves), min_size=1, max_size=3)):
        _put(d, path, data.draw(st.sampled_from(EXTREMES)))
    for key, choices in ENUMS.items():
        if data.draw(st.booleans()):
            section = "render" if key == "surfaces" else "simulation"
            d.setdefault(section, {})[key] = data.draw(st.sampled_from(choices))
    path = tmp_path / "fuzz.yaml"
    path.write_text(yaml.safe_dump(d))
    try:
        scene = load_scene_text(path.read_text(), str(path))
    except SceneError:
        return
    try:
        from foamcli import simulate
        simulate(scene)
        out = tmp_path / "frames"
        out.mkdir(exist_ok=True)
        run_render(plan_render(str(path), str(out / "f_#.png"), size=(32, 24), frames=(0, 0)), ctx=gl)
    except FoamError as exc:
        assert "Traceback" not in str(exc) and str(exc).strip()


EVERY_SECTION = {
    "simulation": {"steps": 3},
    "bubbles": [{"position": [0.3, 0, 0], "radius": 0.04, "velocity": [0, 0.1, 0], "mass": 0.001,
                 "spawn": 0.0}],
    "formations": [{"kind": "cube", "center": [-0.3, 0, 0], "radius": 0.05, "center_radius": 0.05,
                    "start": 0.0, "interval": 0.0, "jitter": 0.1,
                    "frame": {"stiffness": 100.0, "release": 1.0}}],
    "foam": [{"count": 20, "radius": [0.03, 0.05], "center": [0, 0.3, 0], "spawn": 0.0}],
    "camera": {"position": [0.6, 0.4, 0.8], "target": [0, 0, 0], "up": [0, 1, 0], "fov": 40, "orbit": 10},
}


def _bounded_fields(spec, path=()):
    """(path, bound) for every bound of every number of the schema that EVERY_SECTION has."""
    from foamcli.scene.schema import Field
    if spec.kind == "object":
        for k, f in spec.fields.items():
            yield from _bounded_fields(f, path + (k,))
    elif spec.kind == "list":
        yield from _bounded_fields(spec.item, path + (0,))
    elif spec.kind in ("number", "vec3", "range", "gravity"):
        for bound in (spec.minimum, spec.maximum):
            if bound is not None:
                yield path, bound
    assert isinstance(spec, Field)


def _edge_cases():
    import copy
    from foamcli.scene.schema import SCENE
    for path, bound in _bounded_fields(SCENE):
        d = copy.deepcopy(EVERY_SECTION)
        node = d
        try:
            for k in path[:-1]:
                node = node[k] if not isinstance(node, dict) else node.setdefault(k, {})
        except (IndexError, KeyError):
            continue
        old = node.get(path[-1]) if isinstance(node, dict) else None
        if isinstance(old, list):
            node[path[-1]] = [bound] * len(old)
        elif path[-1] == "gravity":
            node[path[-1]] = [0.0, bound, 0.0]
        else:
            node[path[-1]] = bound
        yield ".".join(map(str, path)) + f"={bound:g}", d


EDGE_CASES = list(_edge_cases())


def test_scenes_at_every_edge_of_the_ranges_simulate_and_render_or_fail_cleanly(gl, tmp_path):
    """Every bounded number of the schema at each end of its range, in a scene with every
    section: it loads, simulates a few steps and draws a frame, or stops with a foamsim
    error, never a crash."""
    import yaml
    from foamcli import simulate
    from foamcli.errors import FoamError
    from foamcli.pipeline import plan_render, run_render
    assert len(EDGE_CASES) > 40
    outcomes = {}
    for name, d in EDGE_CASES:
        path = tmp_path / "edge.yaml"
        path.write_text(yaml.safe_dump(d))
        try:
            load_scene_text(path.read_text(), str(path))
            simulate(load_scene_text(path.read_text(), str(path)))
            run_render(plan_render(str(path), str(tmp_path / "f_#.png"), size=(32, 24),
                                   frames=(0, 0)), ctx=gl)
            outcomes[name] = "ok"
        except FoamError as exc:
            assert str(exc).strip() and "Traceback" not in str(exc), name
            outcomes[name] = type(exc).__name__
    assert sum(o == "ok" for o in outcomes.values()) > len(outcomes) // 2, outcomes


def test_extreme_but_valid_scene_exits_4_with_step_time_bubbles(tmp_path):
    path = tmp_path / "stiff.yaml"
    path.write_text("""
simulation: {dt: 1, steps: 5, stiffness: 1.0e9, integrator: symplectic-euler}
bubbles:
  - {position: [0, 0, 0], radius: 1.0e-5}
  - {position: [1.0e-5, 0, 0], radius: 1.0e-5, velocity: [1000, 0, 0]}
""")
    res = foamsim("simulate", path, "-o", tmp_path / "t.npz")
    assert res.returncode == 4, res.stderr
    assert re.search(r"simulation failed at step \d+ \(t = [\d.e+-]+ s\).*bubbles \d", res.stderr)
    assert "Traceback" not in res.stderr


def test_alias_bomb_is_refused_quickly():
    bomb = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n"
        for p, c in zip("abcdefgh", "bcdefghi"))
    t = time.perf_counter()
    with pytest.raises(SceneError):
        load_scene_text(bomb, "bomb.yaml")
    assert time.perf_counter() - t < 2.0


@pytest.mark.parametrize("text, key", [
    ("simulation: {dt: 0}\n", "simulation.dt: must be > 0 and <= 1"),
    ("camera: {fov: -5}\n", "camera.fov: must be >= 0.1"),
    ("formations: [{kind: cube, radius: -0.05}]\n", "formations[0].radius: must be >= 1e-05"),
    ("foam: [{count: 0}]\n", "foam[0].count: must be >= 1"),
    ("bubbles: [{position: [0, 0, 0], radius: 0.05, mass: -1}]\n", "bubbles[0].mass: must be > 0"),
    ("bubbles: [{position: [0, 0, 0], radius: 0.05, spawn: -1}]\n", "bubbles[0].spawn: must be >= 0"),
    ("simulation: {steps: -3}\n", "simulation.steps: must be >= 0"),
    ("bubbles: [{position: [0, 0, 0], radius: 1e400}]\n", "must be a finite number"),
])
def test_named_traps(text, key):
    with pytest.raises(SceneError, match=re.escape(key)):
        load_scene_text(text, "t.yaml")


# --- limits -------------------------------------------------------------------------
def test_image_larger_than_the_gl_maximum_is_refused(tmp_path):
    res = foamsim("render", "--size", "20000x16", "--frames", "0", "-o", tmp_path / "f_#.png")
    assert res.returncode == 2
    assert "larger than this GL's maximum framebuffer size" in res.stderr
    assert not os.listdir(tmp_path)


def test_limits_name_their_variable(tmp_path):
    res = foamsim("render", "-q", "l", "-o", tmp_path / "x.mp4", env={"FOAMSIM_MAX_FRAMES": "10"})
    assert res.returncode == 2 and "FOAMSIM_MAX_FRAMES" in res.stderr and "68 frames" in res.stderr
    res = foamsim("render", "-o", tmp_path / "x.gif", env={"FOAMSIM_MAX_GIF_BYTES": "1000"})
    assert res.returncode == 2 and "FOAMSIM_MAX_GIF_BYTES" in res.stderr


# --- environment faults -----------------------------------------------------------------
SMALL = """
simulation: {steps: 60, dt: 0.01}
bubbles:
  - {position: [0, 0, 0], radius: 0.05}
  - {position: [0.07, 0.01, 0], radius: 0.04, smoky: true}
camera: {position: [0.1, 0.05, 0.3], target: [0.03, 0, 0]}
render: {width: 96, height: 64, fps: 50}
"""


@pytest.fixture
def small_scene(tmp_path):
    path = tmp_path / "small.yaml"
    path.write_text(SMALL)
    return path


def test_no_egl_gives_exit_3_with_a_hint(small_scene, tmp_path):
    res = foamsim("render", small_scene, "-o", tmp_path / "x.mp4", env={"FOAMSIM_LIBEGL": "libEGL-missing.so"})
    assert res.returncode == 3
    assert "no OpenGL context" in res.stderr and "hint:" in res.stderr and "Traceback" not in res.stderr
    assert not [f for f in os.listdir(tmp_path) if f.startswith("x") or ".part-" in f]
    # simulate needs no GL at all
    res = foamsim("simulate", small_scene, "-o", tmp_path / "t.npz", env={"FOAMSIM_LIBEGL": "libEGL-missing.so"})
    assert res.returncode == 0, res.stderr


def test_simulate_does_not_import_moderngl(small_scene, tmp_path):
    code = ("import sys; from foamcli.cli import main; sys.argv = ['foamsim', 'simulate', "
            f"{str(small_scene)!r}, '-o', {str(tmp_path / 't.npz')!r}]\n"
            "try:\n    main()\nexcept SystemExit as exc:\n"
            "    assert exc.code in (0, None), f'simulate exited {exc.code}'\n"
            "assert 'moderngl' not in sys.modules and 'imageio_ffmpeg' not in sys.modules\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "t.npz").exists()


def test_missing_output_folder_and_unwritable_place(small_scene, tmp_path):
    res = foamsim("render", small_scene, "-o", tmp_path / "nope" / "x.mp4")
    assert res.returncode == 1 and "does not exist" in res.stderr
    res = foamsim("render", small_scene, "-o", "/proc/foamsim-test/f_#.png")
    assert res.returncode == 1 and "Traceback" not in res.stderr


def _limit_file_size(nbytes):
    def apply():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)      # writes past it fail with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, nbytes))
    return apply


@pytest.mark.parametrize("name", ["x.mp4", "x.gif", "f_##.png", "t.npz"])
def test_full_disk_leaves_nothing_under_the_final_name(small_scene, tmp_path, name):
    """A full disk, as the file-size limit makes it: every write past 2 kB fails."""
    args = ["simulate", small_scene] if name.endswith(".npz") else ["render", small_scene]
    res = subprocess.run([sys.executable, "-m", "foamcli", *map(str, args), "-o", str(tmp_path / name)],
                         capture_output=True, text=True, preexec_fn=_limit_file_size(2048), timeout=300)
    assert res.returncode != 0
    assert "Traceback" not in res.stderr and res.stderr.strip()
    left = [f for f in os.listdir(tmp_path) if f != "small.yaml" and ".part-" not in f]
    for f in left:      # a PNG frame that fit is complete; nothing is truncated
        assert f.endswith(".png")
        Image.open(tmp_path / f).load()


# --- interruption ---------------------------------------------------------------------------
# 601 frames, ~3 s to render: long enough that a render on a busy machine is still running
# when the signal lands (301 frames finished first once, with another job on both cores)
LONG = SMALL.replace("steps: 60", "steps: 1200")
LONG_FRAMES = 601


def _render(args, cwd, preexec_fn=default_sigint):
    return subprocess.Popen([sys.executable, "-m", "foamcli", "render", *map(str, args)], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=preexec_fn)


def _finished(out):
    return [f for f in os.listdir(out) if ".part-" not in f]


@pytest.fixture(scope="module")
def reference_frames(tmp_path_factory):
    d = tmp_path_factory.mktemp("reference")
    (d / "long.yaml").write_text(LONG)
    res = foamsim("render", d / "long.yaml", "-o", d / "f_###.png")
    assert res.returncode == 0, res.stderr
    return d, {f: (d / f).read_bytes() for f in os.listdir(d) if f.endswith(".png")}


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL], ids=lambda s: s.name)
def test_interrupted_png_render_resumes_byte_identical(reference_frames, tmp_path, sig):
    _, want = reference_frames
    assert len(want) == LONG_FRAMES
    scene = tmp_path / "long.yaml"
    scene.write_text(LONG)
    rng = random.Random(int(sig))
    for case in range(KILL_CASES):
        out = tmp_path / f"case{case}"
        out.mkdir()
        proc = _render([scene, "-o", out / "f_###.png"], tmp_path)
        # five frames finished (a frame still being written, under its .part- name, is not
        # one), then a random moment while later ones are drawn and saved
        wait_until(lambda: len(_finished(out)) >= 5, proc)
        time.sleep(rng.uniform(0.0, 0.3))
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
        finals = _finished(out)
        assert 5 <= len(finals) < LONG_FRAMES, "the signal did not land mid-render"
        for f in finals:                          # nothing truncated under a final name
            assert (out / f).read_bytes() == want[f]
        if sig != signal.SIGKILL:
            assert proc.returncode == 130, err
            assert not [f for f in os.listdir(out) if ".part-" in f]    # cleaned up
        else:
            assert proc.returncode == -signal.SIGKILL
        res = foamsim("render", scene, "-o", out / "f_###.png", "--skip-existing")
        assert res.returncode == 0, res.stderr
        got = {f: (out / f).read_bytes() for f in os.listdir(out) if ".part-" not in f}
        assert got == want


def test_an_interrupt_inside_compiled_code_is_an_interrupt(capsys):
    """A signal that lands while numba loads a cached kernel raises its KeyboardInterrupt
    inside numba, which hands back a SystemError caused by it (a SIGTERM test above once
    ended with exit 1 and that traceback): still exit 130 and the interrupt's message. A
    SystemError of any other cause is not taken for one."""
    from foamcli import cli

    def interrupted_in_numba():
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise SystemError("CPUDispatcher(...) returned a result with an exception set") from exc

    def broken():
        raise SystemError("something else")

    kept = signal.getsignal(signal.SIGTERM)               # _run sets its own: put it back
    try:
        with pytest.raises(SystemExit) as stop:
            cli._run(interrupted_in_numba)
        assert stop.value.code == 130
        assert "interrupted" in capsys.readouterr().err
        with pytest.raises(SystemError, match="something else"):
            cli._run(broken)
    finally:
        signal.signal(signal.SIGTERM, kept)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=lambda s: s.name)
def test_interrupted_mp4_render_leaves_no_final_file(tmp_path, sig):
    scene = tmp_path / "long.yaml"
    scene.write_text(LONG)
    proc = _render([scene, "-o", tmp_path / "show.mp4"], tmp_path)

    def encoding():        # the temporary MP4 exists and ffmpeg has written into it
        return any(".part-" in f and os.path.getsize(tmp_path / f) > 2000 for f in os.listdir(tmp_path))
    wait_until(encoding, proc)
    proc.send_signal(sig)
    proc.communicate(timeout=120)
    assert not os.path.exists(tmp_path / "show.mp4")
    if sig == signal.SIGINT:
        assert proc.returncode == 130
        assert not [f for f in os.listdir(tmp_path) if ".part-" in f]
    else:
        assert proc.returncode == -signal.SIGKILL


def _ignore_sigint():
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def test_a_render_started_with_sigint_ignored_keeps_ignoring_it(tmp_path):
    """As nohup expects: an inherited SIG_IGN is kept, the render finishes and is whole."""
    scene = tmp_path / "long.yaml"
    scene.write_text(LONG.replace("steps: 1200", "steps: 300"))
    proc = _render([scene, "-o", tmp_path / "f_###.png"], tmp_path, preexec_fn=_ignore_sigint)
    wait_until(lambda: len(os.listdir(tmp_path)) >= 5, proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert len([f for f in os.listdir(tmp_path) if f.endswith(".png") and ".part-" not in f]) == 151


def test_the_interruption_tests_pass_when_the_suite_runs_with_sigint_ignored(tmp_path):
    """The suite started in the background (SIGINT ignored, inherited by every child):
    the interruption tests still see their renders stop."""
    res = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                          os.path.join(ROOT, "tests", "test_failures.py"),
                          "-k", "interrupted_mp4_render_leaves_no_final_file and SIGINT"],
                         cwd=tmp_path, capture_output=True, text=True, preexec_fn=_ignore_sigint,
                         timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "1 passed" in res.stdout, res.stdout


# --- numerical faults -----------------------------------------------------------------------
DIVERGING = """
simulation: {steps: 50, integrator: symplectic-euler, stiffness: 100000, gravity: false}
bubbles:
  - {position: [0, 0, 0], radius: 0.05}
  - {position: [0.03, 0, 0], radius: 0.05}
"""


def test_divergence_stops_with_step_time_bubbles_and_keeps_the_partial_run(tmp_path):
    path = tmp_path / "div.yaml"
    path.write_text(DIVERGING)
    res = foamsim("simulate", path, "-o", tmp_path / "t.npz")
    assert res.returncode == 4
    assert re.search(r"simulation failed at step \d+ \(t = [\d.e+-]+ s\).*bubbles 0, 1", res.stderr)
    assert not os.path.exists(tmp_path / "t.npz")
    z = np.load(tmp_path / "t.incomplete.npz")
    assert not bool(z["complete"]) and "diverged" in str(z["message"])
    assert z["positions"].shape[0] >= 1
    res = foamsim("render", path, "-o", tmp_path / "x.mp4")
    assert res.returncode == 4 and not os.path.exists(tmp_path / "x.mp4")


def test_cg_that_does_not_converge_is_reported(tmp_path):
    path = tmp_path / "cg.yaml"
    path.write_text("""
simulation: {steps: 5, solver: {rtol: 1.0e-14, max_iter: 1}}
foam: [{count: 20}]
""")
    res = foamsim("simulate", path, "-o", tmp_path / "t.npz")
    assert res.returncode == 4
    assert "CG did not converge in 1 iterations" in res.stderr and "bubbles" in res.stderr
