"""The rclpy side of the parameter declarations: descriptors, declaring a schema on a node, live changes.

:mod:`msg_schemas.params` holds the declarations and the file handling without ROS; this module
turns a :class:`~msg_schemas.params.ParamSchema` into ``ParameterDescriptor`` declarations on a
node and keeps the node's frozen config in step with ``set_parameters``.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable, Generic, Iterable, Mapping, TypeVar

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.parameter import Parameter

from msg_schemas.params import (
    ROS_RESERVED_KEYS,
    ParameterError,
    ParamSchema,
    ParamSpec,
    config_from_values,
    plain_value,
)

ConfigT = TypeVar("ConfigT")


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ``rcl_interfaces/ParameterDescriptor`` declaring ``spec``: range, unit, choices, read-only."""
    unit = f" [{spec.unit}]" if spec.unit else ""
    choices = f" Choices: {list(spec.choices)}." if spec.choices is not None else ""
    result = ParameterDescriptor(name=spec.name, description=f"{spec.description}{unit}{choices}",
                                 read_only=not spec.live)
    if spec.range is not None and spec.type in (float, tuple):
        result.floating_point_range = [
            FloatingPointRange(from_value=float(spec.range[0]), to_value=float(spec.range[1]), step=0.0)
        ]
    elif spec.range is not None:
        result.integer_range = [IntegerRange(from_value=int(spec.range[0]), to_value=int(spec.range[1]), step=1)]
    return result


def overrides_to_parameters(values: Mapping[str, Any]) -> list[Parameter]:
    """``{name: value}`` -> a list of ``rclpy.parameter.Parameter`` for a node's ``parameter_overrides``."""
    return [Parameter(name, value=value) for name, value in values.items()]


def declare_parameters(node: Any, schema: ParamSchema) -> dict[str, Any]:
    """Declare every parameter of ``schema`` on ``node`` with its descriptor; the declared values."""
    declared = node.declare_parameters("", [(spec.name, spec.default, descriptor(spec)) for spec in schema.params])
    return {param.name: param.value for param in declared}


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

    def __init__(self, node: Any, schema: ParamSchema, config_type: type[ConfigT],
                 on_change: Callable[[ConfigT], None] | None = None) -> None:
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
            value = plain_value(param.value)
            self._schema.check(param.name, value, source="set_parameters")
            if param.name in self._fields:
                changes[param.name] = value
        return dataclasses.replace(self._config, **changes)

    def _on_set(self, parameters: list[Any]) -> SetParametersResult:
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
