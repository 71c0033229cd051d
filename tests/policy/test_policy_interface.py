"""The light policy interface: it imports no ROS, MuJoCo or torch; its registry, chunk layout, config and
normalisation."""

from __future__ import annotations

import configparser
import json
import math
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest
from policy_doubles import FakeEntryPoint, ZeroPolicy

from facet0_policy.interface import (
    CHUNK_COLUMNS,
    ENTRY_POINT_GROUP,
    EXECUTABLE_COLUMNS,
    HORIZON,
    ROW_PERIOD_S,
    VIEWS,
    BackendConfig,
    BackendEntry,
    BackendRegistry,
    FieldStats,
    Normalizer,
    PolicyObservation,
    advance_chunk,
    check_chunk,
    check_layout,
    data_ticks,
    elapsed_rows,
)
from facet0_ros.policy_backend import SCRIPTED
from msg_schemas.contract import load_contract

REPO = Path(__file__).resolve().parents[2]


def test_importing_the_interface_loads_no_ros_mujoco_pinocchio_or_torch() -> None:
    """In a fresh interpreter: import it, list the installed backends (entry points are not loaded)."""
    code = ("import sys, facet0_policy, facet0_policy.interface as i; i.default_backends().names(); "
            "print(sorted(m for m in ('rclpy', 'mujoco', 'pinocchio', 'torch', 'facet0_ros') if m in sys.modules))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert result.stdout.strip() == "[]", result.stdout + result.stderr


def test_registry_discovers_injected_entry_points_and_loads_each_on_first_use() -> None:
    entry = BackendEntry(ZeroPolicy, description="zeros")
    flow, bare = FakeEntryPoint("flow", entry), FakeEntryPoint("bare", ZeroPolicy)
    registry = BackendRegistry(entry_points=[flow, bare])
    assert registry.names() == ("flow", "bare") and "flow" in registry and len(registry) == 2
    assert flow.loads == 0 and bare.loads == 0  # listing loads nothing
    assert registry.get("flow") is entry and registry.get("flow") is entry and flow.loads == 1
    assert registry.get("bare").factory is ZeroPolicy and not registry.get("bare").privileged  # a bare factory
    policy = registry.make("flow", BackendConfig(horizon=7))
    assert isinstance(policy, ZeroPolicy) and policy.config.horizon == 7


def test_registry_refuses_duplicates_and_suggests_the_closest_name() -> None:
    with pytest.raises(ValueError, match=r"'flow' is already registered \(flow = a:A\); refusing flow = b:B"):
        BackendRegistry(
            entry_points=[FakeEntryPoint("flow", ZeroPolicy, "a:A"), FakeEntryPoint("flow", ZeroPolicy, "b:B")]
        )
    registry = BackendRegistry(entry_points=[FakeEntryPoint("flow", ZeroPolicy)])
    with pytest.raises(ValueError, match="already registered"):
        registry.register("flow", BackendEntry(ZeroPolicy))
    with pytest.raises(KeyError, match=r"unknown policy backend 'flwo' \(known: flow\); did you mean 'flow'\?"):
        registry.get("flwo")
    with pytest.raises(KeyError, match="none are registered.*facet0.policy_backends"):
        BackendRegistry(entry_points=()).get("scripted")


def test_registry_refuses_an_entry_point_that_is_not_a_backend() -> None:
    registry = BackendRegistry(entry_points=[FakeEntryPoint("junk", 42), FakeEntryPoint("nopolicy", lambda config: 1)])
    with pytest.raises(TypeError, match="entry point junk = fake.module:junk is a int"):
        registry.get("junk")
    with pytest.raises(TypeError, match="'nopolicy' built a int, which lacks infer"):
        registry.make("nopolicy", BackendConfig())


def test_setup_cfg_declares_the_group_with_the_scripted_backend() -> None:
    parser = configparser.ConfigParser()
    parser.read(REPO / "setup.cfg")
    lines = [line.strip() for line in parser["options.entry_points"][ENTRY_POINT_GROUP].strip().splitlines()]
    assert "scripted = facet0_ros.policy_backend:SCRIPTED" in lines

    for line in lines:  # every declared target resolves to a backend
        name, value = (part.strip() for part in line.split("="))
        loaded = metadata.EntryPoint(name, value, ENTRY_POINT_GROUP).load()
        assert isinstance(loaded, BackendEntry) or callable(loaded), line
    assert metadata.EntryPoint("scripted", "facet0_ros.policy_backend:SCRIPTED", ENTRY_POINT_GROUP).load() is SCRIPTED


def test_chunk_layout_is_the_contracts() -> None:
    layout = load_contract().chunk_layout
    check_layout(layout.columns, layout.executable_columns, layout.horizon, layout.row_period_s)
    assert (len(CHUNK_COLUMNS), EXECUTABLE_COLUMNS, HORIZON) == (13, 7, 50) and ROW_PERIOD_S == pytest.approx(1 / 15)
    with pytest.raises(ValueError, match="chunk_layout.horizon = 40, the policy interface fixes it to 50"):
        check_layout(layout.columns, layout.executable_columns, 40, layout.row_period_s)
    with pytest.raises(ValueError, match="chunk_layout.row_period_s = 0.05 s"):
        check_layout(layout.columns, layout.executable_columns, layout.horizon, 0.05)


def test_advance_chunk_drops_elapsed_rows_and_repeats_the_last() -> None:
    chunk = np.arange(50.0)[:, None] * np.ones((1, 13))
    advanced = advance_chunk(chunk, 3)
    assert advanced.shape == (50, 13)
    assert np.array_equal(advanced[:47, 0], np.arange(3.0, 50.0)) and np.all(advanced[47:, 0] == 49.0)
    assert np.array_equal(advance_chunk(chunk, 0), chunk) and advance_chunk(chunk, 0) is not chunk
    with pytest.raises(ValueError, match="rows = 50"):
        advance_chunk(chunk, 50)
    period = 1.0 / 15.0
    assert elapsed_rows(10.0, 10.0 + 3 * period, period) == 3  # a row exactly due counts as elapsed
    assert elapsed_rows(10.0, 10.0 + 2.9 * period, period) == 2
    assert elapsed_rows(10.0, 9.9, period) == 0  # a chunk from the (skewed) future: nothing elapsed


def test_check_chunk_names_shape_and_non_finite_entries() -> None:
    with pytest.raises(ValueError, match=r"shape \(49, 13\), expected \(50, 13\)"):
        check_chunk(np.zeros((49, 13)), 50)
    bad = np.zeros((50, 13))
    bad[4, 9] = math.nan
    with pytest.raises(ValueError, match=r"row 4, column 9 \(fz\)"):
        check_chunk(bad, 50)


def test_backend_config_names_the_bad_field(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"BackendConfig.contact_force_n = -1.0 N, allowed \(0, 100\]"):
        BackendConfig(contact_force_n=-1.0)
    with pytest.raises(ValueError, match="BackendConfig.checkpoint = '/nonexistent/ckpt': no such file or directory"):
        BackendConfig(checkpoint="/nonexistent/ckpt")
    with pytest.raises(ValueError, match=r"BackendConfig.device = 'tpu', allowed \['cpu', 'cuda'\] or 'cuda:N'"):
        BackendConfig(device="tpu")
    assert BackendConfig(checkpoint=str(tmp_path), device="cuda:1").device == "cuda:1"


def _observation(history: np.ndarray, mask: np.ndarray, coarse: np.ndarray | None = None) -> PolicyObservation:
    return PolicyObservation(
        time_s=1.0, images={v: np.zeros((2, 2, 3), np.uint8) for v in VIEWS}, image_age_s={v: 0.0 for v in VIEWS},
        image_mask=np.ones(3, bool), instruction="press the RAM", subgoal=None, subgoal_index=-1,
        task_rotation=np.eye(3), kinematic_state=np.arange(7.0), state_valid=True,
        wrench_ticks_s=data_ticks(1.0, len(mask)), wrench_history=history, wrench_mask=mask, coarse_chunk=coarse)


def test_observation_refuses_inconsistent_shapes() -> None:
    with pytest.raises(ValueError, match=r"wrench_history \(10, 3\), wrench_mask \(10,\)"):
        _observation(np.zeros((10, 3)), np.ones(10, bool))


def test_normalizer_round_trips_and_keeps_masked_ticks_missing() -> None:
    rng = np.random.default_rng(0)
    normalizer = Normalizer({
        "kinematic_state": FieldStats.from_samples(rng.normal(2.0, 3.0, (500, 7))),
        "wrench_history": FieldStats.from_samples(rng.normal(-5.0, 10.0, (100, 10, 6))),
        "chunk": FieldStats.from_samples(np.ones((20, 50, 13))),  # constant: std floored, not zero
    })
    values = rng.normal(size=(4, 7))
    assert np.allclose(
        normalizer.denormalize("kinematic_state", normalizer.normalize("kinematic_state", values)), values
    )
    mask = np.array([False, True, True])
    observation = _observation(np.array([[0.0] * 6, [1.0] * 6, [-5.0] * 6]), mask, coarse=np.ones((50, 13)))
    normalized = normalizer.observation(observation)
    stats = normalizer.stats["wrench_history"]
    assert np.all(normalized.wrench_history[0] == 0.0)  # missing stays 0 (the mask decides), never a fake force
    assert np.allclose(normalized.wrench_history[1], (1.0 - stats.mean) / stats.std)
    assert np.allclose(normalized.coarse_chunk, 0.0) and observation.kinematic_state[1] == 1.0  # input untouched
    restored = Normalizer.from_dict(json.loads(json.dumps(normalizer.to_dict())))  # saved beside a checkpoint
    assert np.allclose(restored.normalize("chunk", np.ones(13)), normalizer.normalize("chunk", np.ones(13)))
    assert np.array_equal(Normalizer().normalize("chunk", np.ones(13)), np.ones(13))  # no stats: unchanged


def test_normalizer_refuses_unknown_fields_and_bad_stats() -> None:
    with pytest.raises(ValueError, match="unknown field 'images'"):
        Normalizer({"images": FieldStats(np.zeros(3), np.ones(3))})
    with pytest.raises(ValueError, match="Normalizer.kinematic_state: stats of width 6, expected 7"):
        Normalizer({"kinematic_state": FieldStats(np.zeros(6), np.ones(6))})
    with pytest.raises(ValueError, match="expected finite, std > 0"):
        FieldStats(np.zeros(6), np.zeros(6))
