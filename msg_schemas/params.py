"""Parameter declarations: each parameter declared once, as a config dataclass field, and all else derived.

A node's config dataclass declares every parameter as a field made by :func:`param` (default,
unit, range or choices, description, liveness). From it :func:`schema_of` derives the
:class:`ParamSchema`, :func:`render_params_file` the shipped ``params/<node>.yaml`` (a test checks
the files equal it), and :func:`check_config` the range checks the config runs on construction.
:func:`check_node_args` validates the ``--params-file`` files and ``-p`` overrides of a command line
before the node exists (rclpy would silently ignore an unknown key); :func:`load_config` builds a
node's config from a params file the same way in every mode. No ROS here: declaring the schema on
an rclpy node is :mod:`facet0_ros.plumbing.ros_params`.
"""
from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence, TypeVar

import yaml

# Keys every rclpy node understands without a schema entry.
ROS_RESERVED_KEYS = frozenset({"use_sim_time", "start_type_description_service"})
_TYPES = (bool, int, float, str, tuple)
_TYPE_NAMES = {bool: "bool", int: "integer", float: "double", str: "string", tuple: "double array"}

ConfigT = TypeVar("ConfigT")


class ParameterError(ValueError):
    """A parameter value that the node's schema does not allow."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter of a node.

    Args:
        name: parameter name (also the config dataclass field it fills).
        type: one of bool, int, float, str, or tuple for a fixed-length double array.
        default: the value used when no file or override sets it.
        unit: physical unit ("s", "Hz", "N·m"), "" when unitless.
        range: (min, max) inclusive, for int and float parameters (each element of a tuple).
        choices: the allowed values, for str (or int) parameters.
        description: what the parameter does; the governing equation where there is one.
        live: True if it may change while the node runs; otherwise read-only after start-up.
        length: the number of elements of a tuple parameter.
    """

    name: str
    type: type
    default: Any
    unit: str = ""
    range: tuple[float, float] | None = None
    choices: tuple[Any, ...] | None = None
    description: str = ""
    live: bool = False
    length: int | None = None

    def __post_init__(self) -> None:
        if self.type not in _TYPES:
            raise ValueError(f"ParamSpec {self.name!r}: type {self.type!r} not one of {_TYPES}")
        if self.range is not None:
            if self.type not in (int, float, tuple):
                raise ValueError(f"ParamSpec {self.name!r}: range applies to int/float, not {self.type}")
            low, high = self.range
            if not low <= high:
                raise ValueError(f"ParamSpec {self.name!r}: range {self.range} has min > max")
        error = self.check(self.default)
        if error:
            raise ValueError(f"ParamSpec {self.name!r}: default {error}")

    def allowed(self) -> str:
        """The allowed values in words, for error messages."""
        kind = _TYPE_NAMES[self.type] + (f" of length {self.length}" if self.type is tuple else "")
        unit = f" {self.unit}" if self.unit else ""
        if self.range is not None:
            return f"{kind} in [{self.range[0]}, {self.range[1]}]{unit}"
        if self.choices is not None:
            return f"{kind} one of {list(self.choices)}"
        return kind

    def check(self, value: Any) -> str | None:
        """None if ``value`` is allowed, else a phrase saying what is wrong with it."""
        if self.type is tuple:
            return self._check_array(value)
        # bool is a subclass of int in Python, and ROS keeps double and integer apart.
        if type(value) is not self.type:
            hint = " (write it with a decimal point)" if self.type is float and type(value) is int else ""
            return f"= {value!r} has type {type(value).__name__}, expected {self.allowed()}{hint}"
        if self.type is float and not math.isfinite(value):
            return f"= {value!r} is not finite, expected {self.allowed()}"
        if self.range is not None and not self.range[0] <= value <= self.range[1]:
            return f"= {value!r} is out of range, expected {self.allowed()}"
        if self.choices is not None and value not in self.choices:
            close = difflib.get_close_matches(str(value), [str(c) for c in self.choices], n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            return f"= {value!r} is not allowed, expected {self.allowed()}{hint}"
        return None

    def _check_array(self, value: Any) -> str | None:
        if not isinstance(value, (list, tuple)) or len(value) != self.length:
            return f"= {value!r} is not a list of {self.length} doubles, expected {self.allowed()}"
        for element in value:
            if type(element) is not float or not math.isfinite(element):
                return f"= {value!r} has element {element!r} that is not a finite double, expected {self.allowed()}"
            if self.range is not None and not self.range[0] <= element <= self.range[1]:
                return f"= {value!r} has element {element!r} out of range, expected {self.allowed()}"
        return None


@dataclass(frozen=True)
class ParamSchema:
    """All parameters of one node, by name."""

    node_name: str
    params: tuple[ParamSpec, ...]

    def __post_init__(self) -> None:
        names = [p.name for p in self.params]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"ParamSchema {self.node_name!r}: duplicate parameters {duplicates}")

    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.params)

    def spec(self, name: str) -> ParamSpec:
        for spec in self.params:
            if spec.name == name:
                return spec
        raise KeyError(f"node {self.node_name!r} has no parameter {name!r}; known: {list(self.names())}")

    def defaults(self) -> dict[str, Any]:
        return {p.name: p.default for p in self.params}

    def check(self, name: str, value: Any, source: str = "") -> None:
        """Raise ParameterError naming the node, the key, the value and what is allowed."""
        where = f" (from {source})" if source else ""
        if name in ROS_RESERVED_KEYS:
            return
        if name not in self.names():
            raise ParameterError(
                f"node {self.node_name!r}: unknown parameter {name!r} = {value!r}{where}; "
                f"known parameters: {sorted(self.names())}"
            )
        error = self.spec(name).check(value)
        if error:
            raise ParameterError(f"node {self.node_name!r}: parameter {name!r} {error}{where}")

    def validate(self, values: Mapping[str, Any], source: str = "") -> dict[str, Any]:
        """The defaults updated with ``values``, every key and value checked."""
        for name, value in values.items():
            self.check(name, value, source)
        merged = self.defaults()
        merged.update({k: v for k, v in values.items() if k not in ROS_RESERVED_KEYS})
        return merged


def _flatten(mapping: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """ROS nests parameter namespaces in YAML: ``{a: {b: 1}}`` is parameter ``a.b``."""
    flat: dict[str, Any] = {}
    for key, value in mapping.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(_flatten(value, f"{name}."))
        else:
            flat[name] = value
    return flat


def load_params_file(path: Path | str, node_name: str) -> dict[str, Any]:
    """The ``ros__parameters`` a params file gives ``node_name`` (its own section and ``/**``).

    Raises:
        ParameterError: if the file is not a ROS 2 params file or has no section for the node.
    """
    path = Path(path)
    with open(path, encoding="utf-8") as stream:
        raw = yaml.safe_load(stream) or {}
    if not isinstance(raw, Mapping):
        raise ParameterError(f"params file {path}: expected `node_name: ros__parameters: ...`")
    values: dict[str, Any] = {}
    matched = False
    for section in ("/**", node_name, f"/{node_name}"):
        if section not in raw:
            continue
        body = raw[section]
        if not isinstance(body, Mapping) or "ros__parameters" not in body:
            raise ParameterError(f"params file {path}: section {section!r} has no 'ros__parameters' key")
        values.update(_flatten(body["ros__parameters"] or {}))
        matched = True
    if not matched:
        raise ParameterError(
            f"params file {path}: no section for node {node_name!r} (sections: {sorted(raw)})"
        )
    return values


def parse_ros_args(args: Sequence[str]) -> tuple[list[Path], dict[str, Any]]:
    """The ``--params-file`` paths and ``-p name:=value`` overrides of a ``--ros-args`` command line."""
    files: list[Path] = []
    overrides: dict[str, Any] = {}
    in_ros_args = False
    tokens = iter(args)
    for token in tokens:
        if token == "--ros-args":
            in_ros_args = True
        elif token == "--":
            in_ros_args = False
        elif in_ros_args and token == "--params-file":
            files.append(Path(next(tokens, "")))
        elif in_ros_args and token in ("-p", "--param"):
            name, _, text = next(tokens, "").partition(":=")
            overrides[name] = yaml.safe_load(text)
    return files, overrides


def check_node_args(args: Sequence[str], schema: ParamSchema) -> dict[str, Any]:
    """Validate every params file and ``-p`` override on a node's command line; the merged values.

    Raises:
        ParameterError: on an unknown key, a wrong type or an out-of-range value.
    """
    files, overrides = parse_ros_args(args)
    values = schema.defaults()
    for path in files:
        values.update(schema.validate(load_params_file(path, schema.node_name), source=str(path)))
    for name, value in overrides.items():
        schema.check(name, value, source="-p")
        values[name] = value
    return values


def config_from_values(config_type: type[ConfigT], values: Mapping[str, Any]) -> ConfigT:
    """Build ``config_type`` (a dataclass whose fields are parameter names) from ``values``."""
    names = [f.name for f in dataclasses.fields(config_type)]
    missing = [n for n in names if n not in values]
    if missing:
        raise ParameterError(f"{config_type.__name__}: no parameter value for fields {missing}")
    return config_type(**{n: plain_value(values[n]) for n in names})


def plain_value(value: Any) -> Any:
    """rclpy hands double arrays back as array.array; configs hold tuples."""
    return value if isinstance(value, (bool, int, float, str)) else tuple(float(v) for v in value)


# ----- declarations: one dataclass field per parameter ----------------------------------------------

_META_KEY = "facet0_param"


@dataclass(frozen=True)
class _ParamMeta:
    unit: str
    range: tuple[float, float] | None
    choices: tuple[Any, ...] | None
    description: str
    live: bool


def param(default: Any, description: str, *, unit: str = "", range: tuple[float, float] | None = None,
          choices: Sequence[Any] | None = None, live: bool = False) -> Any:
    """A config dataclass field that declares a node parameter of the same name.

    The type (bool, int, float, str, or a tuple of floats for a double array) is the default's.

    Args:
        default: the value used when no params file or override sets it; the shipped file's value.
        description: what the parameter does; the governing equation where there is one.
        unit: physical unit ("s", "Hz", "N·m"), "" when unitless.
        range: (min, max) inclusive, for numbers (each element of a tuple).
        choices: the allowed values, for strings.
        live: True if it may change while the node runs through ``set_parameters``.
    """
    meta = _ParamMeta(unit, range, tuple(choices) if choices is not None else None, description, live)
    return dataclasses.field(default=default, metadata={_META_KEY: meta})


def _spec(field: dataclasses.Field) -> ParamSpec | None:
    meta = field.metadata.get(_META_KEY)
    if meta is None:
        return None
    default = field.default
    kind = tuple if isinstance(default, tuple) else type(default)
    return ParamSpec(field.name, kind, default, meta.unit, meta.range, meta.choices, meta.description, meta.live,
                     len(default) if kind is tuple else None)


def schema_of(node_name: str, config_type: type) -> ParamSchema:
    """The node's :class:`ParamSchema`: one spec per :func:`param` field of ``config_type``, in order."""
    specs = tuple(spec for spec in map(_spec, dataclasses.fields(config_type)) if spec is not None)
    return ParamSchema(node_name, specs)


def check_config(config: Any) -> None:
    """Check every :func:`param` field of a config against its declaration (call from ``__post_init__``).

    Raises:
        ValueError: naming the config, the field, the value and what is allowed.
    """
    for field in dataclasses.fields(config):
        spec = _spec(field)
        error = spec.check(getattr(config, field.name)) if spec is not None else None
        if error:
            raise ValueError(f"{type(config).__name__}.{field.name} {error}")


def render_params_file(schema: ParamSchema, declared_in: str) -> str:
    """The ``params/<node>.yaml`` text for ``schema``'s defaults, each key commented with unit and meaning."""
    lines = [f"# {schema.node_name}: generated from the declarations in {declared_in}; do not edit by hand,",
             "# run `facet0 params generate` after changing a declaration (a test checks this file equals them).",
             f"{schema.node_name}:", "  ros__parameters:"]
    for spec in schema.params:
        value = list(spec.default) if spec.type is tuple else spec.default
        text = yaml.safe_dump({spec.name: value}, default_flow_style=True, width=1000).strip()[1:-1]
        unit = f"[{spec.unit}] " if spec.unit else ""
        live = " (live)" if spec.live else ""
        choices = (
            f" {{{', '.join(map(str, spec.choices))}}}" if spec.choices is not None and len(spec.choices) <= 8 else ""
        )
        lines.append(f"    {text}  # {unit}{spec.description}{choices}{live}")
    return "\n".join(lines) + "\n"


def load_config(config_type: type[ConfigT], schema: ParamSchema, path: Path | str) -> ConfigT:
    """``config_type`` from the defaults of ``schema`` updated with the node's section of the params file."""
    values = schema.validate(load_params_file(path, schema.node_name), source=str(path))
    return config_from_values(config_type, values)
