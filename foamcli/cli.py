"""The ``foamsim`` command line: parses options and hands validated settings on.

Exit codes: 0 ok, 1 other failure, 2 bad command line or scene, 3 no OpenGL context,
4 the simulation diverged, 130 interrupted.
"""
from __future__ import annotations

import json
import re
import signal
import sys

import click

from .errors import EXIT_FAILURE, EXIT_INTERRUPTED, FoamError, SceneError
from .progress import Progress, show_progress

MIN_SIZE = 16              # pixels: the smallest frame side (render.width's minimum)


class FrameSize(click.ParamType):
    """``WxH`` -> (width, height), both at least MIN_SIZE."""
    name = "WxH"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        m = re.fullmatch(r"\s*(\d+)\s*x\s*(\d+)\s*", str(value))
        if not m or min(int(m.group(1)), int(m.group(2))) < MIN_SIZE:
            self.fail(f"must be WxH with both >= {MIN_SIZE} (got {value!r})", param, ctx)
        return int(m.group(1)), int(m.group(2))


class FrameRange(click.ParamType):
    """``A-B`` or ``A`` -> (first, last), inclusive."""
    name = "A-B"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", str(value))
        if not m:
            self.fail(f"takes A-B or A (got {value!r})", param, ctx)
        a = int(m.group(1))
        return a, int(m.group(2)) if m.group(2) is not None else a


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def _interrupted(exc: BaseException) -> bool:
    """Whether ``exc`` is an interrupt, or came of one: a signal that lands while numba
    loads a cached kernel raises its KeyboardInterrupt inside numba's C code, which hands
    back a SystemError caused by it (seen once in a SIGTERM test of a PNG render)."""
    while exc is not None:
        if isinstance(exc, KeyboardInterrupt):
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def _run(fn, *args, **kwargs):
    """Run a command body; turn foamsim's errors into a message and an exit code."""
    signal.signal(signal.SIGTERM, _raise_interrupt)   # clean up temporary files on kill TERM too
    try:
        return fn(*args, **kwargs)
    except FoamError as exc:
        click.echo(str(exc), err=True)
        sys.exit(exc.exit_code)
    except (KeyboardInterrupt, SystemError) as exc:
        if not _interrupted(exc):
            raise
        click.echo("foamsim: interrupted; no partial output was left under a final name", err=True)
        sys.exit(EXIT_INTERRUPTED)
    except MemoryError:
        click.echo("foamsim: out of memory; try fewer bubbles or a smaller image", err=True)
        sys.exit(EXIT_FAILURE)
    except OSError as exc:
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        click.echo(f"foamsim: {where}{exc.strerror or exc}", err=True)
        sys.exit(EXIT_FAILURE)


def _load(scene_path):
    from .scene.loader import load_scene
    return load_scene(scene_path)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="foamsim", prog_name="foamsim")
def main():
    """foamsim: simulate and render soap-bubble clusters and liquid foam."""


@main.command()
@click.argument("scene", type=click.Path(dir_okay=False))
@click.option("--show", is_flag=True, help="Print the resolved scene (every default filled in).")
def validate(scene, show):
    """Check a scene file; exit 0 if it is valid, 2 with file:line: key: message if not."""
    def body():
        sc = _load(scene)
        if show:
            import yaml
            click.echo(yaml.safe_dump(sc.data, sort_keys=False, default_flow_style=None), nl=False)
        else:
            click.echo(f"{scene}: ok")
    _run(body)


@main.command()
def schema():
    """Print the JSON Schema of a scene file (for yaml-language-server)."""
    from .scene.schema import json_schema
    click.echo(json.dumps(json_schema(), indent=2))


@main.command()
@click.argument("scene", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Trajectory file to write (.npz).")
@click.option("--every", default=1, show_default=True, type=click.IntRange(min=1),
              help="Record every K-th step (and always the last).")
def simulate(scene, output, every):
    """Simulate only (no OpenGL needed) and write a trajectory .npz."""
    def body():
        from .errors import SimulationError
        from .sim.run import simulate as run_simulation
        if not output.endswith(".npz"):
            raise SceneError("the trajectory file must end in .npz", output)
        sc = _load(scene)
        bar = Progress("simulating", sc.data["simulation"]["steps"])
        try:
            traj = run_simulation(sc, every=every, progress=bar)
        except SimulationError as exc:
            bar.close()
            partial = output[:-4] + ".incomplete.npz"
            exc.partial.save(partial)
            click.echo(f"foamsim: kept the {exc.partial.frames} records made before the fault "
                       f"in {partial} (marked incomplete)", err=True)
            raise
        bar.close()
        traj.save(output)
    _run(body)


@main.command()
@click.argument("scene", required=False, type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True,
              help="show.mp4, show.gif, or a PNG pattern like frames/f_####.png.")
@click.option("--format", "fmt", type=click.Choice(["mp4", "gif", "png"]),
              help="Override the format picked from the file name.")
@click.option("-q", "--quality", type=click.Choice(["l", "m", "h"]),
              help="Preset: l 854x480@15, m 1280x720@30, h 1920x1080@60.")
@click.option("--trajectory", type=click.Path(dir_okay=False),
              help="Draw this saved trajectory instead of simulating.")
@click.option("--frames", "frame_range", type=FrameRange(), help="Draw only frames A..B (inclusive).")
@click.option("--skip-existing", is_flag=True, help="PNG sequences: keep frames already written.")
@click.option("--crf", type=click.IntRange(0, 51), help="H.264 quality (default: render.crf).")
@click.option("--size", type=FrameSize(), help="Override render.width and render.height.")
@click.option("--fps", type=click.FloatRange(min=0, min_open=True, max=1000),
              help="Override render.fps.")
@click.option("--wireframe/--no-wireframe", default=None, help="Override render.wireframe.")
@click.option("--preview", type=click.Path(dir_okay=False),
              help="Also write a contact sheet: a PNG grid of frames with their times.")
@click.option("--preview-frames", default=12, show_default=True, type=click.IntRange(1, 100),
              help="How many frames, evenly spread, the contact sheet shows.")
@click.option("--workers", type=click.IntRange(min=1), metavar="N",
              help="Draw on a local Dask cluster of N worker processes (foamsim[farm]).")
@click.option("--scheduler", metavar="ADDRESS",
              help="Draw on the workers of a running Dask scheduler, e.g. tcp://10.0.0.5:8786.")
def render(scene, output, fmt, quality, trajectory, frame_range, skip_existing, crf, size, fps,
           wireframe, preview, preview_frames, workers, scheduler):
    """Simulate and draw a scene (default: the built-in Bubble Show) to MP4, GIF or PNGs."""
    def body():
        from .pipeline import plan_render, run_render
        if workers and scheduler:
            raise SceneError("give --workers (a local cluster) or --scheduler (a running "
                             "one), not both", "--workers")
        if workers or scheduler:
            from .farm import import_distributed
            import_distributed()          # exit 2 with the install command, before any work
        job = plan_render(scene, output, fmt=fmt, quality=quality, trajectory=trajectory,
                          frames=frame_range, skip_existing=skip_existing, crf=crf, size=size,
                          fps=fps, wireframe=wireframe, preview=preview,
                          preview_frames=preview_frames)
        if workers or scheduler:
            from .farm import farm_client, run_farm_render
            with farm_client(workers, scheduler) as client:
                run_farm_render(job, client, progress=show_progress())
        else:
            run_render(job, progress=show_progress())
    _run(body)


@main.command()
@click.argument("scene", required=False, type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, help="show.glb: an animated glTF 2.0 binary.")
@click.option("--trajectory", type=click.Path(dir_okay=False),
              help="Export this saved trajectory instead of simulating.")
@click.option("--frames", "frame_range", type=FrameRange(), help="Only frames A..B (inclusive).")
@click.option("--fps", type=click.FloatRange(min=0, min_open=True, max=1000),
              help="Frames per second of simulated time (default: render.fps).")
@click.option("--cells", type=click.Path(file_okay=False),
              help="Also write the cells as drawn, one PLY mesh per frame, into this folder.")
def export(scene, output, trajectory, frame_range, fps, cells):
    """Export a show (default: the built-in Bubble Show) as an animated glTF for Blender,
    Houdini or a web viewer."""
    def body():
        from .export import plan_export, run_export
        job = plan_export(scene, output, trajectory=trajectory, frames=frame_range, fps=fps,
                          cells=cells)
        run_export(job, progress=show_progress())
    _run(body)


@main.command()
@click.argument("pattern")
@click.option("-o", "--output", required=True, help="show.mp4 or show.gif")
@click.option("--fps", default=30.0, show_default=True, type=click.FloatRange(min=0, min_open=True))
@click.option("--crf", default=20, show_default=True, type=click.IntRange(0, 51))
def encode(pattern, output, fps, crf):
    """Join a PNG sequence (f_####.png) into an MP4 or GIF."""
    def body():
        from .encode import encode_sequence
        encode_sequence(pattern, output, fps=fps, crf=crf)
    _run(body)


@main.command()
@click.option("--workers", type=click.IntRange(min=1), metavar="N",
              help="Also start a local Dask cluster of N workers and check each can draw.")
@click.option("--scheduler", metavar="ADDRESS",
              help="Also check the workers of this running Dask scheduler.")
def doctor(workers, scheduler):
    """Report GL, EGL, ffmpeg and package versions, with a hint for each problem."""
    def body():
        from .doctor import run_doctor
        ok = run_doctor(click.echo, workers=workers, scheduler=scheduler)
        sys.exit(0 if ok else EXIT_FAILURE)
    _run(body)


@main.command()
@click.option("--quick", is_flag=True, help="Small sizes, few steps, one run each (for CI).")
@click.option("--section", "sections", multiple=True,
              type=click.Choice(["timing", "accuracy", "stability", "library", "farm"]),
              help="Run only these sections (repeatable).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON document instead of tables.")
@click.option("--csv", "csv_dir", type=click.Path(file_okay=False), help="Write CSV tables here.")
@click.option("--markdown", "md_file", type=click.Path(dir_okay=False), help="Write a Markdown report.")
@click.option("--plots", "plot_dir", type=click.Path(file_okay=False), help="Write PNG figures here.")
@click.option("--readme", "readme", type=click.Path(dir_okay=False, exists=True),
              help="Rewrite this file's marked bench block (README.md) from the report.")
@click.option("--size", "sizes", multiple=True, type=click.IntRange(min=1), metavar="N",
              help="Time only foams of N bubbles (repeatable; the timing section).")
def bench(quick, sections, as_json, csv_dir, md_file, plot_dir, readme, sizes):
    """Timing tables, error against run time, a stability report, and every shipped
    scene rendered end to end."""
    def body():
        from .bench.runner import SECTIONS, run_bench
        run_bench(quick=quick, sections=sections or SECTIONS, as_json=as_json, csv_dir=csv_dir,
                  md_file=md_file, plot_dir=plot_dir, echo=click.echo,
                  sizes=list(sizes) or None, readme=readme)
    _run(body)


if __name__ == "__main__":
    main()
