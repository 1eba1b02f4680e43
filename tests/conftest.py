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


def radius_of_gyration(p: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((p - p.mean(axis=0)) ** 2, axis=1))))


@pytest.fixture(scope="session")
def gl():
    """The one real EGL context of the test run (Mesa llvmpipe in CI)."""
    from foamcli.render.context import make_context
    ctx = make_context()
    yield ctx
