"""A machine's first run compiles the kernels on every core, not one by one.

numba compiles a kernel on its first call, in the calling process and one after another:
~35 s on a 2-core machine, on one core. With ``cache=True`` a kernel compiled by any
process is in the cache for all, so the first FoamSolver on a machine (an empty cache
folder) starts helper processes that compile their share of the kernels while this one
compiles its own, waits for them, and then loads theirs from the cache. The kernels and
their argument types come from kernel_types.py (tools/kernel_types.py makes it from a
real run; tests/test_precompile.py checks it against one).
The results do not change: the same kernels are compiled for the same types, only where.

A kernel that calls another (not inlined) is compiled with it, in one group, so that no
two processes compile the same code, and first runs started together on one cache folder
take turns (a lock file beside the marker): the later ones find the marker and compile
nothing. Anything that goes wrong here leaves the work to numba's own first calls, as
before: slower, never different.
"""
from __future__ import annotations

import contextlib
import functools
import importlib
import inspect
import os
import pkgutil
import subprocess
import sys
import time

MAX_PROCESSES = 3          # beyond three, decide_faces and its callees (a third of it all) set the time
HELPER_START_S = 2.5       # a helper's import of numpy, numba and foamcli, before it compiles
WAIT_S = 900               # a helper (or another first run) not finished by then is left to numba's first calls
LOCK_POLL_S = 0.2          # how often a first run waiting on another looks again
HELPER = ("import sys; from foamcli.sim.precompile import compile_part; "
          "sys.exit(0 if compile_part(int(sys.argv[1]), int(sys.argv[2])) else 1)")


def marker_path() -> str | None:
    """The file that says this cache folder holds every kernel (None without a cache)."""
    import numba
    folder = numba.config.CACHE_DIR
    if not folder:
        return None
    return os.path.join(folder, f"foamsim-compiled-{_digest()[:16]}")


@functools.lru_cache(maxsize=None)
def _digest() -> str:
    from .. import sources_digest         # read once: the sources do not change in a run
    return sources_digest()


_GIVEN_UP: set[str] = set()   # markers this process tried to earn and could not


def ensure() -> None:
    """Every kernel of kernel_types.py in numba's cache folder: the first time for a
    folder, this process compiles its part and helpers theirs, on the cores it may use
    (later calls of a kernel load it from the cache); after that, nothing to do. Where
    that failed (a stale kernel_types, a helper that timed out), the process leaves the
    rest to numba's first calls: a second try per model built would start helpers again
    for every solver of a test run or a farm worker."""
    parts = processes()
    marker = marker_path()
    if parts < 2 or marker is None or marker in _GIVEN_UP or os.path.exists(marker):
        return                                    # one core: numba's first calls do the same
    with _first_run_lock(marker) as held:
        if held and os.path.exists(marker):      # another first run compiled them meanwhile
            return
        if not _compile_all(parts, marker):
            _GIVEN_UP.add(marker)


@contextlib.contextmanager
def _first_run_lock(marker: str):
    """One first run at a time for a cache folder (a farm's local workers, ``make -j``):
    the others wait here for its marker instead of compiling the same kernels beside it.
    Yields whether the lock is held (not where the folder is read-only, or the wait ran
    past WAIT_S: then this process compiles without it). The kernel frees a lock whose
    holder dies, so an interrupted first run leaves the next one to compile."""
    try:
        import fcntl
        os.makedirs(os.path.dirname(marker), exist_ok=True)
        fh = open(marker + ".lock", "a")
    except (ImportError, OSError):
        yield False
        return
    with fh:
        deadline = time.monotonic() + WAIT_S
        while True:
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
                held = True
                break
            except BlockingIOError:               # another first run holds it
                if time.monotonic() > deadline:
                    held = False
                    break
                time.sleep(LOCK_POLL_S)
            except OSError:                       # a file system without locks
                held = False
                break
        yield held                                # closing the file frees the lock


def _compile_all(parts: int, marker: str) -> bool:
    """This process's part of the kernels and ``parts - 1`` helpers' theirs; the marker
    written once every part has compiled. Returns whether every part did."""
    helpers = [subprocess.Popen([sys.executable, "-c", HELPER, str(k), str(parts)],
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
               for k in range(1, parts)]
    try:
        ok = compile_part(0, parts)
        for helper in helpers:
            ok = helper.wait(timeout=WAIT_S) == 0 and ok
    except subprocess.TimeoutExpired:
        ok = False
    finally:
        for helper in helpers:                    # an interrupt, a timeout: no helper left behind
            if helper.poll() is None:
                helper.kill()
                helper.wait()
    if ok:
        try:
            os.makedirs(os.path.dirname(marker), exist_ok=True)
            with open(marker, "w") as fh:
                fh.write("every kernel of foamcli.sim.kernel_types is in this cache\n")
        except OSError:                           # a cache folder we may not write to
            pass
    return ok


def processes() -> int:
    """How many processes compile: FOAMSIM_PRECOMPILE (``off``: none but numba's own
    first calls; a number), else the cores this process may use, at most MAX_PROCESSES."""
    setting = os.environ.get("FOAMSIM_PRECOMPILE", "")
    if setting == "off":
        return 0
    if setting.isdigit():
        return int(setting)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return min(cores or 1, MAX_PROCESSES)


def partition(parts: int) -> list[list[str]]:
    """kernel_types' groups dealt to ``parts`` processes, the slowest group first to the
    least loaded; part 0 (the process that waits) starts ahead by a helper's start-up."""
    from .kernel_types import KERNELS
    groups: dict[int, list] = {}
    for group, seconds, name, _ in KERNELS:
        groups.setdefault(group, [0.0, []])
        groups[group][0] += seconds
        groups[group][1].append(name)
    load = [0.0] + [HELPER_START_S] * (parts - 1)
    out: list[list[str]] = [[] for _ in range(parts)]
    for seconds, names in sorted(groups.values(), key=lambda g: (-g[0], g[1])):
        k = min(range(parts), key=load.__getitem__)
        load[k] += seconds
        out[k] += names
    return out


def compile_part(part: int, parts: int) -> bool:
    """Compile this part's kernels; False where one could not be (a stale kernel_types)."""
    from numba.core import sigutils
    from numba.core.errors import NumbaError
    from .kernel_types import KERNELS
    args = {name: text for _, _, name, text in KERNELS}
    found = dispatchers()
    ok = True
    for name in partition(parts)[part]:
        try:
            found[name].compile(sigutils.normalize_signature(args[name])[0])
        except (KeyError, NumbaError, TypeError):
            ok = False
    return ok


def dispatchers() -> dict:
    """{"module.name": dispatcher} for the kernels of foamcli.sim and foamcli.walls that
    are compiled on their own (inlined helpers have no code of their own)."""
    from numba.core.registry import CPUDispatcher
    out = {}
    for sub in ("foamcli.sim", "foamcli.walls"):
        for info in pkgutil.iter_modules(importlib.import_module(sub).__path__):
            module = importlib.import_module(f"{sub}.{info.name}")
            for name, obj in vars(module).items():
                if (isinstance(obj, CPUDispatcher) and obj.__module__ == module.__name__
                        and obj.targetoptions.get("inline") != "always"):
                    out[f"{module.__name__}.{name}"] = obj
    return out


def type_text(t) -> str:
    """A numba argument type as numba parses it back: C arrays and scalars only."""
    from numba.core import types
    if isinstance(t, types.Array):
        if t.layout != "C" or not t.mutable or not t.aligned:
            raise ValueError(f"a kernel takes {t}: kernel_types holds C arrays only")
        return f"{t.dtype}[{', '.join([':'] * (t.ndim - 1) + ['::1'])}]"
    return "boolean" if str(t) == "bool" else str(t)


def signature_text(args) -> str:
    """A kernel's argument types as kernel_types.py holds them (numba's syntax)."""
    return "(" + ", ".join(type_text(a) for a in args) + ",)"


def callees(kernel, known: dict) -> set[str]:
    """The kernels of ``known`` that ``kernel`` calls, through its inlined helpers: the
    global names its code reads (and module attributes of them)."""
    from numba.core.registry import CPUDispatcher
    by_id = {id(d): name for name, d in known.items()}
    out, todo, seen = set(), [kernel.py_func], set()
    while todo:
        func = todo.pop()
        if func in seen:
            continue
        seen.add(func)
        names = func.__code__.co_names
        for name in names:
            obj = func.__globals__.get(name)
            targets = [obj] if isinstance(obj, CPUDispatcher) else \
                [getattr(obj, n, None) for n in names] if inspect.ismodule(obj) else []
            for target in targets:
                if not isinstance(target, CPUDispatcher):
                    continue
                if id(target) in by_id:
                    out.add(by_id[id(target)])
                elif target.targetoptions.get("inline") == "always":
                    todo.append(target.py_func)
    return out


def groups_of(used: dict, calls: dict) -> dict[str, int]:
    """Kernels joined when one calls another: {name: group number}."""
    parent = {name: name for name in used}

    def root(n):
        while parent[n] != n:
            n = parent[n]
        return n
    for name in used:
        for other in calls[name]:
            if other in parent:
                parent[root(other)] = root(name)
    roots = sorted({root(n) for n in used})
    return {name: roots.index(root(name)) for name in used}
