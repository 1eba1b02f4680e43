"""Rendering on a Dask cluster (foamsim render --workers / --scheduler): real worker
processes, each with its own EGL context, and the real encoder on the driver."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import psutil
import pytest

from conftest import default_sigint, foamsim, wait_until

from foamcli.farm import chunks_of

# 78 steps of 0.01 s at 50 fps: frames 0..39
SCENE = """
simulation: {steps: 78, dt: 0.01}
bubbles:
  - {position: [0, 0, 0], radius: 0.05}
  - {position: [0.07, 0.01, 0], radius: 0.04, smoky: true}
  - {position: [0.02, 0.07, 0.01], radius: 0.045}
camera: {position: [0.1, 0.05, 0.3], target: [0.03, 0, 0]}
render: {width: %d, height: %d, fps: 50}
"""
FRAMES = 40


def _pngs(folder) -> dict:
    """The finished frames under their final names (a frame being written is a hidden
    .NAME.part-PID.png, renamed when whole: reading one raced its rename)."""
    return {f: (folder / f).read_bytes() for f in sorted(os.listdir(folder))
            if f.endswith(".png") and ".part-" not in f}


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    """The scene, and its PNGs and MP4 rendered in one process: what a farm must equal."""
    d = tmp_path_factory.mktemp("single")
    (d / "s.yaml").write_text(SCENE % (160, 96))
    (d / "big.yaml").write_text(SCENE % (640, 400))
    for name, out in (("s", "png/f_###.png"), ("s", "show.mp4"), ("big", "big/f_###.png")):
        res = foamsim("render", d / f"{name}.yaml", "-o", d / out)
        assert res.returncode == 0, res.stderr
    assert len(_pngs(d / "png")) == FRAMES
    return d


def _ffmpeg_frames(path):
    """The decoded RGB frames of a video, by the ffmpeg that imageio-ffmpeg ships."""
    import imageio_ffmpeg
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = reader.__next__()
    w, h = meta["size"]
    for raw in reader:
        yield np.frombuffer(raw, np.uint8).reshape(h, w, 3)


def test_chunks_are_runs_of_consecutive_frames_cut_to_size():
    assert chunks_of([0, 1, 2, 3, 4], 2) == [(0, 2), (2, 4), (4, 5)]
    # frames already on disk split the runs: no chunk spans a gap
    assert chunks_of([0, 1, 5, 6, 7, 9], 8) == [(0, 2), (2, 5), (5, 6)]
    assert chunks_of([], 4) == []


def test_two_local_workers_render_png_frames_byte_identical(single, tmp_path):
    res = foamsim("render", single / "s.yaml", "-o", tmp_path / "f_###.png", "--workers", "2")
    assert res.returncode == 0, res.stderr
    assert _pngs(tmp_path) == _pngs(single / "png")


def test_two_local_workers_render_the_same_mp4_frames(single, tmp_path):
    res = foamsim("render", single / "s.yaml", "-o", tmp_path / "show.mp4", "--workers", "2")
    assert res.returncode == 0, res.stderr
    ours, theirs = list(_ffmpeg_frames(tmp_path / "show.mp4")), list(_ffmpeg_frames(single / "show.mp4"))
    assert len(ours) == len(theirs) == FRAMES
    for a, b in zip(ours, theirs):
        assert np.array_equal(a, b)
    # the video is playable from the start: moov before mdat, as a single render's
    data = (tmp_path / "show.mp4").read_bytes()
    assert data.index(b"moov") < data.index(b"mdat")


def test_skip_existing_sends_only_missing_frames_and_keeps_the_rest(single, tmp_path):
    reference = _pngs(single / "png")
    kept = {}
    for name in list(reference)[:25]:
        (tmp_path / name).write_bytes(reference[name])
        kept[name] = os.stat(tmp_path / name).st_ino
    res = foamsim("render", single / "s.yaml", "-o", tmp_path / "f_###.png", "--workers", "2",
                  "--skip-existing")
    assert res.returncode == 0, res.stderr
    assert _pngs(tmp_path) == reference
    assert {n: os.stat(tmp_path / n).st_ino for n in kept} == kept      # not written again


def _workers_of(pid: int) -> list:
    """The worker processes a local cluster spawned under ``pid``."""
    found = []
    for child in psutil.Process(pid).children(recursive=True):
        try:
            if "spawn_main" in " ".join(child.cmdline()):
                found.append(child)
        except psutil.Error:        # gone, or a zombie not yet reaped
            pass
    return found


def _start(args, cwd):
    return subprocess.Popen([sys.executable, "-m", "foamcli", "render", *map(str, args)], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=default_sigint)


def test_a_worker_killed_mid_render_loses_no_frame(single, tmp_path):
    out = tmp_path / "f_###.png"
    proc = _start([single / "big.yaml", "-o", out, "--workers", "2"], tmp_path)
    wait_until(lambda: len(_workers_of(proc.pid)) == 2 and _pngs(tmp_path), proc, timeout=120)
    done_at_kill = len(_pngs(tmp_path))
    victim = _workers_of(proc.pid)[0]
    victim.kill()
    assert done_at_kill < FRAMES
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert not victim.is_running() or victim.status() == psutil.STATUS_ZOMBIE
    assert _pngs(tmp_path) == _pngs(single / "big")      # every frame, each whole and equal
    assert not [f for f in os.listdir(tmp_path) if ".part-" in f]


def test_ctrl_c_stops_the_cluster_and_leaves_no_final_file(single, tmp_path):
    proc = _start([single / "big.yaml", "-o", tmp_path / "show.mp4", "--workers", "2"], tmp_path)
    wait_until(lambda: len(_workers_of(proc.pid)) == 2 and any(".part-" in f for f in os.listdir(tmp_path)),
               proc, timeout=120)
    workers = _workers_of(proc.pid)
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert os.listdir(tmp_path) == []
    gone = psutil.wait_procs(workers, timeout=30)[1]
    assert not [w for w in gone if w.status() != psutil.STATUS_ZOMBIE]


def test_an_unreachable_scheduler_is_exit_1_within_the_timeout(single, tmp_path):
    from foamcli.farm import CONNECT_TIMEOUT
    t = time.monotonic()
    res = foamsim("render", single / "s.yaml", "-o", tmp_path / "x.mp4", "--scheduler",
                  "tcp://127.0.0.1:9")
    assert res.returncode == 1
    assert time.monotonic() - t < CONNECT_TIMEOUT + 30
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in res.stderr
    assert "Traceback" not in res.stderr
    assert os.listdir(tmp_path) == []


def test_a_malformed_scheduler_address_is_exit_2(single, tmp_path):
    res = foamsim("render", single / "s.yaml", "-o", tmp_path / "x.mp4", "--scheduler", "nowhere")
    assert res.returncode == 2
    assert "--scheduler" in res.stderr and "PROTOCOL://HOST:PORT" in res.stderr


def test_without_the_farm_extra_the_options_are_exit_2_with_the_install_command(single, tmp_path):
    # dask.distributed made unimportable, as on an install without foamsim[farm]
    code = ("import sys; sys.modules['distributed'] = None; from foamcli.cli import main; "
            "main()")
    for option in (["--workers", "2"], ["--scheduler", "tcp://127.0.0.1:8786"]):
        res = subprocess.run([sys.executable, "-c", code, "render", str(single / "s.yaml"), "-o",
                              str(tmp_path / "x.mp4"), *option], capture_output=True, text=True,
                             timeout=120)
        assert res.returncode == 2, res.stderr
        assert "pip install 'foamsim[farm]'" in res.stderr and "Traceback" not in res.stderr
    assert os.listdir(tmp_path) == []


def test_a_worker_without_gl_fails_with_the_doctor_hint_naming_it(single, tmp_path):
    res = foamsim("render", single / "s.yaml", "-o", tmp_path / "x.mp4", "--workers", "1",
                  env={"FOAMSIM_LIBEGL": "libEGL-missing.so"})
    assert res.returncode == 3, res.stderr
    last = res.stderr.strip().splitlines()[-2:]
    assert last[0].startswith("foamsim: worker 0 (tcp://") and "no OpenGL context" in last[0]
    assert last[1].startswith("hint: ") and "libegl" in last[1].lower()
    assert os.listdir(tmp_path) == []


def test_doctor_checks_every_worker_of_a_local_cluster():
    res = foamsim("doctor", "--workers", "2")
    assert res.returncode == 0, res.stdout + res.stderr
    lines = [ln for ln in res.stdout.splitlines() if ln.strip().startswith("ok worker")]
    assert len(lines) == 2 and all("foamsim" in ln and "|" in ln for ln in lines)
