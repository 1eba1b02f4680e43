"""The layout's rules (docs/architecture.md): what may import what, checked on the
source (every import, also those inside functions), and small modules."""
import ast
import glob
import os

import pytest

from conftest import ROOT

PACKAGE = os.path.join(ROOT, "foamcli")
# module prefix -> foamcli modules it may import (besides its own package)
ALLOWED = {
    "foamcli.walls": {"foamcli.parallel"},
    "foamcli.sim": {"foamcli.walls", "foamcli.parallel", "foamcli.errors", "foamcli.atomic",
                    "foamcli.sources_digest"},
    "foamcli.scene": {"foamcli.errors", "foamcli.limits", "foamcli.timeline", "foamcli.sim.formations"},
    "foamcli.render": {"foamcli.errors", "foamcli.resources"},
    "foamcli.encode": {"foamcli.errors", "foamcli.atomic"},
    "foamcli.export": {"foamcli.__version__", "foamcli.pipeline", "foamcli.errors", "foamcli.atomic",
                       "foamcli.resources", "foamcli.scene", "foamcli.timeline", "foamcli.progress",
                       "foamcli.walls", "foamcli.render.camera", "foamcli.render.mesh"},
    "foamcli.timeline": set(),
    "foamcli.parallel": set(),
}
# third-party packages that only some layers may use
GL_AND_VIDEO = {"moderngl", "glcontext", "imageio", "imageio_ffmpeg"}
MAX_LINES = 450


def modules():
    for path in sorted(glob.glob(os.path.join(PACKAGE, "**", "*.py"), recursive=True)):
        rel = os.path.relpath(path, ROOT)[:-3].replace(os.sep, ".")
        yield (rel[:-len(".__init__")] if rel.endswith(".__init__") else rel), path


def imports_of(name, path):
    """Absolute names of everything the module imports."""
    package = name if path.endswith("__init__.py") else name.rpartition(".")[0]
    with open(path) as fh:
        tree = ast.parse(fh.read())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module
            for a in node.names:             # "from . import limits" names a module
                yield f"{mod}.{a.name}" if node.module is None else mod


MODULES = list(modules())


@pytest.mark.parametrize("name, path", MODULES, ids=[m for m, _ in MODULES])
def test_module_imports_follow_the_layers(name, path):
    rule = next((allowed for prefix, allowed in ALLOWED.items()
                 if name == prefix or name.startswith(prefix + ".")), None)
    own = ".".join(name.split(".")[:2])
    for imported in imports_of(name, path):
        top = imported.split(".")[0]
        if rule is not None and top in GL_AND_VIDEO:
            assert own in ("foamcli.render", "foamcli.encode"), f"{name} imports {imported}"
        if rule is None or not imported.startswith("foamcli") or imported.startswith(own):
            continue
        assert any(imported == a or imported.startswith(a + ".") for a in rule), \
            f"{name} imports {imported}, which docs/architecture.md does not allow"


def test_the_rules_can_fail():
    """The checker sees a forbidden import: render/draw.py, if it imported the solver."""
    bad = os.path.join(ROOT, "tests", "_bad_import_probe.py")
    try:
        with open(bad, "w") as fh:
            fh.write("def f():\n    from ..sim.solver import FoamSolver\n")
        names = list(imports_of("foamcli.render.draw", bad))
    finally:
        os.unlink(bad)
    assert names == ["foamcli.sim.solver"]
    assert not any(names[0].startswith(a) for a in ALLOWED["foamcli.render"])


@pytest.mark.parametrize("name, path", MODULES, ids=[m for m, _ in MODULES])
def test_modules_are_small_enough_to_read_in_one_sitting(name, path):
    with open(path) as fh:
        lines = sum(1 for _ in fh)
    assert lines <= MAX_LINES, f"{name}: {lines} lines"
