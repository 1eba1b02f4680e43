"""Errors a user can meet, each with its exit code (README, "When something goes wrong")."""
from __future__ import annotations

EXIT_FAILURE = 1        # any other failure (I/O, encoder, ...)
EXIT_USAGE = 2          # bad command line or bad scene
EXIT_NO_GL = 3          # no OpenGL context could be made
EXIT_NUMERICAL = 4      # the simulation diverged (NaN/Inf, CG did not converge)
EXIT_INTERRUPTED = 130  # Ctrl-C or SIGTERM (128 + SIGINT)


class FoamError(Exception):
    """Base of the errors foamsim reports as a message, never as a traceback."""
    exit_code = EXIT_FAILURE


class SceneError(FoamError):
    """A scene (or a command-line value) is wrong: ``file:line:col: key: what is wrong``."""
    exit_code = EXIT_USAGE

    def __init__(self, message: str, path: str = "<scene>", line: int | None = None,
                 col: int | None = None, key: str | None = None):
        self.path, self.line, self.col, self.key, self.message = path, line, col, key, message
        where = path
        if line is not None:
            where += f":{line}" + (f":{col}" if col is not None else "")
        super().__init__(f"{where}: {key + ': ' if key else ''}{message}")


class LimitError(SceneError):
    """A size limit (bubbles, pixels, frames, file size) would be exceeded."""


class NoGLError(FoamError):
    """No OpenGL context could be made; the message carries a hint."""
    exit_code = EXIT_NO_GL


class EncoderError(FoamError):
    """ffmpeg is missing or failed."""


class SimulationError(FoamError):
    """The simulation diverged or a linear solve failed; names step, time and bubbles."""
    exit_code = EXIT_NUMERICAL

    def __init__(self, message: str, step: int, time: float, bubbles=()):
        self.step, self.time, self.bubbles = step, time, list(bubbles)
        names = ", ".join(str(b) for b in self.bubbles[:8])
        more = f" (and {len(self.bubbles) - 8} more)" if len(self.bubbles) > 8 else ""
        who = f"; bubbles {names}{more}" if self.bubbles else ""
        super().__init__(f"foamsim: simulation failed at step {step} (t = {time:.6g} s): "
                         f"{message}{who}")
