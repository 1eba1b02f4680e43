"""Rendering on many machines: Dask workers draw, this process simulates and writes.

The driver (this process) checks the job, simulates the scene once (or reads
``--trajectory``) and sends every frame's state to the workers once, as one broadcast.
Each worker draws chunks of consecutive frames with a GL context of its own, made at its
first task and kept for the life of the worker process, and sends each frame back as PNG
bytes, encoded as every PNG foamsim writes is (encode.png_bytes). The driver hands the
frames to the job's sink in frame order as they come, with at most ``window`` chunks in
flight or waiting for an earlier one: memory holds a window of frames, not the show.

A worker that dies has its tasks run again elsewhere by Dask's scheduler; the driver
alone writes, each frame once and in order, under the same write-then-rename rules as a
render on one machine. Dask (``dask.distributed``) is an optional extra, imported only
when a farm is asked for.
"""
from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import re
import threading
import uuid
from dataclasses import dataclass

import numpy as np

from .encode import frame_path, png_bytes, png_image
from .errors import EXIT_FAILURE, FoamError, NoGLError, SceneError
from .pipeline import (FrameState, RenderJob, check_gl_size, frame_states, open_sink,
                       scene_environment)
from .progress import Progress

INSTALL = "pip install 'foamsim[farm]'"
SCHEDULER_ADDRESS = re.compile(r"(?:[a-z]+://)?(?:\[[0-9a-fA-F:]+\]|[\w.-]+):\d{1,5}")
CONNECT_TIMEOUT = 15.0   # s: how long a scheduler (and its first worker) may take to answer
MAX_CHUNK = 16           # frames a task draws at most
CHUNKS_PER_WORKER = 4    # tasks per worker over a render, so that a slow or lost one costs little
WINDOW_PER_WORKER = 3    # chunks in flight or waiting to be written, per worker


def import_distributed():
    """dask.distributed, or a SceneError (exit 2) naming the extra to install."""
    try:
        import distributed
    except ImportError as exc:
        raise SceneError(f"rendering on a Dask cluster needs the farm extra ({exc.name or 'dask'} "
                         f"is not installed): {INSTALL}", "--workers/--scheduler") from None
    return distributed


@contextlib.contextmanager
def farm_client(workers: int | None = None, scheduler: str | None = None):
    """A dask Client: on a local cluster of ``workers`` processes it starts (and stops on
    the way out, Ctrl-C included), or on the running scheduler at ``scheduler``."""
    distributed = import_distributed()
    if scheduler:
        if not SCHEDULER_ADDRESS.fullmatch(scheduler):
            raise SceneError(f"{scheduler!r} is not a scheduler address: give PROTOCOL://HOST:PORT, "
                             "e.g. tcp://10.0.0.5:8786", "--scheduler")
        try:
            client = distributed.Client(scheduler, timeout=CONNECT_TIMEOUT, set_as_default=False)
        except Exception as exc:            # refused, timed out, a malformed address
            raise FoamError(f"foamsim: cannot reach the Dask scheduler at {scheduler} within "
                            f"{CONNECT_TIMEOUT:g} s ({exc}); start one with `dask scheduler` and "
                            "give its address as tcp://HOST:8786") from None
        try:
            try:
                client.wait_for_workers(1, timeout=CONNECT_TIMEOUT)
            except Exception:
                raise FoamError(f"foamsim: the Dask scheduler at {scheduler} has no workers "
                                f"after {CONNECT_TIMEOUT:g} s; start some with "
                                f"`dask worker {scheduler} --nthreads 1`") from None
            yield client
        finally:
            with contextlib.suppress(Exception):
                client.close()
        return
    # one thread a worker: a worker draws one frame at a time (llvmpipe already uses every
    # core), and its GL context lives on that thread
    cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=logging.CRITICAL)
    try:
        client = distributed.Client(cluster, set_as_default=False)
        try:
            yield client
        finally:
            with contextlib.suppress(Exception):
                client.close()
    finally:
        with contextlib.suppress(Exception):
            cluster.close(timeout=20)


# -- the driver ---------------------------------------------------------------------------

@dataclass
class _Show:
    """What every worker gets once: the job (without its trajectory), the cube map's faces
    (a worker may not have the scene's folder), and every frame's state."""
    job: RenderJob
    environment: object          # (size, [six faces]) or None
    states: list                 # FrameState per frame to draw, in order
    token: str                   # names this render on the workers
    version: str                 # the driver's foamsim: every worker must draw with the same


def chunks_of(frames: list[int], size: int) -> list[tuple[int, int]]:
    """(lo, hi) positions into ``frames``: runs of consecutive frame numbers, each cut into
    pieces of at most ``size``."""
    out, lo = [], 0
    for k in range(1, len(frames) + 1):
        if k == len(frames) or frames[k] != frames[k - 1] + 1 or k - lo == size:
            out.append((lo, k))
            lo = k
    return out


def run_farm_render(job: RenderJob, client, progress: bool = False) -> list[int]:
    """Draw the job's frames on ``client``'s workers and write them here; returns the frame
    indices written, in order."""
    from . import __version__
    todo = list(job.frames)
    if job.fmt == "png" and job.skip_existing:
        todo = [f for f in todo if not os.path.exists(frame_path(job.output, f))]
    if not todo:
        return []
    workers = max(1, len(client.scheduler_info().get("workers", {})))
    states: list[FrameState] = list(frame_states(job, todo))       # simulate once, here
    folder = scene_environment(job)
    if folder is not None:
        from .render.environment import load_faces
        environment = load_faces(folder)
    else:
        environment = None
    show = _Show(dataclasses.replace(job, trajectory=None, preview=None), environment, states,
                 uuid.uuid4().hex, __version__)
    [show_future] = client.scatter([show], broadcast=True)
    size = int(np.clip(np.ceil(len(todo) / (CHUNKS_PER_WORKER * workers)), 1, MAX_CHUNK))
    pending = iter(chunks_of(todo, size))
    window = WINDOW_PER_WORKER * workers

    distributed = import_distributed()
    running: dict = {}             # future key -> (future, (lo, hi))
    ready: dict = {}               # lo -> PNG bytes of frames lo..hi-1, waiting for earlier ones
    finished = distributed.as_completed(loop=client.loop)
    written: list[int] = []
    writer = open_sink(job, todo)
    bar = Progress(f"rendering {os.path.basename(job.output)} on {workers} workers", len(todo),
                   enabled=progress)

    def submit():
        while len(running) + len(ready) < window:
            chunk = next(pending, None)
            if chunk is None:
                return
            fut = client.submit(draw_chunk, show_future, *chunk, pure=False,
                                key=f"foamsim-frames-{todo[chunk[0]]}-{todo[chunk[1] - 1]}-{show.token}")
            running[fut.key] = fut, chunk
            finished.add(fut)

    try:
        submit()
        for fut in finished:
            lo, hi = running.pop(fut.key)[1]
            ready[lo] = _result(fut, distributed, todo[lo], todo[hi - 1])
            fut.release()
            while len(written) in ready:
                for data in ready.pop(len(written)):
                    writer.write(todo[len(written)], png_image(data))
                    written.append(todo[len(written)])
                bar(len(written))
            submit()
        bar.close()
        if len(written) != len(todo):         # cannot happen unless a task went missing
            raise FoamError(f"foamsim: the farm returned {len(written)} of {len(todo)} frames")
        writer.close()
    except BaseException:
        writer.abort()
        with contextlib.suppress(Exception):
            client.cancel([f for f, _ in running.values()])
        raise
    finally:
        with contextlib.suppress(Exception):
            show_future.release()
    return written


def _result(fut, distributed, first: int, last: int) -> list[bytes]:
    try:
        return fut.result()
    except WorkerFailure as exc:
        raise exc.as_error() from None
    except distributed.KilledWorker as exc:
        raise FoamError(f"foamsim: frames {first}-{last}: the workers drawing them died "
                        f"again and again ({exc}); see the workers' logs") from None


# -- the workers -----------------------------------------------------------------------

class WorkerFailure(Exception):
    """A foamsim error on a worker, carried back to the driver (message, exit code)."""

    def __init__(self, message: str, exit_code: int = EXIT_FAILURE):
        super().__init__(message, exit_code)
        self.message, self.exit_code = message, exit_code

    def as_error(self) -> FoamError:
        cls = NoGLError if self.exit_code == NoGLError.exit_code else FoamError
        err = cls(self.message)
        err.exit_code = self.exit_code
        return err


_LOCK = threading.Lock()
_WORKER: dict = {"ctx": None, "token": None, "drawing": None}


def _worker_name(w=None) -> str:
    try:
        if w is None:
            from distributed import get_worker
            w = get_worker()
        return f"{w.name} ({w.address})" if w.name != w.address else str(w.address)
    except Exception:
        return f"pid {os.getpid()}"


def worker_context():
    """This worker process's GL context, made at its first use and kept."""
    if _WORKER["ctx"] is None:
        from .render.context import make_context
        ctx = make_context()
        # a worker lives across renders: a render's GL objects go with its drawing
        ctx.gc_mode = "auto"
        _WORKER["ctx"] = ctx
    return _WORKER["ctx"]


def draw_chunk(show: _Show, lo: int, hi: int) -> list[bytes]:
    """Frames ``show.states[lo:hi]`` drawn here, as PNG bytes (a task on a worker)."""
    from . import __version__
    from .pipeline import _Drawing
    with _LOCK:                      # one frame at a time per process, on its one context
        try:
            if show.version != __version__:
                raise FoamError(f"foamsim: this worker has foamsim {__version__}, the driver "
                                f"{show.version}: install the same version on every machine")
            ctx = worker_context()
            with ctx:                # current on whichever thread runs the task
                if _WORKER["token"] != show.token:
                    check_gl_size(show.job, ctx)
                    _WORKER["drawing"] = _Drawing(show.job, ctx, show.states[0],
                                                  environment=show.environment)
                    _WORKER["token"] = show.token
                draw = _WORKER["drawing"]
                return [png_bytes(draw(state)) for state in show.states[lo:hi]]
        except FoamError as exc:
            text = str(exc)
            text = text[len("foamsim: "):] if text.startswith("foamsim: ") else text
            raise WorkerFailure(f"foamsim: worker {_worker_name()}: {text}", exc.exit_code) from None


def worker_report(dask_worker=None) -> dict:
    """What ``foamsim doctor`` asks each worker (``client.run`` passes the worker): its GL,
    or the error and hint, and its foamsim."""
    from . import __version__
    from .doctor import gl_report
    with _LOCK:
        report = gl_report()
    report["foamsim"] = __version__
    report["name"] = _worker_name(dask_worker)
    return report
