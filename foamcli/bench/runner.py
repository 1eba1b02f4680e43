"""``foamsim bench``: run the sections, print tables, write JSON / CSV / Markdown / plots."""
from __future__ import annotations

import csv
import json
import os
import time

from .machine import machine_info, memory_pass_ms


def run_bench(quick: bool, sections, as_json: bool, csv_dir, md_file, plot_dir, echo,
              sizes=None) -> dict:
    log = (lambda msg: None) if as_json else echo
    ctx = None
    if "timing" in sections:
        from ..errors import NoGLError
        from ..render.context import make_context
        try:
            ctx = make_context()
        except NoGLError as exc:
            log(f"  (no GL: drawing is not timed) {str(exc).splitlines()[0]}")
    report = {"machine": machine_info(with_gl=ctx is not None), "quick": quick,
              "started": time.strftime("%Y-%m-%d %H:%M:%S")}
    report["machine"]["memory_pass_ms"] = {"start": memory_pass_ms()}
    if "timing" in sections:
        from .timing import THESIS_HARDWARE, run_timing
        report["timing"] = {"thesis_hardware": THESIS_HARDWARE, "rows": run_timing(quick, ctx, echo=log, sizes=sizes)}
    if "accuracy" in sections:
        from .accuracy import run_accuracy
        report["accuracy"] = run_accuracy(quick, echo=log)
    if "stability" in sections:
        from .stability import run_stability
        report["stability"] = run_stability(quick, echo=log)
    report["machine"]["memory_pass_ms"]["end"] = memory_pass_ms()
    if as_json:
        echo(json.dumps(report, indent=1, default=_plain))
    else:
        echo(markdown(report))
    if md_file:
        figures = plot(report, plot_dir, os.path.dirname(os.path.abspath(md_file))) if plot_dir else []
        with open(md_file, "w") as fh:
            fh.write(markdown(report, figures))
    elif plot_dir:
        plot(report, plot_dir, None)
    if csv_dir:
        write_csv(report, csv_dir)
    return report


def _plain(x):
    try:
        return x.item()
    except AttributeError:
        return str(x)


def _fmt(x, digits=3):
    if x is None:
        return "–"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def _table(header, rows) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(_fmt(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _settled(r) -> str:
    if "settle_steps" not in r or r["bubbles"] <= 1:
        return "–"
    return f"{r['foam']} after {r['settle_steps']}"


def timing_table(t) -> str:
    header = ["bubbles", "foam", "sim steps/s", "one state again", "thesis method steps/s", "speed-up", "draw fps",
              "sim+draw fps", "thesis on/off (Cholesky)", "thesis on/off (GPU CG)"]
    rows = []
    for r in t["rows"]:
        th = lambda a, b: (f"{_fmt(r.get(a))} / {_fmt(r.get(b))}" if a in r else "–")   # noqa: E731
        rows.append([r["bubbles"], _settled(r), r["sim_steps_per_s"], r.get("sim_resting_steps_per_s"),
                     r.get("thesis_method_steps_per_s"),
                     r.get("speedup_vs_thesis_method"), r.get("draw_fps"), r.get("sim_and_draw_fps"),
                     th("thesis_cholesky_on", "thesis_cholesky_off"),
                     th("thesis_gpu_cg_on", "thesis_gpu_cg_off")])
    return _table(header, rows)


def accuracy_tables(a) -> str:
    parts = []
    for name, sc in a["scenes"].items():
        parts.append(f"**{name}** ({sc['bubbles']} bubbles, T = {sc['T']} s; reference: "
                     f"{sc['reference']}; contact set fixed: {sc['reference_contacts_fixed']}); "
                     f"fitted order of backward Euler (its three smallest steps): "
                     f"{_fmt(sc['backward_euler_order'])}\n")
        parts.append(_table(["configuration", "dt", "outcome", "error (radii)", "run time s",
                             "CG iterations"],
                            [[r["config"], r["dt"], r["outcome"], r.get("error"), r.get("seconds"),
                              r.get("cg_iterations")] for r in sc["runs"]]))
    return "\n\n".join(parts)


def stability_tables(s) -> str:
    parts = []
    for name, rows in s["sweeps"].items():
        steps = sorted({r.get("steps", s["steps"]) for r in rows})
        parts.append(f"**{name}** ({' / '.join(map(str, steps))} steps each)\n")
        parts.append(_table([name] + s["variants"],
                            [[r["value"]] + [r["cells"].get(v, "–") for v in s["variants"]] for r in rows]))
    if s.get("criteria"):
        parts.append("Verdicts, tried in this order (the first that holds):\n\n" + "\n".join(
            f"- *{v}*: {s['criteria'][v]}" for v in reversed(s["outcomes"])))
    return "\n\n".join(parts)


def markdown(report, figures=()) -> str:
    m = report["machine"]
    gl = m.get("gl") or {}
    lines = ["# foamsim bench", "",
             f"Machine: {m['cpu']}, {m['cores']} cores; GL: {gl.get('renderer', 'none')} "
             f"({gl.get('version', '–')}); Python {m['python']}, numpy {m['packages'].get('numpy')}, "
             f"scipy {m['packages'].get('scipy')}, moderngl {m['packages'].get('moderngl')}. "
             f"Run {report['started']}{' (quick)' if report['quick'] else ''}.", ""]
    mem = m.get("memory_pass_ms")
    if mem:
        lines += [f"Memory speed while it ran (one pass over 32 MB, best of 20): "
                  f"{_fmt(mem.get('start'))} ms at the start, {_fmt(mem.get('end'))} ms at the end. "
                  "The simulation is memory bound: its steps/s follow this figure, which on a "
                  "shared machine moves from hour to hour, so runs compare only beside it.", ""]
    if "timing" in report:
        lines += ["## Timing", "",
                  "Frames per second in the thesis's form (model.md §6): the simulation alone "
                  "(steps/s of a random foam, default contact rule, solver and damping, stepped "
                  "on after it settled for at most 1,500 steps; 100,000 bubbles take hours and are "
                  "timed as far as `foamsim bench --settle-more` has settled them, 40 steps if "
                  "never); \"foam\" says how it moved while it was timed: at rest (no "
                  "bubble moved 1e-8 radii in a step), settled (in every step half of them moved "
                  "less than 1e-7 radii and none 1e-4) or moving; \"one state again\": stepping "
                  "one state again and again, every decision reused and CG started each time "
                  "from that state's own past solutions, which is what any foam at rest costs), the "
                  "drawing alone (1280x720, exact surfaces, cube map, smoke, walls computed per "
                  "frame) and both. The thesis's "
                  f"figures were measured on {report['timing']['thesis_hardware']}. "
                  "\"thesis method\" is foamsim's re-implementation of the thesis's method "
                  "(dense 3n x 3n matrices, dense Cholesky, all-pairs contacts) on this machine.",
                  "", timing_table(report["timing"]), ""]
    if "accuracy" in report:
        lines += ["## Error against run time", "", accuracy_tables(report["accuracy"]), ""]
    if "stability" in report:
        lines += ["## Stability", "", stability_tables(report["stability"]), ""]
    for title, path in figures:
        lines += [f"![{title}]({path})", ""]
    return "\n".join(lines)


def write_csv(report, folder: str) -> None:
    os.makedirs(folder, exist_ok=True)
    if "timing" in report:
        rows = report["timing"]["rows"]
        keys = sorted({k for r in rows for k in r})
        with open(os.path.join(folder, "timing.csv"), "w", newline="") as fh:
            w = csv.DictWriter(fh, keys)
            w.writeheader()
            w.writerows(rows)
    if "accuracy" in report:
        with open(os.path.join(folder, "accuracy.csv"), "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["scene", "config", "dt", "outcome", "error", "seconds", "cg_iterations"])
            for name, sc in report["accuracy"]["scenes"].items():
                for r in sc["runs"]:
                    w.writerow([name, r["config"], r["dt"], r["outcome"], r.get("error"),
                                r.get("seconds"), r.get("cg_iterations")])
    if "stability" in report:
        with open(os.path.join(folder, "stability.csv"), "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["sweep", "value", "variant", "outcome"])
            for name, rows in report["stability"]["sweeps"].items():
                for r in rows:
                    for v, o in r["cells"].items():
                        w.writerow([name, r["value"], v, o])


def plot(report, folder: str, relative_to: str | None):
    """PNG figures (matplotlib, the optional 'bench' extra); returns [(title, path)]."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        from ..errors import FoamError
        raise FoamError("foamsim: --plots needs matplotlib: pip install 'foamsim[bench]'") from None
    import numpy as np
    os.makedirs(folder, exist_ok=True)
    figures = []

    def save(fig, name, title):
        path = os.path.join(folder, name)
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
        figures.append((title, os.path.relpath(path, relative_to) if relative_to else path))

    if "accuracy" in report:
        for name, sc in report["accuracy"]["scenes"].items():
            fig, ax = plt.subplots(figsize=(6, 4.2))
            configs = [c for c in dict.fromkeys(r["config"] for r in sc["runs"])]
            for c in configs:
                pts = [(r["seconds"], r["error"]) for r in sc["runs"]
                       if r["config"] == c and r.get("error") and r.get("seconds")]
                if pts:
                    xs, ys = zip(*sorted(pts))
                    ax.loglog(xs, ys, "o-" if len(pts) > 1 else "s", label=c, ms=4)
            ax.set_xlabel("run time, s (best of several)")
            ax.set_ylabel("error, mean bubble radii")
            ax.set_title(f"work-precision: {name}")
            ax.legend(fontsize=6)
            ax.grid(True, which="both", alpha=0.3)
            save(fig, f"accuracy-{name}.png", f"work-precision diagram, {name}")
    if "stability" in report:
        s = report["stability"]
        for name, rows in s["sweeps"].items():
            grid = np.array([[s["outcomes"].index(r["cells"][v]) if v in r["cells"] else -1
                              for v in s["variants"]] for r in rows], float)
            grid[grid < 0] = np.nan
            fig, ax = plt.subplots(figsize=(6, 0.5 + 0.4 * len(rows)))
            colours = ["#4caf50", "#ffb300", "#e65100", "#8e24aa", "#b71c1c"][:len(s["outcomes"])]
            cmap = matplotlib.colors.ListedColormap(colours)
            ax.imshow(grid, cmap=cmap, vmin=-0.5, vmax=len(colours) - 0.5, aspect="auto")
            ax.set_xticks(range(len(s["variants"])), s["variants"], rotation=30, ha="right", fontsize=7)
            ax.set_yticks(range(len(rows)), [_fmt(r["value"]) for r in rows], fontsize=7)
            ax.set_ylabel(name, fontsize=7)
            for (y, x), val in np.ndenumerate(grid):
                if not np.isnan(val):
                    ax.text(x, y, s["outcomes"][int(val)], ha="center", va="center", fontsize=6)
            safe = "-".join("".join(ch if ch.isascii() and ch.isalnum() else " " for ch in name).split())
            save(fig, f"stability-{safe}.png", f"stability: {name}")
    if "timing" in report:
        rows = report["timing"]["rows"]
        fig, ax = plt.subplots(figsize=(6, 4.2))
        ns = [r["bubbles"] for r in rows]
        ax.loglog(ns, [r["sim_steps_per_s"] for r in rows], "o-", label="foamsim simulation, steps/s")
        pts = [(r["bubbles"], r["sim_resting_steps_per_s"]) for r in rows if "sim_resting_steps_per_s" in r]
        if pts:
            ax.loglog(*zip(*pts), "o:", label="the same foam at rest (contacts reused), steps/s")
        pts = [(r["bubbles"], r["thesis_method_steps_per_s"]) for r in rows if "thesis_method_steps_per_s" in r]
        if pts:
            ax.loglog(*zip(*pts), "s--", label="thesis method (dense Cholesky), steps/s")
        pts = [(r["bubbles"], r["draw_fps"]) for r in rows if "draw_fps" in r]
        if pts:
            ax.loglog(*zip(*pts), "^-", label="foamsim drawing 1280x720, frames/s")
        ref = [(r["bubbles"], r["thesis_gpu_cg_off"]) for r in rows if r.get("thesis_gpu_cg_off")]
        if ref:
            ax.loglog(*zip(*ref), "x:", label="thesis GPU CG, drawing off (2014 hardware)")
        ax.set_xlabel("bubbles")
        ax.set_ylabel("per second")
        ax.legend(fontsize=7)
        ax.grid(True, which="both", alpha=0.3)
        save(fig, "timing.png", "timing")
    return figures
