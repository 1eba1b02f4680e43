"""Read a scene file safely and check it against the schema.

YAML is composed into nodes (no object is ever constructed from a tag), and every
scalar is read by strict rules: ``yes``/``no``/``on``/``off`` stay strings, so a
boolean key must say ``true`` or ``false``. Anchors and aliases are refused (a scene
needs none, and that rules out alias bombs). Every error names file, line, column
and key: ``scene.yaml:12:5: simulation.dt: must be > 0 (got -0.01)``.
"""
from __future__ import annotations

import difflib
import math
import os
import re
from dataclasses import dataclass, field
from typing import Any

import yaml

from .. import limits
from ..errors import LimitError, SceneError
from ..timeline import frame_count
from .schema import REQUIRED, SCENE, Field

_INT = re.compile(r"[-+]?[0-9]+$")
_FLOAT = re.compile(r"[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?$")
_SPECIAL_FLOATS = {".inf": math.inf, "+.inf": math.inf, "-.inf": -math.inf, ".nan": math.nan}
_CORE_TAGS = {"tag:yaml.org,2002:" + t for t in ("str", "int", "float", "bool", "null", "seq", "map")}


@dataclass
class Scene:
    """A validated scene: ``data`` is the fully defaulted tree of schema.SCENE."""
    data: dict
    path: str = "<scene>"
    marks: dict = field(default_factory=dict)   # "render.width" -> (line, col)

    def error(self, key: str, message: str) -> SceneError:
        """A SceneError pointing at ``key``'s place in the file (or its nearest parent's)."""
        probe = key
        while probe and probe not in self.marks:
            probe = probe.rpartition(".")[0]
        line, col = self.marks.get(probe, (None, None))
        return SceneError(message, self.path, line, col, key)

    def __getitem__(self, key):
        return self.data[key]


def load_scene(path: str | os.PathLike, render_limits: bool = True) -> Scene:
    """Load and validate a scene file; raises SceneError (exit code 2) on any problem.

    ``render_limits``: also check the pixel and frame limits at the scene's own size and
    rate (a render that overrides them checks its own).
    """
    path = os.fspath(path)
    limit = limits.get("scene_bytes")
    try:
        size = os.stat(path).st_size
        if size > limit.value:
            raise LimitError(f"file is {size:,} bytes; {limit.hint()}", path, 1, 1)
        with open(path, "rb") as fh:
            raw = fh.read(limit.value + 1)
    except OSError as exc:
        raise SceneError(f"cannot read scene: {exc.strerror or exc}", path) from None
    return load_scene_text(raw, path, render_limits)


def load_scene_text(raw: bytes | str, path: str = "<scene>", render_limits: bool = True) -> Scene:
    """Validate scene text (bytes are decoded as UTF-8)."""
    limit = limits.get("scene_bytes")
    if len(raw) > limit.value:
        raise LimitError(f"scene is {len(raw):,} bytes; {limit.hint()}", path, 1, 1)
    if isinstance(raw, bytes):
        if b"\x00" in raw:
            raise SceneError("not a text file (it contains NUL bytes)", path, 1, 1)
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            line = raw[:exc.start].count(b"\n") + 1
            raise SceneError(f"not UTF-8 text (byte {exc.start})", path, line) from None
    else:
        text = raw
    try:
        documents = list(yaml.compose_all(text, Loader=yaml.SafeLoader))
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        what = exc.problem or exc.context or "invalid YAML"
        if "\\t" in what or "tab" in what.lower():
            what += " (tabs cannot indent YAML; use spaces)"
        raise SceneError(f"invalid YAML: {what}", path,
                         mark.line + 1 if mark else None, mark.column + 1 if mark else None) from None
    except yaml.YAMLError as exc:
        raise SceneError(f"invalid YAML: {exc}", path) from None
    except RecursionError:
        raise SceneError("invalid YAML: nested too deeply", path) from None
    documents = [d for d in documents if d is not None]
    if len(documents) > 1:
        m = documents[1].start_mark
        raise SceneError("a scene file holds one YAML document, this one has several",
                         path, m.line + 1, m.column + 1)
    if not documents:
        raise SceneError("the scene is empty: give at least one of bubbles, formations or foam",
                         path, 1, 1)
    checker = _Checker(path)
    data = checker.check(SCENE, documents[0], "")
    scene = Scene(data, path, checker.marks)
    _check_across(scene)
    if render_limits:
        ren = data["render"]
        check_frame_limits(scene, ren["width"], ren["height"], ren["fps"])
    return scene


class _Checker:
    def __init__(self, path: str):
        self.path = path
        self.marks: dict = {}
        self._seen: set = set()

    def fail(self, node, key: str, message: str):
        m = node.start_mark
        raise SceneError(message, self.path, m.line + 1, m.column + 1, key or None)

    def check(self, spec: Field, node, key: str) -> Any:
        if id(node) in self._seen:   # the composer hands an alias back as the same node
            self.fail(node, key, "anchors and aliases (&name, *name) are not allowed in scenes")
        self._seen.add(id(node))
        if node.tag not in _CORE_TAGS:
            tag = node.tag.replace("tag:yaml.org,2002:", "!!")
            self.fail(node, key, f"YAML tag {tag} is not allowed (scenes hold plain values only)")
        self.marks[key] = (node.start_mark.line + 1, node.start_mark.column + 1)
        value = _scalar(node) if isinstance(node, yaml.ScalarNode) else node
        if value is None and spec.kind != "object":
            if spec.default is REQUIRED:
                self.fail(node, key, "is required and cannot be null")
            if spec.kind == "list":
                return []
            if spec.nullable or spec.default is None:
                return None
            if spec.kind == "string" and key.endswith("environment"):
                return "none"
            self.fail(node, key, f"cannot be null (expected {_expected(spec)})")
        return getattr(self, "_" + spec.kind)(spec, node, value, key)

    # --- containers ---------------------------------------------------------------
    def _object(self, spec, node, value, key):
        if value is None:
            return {k: self._default(f, node, _join(key, k)) for k, f in spec.fields.items()}
        if not isinstance(node, yaml.MappingNode):
            self.fail(node, key, f"expected a mapping of keys, got {_kind(node)}")
        out, seen = {}, {}
        for knode, vnode in node.value:
            name = _scalar(knode) if isinstance(knode, yaml.ScalarNode) else None
            if not isinstance(name, str):
                self.fail(knode, key, "keys must be plain names")
            if name in seen:
                self.fail(knode, _join(key, name),
                          f"duplicate key (first given on line {seen[name]})")
            seen[name] = knode.start_mark.line + 1
            if name not in spec.fields:
                near = difflib.get_close_matches(name, spec.fields, n=1)
                hint = f"; did you mean '{near[0]}'?" if near else \
                    f"; known keys: {', '.join(spec.fields)}"
                self.fail(knode, _join(key, name), f"unknown key{hint}")
            out[name] = self.check(spec.fields[name], vnode, _join(key, name))
        return {name: out[name] if name in out else self._default(f, node, _join(key, name))
                for name, f in spec.fields.items()}

    def _default(self, spec, node, key):
        if spec.kind == "object":
            return {k: self._default(f, node, _join(key, k)) for k, f in spec.fields.items()}
        if spec.default is REQUIRED:
            self.fail(node, key, "is required")
        return list(spec.default) if isinstance(spec.default, list) else spec.default

    def _list(self, spec, node, value, key):
        if not isinstance(node, yaml.SequenceNode):
            self.fail(node, key, f"expected a list, got {_kind(node)}")
        return [self.check(spec.item, item, f"{key}[{i}]") for i, item in enumerate(node.value)]

    # --- scalars ------------------------------------------------------------------
    def _number(self, spec, node, value, key):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(node, key, f"expected a number, got {_show(node)}")
        value = float(value)
        if not math.isfinite(value):
            self.fail(node, key, f"must be a finite number (got {_show(node)})")
        self._bounds(spec, node, key, value)
        return value

    def _integer(self, spec, node, value, key):
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(node, key, f"expected a whole number, got {_show(node)}")
        self._bounds(spec, node, key, value)
        return value

    def _bounds(self, spec, node, key, value):
        if not _within(spec, value):
            self.fail(node, key, f"must be {_range_text(spec)} (got {_show(node)})")

    def _boolean(self, spec, node, value, key):
        if not isinstance(value, bool):
            extra = " (YAML 1.1 would read it as a boolean; write true or false)" \
                if str(value).lower() in ("yes", "no", "on", "off", "y", "n") else ""
            self.fail(node, key, f"expected true or false, got {_show(node)}{extra}")
        return value

    def _string(self, spec, node, value, key):
        if not isinstance(node, yaml.ScalarNode):
            self.fail(node, key, f"expected text, got {_kind(node)}")
        return node.value if node.style is None else str(value)

    def _enum(self, spec, node, value, key):
        if not isinstance(value, str) or value not in spec.choices:
            near = difflib.get_close_matches(str(value), spec.choices, n=1)
            hint = f"; did you mean '{near[0]}'?" if near else ""
            self.fail(node, key, f"must be one of {', '.join(spec.choices)} "
                                 f"(got {_show(node)}){hint}")
        return value

    def _numbers(self, node, key, count, spec=None):
        """``count`` numbers, each within the bounds of ``spec`` (if any)."""
        if not isinstance(node, yaml.SequenceNode) or len(node.value) != count:
            self.fail(node, key, f"expected a list of {count} numbers, like "
                                 f"[{', '.join(['0.0'] * count)}], got {_show(node)}")
        num = Field("number", "") if spec is None else _component(spec)
        return [self.check(num, item, f"{key}[{i}]") for i, item in enumerate(node.value)]

    def _vec3(self, spec, node, value, key):
        return self._numbers(node, key, 3, spec)

    def _range(self, spec, node, value, key):
        if isinstance(node, yaml.ScalarNode):
            lo = hi = self._number(_component(spec), node, value, key)
        else:
            lo, hi = self._numbers(node, key, 2, spec)
        if lo > hi:
            self.fail(node, key, f"the first value is the smaller one (got [{lo:g}, {hi:g}])")
        return [lo, hi]

    def _gravity(self, spec, node, value, key):
        if value is False:
            return False
        if isinstance(value, bool):
            self.fail(node, key, "give a vector like [0, -9.78, 0], or false to leave gravity out")
        return self._numbers(node, key, 3, spec)


def _check_across(scene: Scene) -> None:
    """Checks that involve more than one key, and the size limits."""
    d = scene.data
    cam = d["camera"]
    view = [t - p for t, p in zip(cam["target"], cam["position"])]
    dist = math.sqrt(sum(c * c for c in view))
    if dist < 1e-9:
        raise scene.error("camera.target", "the camera sits on its target; move position or target")
    up = cam["up"]
    cross = [view[1] * up[2] - view[2] * up[1], view[2] * up[0] - view[0] * up[2],
             view[0] * up[1] - view[1] * up[0]]
    if math.sqrt(sum(c * c for c in cross)) < 1e-9 * dist * max(1e-300, math.sqrt(sum(u * u for u in up))):
        raise scene.error("camera.up", "up must not be parallel to the view direction (or zero)")
    for i, f in enumerate(d["formations"]):
        fr = f["frame"]
        if fr["release"] is not None and fr["stiffness"] == 0:
            raise scene.error(f"formations[{i}].frame.release", "has no frame to release "
                                                              "(frame.stiffness is 0)")

    count = bubble_count(d)
    if count == 0:
        raise SceneError("the scene has no bubbles: give bubbles, formations or foam",
                         scene.path, 1, 1)
    lim = limits.get("bubbles")
    if count > lim.value:
        key = "foam" if d["foam"] else "bubbles"
        raise _limit(scene, key, f"the scene has {count:,} bubbles; {lim.hint()}")
    sim = d["simulation"]
    lim = limits.get("steps")
    if sim["steps"] > lim.value:
        raise _limit(scene, "simulation.steps", f"{sim['steps']:,} steps; {lim.hint()}")


def check_frame_limits(scene: Scene, width: int, height: int, fps: float) -> None:
    """Pixel and frame-count limits for a render of ``scene`` at this size and rate."""
    lim = limits.get("pixels")
    if width * height > lim.value:
        raise _limit(scene, "render.width", f"{width}x{height} is {width * height:,} pixels; "
                                            f"{lim.hint()}")
    sim = scene.data["simulation"]
    frames = frame_count(sim["steps"] * sim["dt"], fps)
    lim = limits.get("frames")
    if frames > lim.value:
        raise _limit(scene, "render.fps", f"the render would have {frames:,} frames; {lim.hint()}")


def _limit(scene: Scene, key: str, message: str) -> LimitError:
    err = scene.error(key, message)
    return LimitError(err.message, err.path, err.line, err.col, err.key)


def bubble_count(data: dict) -> int:
    """Bubbles a scene expands to: explicit ones, each formation's outer ones and centre, foams."""
    from ..sim.formations import formation_normals   # light import: numpy only
    return len(data["bubbles"]) + sum(len(formation_normals(f["kind"])) + 1 for f in data["formations"]) \
        + sum(f["count"] for f in data["foam"])


# --- scalar reading --------------------------------------------------------------------
def _scalar(node: yaml.ScalarNode):
    """A scalar by strict YAML 1.2-core rules; quoted scalars are always text."""
    text = node.value
    if node.style is not None:          # '...' or "..." or block scalars
        return text
    if node.tag == "tag:yaml.org,2002:str" and _explicit(node):
        return text
    if text in ("", "~", "null", "Null", "NULL"):
        return None
    if text in ("true", "True", "TRUE"):
        return True
    if text in ("false", "False", "FALSE"):
        return False
    if _INT.match(text):
        return int(text)
    if _FLOAT.match(text):
        return float(text)
    if text.lower() in _SPECIAL_FLOATS:
        return _SPECIAL_FLOATS[text.lower()]
    return text


def _explicit(node) -> bool:
    """Whether the str tag was written (!!str) rather than resolved."""
    resolved = yaml.SafeLoader.resolve(yaml.SafeLoader, yaml.ScalarNode, node.value, (True, False))
    return resolved != node.tag


def _component(spec: Field) -> Field:
    """A number field with the bounds of a vector's or range's components."""
    return Field("number", "", minimum=spec.minimum, exclusive_minimum=spec.exclusive_minimum,
                 maximum=spec.maximum, exclusive_maximum=spec.exclusive_maximum)


def _within(spec: Field, value) -> bool:
    return not ((spec.minimum is not None and value < spec.minimum)
                or (spec.exclusive_minimum is not None and value <= spec.exclusive_minimum)
                or (spec.maximum is not None and value > spec.maximum)
                or (spec.exclusive_maximum is not None and value >= spec.exclusive_maximum))


def _range_text(spec: Field) -> str:
    """The allowed values in words: '> 0', '>= 1e-05 and <= 10', ..."""
    parts = []
    if spec.minimum is not None:
        parts.append(f">= {spec.minimum:g}")
    elif spec.exclusive_minimum is not None:
        parts.append(f"> {spec.exclusive_minimum:g}")
    if spec.maximum is not None:
        parts.append(f"<= {spec.maximum:g}")
    elif spec.exclusive_maximum is not None:
        parts.append(f"< {spec.exclusive_maximum:g}")
    return " and ".join(parts)


def _join(key: str, name: str) -> str:
    return f"{key}.{name}" if key else name


def _kind(node) -> str:
    if isinstance(node, yaml.MappingNode):
        return "a mapping"
    if isinstance(node, yaml.SequenceNode):
        return "a list"
    return _show(node)


def _show(node) -> str:
    if isinstance(node, yaml.ScalarNode):
        text = node.value if len(node.value) <= 40 else node.value[:37] + "..."
        return repr(text) if node.style is not None or not _looks_numeric(text) else text
    return _kind(node)


def _looks_numeric(text: str) -> bool:
    return bool(_INT.match(text) or _FLOAT.match(text)) or text.lower() in _SPECIAL_FLOATS


def _expected(spec: Field) -> str:
    return {"number": "a number", "integer": "a whole number", "boolean": "true or false",
            "string": "text", "enum": "one of " + ", ".join(spec.choices),
            "vec3": "a list of 3 numbers", "range": "[min, max]",
            "gravity": "a vector or false", "list": "a list", "object": "a mapping"}[spec.kind]
