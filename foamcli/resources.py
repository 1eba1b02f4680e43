"""Files shipped beside the code: shaders/, cubemaps/, scenes/ (installed as foamcli.* packages)."""
from __future__ import annotations

import os
from importlib import resources

_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def resource_dir(name: str) -> str:
    """Folder of ``shaders``, ``cubemaps`` or ``scenes``: the repository's, else the installed one."""
    here = os.path.join(_ROOT, name)
    if os.path.isdir(here):
        return here
    return str(resources.files(f"foamcli.{name}"))


def default_scene_path() -> str:
    return os.path.join(resource_dir("scenes"), "bubble-show-cube.yaml")
