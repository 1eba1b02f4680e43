"""Write files under a temporary name in the same folder and rename them when whole.

A failed, interrupted or killed run never leaves a half-written file under the final
name: at worst a ``.NAME.part-PID`` file is left, which no reader mistakes for output.
"""
from __future__ import annotations

import contextlib
import os

from .errors import FoamError


def _temp_name(path: str) -> str:
    folder, name = os.path.split(os.path.abspath(path))
    stem, ext = os.path.splitext(name)
    # keep the extension last: ffmpeg and Pillow pick the format from it
    return os.path.join(folder, f".{stem}.part-{os.getpid()}{ext}")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike):
    """Yield a temporary path; on success rename it to ``path``, on failure remove it."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise FoamError(f"foamsim: cannot write {path}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise FoamError(f"foamsim: cannot write {path}: folder {folder} is not writable")
    tmp = _temp_name(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as exc:             # full disk, read-only or vanished folder, ...
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise FoamError(f"foamsim: cannot write {path}: {exc.strerror or exc}; "
                        "nothing was left under that name") from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
