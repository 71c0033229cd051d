"""The privileged-state student: scene features seen from the tool, a model that reads them instead of the views,
and the ``flow-state`` backend that runs it from the privileged view."""
from __future__ import annotations

import math

import numpy as np
import pytest
from tiny_policy import IMAGE_SIZE, train_tiny

from facet0_policy.data.build import BuildOptions, build_dataset
from facet0_policy.data.config import SampleConfig
from facet0_policy.data.loader import SampleDataset
from facet0_policy.flow_backend import FlowBackend, FlowStateBackend
from facet0_policy.interface import BackendConfig, MissingInput, PolicyObservation, exp3
from facet0_policy.interface.scene import SCENE_WIDTH, scene_features
from facet0_ros.observation import observed_scene
from facet0_sim.expert import ExpertObservation

RNG = np.random.default_rng(0)


def _pose(spread: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    return RNG.uniform(-spread, spread, 3), exp3(RNG.uniform(-1.0, 1.0, 3))


def _view(tcp, part, held: bool = True) -> ExpertObservation:
    slot = _pose()
    return ExpertObservation(time=0.0, subgoal_index=1, tcp_pose=tcp, gripper_opening=0.0, part_pose=part,
                             part_held=held, part_goal_pose=slot, slot_frame=slot,
                             press_points=(_pose(), _pose()), latches_clicked=(True, False))


def _features(view: ExpertObservation) -> np.ndarray:
    return scene_features(view.tcp_pose[0][None], view.tcp_pose[1][None], view.part_pose[0][None],
                          view.part_pose[1][None], np.array([view.part_held]), view.slot_frame[0][None],
                          view.slot_frame[1][None], np.array([[p for p, _ in view.press_points]]),
                          np.array([view.latches_clicked], float))[0]


def test_the_scene_is_seen_from_the_tool_so_moving_the_whole_cell_changes_nothing() -> None:
    view = _view(_pose(), _pose())
    turn, shift = exp3(np.array([0.3, -0.2, 1.1])), np.array([0.05, -0.1, 0.02])

    def moved(pose):
        return shift + turn @ pose[0], turn @ pose[1]

    again = ExpertObservation(**{**vars(view), "tcp_pose": moved(view.tcp_pose), "part_pose": moved(view.part_pose),
                                 "slot_frame": moved(view.slot_frame),
                                 "press_points": tuple(moved(p) for p in view.press_points)})
    first = _features(view)
    assert first.shape == (SCENE_WIDTH,) and np.all(np.isfinite(first))
    np.testing.assert_allclose(_features(again), first, atol=1e-5)
    other = ExpertObservation(**{**vars(view), "part_pose": _pose()})
    assert np.abs(_features(other) - first).max() > 0.1  # ... while the part's pose does


def test_a_held_part_is_carried_with_the_tool_from_the_view_to_the_decision() -> None:
    tcp_then, part = _pose(), _pose()
    step = exp3(np.array([0.0, 0.0, 0.4]))
    tcp_now = (tcp_then[0] + np.array([0.03, 0.0, -0.02]), step @ tcp_then[1])
    view = _view(tcp_now, part)  # the view's part pose is the one at tcp_then
    carried = observed_scene(view, tcp_then)
    grip = (tcp_then[1].T @ (part[0] - tcp_then[0]), tcp_then[1].T @ part[1])
    moved_part = (tcp_now[0] + tcp_now[1] @ grip[0], tcp_now[1] @ grip[1])
    np.testing.assert_allclose(carried, _features(ExpertObservation(**{**vars(view), "part_pose": moved_part})),
                               atol=1e-5)
    np.testing.assert_allclose(carried[:3], grip[0] / 0.1, atol=1e-5)  # the part stays where it is held
    loose = _view(tcp_now, part, held=False)
    np.testing.assert_allclose(observed_scene(loose, tcp_then), _features(loose), atol=1e-6)  # not held: as seen


@pytest.fixture(scope="module")
def state_checkpoint(tmp_path_factory: pytest.TempPathFactory):
    from synthetic_bags import BagSpec, write_bag  # noqa: PLC0415

    root = tmp_path_factory.mktemp("state")
    views = {"scene_left": IMAGE_SIZE, "scene_right": IMAGE_SIZE, "wrist": IMAGE_SIZE}
    bags = [write_bag(root / "bags" / f"ram_{seed:06d}", BagSpec(seed=seed, views=views, expert_view=True))
            for seed in range(1, 5)]
    build_dataset(bags, root / "dataset", BuildOptions(config=SampleConfig(), val_fraction=0.25))
    checkpoint = train_tiny(root / "dataset", root / "run", "coarse", scene_input="privileged", views=[])
    return root / "dataset", checkpoint


def test_the_dataset_carries_each_ticks_scene_from_the_latest_view(state_checkpoint) -> None:
    dataset = SampleDataset(state_checkpoint[0], "all", images=False)
    sample = dataset.sample(len(dataset) // 2)
    assert sample["scene"].shape == (SCENE_WIDTH,) and np.all(np.isfinite(sample["scene"]))
    # the synthetic view's part x is its stamp (20 Hz): the tick's view is the latest at or before the tick
    tcp_x = sample["state"][0]
    part_tcp = exp3(sample["state"][3:6]) @ (sample["scene"][:3] * 0.1) + sample["state"][:3]
    assert part_tcp[0] == pytest.approx(math.floor(sample["time_s"] / 0.05 + 1e-6) * 0.05, abs=1e-5)
    assert tcp_x != part_tcp[0]


def _observation(scene: np.ndarray | None) -> PolicyObservation:
    state = np.array([0.4, 0.0, 0.3, math.pi, 0.0, 0.0, 1.0])
    return PolicyObservation(time_s=1.0, images={}, image_age_s={}, image_mask=np.zeros(0, bool), instruction="",
                             subgoal=None, subgoal_index=0, task_rotation=np.eye(3), kinematic_state=state,
                             state_valid=True, wrench_ticks_s=np.zeros(10), wrench_history=np.zeros((10, 6)),
                             wrench_mask=np.ones(10, bool), views=(), scene_features=scene)


def test_the_state_backend_reads_the_scene_not_the_views_and_the_view_backend_refuses_it(state_checkpoint) -> None:
    config = BackendConfig(task="ram", checkpoint=str(state_checkpoint[1]))
    backend = FlowStateBackend(config)
    scene = RNG.normal(size=SCENE_WIDTH).astype(np.float32)
    chunk = backend.infer(_observation(scene))
    assert chunk.shape == (50, 13) and np.all(np.isfinite(chunk))
    backend.reset()
    assert np.abs(backend.infer(_observation(scene + 1.0)) - chunk).max() > 1e-6  # the scene reaches the chunk
    with pytest.raises(MissingInput, match="expert_view"):
        backend.infer(_observation(None))
    with pytest.raises(ValueError, match="flow-state"):
        FlowBackend(config)


def test_the_plain_loop_runs_the_state_student_from_the_privileged_view_with_the_cameras_off(state_checkpoint,
                                                                                             monkeypatch) -> None:
    from facet0_policy.presets import resolve_policy  # noqa: PLC0415
    from facet0_ros.cell_loop import CellLoop  # noqa: PLC0415 (the sim)
    from facet0_ros.config.cell import CellParams  # noqa: PLC0415

    params = CellParams.load().with_policy(resolve_policy("state", checkpoint=str(state_checkpoint[1])))
    loop = CellLoop("ram", params=params)
    try:
        renders = []
        monkeypatch.setattr(loop.devices.cameras, "read_frames", lambda: renders.append(1))
        report = loop.run_trial(0, on_tick=lambda cell: cell.clock_s > 1.5)
    finally:
        loop.close()
    assert not renders  # no slot reads frames and no bag records them
    assert loop.coarse.assembler.config.views == () == loop.refinement.assembler.config.views
    assert report.holds["coarse_policy"] <= 1  # only before the first view: never for want of a frame
    assert loop.coarse.parts.backend.calls >= 14  # it decided at 10 Hz
