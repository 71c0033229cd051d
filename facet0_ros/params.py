"""Parameter schemas: one place per node giving each parameter its type, default, unit, range and liveness.

A node lists its parameters as a :class:`ParamSchema`. :func:`check_node_args` validates the
``--params-file`` files and ``-p`` overrides of a command line before the node exists (rclpy would
silently ignore an unknown key), :func:`declare_parameters` declares each parameter with a
``ParameterDescriptor`` (range, unit in the description, ``read_only`` unless live), and
:class:`LiveConfig` keeps a node's frozen config dataclass in step with live changes made through
the standard ``set_parameters`` service.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Generic, Iterable, Mapping, Sequence, TypeVar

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
            return f"= {value!r} is not allowed, expected {self.allowed()}"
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

    def descriptor(self) -> Any:
        """The ``rcl_interfaces/ParameterDescriptor`` declaring this parameter."""
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

        unit = f" [{self.unit}]" if self.unit else ""
        choices = f" Choices: {list(self.choices)}." if self.choices is not None else ""
        descriptor = ParameterDescriptor(
            name=self.name,
            description=f"{self.description}{unit}{choices}",
            read_only=not self.live,
        )
        if self.range is not None and self.type in (float, tuple):
            descriptor.floating_point_range = [
                FloatingPointRange(from_value=float(self.range[0]), to_value=float(self.range[1]), step=0.0)
            ]
        elif self.range is not None:
            descriptor.integer_range = [
                IntegerRange(from_value=int(self.range[0]), to_value=int(self.range[1]), step=1)
            ]
        return descriptor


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


def overrides_to_parameters(values: Mapping[str, Any]) -> list[Any]:
    """``{name: value}`` -> a list of ``rclpy.parameter.Parameter`` for a node's ``parameter_overrides``."""
    from rclpy.parameter import Parameter

    return [Parameter(name, value=value) for name, value in values.items()]


def declare_parameters(node: Any, schema: ParamSchema) -> dict[str, Any]:
    """Declare every parameter of ``schema`` on ``node`` with its descriptor; the declared values."""
    declared = node.declare_parameters(
        "", [(spec.name, spec.default, spec.descriptor()) for spec in schema.params]
    )
    return {param.name: param.value for param in declared}


def config_from_values(config_type: type[ConfigT], values: Mapping[str, Any]) -> ConfigT:
    """Build ``config_type`` (a dataclass whose fields are parameter names) from ``values``."""
    names = [f.name for f in dataclasses.fields(config_type)]
    missing = [n for n in names if n not in values]
    if missing:
        raise ParameterError(f"{config_type.__name__}: no parameter value for fields {missing}")
    return config_type(**{n: _plain(values[n]) for n in names})


def _plain(value: Any) -> Any:
    """rclpy hands double arrays back as array.array; configs hold tuples."""
    return value if isinstance(value, (bool, int, float, str)) else tuple(float(v) for v in value)


class LiveConfig(Generic[ConfigT]):
    """A node's frozen config, rebuilt with ``dataclasses.replace`` on every accepted live change.

    rclpy already rejects read-only, wrong-type and out-of-range values through the descriptors;
    this adds the schema's choices and the config's own cross-field checks (``__post_init__``), and
    commits only after the whole request succeeded.

    Args:
        node: the rclpy node the schema was declared on.
        schema: its parameter schema.
        config_type: a frozen dataclass whose fields are a subset of the schema's names.
        on_change: called with the new config after each accepted change.
    """

    def __init__(
        self,
        node: Any,
        schema: ParamSchema,
        config_type: type[ConfigT],
        on_change: Callable[[ConfigT], None] | None = None,
    ) -> None:
        self._schema = schema
        self._fields = frozenset(f.name for f in dataclasses.fields(config_type))
        values = {name: node.get_parameter(name).value for name in schema.names()}
        self._config = config_from_values(config_type, values)
        self._pending: ConfigT | None = None
        self._on_change = on_change
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._on_post_set)

    @property
    def config(self) -> ConfigT:
        return self._config

    def _candidate(self, parameters: Iterable[Any]) -> ConfigT:
        changes = {}
        for param in parameters:
            if param.name in ROS_RESERVED_KEYS:
                continue
            spec = self._schema.spec(param.name)
            if not spec.live:
                raise ParameterError(f"node {self._schema.node_name!r}: parameter {param.name!r} is read-only")
            value = _plain(param.value)
            self._schema.check(param.name, value, source="set_parameters")
            if param.name in self._fields:
                changes[param.name] = value
        return dataclasses.replace(self._config, **changes)

    def _on_set(self, parameters: list[Any]) -> Any:
        from rcl_interfaces.msg import SetParametersResult

        try:
            self._pending = self._candidate(parameters)
        except (ParameterError, ValueError, KeyError) as error:
            self._pending = None
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _on_post_set(self, parameters: list[Any]) -> None:
        if self._pending is None:
            return
        self._config, self._pending = self._pending, None
        if self._on_change is not None:
            self._on_change(self._config)
