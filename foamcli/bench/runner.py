"""``foamsim bench``: run the sections, print tables, write JSON / CSV / Markdown / plots."""
from __future__ import annotations

import csv
import json
import os
import time

from .machine import machine_info, memory_pass_ms


SECTIONS = ("timing", "accuracy", "stability", "library", "farm")
README_BEGIN = "<!-- bench:begin (make bench writes this block from foamsim bench's own report) -->"
README_END = "<!-- bench:end -->"


def run_bench(quick: bool, sections, as_json: bool, csv_dir, md_file, plot_dir, echo,
              sizes=None, readme=None) -> dict:
    log = (lambda msg: None) if as_json else echo
    ctx = None
    if {"timing", "library", "farm"} & set(sections):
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
        report["timing"] = {"thesis_hardware": THESIS_HARDWARE,
                            **run_timing(quick, ctx, echo=log, sizes=sizes)}
    if "accuracy" in sections:
        from .accuracy import run_accuracy
        report["accuracy"] = run_accuracy(quick, echo=log)
    if "stability" in sections:
        from .stability import run_stability
        report["stability"] = run_stability(quick, echo=log)
    if "library" in sections and ctx is not None:
        from .library import run_library
        report["library"] = {"rows": run_library(quick, ctx, echo=log)}
    if "farm" in sections and ctx is not None:
        from .farm import run_farm
        report["farm"] = run_farm(quick, ctx, echo=log)
    report["machine"]["memory_pass_ms"]["end"] = memory_pass_ms()
    report["finished"] = time.strftime("%Y-%m-%d %H:%M:%S")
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
    if readme:
        write_readme_block(readme, report)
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


def _rate(stats) -> str:
    """steps/s from the mean step, with the 10th-90th percentile of the step in ms."""
    if not stats or not stats.get("steps"):
        return "–"
    return (f"{_fmt(stats['steps_per_s'])} ({_fmt(stats['p10_s'] * 1e3, 2)}–"
            f"{_fmt(stats['p90_s'] * 1e3, 2)} ms)")


def _settle(r) -> str:
    s = r["settle"]
    alone = s.get("alone", 0)
    return (f"{'' if s['settled'] else 'not '}settled after {s['steps']:,} steps, "
            f"{_fmt(s['seconds'], 3)} s" + (f" ({alone:,} fallen away)" if alone else ""))


def timing_table(t) -> str:
    header = ["bubbles", "moving: steps/s (step p10–p90)", "settling", "settled: steps/s (step p10–p90)",
              "thesis method: steps/s", "speed-up", "draw fps", "sim+draw fps", "memory B/bubble",
              "thesis on/off (Cholesky)", "thesis on/off (GPU CG)"]
    rows = []
    for r in t["rows"]:
        th = lambda a, b: (f"{_fmt(r.get(a))} / {_fmt(r.get(b))}" if a in r else "–")   # noqa: E731
        rows.append([f"{r['bubbles']:,}", _rate(r["moving"]), _settle(r), _rate(r.get("settled")),
                     _rate(r.get("thesis_method")), r.get("speedup_vs_thesis_method"),
                     (r.get("draw") or {}).get("steps_per_s"),
                     (r.get("sim_and_draw") or {}).get("steps_per_s"),
                     None if r.get("memory_bytes_per_bubble") is None
                     else f"{r['memory_bytes_per_bubble']:,.0f}",
                     th("thesis_cholesky_on", "thesis_cholesky_off"),
                     th("thesis_gpu_cg_on", "thesis_gpu_cg_off")])
    return _table(header, rows)


def volume_cost_table(t) -> str | None:
    """What keeping the air costs: the default (volume: preserve) against free-radius."""
    rows = []
    for r in t["rows"]:
        v = r.get("volume_cost")
        if not v:
            continue
        mine, free = v["preserve"], v["free_radius"]
        ratio = lambda key: None if v.get(key) is None else f"{v[key]:.2f}x"   # noqa: E731
        rows.append([f"{r['bubbles']:,}", _rate(mine["moving"]), _rate(free["moving"]), ratio("moving_ratio"),
                     _rate(mine.get("settled")), _rate(free.get("settled")), ratio("settled_ratio")])
    if not rows:
        return None
    return _table(["bubbles", "moving: preserve", "moving: free-radius", "step time ratio",
                   "settled: preserve", "settled: free-radius", "step time ratio"], rows)


VOLUME_COST_CAPTION = ("What keeping the air costs: the same foam under the default and under "
                       "`volume: free-radius` (the thesis's rule: grown, not spread, no volume "
                       "solve), both grown again and stepped side by side, one step of each in "
                       "turn, so that the machine's changes of speed fall on both; steps/s (step "
                       "p10–p90); the ratio is the default's mean step over free-radius's (issue "
                       "17 asks for at most 1.3x at 10,000):")


def timing_notes(t) -> list[str]:
    c = t.get("compile") or {}
    return [f"The foams: {t['foam']}. Moving: the first {t['moving_steps']} steps after "
            f"growing the foam (mean step; in brackets the 10th–90th percentile of a step). "
            f"Settling: on from there until settled ({t['settled_when']}), at most "
            f"{t['settle_limit']}; the steps and seconds count from the grown foam. Settled: "
            f"{t['settled_steps']} more steps, gravity still on. The thesis method: "
            "foamsim's re-implementation of the thesis's method (dense 3n x 3n matrices, "
            "all-pairs overlap contacts, LAPACK Cholesky, no Python loops) from the same grown "
            "foam, the same number of steps, timed the same way; it has neither walls nor a "
            "volume solve, which foamsim's default step does, so the speed-up is foamsim's "
            "whole default step against the thesis's method. Drawing: 1280x720, cube map, "
            "smoke, walls per frame, 4x multisampling. Memory: peak resident set above the "
            "interpreter's before the row, per bubble. The thesis's figures were measured on "
            f"{t['thesis_hardware']}.",
            "",
            f"numba kernels: a fresh interpreter's import and first two steps (one on the "
            "large foams' parallel CG) took "
            f"{_fmt(c.get('first_run_s'))} s with an empty numba cache (the first run on a "
            f"machine, every kernel compiled) and {_fmt(c.get('cached_s'))} s with the cache "
            "that left" + (f" (issue 15's target for the first: under {_fmt(c['target_s'])} s, "
                           f"{'met' if c.get('met') else 'not met'} on this machine)."
                           if "target_s" in c else ".")
            + (f" This run's own kernels took {_fmt(c['warm_s'])} s to compile or load before "
               "its first row." if "warm_s" in c else "")]


def accuracy_tables(a) -> str:
    parts = []
    for name, sc in a["scenes"].items():
        order = sc["backward_euler_order"]
        local = ", ".join(f"{_fmt(o['order'], 2)}" for o in sc.get("local_orders", []))
        order_text = (f"{_fmt(order)} (fitted over dt = {', '.join(_fmt(h) for h in sc['order_from_dts'])})"
                      if order is not None else "not fitted: the points are not asymptotic")
        cheap = []
        for target, best in sc.get("cheapest", {}).items():
            cheap.append(f"below {target} radii: " + ("none of these" if best is None else
                         f"{best['config']} at dt = {_fmt(best['dt'])}, {_fmt(best['seconds'])} s"))
        parts.append(f"**{name}** ({sc['bubbles']} bubbles, T = {sc['T']} s; bubbles moved "
                     f"{_fmt(sc['moved_radii']['median'], 2)} radii (median), "
                     f"{_fmt(sc['moved_radii']['max'], 2)} at most; reference: {sc['reference']}). "
                     f"Backward Euler's order: {order_text}; from each dt to the next: {local}. "
                     f"Cheapest {'; '.join(cheap)}.\n")
        parts.append(_table(["configuration", "dt", "steps", "outcome", "error (radii)", "run time s",
                             "spread s", "CG iterations"],
                            [[r["config"], r["dt"], r.get("steps"), r["outcome"], r.get("error"),
                              r.get("seconds"), r.get("spread"), r.get("cg_iterations")]
                             for r in sc["runs"]]))
    return "\n\n".join(parts)


def library_table(rows) -> str:
    return _table(["scene", "bubbles", "frames", "size", "simulate s", "draw s", "encode s",
                   "total s", "spread s", "output fps"],
                  [[r["scene"], r["bubbles"], r["frames"], r["size"], r["simulate_s"], r["draw_s"],
                    r["encode_s"], r["total_s"], r["total_spread_s"], r["output_fps"]] for r in rows])


def farm_table(f) -> str:
    if "skipped" in f:
        return f"(skipped: {f['skipped']})"
    return _table(["render", "cluster start s", "render s", "spread s", "frames/s"],
                  [[r["how"], r["cluster_start_s"], r["seconds"], r["spread_s"], r["fps"]]
                   for r in f["rows"]])


def farm_caption(f) -> str:
    if "skipped" in f:
        return ""
    return (f"`foamsim render {f['scene']} --frames 0-{f['frames'] - 1} -o show.mp4` "
            f"({f['size']}), in one process and with `--workers N` (a local Dask cluster); "
            f"median of {f['repeats']}, the cluster's start apart. On one machine llvmpipe "
            "already draws on every core, so local workers cannot gain, and each frame's "
            "trip as a PNG (encode, send, decode) costs: the farm is for many machines.")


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
    if report.get("finished"):
        lines[2] = lines[2].rstrip(".") + f", finished {report['finished']}."
    if "timing" in report:
        lines += ["## Timing", "", timing_table(report["timing"]), "", *timing_notes(report["timing"]), ""]
        cost = volume_cost_table(report["timing"])
        if cost:
            lines += [VOLUME_COST_CAPTION, "", cost, ""]
    if "accuracy" in report:
        a = report["accuracy"]
        lines += ["## Error against run time", "",
                  f"Every run ends exactly at T; the error is the mean distance from the reference "
                  f"at T in mean radii; past {a['diverged_above']:g} radii a run has diverged. "
                  f"Run times: the median of {a['repeats']} runs.", "", accuracy_tables(a), ""]
    if "stability" in report:
        lines += ["## Stability", "", stability_tables(report["stability"]), ""]
    if "library" in report:
        lines += ["## The scenes end to end", "",
                  "`foamsim render scenes/X.yaml -o X.mp4` with each scene's own settings, "
                  "median of the renders, spread = max - min of the total"
                  + (" (--quick: its first frames, once)" if report["quick"] else "") + ".", "",
                  library_table(report["library"]["rows"]), ""]
    if "farm" in report:
        lines += ["## Rendering on a farm", "", farm_caption(report["farm"]), "",
                  farm_table(report["farm"]), ""]
    for title, path in figures:
        lines += [f"![{title}]({path})", ""]
    return "\n".join(lines)


def _flat(row: dict, prefix: str = "") -> dict:
    """A row's nested dicts as dotted keys (moving.steps_per_s), for CSV."""
    out = {}
    for k, v in row.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def _write_rows(path: str, rows: list[dict]) -> None:
    flat = [_flat(r) for r in rows]
    keys = list(dict.fromkeys(k for r in flat for k in r))
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, keys)
        w.writeheader()
        w.writerows(flat)


def write_csv(report, folder: str) -> None:
    os.makedirs(folder, exist_ok=True)
    if "timing" in report:
        _write_rows(os.path.join(folder, "timing.csv"), report["timing"]["rows"])
    if "library" in report:
        _write_rows(os.path.join(folder, "library.csv"), report["library"]["rows"])
    if report.get("farm", {}).get("rows"):
        _write_rows(os.path.join(folder, "farm.csv"), report["farm"]["rows"])
    if "accuracy" in report:
        _write_rows(os.path.join(folder, "accuracy.csv"),
                    [{"scene": name, **r} for name, sc in report["accuracy"]["scenes"].items()
                     for r in sc["runs"]])
    if "stability" in report:
        _write_rows(os.path.join(folder, "stability.csv"),
                    [{"sweep": name, "value": r["value"], "variant": v, "steps": c["steps"],
                      "verdict": c["verdict"], "why": c["why"]}
                     for name, rows in report["stability"]["details"].items()
                     for r in rows for v, c in r["cells"].items()])


def readme_block(report) -> str:
    """The README's performance block: what a user asks first, from this report."""
    lines = [README_BEGIN, ""]
    m = report["machine"]
    lines += [f"`foamsim bench` on {m['cpu']}, {m['cores']} cores, "
              f"{(m.get('gl') or {}).get('renderer', 'no GL')}; run {report['started']}"
              f"{' (quick)' if report['quick'] else ''}. The whole report: "
              "[docs/bench.md](docs/bench.md).", ""]
    if "library" in report:
        lines += ["How long `foamsim render scenes/X.yaml -o X.mp4` takes:", "",
                  library_table(report["library"]["rows"]), ""]
    if "farm" in report:
        lines += [farm_caption(report["farm"]), "", farm_table(report["farm"]), ""]
    if "timing" in report:
        t = report["timing"]
        lines += [f"The simulation of a freshly grown foam with the scene defaults (gravity on): "
                  f"the first {t['moving_steps']} steps (moving), settling, and the settled foam "
                  "still falling:", "",
                  _table(["bubbles", "moving: steps/s (step p10–p90)", "settling",
                          "settled: steps/s", "vs the thesis's method", "memory B/bubble"],
                         [[f"{r['bubbles']:,}", _rate(r["moving"]), _settle(r), _rate(r.get("settled")),
                           None if r.get("speedup_vs_thesis_method") is None
                           else f"{r['speedup_vs_thesis_method']:.2g}x",
                           None if r.get("memory_bytes_per_bubble") is None
                           else f"{r['memory_bytes_per_bubble']:,.0f}"]
                          for r in t["rows"] if r["bubbles"] >= 10]), ""]
        cost = volume_cost_table(t)
        if cost:
            lines += [VOLUME_COST_CAPTION, "", cost, ""]
    if "accuracy" in report:
        lines += ["The cheapest configuration for an error (mean bubble radii at T):", ""]
        for name, sc in report["accuracy"]["scenes"].items():
            cheap = [f"< {target}: " + ("none" if best is None else
                     f"{best['config']} dt = {_fmt(best['dt'])} ({_fmt(best['seconds'])} s)")
                     for target, best in sc["cheapest"].items()]
            lines.append(f"- {name} (T = {sc['T']} s): " + "; ".join(cheap))
        lines.append("")
    lines.append(README_END)
    return "\n".join(lines)


def write_readme_block(path: str, report) -> None:
    """Rewrite the marked block of ``path`` (README.md) from ``report``; the file must
    hold both markers."""
    from ..atomic import atomic_path
    from ..errors import FoamError
    with open(path) as fh:
        text = fh.read()
    begin, end = text.find(README_BEGIN), text.find(README_END)
    if begin < 0 or end < begin:
        raise FoamError(f"foamsim: {path} has no bench block ({README_BEGIN!r} ... {README_END!r})")
    text = text[:begin] + readme_block(report) + text[end + len(README_END):]
    with atomic_path(path) as tmp:
        with open(tmp, "w") as fh:
            fh.write(text)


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
            ax.set_xlabel("run time, s (median of repeats)")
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

        def curve(key, fmt, label, value=lambda st: st.get("steps_per_s")):
            pts = [(r["bubbles"], value(r[key])) for r in rows if r.get(key) and value(r[key])]
            if pts:
                ax.loglog(*zip(*pts), fmt, label=label)
        curve("moving", "o-", "foamsim, moving (first steps), steps/s")
        curve("settled", "o:", "foamsim, settled (gravity on), steps/s")
        curve("thesis_method", "s--", "thesis method (dense Cholesky), steps/s")
        curve("draw", "^-", "foamsim drawing 1280x720, frames/s")
        ref = [(r["bubbles"], r["thesis_gpu_cg_off"]) for r in rows if r.get("thesis_gpu_cg_off")]
        if ref:
            ax.loglog(*zip(*ref), "x:", label="thesis GPU CG, drawing off (2014 hardware)")
        ax.set_xlabel("bubbles")
        ax.set_ylabel("per second")
        ax.legend(fontsize=7)
        ax.grid(True, which="both", alpha=0.3)
        save(fig, "timing.png", "timing")
    return figures
