"""Named policies: presets resolve (aliases, checkpoint overrides, typos, missing checkpoints), the passthrough
backend, and the Wilson interval the reports print."""
from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from policy_doubles import FakeEntryPoint

from facet0_policy import presets
from facet0_policy.interface import BackendConfig, BackendRegistry, MissingInput, PolicyObservation, data_ticks
from facet0_policy.passthrough import PASSTHROUGH, PassThroughBackend
from facet0_policy.presets import (
    DEFAULT_LEARNED,
    LEARNED_EXECUTION_HORIZON_S,
    POLICIES,
    checkpoints_dir,
    require_backends,
    resolve_checkpoint,
    resolve_policy,
)
from facet0_ros.commands.tooling import format_rate, policy_from_args, wilson_interval
from facet0_ros.config.cell import CellParams
from facet0_sim.tasks import TASKS

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def shipped(tmp_path, monkeypatch) -> Path:
    """A checkpoints folder holding the shipped names (empty folders), in place of the package's."""
    folder = tmp_path / "checkpoints"
    for name in ("align_coarse", "align_refine", "action_only_coarse", "wrench_input_coarse", "state_coarse"):
        (folder / name).mkdir(parents=True)
    monkeypatch.setattr(presets, "checkpoints_dir", lambda: folder)
    return folder


def test_every_preset_names_its_slots() -> None:
    assert set(POLICIES.names()) == {"scripted", "align", "align-coarse-only", "align-action-only",
                                     "align-wrench-input", "rl", "rl-awr", "rl-vision-critic", "state", "learned"}
    assert POLICIES.get("rl").guidance_scale == POLICIES.get("rl-vision-critic").guidance_scale > 0.0
    assert POLICIES.get("rl-awr").guidance_scale == 0.0  # AWR trains no guided branch
    scripted = POLICIES.get("scripted")
    assert (scripted.coarse_backend, scripted.coarse_checkpoint, scripted.refinement_backend,
            scripted.refinement_checkpoint) == ("scripted", "", "scripted", "")
    assert POLICIES.get("align-coarse-only").refinement_backend == "passthrough"
    assert POLICIES.get("align-action-only").coarse_checkpoint == "action_only_coarse"
    assert POLICIES.get("align-wrench-input").coarse_checkpoint == "wrench_input_coarse"


def test_the_state_student_is_marked_privileged_wherever_it_is_reported_and_never_learned(shipped) -> None:
    state = resolve_policy("state")
    assert (state.coarse_backend, state.refinement_backend) == ("flow-state", "passthrough")
    assert state.privileged and state.label == "state [privileged]"
    assert state.report_fields()["privileged"] and state.report_fields()["policy"] == "state [privileged]"
    assert not resolve_policy("learned").privileged and "[privileged]" not in resolve_policy("learned").label
    assert [n for n in POLICIES.names() if POLICIES.get(n).privileged] == ["state"]


def test_scripted_resolves_without_checkpoints() -> None:
    policy = resolve_policy("scripted")
    assert policy.label == "scripted" and policy.alias_of == ""
    assert (policy.coarse_checkpoint, policy.refinement_checkpoint) == ("", "")
    assert policy.report_fields() == {"policy": "scripted", "checkpoint": "", "refinement_checkpoint": "",
                                      "privileged": False}


def test_learned_is_an_alias_of_align_and_says_so(shipped) -> None:
    learned, align = resolve_policy("learned"), resolve_policy(DEFAULT_LEARNED)
    assert DEFAULT_LEARNED == "align"
    assert learned.name == "learned" and learned.alias_of == "align" and learned.label == "learned -> align"
    assert learned.report_fields()["policy"] == "learned -> align"
    same = ("coarse_backend", "coarse_checkpoint", "refinement_backend", "refinement_checkpoint")
    assert [getattr(learned, f) for f in same] == [getattr(align, f) for f in same]
    assert (align.coarse_backend, align.refinement_backend) == ("flow", "flow-refine")
    assert align.coarse_checkpoint == str(shipped / "align_coarse")
    assert align.refinement_checkpoint == str(shipped / "align_refine")


def test_checkpoint_overrides_replace_one_slot_each(shipped, tmp_path, monkeypatch) -> None:
    mine = tmp_path / "runs" / "mine"
    mine.mkdir(parents=True)
    monkeypatch.chdir(tmp_path)
    policy = resolve_policy("align", checkpoint="runs/mine")  # relative to the working directory
    assert policy.coarse_checkpoint == str(mine) and Path(policy.coarse_checkpoint).is_absolute()
    assert policy.refinement_checkpoint == str(shipped / "align_refine")  # the preset's own
    both = resolve_policy("align-coarse-only", checkpoint="action_only_coarse")  # a shipped name
    assert both.coarse_checkpoint == str(shipped / "action_only_coarse") and both.refinement_checkpoint == ""
    refined = resolve_policy("align", refinement_checkpoint=str(mine))
    assert refined.refinement_checkpoint == str(mine) and refined.coarse_checkpoint == str(shipped / "align_coarse")


def test_a_checkpoint_for_a_backend_without_weights_is_refused(tmp_path) -> None:
    with pytest.raises(ValueError, match=r"policy 'scripted': the coarse slot's backend 'scripted' takes no "
                                         r"checkpoint"):
        resolve_policy("scripted", checkpoint=str(tmp_path))
    with pytest.raises(ValueError, match="refinement slot's backend 'passthrough' takes no checkpoint"):
        resolve_policy("align-coarse-only", checkpoint=str(tmp_path), refinement_checkpoint=str(tmp_path))


def test_an_unknown_name_lists_the_names_and_suggests_the_closest() -> None:
    with pytest.raises(KeyError, match=r"unknown policy 'algin' \(known: .*align-coarse-only.*scripted.*\); "
                                       r"did you mean 'align'\?"):
        resolve_policy("algin")


def test_a_missing_shipped_checkpoint_says_where_it_looked_and_how_to_build_it(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(presets, "checkpoints_dir", lambda: tmp_path / "checkpoints")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(FileNotFoundError) as caught:
        resolve_policy("align")
    message = str(caught.value)
    assert "policy 'align', coarse slot: checkpoint 'align_coarse' not found" in message
    assert str(tmp_path / "checkpoints" / "align_coarse") in message  # where it looked
    assert str(tmp_path / "align_coarse") in message  # and as a path
    assert "make train" in message and "--checkpoint" in message
    (tmp_path / "checkpoints" / "align_coarse").mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match=r"refinement slot: checkpoint 'align_refine'.*shipped: "
                                                r"align_coarse.*--refinement-checkpoint"):
        resolve_policy("align")
    assert resolve_checkpoint("") == ""


def test_the_cell_params_take_both_slots_from_the_policy(shipped) -> None:
    shipped_params = CellParams.load()
    params = shipped_params.with_policy(resolve_policy("align-coarse-only"))
    assert (params.coarse_policy.backend, params.coarse_policy.checkpoint) == ("flow", str(shipped / "align_coarse"))
    assert (params.refinement_expert.backend, params.refinement_expert.checkpoint) == ("passthrough", "")
    assert params.refinement_expert.rate_hz == shipped_params.refinement_expert.rate_hz  # nothing else changes
    assert params.safety_operator == shipped_params.safety_operator
    # a learned policy runs each coarse chunk for its execution horizon; the scripted expert re-plans every decision
    assert params.coarse_policy.execution_horizon_s == LEARNED_EXECUTION_HORIZON_S > 0.0
    assert shipped_params.with_policy(resolve_policy("scripted")).coarse_policy.execution_horizon_s == 0.0


def test_a_guidance_scale_reaches_the_coarse_node_and_the_label_and_is_checked(shipped) -> None:
    args = argparse.Namespace(policy="align", checkpoint=None, refinement_checkpoint=None, guidance_scale=1.5)
    policy = policy_from_args(args, registered=("flow", "flow-refine"))
    assert policy.guidance_scale == 1.5 and policy.label == "align (s = 1.5)"
    params = CellParams.load().with_policy(policy)
    assert params.coarse_policy.guidance_scale == 1.5 and params.coarse_policy.backend_config().guidance_scale == 1.5
    assert CellParams.load().with_policy(resolve_policy("align")).coarse_policy.guidance_scale == 0.0
    with pytest.raises(ValueError, match="--guidance-scale 11.0: allowed"):
        policy_from_args(argparse.Namespace(**{**vars(args), "guidance_scale": 11.0}), registered=("flow",))


def test_the_checkpoints_folder_is_package_data_of_facet0_policy() -> None:
    assert checkpoints_dir() == REPO / "facet0_policy" / "checkpoints"


def test_require_backends_names_the_slot_and_the_missing_backend(shipped) -> None:
    registry = BackendRegistry(entry_points=[FakeEntryPoint("scripted", PASSTHROUGH),
                                             FakeEntryPoint("flow", PASSTHROUGH)])
    require_backends(resolve_policy("scripted"), registry)
    with pytest.raises(KeyError, match=r"policy 'learned -> align': the refinement slot's backend 'flow-refine' "
                                       r"is not registered \(registered: flow, scripted\)"):
        require_backends(resolve_policy("learned"), registry)


def test_importing_the_presets_loads_no_torch_ros_or_mujoco() -> None:
    probe = "import json, sys, facet0_policy.presets, facet0_policy.passthrough; print(json.dumps(sorted(sys.modules)))"
    loaded = json.loads(subprocess.run([sys.executable, "-c", probe], cwd=REPO, check=True, capture_output=True,
                                       text=True).stdout)
    assert [m for m in loaded if m.split(".")[0] in ("torch", "rclpy", "mujoco", "pinocchio")] == []


# ----- the passthrough backend ------------------------------------------------------------------------------
def _observation(coarse: np.ndarray | None) -> PolicyObservation:
    return PolicyObservation(
        time_s=1.0, images={}, image_age_s={}, image_mask=np.zeros(3, bool), instruction="",
        subgoal=TASKS.get("ram").subgoals[2], subgoal_index=2, task_rotation=np.eye(3),
        kinematic_state=np.zeros(7), state_valid=True, wrench_ticks_s=data_ticks(1.0, 10),
        wrench_history=np.zeros((10, 6)), wrench_mask=np.ones(10, bool), coarse_chunk=coarse)


def test_passthrough_returns_the_coarse_chunk_and_holds_without_one() -> None:
    coarse = np.arange(50 * 13, dtype=float).reshape(50, 13)
    backend = PassThroughBackend(BackendConfig())
    out = backend.infer(_observation(coarse))
    assert np.array_equal(out, coarse)
    out[0, 0] = -1.0  # a copy: the caller may not change the observation's chunk through it
    assert coarse[0, 0] == 0.0
    with pytest.raises(MissingInput, match="coarse chunk"):
        backend.infer(_observation(None))
    backend.reset()


def test_passthrough_joins_the_registry_through_its_entry_point_and_has_no_weights(tmp_path) -> None:
    registry = BackendRegistry(entry_points=[FakeEntryPoint("passthrough", PASSTHROUGH,
                                                            "facet0_policy.passthrough:PASSTHROUGH")])
    policy = registry.make("passthrough", BackendConfig())
    assert isinstance(policy, PassThroughBackend) and not registry.get("passthrough").privileged
    with pytest.raises(ValueError, match="no weights"):
        registry.make("passthrough", BackendConfig(checkpoint=str(tmp_path)))


def test_setup_cfg_registers_passthrough() -> None:
    text = (REPO / "setup.cfg").read_text(encoding="utf-8")
    assert "passthrough = facet0_policy.passthrough:PASSTHROUGH" in text


# ----- the Wilson interval -----------------------------------------------------------------------------------
@pytest.mark.parametrize("successes, n, expected", [
    (8, 10, (0.4902, 0.9433)),
    (0, 10, (0.0, 0.2775)),
    (10, 10, (0.7225, 1.0)),
    (42, 50, (0.7149, 0.9166)),
    (1, 1, (0.2065, 1.0)),
])
def test_wilson_interval_matches_known_values(successes, n, expected) -> None:
    assert wilson_interval(successes, n) == pytest.approx(expected, abs=1e-4)


def test_wilson_interval_narrows_with_trials_and_refuses_bad_counts() -> None:
    few, many = wilson_interval(8, 10), wilson_interval(80, 100)
    assert many[1] - many[0] < few[1] - few[0] and many[0] < 0.8 < many[1]
    assert wilson_interval(8, 10, z=2.576)[0] < few[0]  # 99 % is wider
    for bad in ((11, 10), (-1, 10), (0, 0)):
        with pytest.raises(ValueError, match="wilson_interval"):
            wilson_interval(*bad)
    assert format_rate(42, 50) == "84% [71-92]"
    assert format_rate(8, 10) == "80% [49-94]"


def test_resolved_policies_are_frozen() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        resolve_policy("scripted").coarse_backend = "flow"


def test_the_refined_presets_run_at_the_guidance_scale_their_update_trained_for() -> None:
    from facet0_policy.refine.update import UpdateConfig  # noqa: PLC0415 (the refinement configs: this test only)
    from msg_schemas.share import params_dir  # noqa: PLC0415 (as above)

    assert UpdateConfig.load(params_dir() / "refine" / "update.yaml").guidance_scale == presets.RL_GUIDANCE_SCALE
