"""Parameter schemas: start-up validation of params files, descriptors, and live changes through set_parameters."""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path

import pytest
import rclpy
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter

from facet0_ros.nodes import arm_driver_node as arm_driver
from facet0_ros.plumbing.ros_params import LiveConfig, declare_parameters
from msg_schemas.params import (
    ParameterError,
    ParamSchema,
    ParamSpec,
    check_node_args,
    config_from_values,
    load_params_file,
)

SCHEMA = ParamSchema(
    "loop_node",
    (
        ParamSpec("rate_hz", float, 200.0, "Hz", range=(1.0, 1000.0), description="loop rate", live=True),
        ParamSpec("timeout_s", float, 0.05, "s", range=(0.001, 1.0), description="input timeout", live=True),
        ParamSpec("mode", str, "hold", choices=("hold", "track"), description="behaviour", live=True),
        ParamSpec("history", int, 10, "samples", range=(1, 100), description="history length"),
    ),
)


@dataclass(frozen=True)
class LoopConfig:
    rate_hz: float
    timeout_s: float
    mode: str
    history: int

    def __post_init__(self) -> None:
        if self.timeout_s * self.rate_hz < 1.0:
            raise ValueError(
                f"LoopConfig.timeout_s = {self.timeout_s} s is shorter than one period at {self.rate_hz} Hz"
            )


def write_params(tmp_path: Path, body: str, node: str = "loop_node") -> Path:
    path = tmp_path / "params.yaml"
    path.write_text(f"{node}:\n  ros__parameters:\n" + "".join(f"    {line}\n" for line in body.splitlines()))
    return path


def test_valid_file_merges_over_defaults(tmp_path: Path) -> None:
    path = write_params(tmp_path, "rate_hz: 500.0\nmode: track")
    values = check_node_args(["--ros-args", "--params-file", str(path)], SCHEMA)
    assert values == {"rate_hz": 500.0, "timeout_s": 0.05, "mode": "track", "history": 10}
    assert config_from_values(LoopConfig, values).rate_hz == 500.0


@pytest.mark.parametrize(
    "line, fragments",
    [
        ("rate_hz_typo: 500.0", ["'loop_node'", "unknown parameter 'rate_hz_typo'", "500.0", "rate_hz"]),
        ("rate_hz: fast", ["'loop_node'", "'rate_hz'", "'fast'", "double in [1.0, 1000.0] Hz"]),
        ("rate_hz: 5000.0", ["'loop_node'", "'rate_hz'", "5000.0", "out of range", "[1.0, 1000.0] Hz"]),
        ("rate_hz: 500", ["'rate_hz'", "type int", "decimal point"]),
        ("history: 1000", ["'history'", "1000", "[1, 100] samples"]),
        ("mode: drift", ["'mode'", "'drift'", "['hold', 'track']"]),
    ],
)
def test_bad_file_fails_naming_node_key_value_and_range(tmp_path: Path, line: str, fragments: list[str]) -> None:
    path = write_params(tmp_path, line)
    with pytest.raises(ParameterError) as error:
        check_node_args(["--ros-args", "--params-file", str(path)], SCHEMA)
    for fragment in fragments:
        assert fragment in str(error.value)
    assert str(path) in str(error.value)


def test_file_without_a_section_for_the_node_fails(tmp_path: Path) -> None:
    path = write_params(tmp_path, "rate_hz: 500.0", node="other_node")
    with pytest.raises(ParameterError, match="no section for node 'loop_node'.*other_node"):
        load_params_file(path, "loop_node")


def test_wildcard_section_and_nested_keys(tmp_path: Path) -> None:
    path = tmp_path / "p.yaml"
    path.write_text("/**:\n  ros__parameters:\n    use_sim_time: true\n"
                    "loop_node:\n  ros__parameters:\n    filter:\n      cutoff_hz: 30.0\n")
    assert load_params_file(path, "loop_node") == {"use_sim_time": True, "filter.cutoff_hz": 30.0}


def test_command_line_override_is_checked() -> None:
    assert check_node_args(["--ros-args", "-p", "history:=20"], SCHEMA)["history"] == 20
    with pytest.raises(ParameterError, match="'history' = 0 is out of range"):
        check_node_args(["--ros-args", "-p", "history:=0"], SCHEMA)


def test_schema_rejects_a_default_outside_its_own_range() -> None:
    with pytest.raises(ValueError, match="'gain'.*out of range"):
        ParamSpec("gain", float, 5.0, "N/m", range=(0.0, 1.0))


def test_descriptors_carry_range_unit_and_read_only(ros) -> None:
    node = ros.add(rclpy.create_node("loop_node", context=ros.context))
    declare_parameters(node, SCHEMA)
    rate = node.describe_parameter("rate_hz")
    assert (rate.floating_point_range[0].from_value, rate.floating_point_range[0].to_value) == (1.0, 1000.0)
    assert "[Hz]" in rate.description and not rate.read_only
    history = node.describe_parameter("history")
    assert history.read_only and history.integer_range[0].to_value == 100


def make_live_node(ros, overrides: dict | None = None):
    node = ros.add(rclpy.create_node(
        "loop_node", context=ros.context,
        parameter_overrides=[Parameter(k, value=v) for k, v in (overrides or {}).items()],
    ))
    declare_parameters(node, SCHEMA)
    seen: list[LoopConfig] = []
    return node, LiveConfig(node, SCHEMA, LoopConfig, on_change=seen.append), seen


def test_overrides_reach_the_config(ros) -> None:
    _, live, _ = make_live_node(ros, {"rate_hz": 400.0, "history": 20})
    assert live.config == LoopConfig(rate_hz=400.0, timeout_s=0.05, mode="hold", history=20)


def test_live_change_in_range_is_applied_out_of_range_rejected(ros) -> None:
    node, live, seen = make_live_node(ros)
    assert node.set_parameters([Parameter("rate_hz", value=500.0)])[0].successful
    assert live.config.rate_hz == 500.0 and seen[-1].rate_hz == 500.0
    result = node.set_parameters([Parameter("rate_hz", value=2000.0)])[0]
    assert not result.successful and live.config.rate_hz == 500.0
    result = node.set_parameters([Parameter("mode", value="drift")])[0]
    assert not result.successful and "['hold', 'track']" in result.reason and live.config.mode == "hold"


def test_read_only_parameter_rejected(ros) -> None:
    node, live, seen = make_live_node(ros)
    result = node.set_parameters([Parameter("history", value=20)])[0]
    assert not result.successful and "read-only" in result.reason
    assert live.config.history == 10 and not seen


def test_cross_field_check_of_the_config_rejects_atomically(ros) -> None:
    node, live, _ = make_live_node(ros)
    # 0.002 s is shorter than one 200 Hz period: the config's own __post_init__ refuses it.
    result = node.set_parameters_atomically([Parameter("timeout_s", value=0.002)])
    assert not result.successful and "shorter than one period" in result.reason
    assert live.config.timeout_s == 0.05 and node.get_parameter("timeout_s").value == 0.05
    accepted = node.set_parameters_atomically(
        [Parameter("timeout_s", value=0.002), Parameter("rate_hz", value=1000.0)]
    )
    assert accepted.successful and (live.config.timeout_s, live.config.rate_hz) == (0.002, 1000.0)


def test_live_change_through_the_set_parameters_service(ros) -> None:
    node, live, _ = make_live_node(ros)
    client = ros.probe.create_client(SetParameters, "/loop_node/set_parameters")
    assert ros.spin_until(client.service_is_ready)

    def call(name: str, value: float):
        request = SetParameters.Request(parameters=[ParameterMsg(
            name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value))])
        future = client.call_async(request)
        assert ros.spin_until(future.done)
        return future.result().results[0]

    assert call("rate_hz", 250.0).successful and live.config.rate_hz == 250.0
    rejected = call("rate_hz", 0.5)
    assert not rejected.successful and live.config.rate_hz == 250.0


ARRAY_SCHEMA = ParamSchema(
    "tool_node",
    (ParamSpec("tool_com", tuple, (0.0, 0.0, 0.05), "m", range=(-0.5, 0.5), length=3,
               description="tool centre of mass in the sensor frame", live=True),),
)


@dataclass(frozen=True)
class ToolConfig:
    tool_com: tuple[float, float, float]


def test_array_parameter_checks_length_and_elements() -> None:
    assert ARRAY_SCHEMA.validate({"tool_com": [0.0, 0.01, 0.1]})["tool_com"] == [0.0, 0.01, 0.1]
    with pytest.raises(ParameterError, match="not a list of 3 doubles"):
        ARRAY_SCHEMA.validate({"tool_com": [0.0, 0.1]})
    with pytest.raises(ParameterError, match="element 0.9 out of range"):
        ARRAY_SCHEMA.validate({"tool_com": [0.0, 0.0, 0.9]})


def test_array_parameter_live_change_reaches_the_config(ros) -> None:
    node = ros.add(rclpy.create_node("tool_node", context=ros.context))
    declare_parameters(node, ARRAY_SCHEMA)
    live = LiveConfig(node, ARRAY_SCHEMA, ToolConfig)
    assert live.config.tool_com == (0.0, 0.0, 0.05)
    assert node.set_parameters([Parameter("tool_com", value=[0.0, 0.0, 0.12])])[0].successful
    assert live.config.tool_com == (0.0, 0.0, 0.12)
    assert not node.set_parameters([Parameter("tool_com", value=[0.0, 0.0, 2.0])])[0].successful
    assert live.config.tool_com == (0.0, 0.0, 0.12)


@pytest.mark.parametrize("node", ["arm_driver", "ft_driver", "camera_driver"])
def test_driver_params_files_validate_against_their_schema(node: str) -> None:
    schema = importlib.import_module(f"facet0_ros.nodes.{node}_node").SCHEMA
    path = Path(__file__).resolve().parents[2] / "params" / f"{node}.yaml"
    values = check_node_args(["--ros-args", "--params-file", str(path)], schema)
    assert set(values) == set(schema.names())


def test_driver_main_refuses_a_bad_params_file(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path = write_params(tmp_path, "command_timeout_s: 5.0", node="arm_driver")
    assert arm_driver.main(["arm_driver", "--ros-args", "--params-file", str(path)]) == 2
    message = capsys.readouterr().err
    assert "'arm_driver'" in message and "'command_timeout_s' = 5.0 is out of range" in message
    assert "[0.002, 1.0] s" in message
