"""Shared helpers. The GL context is made in one place (the ``gl`` fixture), as moderngl's tests do."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from foamcli import load_scene_text

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def scene(text: str, path: str = "test.yaml"):
    """A validated Scene from YAML text (dedented)."""
    return load_scene_text(textwrap.dedent(text), path)


def foamsim(*args, cwd=None, env=None, timeout=600, input=None):
    """Run the real command line in a subprocess; returns CompletedProcess (text)."""
    full_env = dict(os.environ)
    full_env.update(env or {})
    return subprocess.run([sys.executable, "-m", "foamcli", *map(str, args)], cwd=cwd,
                          env=full_env, capture_output=True, text=True, timeout=timeout, input=input)


def default_sigint():
    """preexec_fn for a render a test interrupts: a shell starts background jobs (make test &,
    nohup, some CI runners) with SIGINT ignored, and children inherit that; foamsim rightly
    keeps an inherited SIG_IGN, so those renders start with the default action, however
    the suite itself was started."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def wait_until(ready, proc, timeout=60.0):
    """Poll until ready() while proc still runs: a signal or a kill must land mid-render."""
    import time
    end = time.monotonic() + timeout
    while not ready():
        assert proc.poll() is None, "the render finished before the test could act on it"
        assert time.monotonic() < end, "the render never got going"
        time.sleep(0.02)


def radius_of_gyration(p: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((p - p.mean(axis=0)) ** 2, axis=1))))


@pytest.fixture(scope="session")
def gl():
    """The one real EGL context of the test run (Mesa llvmpipe in CI)."""
    from foamcli.render.context import make_context
    ctx = make_context()
    yield ctx
