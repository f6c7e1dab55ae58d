"""One way to say what a pydantic validation error is about (``key.path: message``), one
way to load a versioned JSON file into its pydantic model, and one way to read a YAML
file a user wrote (:func:`load_yaml`: bounded in size, nesting and alias expansion)."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import TypeVar

import yaml
from pydantic import BaseModel, ValidationError

M = TypeVar("M", bound=BaseModel)


def describe(exc: ValidationError) -> str:
    """The first error as ``a.b.0: message`` (``(top level)`` when it has no location)."""
    first = exc.errors()[0]
    where = ".".join(str(p) for p in first["loc"]) or "(top level)"
    return f"{where}: {first['msg']}"


def read_json_model(path: str | Path, model: type[M], error: type[ValueError], what: str) -> M:
    """Load a JSON file into ``model``; ``error`` names the file and, for a bad file, what is
    wrong (``what``: e.g. "contract table", for the messages)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise error(f"{path}: no such {what}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise error(f"{path}: not a JSON {what} ({exc})") from None
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise error(f"{path}: {describe(exc)}") from None


def size_limit(name: str, default: int) -> int:
    """A size limit, raised by the environment variable LOGICFLIGHT_<name>."""
    value = os.environ.get(f"LOGICFLIGHT_{name}")
    return int(value) if value and value.isdigit() else default


YAML_MAX_BYTES = size_limit("YAML_MAX_BYTES", 4_000_000)  # bytes of one YAML file
YAML_MAX_DEPTH = size_limit("YAML_MAX_DEPTH", 64)  # nested mappings and sequences
YAML_MAX_NODES = size_limit("YAML_MAX_NODES", 1_000_000)  # nodes once every alias is expanded


class YAMLInputError(ValueError):
    """A YAML input refused before its values are built: beyond a size limit (the message
    names the limit and how to raise it) or not UTF-8 text."""


def _shape(root: yaml.Node, limit: int) -> tuple[int, int, yaml.Node]:
    """(nesting depth, nodes with every alias expanded, the deepest node) of a composed
    document, without expanding it: each node's once, from its children's (shared nodes
    count at each use). Iterative; sizes stop counting past ``limit``."""
    shape: dict[int, tuple[int, int, yaml.Node]] = {}
    stack = [(root, False)]
    while stack:
        node, done = stack.pop()
        if id(node) in shape:
            continue
        children = [c for pair in node.value for c in pair] if isinstance(node, yaml.MappingNode) else \
            (node.value if isinstance(node, yaml.SequenceNode) else [])
        if not done:
            stack.append((node, True))
            stack.extend((c, False) for c in children if id(c) not in shape)
            continue
        below = [shape[id(c)] for c in children]
        deepest = max(below, key=lambda d: d[0], default=(0, 0, node))
        shape[id(node)] = (1 + deepest[0], min(limit + 1, 1 + sum(b[1] for b in below)), deepest[2])
    return shape[id(root)]


_BRACKETS = re.compile(r"[\[\]{}]")
_INDENT = re.compile(r"^[ \t\-?:]*", re.M)


def _guard_nesting(text: str, source: str) -> None:
    """Refuse, cheaply and before composing, a text nested deep enough to exhaust a
    recursive composer: flow brackets deeper than YAML_MAX_DEPTH (quoted brackets count too),
    or lines indented more than 8 × YAML_MAX_DEPTH columns."""
    depth = 0
    for m in _BRACKETS.finditer(text):
        depth += 1 if m.group() in "[{" else -1
        if depth > YAML_MAX_DEPTH:
            line = text.count("\n", 0, m.start()) + 1
            raise YAMLInputError(f"{source}: line {line}: nested deeper than {YAML_MAX_DEPTH} levels "
                                 "(raise LOGICFLIGHT_YAML_MAX_DEPTH if it really is this deep)")
    if max((m.end() - m.start() for m in _INDENT.finditer(text)), default=0) > 8 * YAML_MAX_DEPTH:
        raise YAMLInputError(f"{source}: indented more than {8 * YAML_MAX_DEPTH} columns "
                             "(raise LOGICFLIGHT_YAML_MAX_DEPTH if it really is this deep)")


def load_yaml(text: str, source: str) -> object:
    """Parse one YAML document a user wrote (a mission, a config), refusing what would
    exhaust the tool: more than YAML_MAX_BYTES, nesting deeper than YAML_MAX_DEPTH, more
    than YAML_MAX_NODES nodes with aliases expanded (an alias bomb). Raises
    :class:`YAMLInputError` naming the limit and its environment variable, or
    ``yaml.YAMLError`` for a text that is not YAML. Uses libyaml when PyYAML has it."""
    if len(text.encode("utf-8", "replace")) > YAML_MAX_BYTES:
        raise YAMLInputError(f"{source}: larger than {YAML_MAX_BYTES} bytes "
                             "(raise LOGICFLIGHT_YAML_MAX_BYTES if it really is this big)")
    _guard_nesting(text, source)
    loader = (yaml.CSafeLoader if yaml.__with_libyaml__ else yaml.SafeLoader)(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        depth, size, deepest = _shape(node, YAML_MAX_NODES)
        if depth > YAML_MAX_DEPTH:
            raise YAMLInputError(f"{source}: line {deepest.start_mark.line + 1}: nested deeper than {YAML_MAX_DEPTH} "
                                 "levels (raise LOGICFLIGHT_YAML_MAX_DEPTH if it really is this deep)")
        if size > YAML_MAX_NODES:
            raise YAMLInputError(f"{source}: more than {YAML_MAX_NODES} values once its aliases (*name) are "
                                 "expanded (raise LOGICFLIGHT_YAML_MAX_NODES if it really is this big)")
        return loader.construct_document(node)
    finally:
        loader.dispose()


def load_yaml_file(path: str | Path) -> object:
    """:func:`load_yaml` of a file, its size checked before it is read (OSError if it cannot
    be read, YAMLInputError if it is too large or not text)."""
    path = Path(path)
    if path.stat().st_size > YAML_MAX_BYTES:
        raise YAMLInputError(f"{path}: larger than {YAML_MAX_BYTES} bytes "
                             "(raise LOGICFLIGHT_YAML_MAX_BYTES if it really is this big)")
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise YAMLInputError(f"{path}: not a text file (UTF-8)") from None
    return load_yaml(text, str(path))
