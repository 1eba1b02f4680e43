"""Write foamcli/sim/kernel_types.py: the kernels a step compiles, their argument types,
their groups (a kernel with the kernels it calls) and what each took to compile here;
foamcli/sim/precompile.py deals the groups to the cores of a machine's first run. Run it
after a kernel's or a caller's types change (tests/test_precompile.py fails until then):
    python tools/kernel_types.py
It runs the bench's warm-up with numba's own first calls (FOAMSIM_PRECOMPILE=off), reads
the types each kernel was compiled for, then compiles a fresh copy of each to time it.
"""
import os
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
os.environ["FOAMSIM_PRECOMPILE"] = "off"
os.environ.setdefault("NUMBA_CACHE_DIR", tempfile.mkdtemp(prefix="foamsim-kernel-types-"))

from numba.core import sigutils  # noqa: E402

from foamcli.bench.timing import warm_kernels  # noqa: E402
from foamcli.sim.precompile import callees, dispatchers, groups_of, signature_text  # noqa: E402

HEADER = '''"""Every compiled kernel a step runs, with its argument types: (group, seconds to
compile here, kernel, types). Kernels that call one another share a group. Written by
tools/kernel_types.py; tests/test_precompile.py checks it against a run."""
'''


def main(path: str) -> None:
    warm_kernels()
    found = dispatchers()
    used = {name: d.signatures for name, d in found.items() if d.signatures}
    group = groups_of(used, {name: callees(found[name], found) for name in used})
    order = sorted(used, key=lambda n: (group[n], n))
    lines = []
    for name in order:
        (args,) = used[name]          # one set of types each (the test holds it)
        text = signature_text(args)
        fresh = found[name].__class__(found[name].py_func, targetoptions=found[name].targetoptions)
        t = time.perf_counter()
        fresh.compile(sigutils.normalize_signature(text)[0])
        lines.append(f'    ({group[name]}, {time.perf_counter() - t:.2f}, "{name}",\n     "{text}"),')
    with open(path, "w") as fh:
        fh.write(HEADER + "KERNELS = (\n" + "\n".join(lines) + "\n)\n")


if __name__ == "__main__":
    main(os.path.join(ROOT, "foamcli", "sim", "kernel_types.py"))
