"""One declaration per parameter: the shipped files are generated from it, and all three modes run the same configs."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from facet0_ros.cell_loop import CellLoop
from facet0_ros.config.cell import CellParams
from facet0_ros.config.cli import generate, rendered_files
from facet0_ros.launch.launcher import load_cell_description
from facet0_ros.lockstep import LockstepCell, LockstepConfig
from facet0_sim.cell import CHASSIS_PLATE_HALF_SIZE, Cell
from msg_schemas.params import (
    ParameterError,
    check_config,
    check_node_args,
    config_from_values,
    param,
    schema_of,
)
from msg_schemas.share import params_dir

RUN_OPTIONS = {"cell_sim": ("task", "mode", "base_seed"), "task_supervisor": ("task", "trial_timeout_s"),
               "coarse_policy": ("task", "backend"), "refinement_expert": ("task", "backend")}
KEEP_OUT_HEIGHT = 0.03  # m above the chassis top that free-space targets over the chassis stay above


def test_every_shipped_params_file_equals_what_its_declarations_generate() -> None:
    for node, text in rendered_files().items():
        assert (params_dir() / f"{node}.yaml").read_text(encoding="utf-8") == text, node


def test_the_check_fails_on_a_hand_edited_file(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    for node, text in rendered_files().items():
        (tmp_path / f"{node}.yaml").write_text(text, encoding="utf-8")
    assert generate(tmp_path, check=True) == 0
    path = tmp_path / "ft_driver.yaml"
    path.write_text(path.read_text().replace("tare_samples: 20", "tare_samples: 50"), encoding="utf-8")
    assert generate(tmp_path, check=True) == 1
    assert "ft_driver.yaml" in capsys.readouterr().err


def test_every_config_field_is_a_declared_parameter() -> None:
    for node in CellParams.node_names():
        schema = CellParams.schema(node)
        config_type = type(getattr(CellParams.load(), node))
        assert schema.names() == tuple(f.name for f in dataclasses.fields(config_type)), node
        for spec in schema.params:
            assert spec.description, f"{node}.{spec.name} has no description"


def test_a_declaration_checks_its_range_on_construction() -> None:
    @dataclasses.dataclass(frozen=True)
    class Probe:
        rate_hz: float = param(10.0, "a rate", unit="Hz", range=(1.0, 20.0))

        def __post_init__(self) -> None:
            check_config(self)

    assert schema_of("probe", Probe).spec("rate_hz").allowed() == "double in [1.0, 20.0] Hz"
    with pytest.raises(ValueError, match=r"Probe.rate_hz = 30.0 is out of range, expected double in \[1.0, 20.0\] Hz"):
        Probe(rate_hz=30.0)


def test_a_bad_value_in_a_params_folder_fails_naming_file_node_and_range(tmp_path: Path) -> None:
    for node, text in rendered_files().items():
        (tmp_path / f"{node}.yaml").write_text(text, encoding="utf-8")
    path = tmp_path / "hybrid_controller.yaml"
    path.write_text(path.read_text().replace("force_kp: 0.5", "force_kp: 50.0"), encoding="utf-8")
    with pytest.raises(ParameterError) as error:
        CellParams.load(tmp_path)
    assert all(s in str(error.value) for s in (str(path), "'hybrid_controller'", "'force_kp'", "[0.0, 10.0]"))


def _realtime_configs() -> dict[str, object]:
    """Each node's config as its process builds it from ``params/cell.yaml``'s command line."""
    configs = {}
    for spec in load_cell_description(params_dir() / "cell.yaml").nodes:
        if spec.name not in CellParams.node_names():
            continue
        schema = CellParams.schema(spec.name)
        values = check_node_args(["--ros-args", "--params-file", str(spec.params_file)], schema)
        configs[spec.name] = config_from_values(type(getattr(CellParams.load(), spec.name)), values)
    return configs


def _without_run_options(node: str, config: object) -> object:
    defaults = type(config)()
    return dataclasses.replace(config, **{k: getattr(defaults, k) for k in RUN_OPTIONS.get(node, ())})


def test_realtime_lockstep_and_the_plain_loop_build_the_same_config_for_every_node() -> None:
    realtime = _realtime_configs()
    assert set(realtime) == set(CellParams.node_names())
    with LockstepCell(LockstepConfig(task="ram", cameras=True, policy_nodes=True)) as cell:
        lockstep = {name: node.live.config for name, node in cell.nodes.items()}
    loop = CellLoop("ram")
    try:
        plain = {node: getattr(loop.params, node) for node in CellParams.node_names()}
        # the plain loop's cores are the nodes' cores, built from those configs, nothing of their own
        assert loop.controller.config == plain["hybrid_controller"]
        assert loop.controller.controller.config == plain["hybrid_controller"].controller()
        assert loop.safety.safety.config == plain["safety_operator"].safety()
        assert loop.ft.config == plain["ft_driver"] and loop.arm.config == plain["arm_driver"]
        assert loop.coarse.parts.core.config == plain["coarse_policy"]
        assert loop.refinement.parts.core.config == plain["refinement_expert"]
        assert loop.supervisor.config == dataclasses.replace(plain["task_supervisor"],
                                                             trial_timeout_s=loop.config.max_trial_time)
    finally:
        loop.close()
    for node in CellParams.node_names():
        assert _without_run_options(node, lockstep[node]) == realtime[node] == plain[node], node


def test_the_declared_tool_and_boxes_are_this_cells() -> None:
    config = CellParams.load()
    cell = Cell()
    try:
        assert config.ft_driver.tool_mass == pytest.approx(cell.tool_mass(), abs=5e-3)
        np.testing.assert_allclose(config.ft_driver.tool_com, cell.tool_com(), atol=5e-5)
        chassis = np.asarray(cell.config.chassis_position)
        margin = cell.config.chassis_xy_range + CHASSIS_PLATE_HALF_SIZE[0] * math.sin(cell.config.chassis_yaw_range)
        half = np.asarray(CHASSIS_PLATE_HALF_SIZE[:2]) + margin
    finally:
        cell.close()
    safety = config.safety_operator
    assert safety.keep_out_enabled
    # the keep-out box covers every randomised chassis pose (to 0.1 mm) and tops out KEEP_OUT_HEIGHT above it
    np.testing.assert_allclose(safety.keep_out_min[:2], chassis[:2] - half, atol=1e-4)
    np.testing.assert_allclose(safety.keep_out_max[:2], chassis[:2] + half, atol=1e-4)
    assert safety.keep_out_max[2] == pytest.approx(chassis[2] + KEEP_OUT_HEIGHT, abs=1e-9)
    assert config.hybrid_controller.rate_hz * cell.config.control_period == pytest.approx(1.0)
    assert config.ft_driver.sample_rate_hz * cell.config.control_period == pytest.approx(1.0)
