"""Structural check of a YAML document against a typed schema, before Drake loads it.

pydrake's ``yaml_load_typed`` rejects unknown keys and bad values but does not
say where ("The fields ['kpp'] were unknown to the schema"). This walks the
YAML node tree alongside the schema (Python dataclasses and pydrake's bound
structs, which list their ``__fields__``) and reports the first problem as
``file:line: key.path: what is wrong``.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from pathlib import Path

import numpy as np
import yaml

from usn_drake.errors import ScenarioError

_YAML_SPECIAL_FLOATS = {".nan": "nan", ".inf": "inf", "+.inf": "inf", "-.inf": "-inf"}


def _fields(schema) -> dict[str, object] | None:
    if dataclasses.is_dataclass(schema):
        hints = typing.get_type_hints(schema)
        return {f.name: hints.get(f.name, object) for f in dataclasses.fields(schema)}
    bound = getattr(schema, "__fields__", None)
    if isinstance(bound, tuple) and all(hasattr(f, "name") for f in bound):
        return {f.name: f.type for f in bound}
    return None


_SCALAR_WORDS = {float: "a number", int: "an integer", str: "a string", bool: "true or false"}


def _type_name(t) -> str:
    return getattr(t, "__name__", str(t))


class _Checker:
    def __init__(self, filename: str):
        self.filename = filename

    def fail(self, node: yaml.Node, path: str, message: str) -> typing.NoReturn:
        line = node.start_mark.line + 1 if node is not None else "?"
        where = path or "(top level)"
        raise ScenarioError(f"{self.filename}:{line}: {where}: {message}")

    def check(self, node: yaml.Node, schema, path: str) -> None:
        origin = typing.get_origin(schema)
        args = typing.get_args(schema)
        if origin is typing.Union:
            self._check_union(node, args, path)
            return
        if origin in (list, typing.List, tuple) or schema in (list,):
            if not isinstance(node, yaml.SequenceNode):
                self.fail(node, path, f"expected a list, got {self._describe(node)}")
            for i, item in enumerate(node.value):
                self.check(item, args[0] if args else object, f"{path}[{i}]")
            return
        if origin in (dict, typing.Mapping, typing.Dict) or origin is typing.get_origin(typing.Mapping[str, int]):
            if not isinstance(node, yaml.MappingNode):
                self.fail(node, path, f"expected a mapping, got {self._describe(node)}")
            self._no_repeated_keys(node, path)
            for key, value in node.value:
                self.check(value, args[1] if len(args) > 1 else object, f"{path}.{key.value}" if path else key.value)
            return
        if schema is np.ndarray:
            self._check_numbers(node, path)
            return
        if schema in (float, int, bool, str):
            self._check_scalar(node, schema, path)
            return
        fields = _fields(schema)
        if fields is None:
            return  # opaque type: Drake checks it when loading
        if isinstance(node, yaml.ScalarNode) and node.value in ("", "~", "null") and node.tag.endswith(":null"):
            return
        if not isinstance(node, yaml.MappingNode):
            self.fail(node, path, f"expected a mapping for {_type_name(schema)}, got {self._describe(node)}")
        self._no_repeated_keys(node, path)
        for key, value in node.value:
            name = key.value
            sub = f"{path}.{name}" if path else name
            if name not in fields:
                known = ", ".join(sorted(fields))
                self.fail(key, sub, f"unknown key {name!r} (known keys: {known})")
            self.check(value, fields[name], sub)

    def _no_repeated_keys(self, node: yaml.MappingNode, path: str) -> None:
        """YAML lets the last of two equal keys win silently; in a scenario that hides a typo."""
        first: dict[str, int] = {}
        for key, _ in node.value:
            name = str(key.value)
            if name in first:
                sub = f"{path}.{name}" if path else name
                self.fail(key, sub, f"given twice in one mapping (first on line {first[name]})")
            first[name] = key.start_mark.line + 1

    def _check_union(self, node: yaml.Node, options, path: str) -> None:
        if type(None) in options and isinstance(node, yaml.ScalarNode) and node.tag.endswith(":null"):
            return
        options = [o for o in options if o is not type(None)]
        tag = node.tag if node.tag.startswith("!") and not node.tag.startswith("!!") else None
        if tag:
            wanted = tag[1:]
            for option in options:
                if _type_name(option) == wanted:
                    self.check(node, option, path)
                    return
            names = ", ".join("!" + _type_name(o) for o in options)
            self.fail(node, path, f"unknown tag {tag} (expected one of {names})")
        # Untagged: Drake takes the first alternative; scalars may match any scalar type.
        scalar_options = [o for o in options if o in (float, int, bool, str)]
        if isinstance(node, yaml.ScalarNode) and scalar_options:
            self._check_scalar(node, scalar_options[0], path)
            return
        self.check(node, options[0], path)

    def _check_scalar(self, node: yaml.Node, schema, path: str) -> None:
        if not isinstance(node, yaml.ScalarNode):
            self.fail(node, path, f"expected {_SCALAR_WORDS[schema]}, got {self._describe(node)}")
        text = node.value
        if schema is str:
            return
        if schema is bool:
            if text.lower() not in ("true", "false", "yes", "no", "on", "off"):
                self.fail(node, path, f"expected true or false, got {text!r}")
            return
        try:   # YAML's own spellings of the special floats, which Python's float() does not read
            value = int(text) if schema is int else float(_YAML_SPECIAL_FLOATS.get(text.lower(), text))
        except ValueError:
            self.fail(node, path, f"expected {_SCALAR_WORDS[schema]}, got {text!r}")
        # An infinity spelled as one goes on to the key's own range check; NaN, 1e999 and the like stop here.
        if schema is float and not math.isfinite(value) and text.lower().lstrip("+-") not in (".inf", "inf"):
            self.fail(node, path, f"expected a finite number, got {text!r}")

    def _check_numbers(self, node: yaml.Node, path: str) -> None:
        if isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                self._check_numbers(item, f"{path}[{i}]")
        elif isinstance(node, yaml.MappingNode):
            return  # a tagged random vector; Drake checks it
        else:
            self._check_scalar(node, float, path)

    @staticmethod
    def _describe(node: yaml.Node) -> str:
        if isinstance(node, yaml.ScalarNode):
            return f"{node.value!r}"
        return "a list" if isinstance(node, yaml.SequenceNode) else "a mapping"


def _yaml_syntax_message(exc: "yaml.YAMLError", filename: str | Path) -> str:
    """``file:line:column: not valid YAML: what the parser met`` (PyYAML's own text names the
    file "<unicode string>", as it was read from text)."""
    mark = getattr(exc, "problem_mark", None)
    if mark is None:
        return f"{filename}: not valid YAML: {exc}"
    what = "; ".join(str(part) for part in (getattr(exc, "context", None), getattr(exc, "problem", None)) if part)
    began = getattr(exc, "context_mark", None)
    if began is not None and (began.line, began.column) != (mark.line, mark.column):
        what += f" (what it was parsing began at {began.line + 1}:{began.column + 1})"
    return f"{filename}:{mark.line + 1}:{mark.column + 1}: not valid YAML: {what}"


def check_yaml_against_schema(text: str, schema, filename: str | Path, child_name: str | None = None) -> None:
    """Raise ScenarioError naming file, line and key path for the first mismatch."""
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        raise ScenarioError(_yaml_syntax_message(exc, filename)) from None
    if root is None or (isinstance(root, yaml.MappingNode) and not root.value) or \
            (isinstance(root, yaml.ScalarNode) and root.tag.endswith(":null")):
        # Empty, only comments, {} or ---: Drake's loader would fail obscurely on it.
        raise ScenarioError(f"{filename}: holds no keys (an empty scenario or overlay is most likely the wrong file)")
    if child_name is not None:
        if not isinstance(root, yaml.MappingNode):
            raise ScenarioError(f"{filename}: expected a mapping at the top level")
        matches = [v for k, v in root.value if k.value == child_name]
        if not matches:
            raise ScenarioError(f"{filename}: no top-level key {child_name!r}")
        root = matches[0]
    _Checker(str(filename)).check(root, schema, "")
