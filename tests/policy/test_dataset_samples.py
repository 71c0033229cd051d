"""Samples cut from synthetic bags with known values: the pairing rule, causal history, masks, skew rejection,
the ROS assembler's sampling, the loader and the relative-chunk / normalizer round trips."""
from __future__ import annotations

import numpy as np
import pytest
from synthetic_bags import OPENING, SIZES, BagSpec, edited_copy, write_bag

from facet0_policy.data.bag import EpisodeError, read_episode
from facet0_policy.data.build import BuildOptions, build_dataset
from facet0_policy.data.config import SampleConfig
from facet0_policy.data.loader import SampleDataset, make_loader
from facet0_policy.data.sampling import DONE_INSTRUCTION, cut_episode, next_instruction, sample_window
from facet0_policy.data.transforms import (
    ROW_STD_FLOOR,
    Normalize,
    RelativeChunk,
    absolute_chunk,
    denormalize_chunk,
    fit_normalizer,
    offsets_centred,
    relative_chunk,
)
from facet0_policy.interface import FieldStats, Normalizer, exp3, log3
from facet0_ros.observation import ObservationAssembler, ObservationConfig, WrenchToArray
from facet0_sim.tasks import TASKS

CONFIG = SampleConfig()
RATE = CONFIG.data_rate_hz


def _cut(tmp_path, spec=BagSpec(), config=CONFIG):
    episode = read_episode(write_bag(tmp_path / "ram_000007", spec))
    return episode, cut_episode(episode, config)


def _latest(stamps: np.ndarray, time_s: float) -> float:
    return float(stamps[stamps <= time_s][-1])


def test_the_reader_is_strict_a_target_with_bytes_after_its_cdr_is_dropped_and_counted(tmp_path):
    bag = write_bag(tmp_path / "ram_000007")
    targets = read_episode(bag).targets.values.shape[0]
    one_padded = read_episode(edited_copy(bag, tmp_path / "one" / "ram_000007", "/safety/target",
                                          lambda data: data + bytes(12), every=targets))
    assert one_padded.dropped == {"/safety/target": 1}
    assert one_padded.targets.values.shape[0] == targets - 1
    with pytest.raises(EpisodeError, match=f"no usable message on /safety/target \\({targets} failed"):
        read_episode(edited_copy(bag, tmp_path / "all" / "ram_000007", "/safety/target", lambda data: data + bytes(12)))


def test_row_k_pairs_the_action_applied_at_t_plus_k_with_the_wrench_at_t_plus_k_plus_1(tmp_path):
    episode, timeline = _cut(tmp_path)
    applied, wrench_stamps = episode.targets.stamps_s, episode.wrench.stamps_s
    for tick in timeline.accepted[:: 7]:
        sample = sample_window(timeline, int(tick), CONFIG.horizon)
        for k in np.flatnonzero(sample["action_mask"]):
            at = timeline.tick_time(tick + k)
            assert sample["target"][k, 0] == pytest.approx(_latest(applied, at), abs=1e-12)  # x = its log time
        for k in np.flatnonzero(sample["wrench_mask"]):
            after = timeline.tick_time(tick + k + 1)
            assert sample["target"][k, 7] == pytest.approx(_latest(wrench_stamps, after), abs=1e-12)  # fx = stamp
            assert sample["target"][k, 7] > timeline.tick_time(tick + k)  # measured after the action's tick


def test_a_reached_target_row_is_the_pose_measured_one_tick_later_with_the_commanded_gripper(tmp_path):
    episode, timeline = _cut(tmp_path, BagSpec(perturbation=(1.0, 1.3)))
    last = timeline.ticks - 1
    for tick in (0, 9, last - 3):
        commanded = sample_window(timeline, tick, CONFIG.horizon)
        reached = sample_window(timeline, tick, CONFIG.horizon, "reached")
        rows = np.flatnonzero(reached["action_mask"])
        assert rows.size and np.array_equal(reached["target"][rows, :6], timeline.state[tick + rows + 1, :6])
        assert np.array_equal(reached["target"][:, 6:], commanded["target"][:, 6:])  # gripper command, wrench
        # the same masks (a perturbed target's pose is not a label either), and the last tick has no next pose
        assert np.array_equal(reached["action_mask"], commanded["action_mask"] & (tick + np.arange(50) + 1 <= last))
    assert not np.array_equal(reached["target"][:, :6], commanded["target"][:, :6])
    with pytest.raises(ValueError, match="action_target"):
        sample_window(timeline, 0, CONFIG.horizon, "planned")


def test_the_log_time_not_the_header_stamp_decides_which_target_was_applied(tmp_path):
    episode, timeline = _cut(tmp_path, BagSpec(target_lag_s=0.05))
    sample = sample_window(timeline, int(timeline.accepted[5]), CONFIG.horizon)
    ticks = timeline.tick_time(timeline.accepted[5] + np.arange(CONFIG.horizon))
    used = sample["target"][sample["action_mask"], 0]
    assert np.all(used <= ticks[sample["action_mask"]] + 1e-12)  # never a target applied after its tick
    by_header = np.array([_latest(episode.targets.stamps_s - 0.05, t) + 0.05 for t in ticks[sample["action_mask"]]])
    assert np.any(np.abs(by_header - used) > 1e-6)  # pairing by header stamp would pick other targets


def test_the_history_never_holds_a_sample_from_after_t(tmp_path):
    episode, timeline = _cut(tmp_path)
    for tick in timeline.accepted:
        sample = sample_window(timeline, int(tick), CONFIG.horizon)
        valid = sample["wrench_history_mask"]
        assert np.all(sample["wrench_history"][valid, 0] <= timeline.tick_time(tick) + 1e-12)  # fx = its stamp
        latest = _latest(episode.wrench.stamps_s, timeline.tick_time(tick))
        assert sample["wrench_history"][-1, 0] == pytest.approx(latest, abs=1e-12)


def test_the_wrench_history_is_the_ros_assemblers(tmp_path):
    episode, timeline = _cut(tmp_path, BagSpec(wrench_gap=(1.0, 1.2)))
    assembler = ObservationAssembler(ObservationConfig(wrench_max_gap_s=CONFIG.wrench_max_gap_s,
                                                       wrench_history_length=CONFIG.history_length,
                                                       wrench_stream_rate_hz=5000.0))
    convert = WrenchToArray()
    for tick in (10, 17, 20, 30):
        now = float(timeline.tick_time(tick))
        assembler.wrench.clear()
        for stamp, row in zip(episode.wrench.stamps_s, episode.wrench.values):
            if stamp <= now:
                assembler.on_wrench(convert.to_msg(stamp, row))
        observation = assembler.build(now)
        sample = sample_window(timeline, tick, CONFIG.horizon)
        assert np.array_equal(sample["wrench_history_mask"], observation.wrench_mask)
        assert np.array_equal(sample["wrench_history"], observation.wrench_history)


def test_masks_cover_the_episode_end(tmp_path):
    _, timeline = _cut(tmp_path)
    last = timeline.ticks - 1
    sample = sample_window(timeline, last - 3, CONFIG.horizon)
    assert sample["action_mask"].tolist() == [True] * 4 + [False] * (CONFIG.horizon - 4)
    assert sample["wrench_mask"].tolist() == [True] * 3 + [False] * (CONFIG.horizon - 3)
    assert np.all(sample["target"][4:, :7] == sample["target"][3, :7])  # padded with the last action
    assert np.all(sample["target"][3:, 7:] == 0.0)


def test_perturbed_actions_are_masked_and_the_recovery_kept(tmp_path):
    episode, timeline = _cut(tmp_path, BagSpec(perturbation=(1.0, 1.3)))
    sample = sample_window(timeline, 0, CONFIG.horizon)
    inside = timeline.ticks > np.arange(CONFIG.horizon)
    applied = sample["target"][:, 0]
    perturbed = (applied >= 1.0) & (applied < 1.3) & inside
    assert perturbed.sum() >= 4
    assert not np.any(sample["action_mask"][perturbed])
    assert np.all(sample["action_mask"][inside & ~perturbed & (applied > 0)])
    assert np.all(sample["wrench_mask"][perturbed])  # the wrench is still measured


def test_skewed_samples_are_rejected_per_reason_not_interpolated(tmp_path):
    _, clean = _cut(tmp_path / "clean")
    _, gappy = _cut(tmp_path / "gappy", BagSpec(wrench_gap=(1.0, 1.2), image_gap=(2.0, 2.3)))
    times = gappy.tick_time(np.arange(gappy.ticks))
    expected_images = np.count_nonzero((times >= 2.0 + 0.1 - 0.01) & (times < 2.3 + 0.1))  # frames ~tick - 10 ms
    assert gappy.rejected["wrench_skew"] == np.count_nonzero((times > 1.0 + 0.01) & (times < 1.2))
    assert gappy.rejected["image_skew"] == pytest.approx(expected_images, abs=1)
    assert clean.rejected == {"image_skew": 0, "state_skew": 0, "wrench_skew": 0}
    assert gappy.accepted.size == clean.accepted.size - sum(gappy.rejected.values())
    strict = cut_episode(read_episode(tmp_path / "gappy" / "ram_000007"), SampleConfig(image_tolerance_s=0.005))
    assert strict.accepted.size == 0 and strict.rejected["image_skew"] == strict.ticks


def test_state_labels_and_frames_are_the_latest_at_or_before_t(tmp_path):
    episode, timeline = _cut(tmp_path)
    tick = 20
    now = float(timeline.tick_time(tick))
    assert timeline.state[tick, 0] == pytest.approx(_latest(episode.state.stamps_s, now), abs=1e-12)
    assert timeline.state[tick, 5] == pytest.approx(timeline.state[tick, 0])  # rotation about z by t
    assert timeline.state[tick, 6] == pytest.approx(OPENING)
    chain = tuple((g.verb, g.instruction) for g in TASKS.get("ram").subgoals)
    assert next_instruction(chain, 0) == chain[1][1] and next_instruction(chain, len(chain) - 1) == DONE_INSTRUCTION
    assert timeline.subgoal_index[tick] == int(now >= 1.5)
    assert bool(timeline.contact[tick]) == (now >= 1.5)
    frame = episode.frames["wrist"]
    assert frame.stamps_s[timeline.frame_index["wrist"][tick]] == pytest.approx(now - 0.01)


def _dataset(tmp_path, specs: dict[str, BagSpec], **options) -> SampleDataset:
    bags = [write_bag(tmp_path / "bags" / name, spec) for name, spec in specs.items()]
    build_dataset(bags, tmp_path / "ds", BuildOptions(config=CONFIG, **options))
    return SampleDataset(tmp_path / "ds", "all")


def test_the_loader_batches_three_views_of_their_own_size_and_the_labels(tmp_path):
    dataset = _dataset(tmp_path, {"ram_000001": BagSpec(seed=1), "ram_000002": BagSpec(seed=2)}, val_fraction=0.5)
    batch = next(iter(make_loader(dataset, batch_size=8, workers=0)))
    for view, size in SIZES.items():
        assert tuple(batch["images"][view].shape) == (8, size, size, 3)
    assert tuple(batch["target"].shape) == (8, 50, 13) and tuple(batch["wrench_history"].shape) == (8, 10, 6)
    assert batch["action_mask"].dtype.is_floating_point is False and len(batch["instruction"]) == 8
    assert set(batch["instruction"]) == {TASKS.get("ram").instruction} and set(batch["task"]) == {"ram"}
    sample = dataset.sample(0)
    assert sample["episode"] in ("ram_000001", "ram_000002") and sample["seed"] in (1, 2) and sample["success"]
    assert int(sample["images"]["wrist"][0, 0, 0]) == round(sample["time_s"] * RATE) % 256  # the tick's frame
    splits = [len(SampleDataset(tmp_path / "ds", s)) for s in ("train", "val")]
    assert sum(splits) == len(dataset)


def test_failed_episodes_are_excluded_unless_asked_for_and_then_labelled(tmp_path):
    specs = {"ram_000001": BagSpec(), "ram_000002": BagSpec(success=False)}
    default = _dataset(tmp_path / "default", specs)
    assert {default.sample(i)["episode"] for i in range(len(default))} == {"ram_000001"}
    kept = _dataset(tmp_path / "kept", specs, include_failed=True)
    labels = {kept.sample(i)["episode"]: kept.sample(i)["success"] for i in range(len(kept))}
    assert labels == {"ram_000001": True, "ram_000002": False}


def test_the_relative_chunk_round_trips_and_is_continuous_through_pi_in_state_and_target(tmp_path):
    rng = np.random.default_rng(0)
    state = np.concatenate([rng.normal(size=3), [0.0, 0.0, np.pi - 1e-3], [0.4]])
    chunk = np.concatenate([rng.normal(size=(50, 3)), rng.normal(size=(50, 3)), rng.uniform(size=(50, 1)),
                            rng.normal(size=(50, 6))], axis=1)
    chunk[:, 3:6] *= (np.pi - 0.05) / np.maximum(np.linalg.norm(chunk[:, 3:6], axis=1, keepdims=True), np.pi)
    back = absolute_chunk(state, relative_chunk(state, chunk))
    assert np.allclose(back, chunk, rtol=0.0, atol=1e-10)
    flipped = state.copy()
    flipped[3:6] = [0.0, 0.0, -(np.pi - 1e-3)]  # nearly the same pose, the rotation vector on the other side
    near = np.tile(state, (50, 1))[:, :7]
    near = np.concatenate([near, np.zeros((50, 6))], axis=1)
    assert np.allclose(exp3(state[3:6]), exp3(flipped[3:6]), atol=3e-3)
    assert np.allclose(relative_chunk(state, near), relative_chunk(flipped, near), atol=3e-3)
    near_flipped = near.copy()
    near_flipped[:, 3:6] = flipped[3:6]  # the targets' rotation vectors on the other side of pi
    assert np.allclose(relative_chunk(state, near), relative_chunk(state, near_flipped), atol=3e-3)
    assert not np.allclose(near[:, 3:6], near_flipped[:, 3:6], atol=1.0)  # which the raw columns are not


def test_a_relative_rotation_round_trips_is_the_identity_at_the_state_and_ignores_a_common_turn():
    rng = np.random.default_rng(1)
    state = np.concatenate([rng.normal(size=3), [np.pi - 0.02, 0.01, 0.3], [0.4]])  # the tool pointing down
    turns = [exp3(np.array([0.0, 0.0, 0.06 * k])) @ exp3(state[3:6]) for k in range(50)]  # a rotate's rows
    chunk = np.concatenate([rng.normal(size=(50, 3)), np.stack([log3(r) for r in turns]), rng.uniform(size=(50, 1)),
                            rng.normal(size=(50, 6))], axis=1)
    relative = relative_chunk(state, chunk, "relative")
    assert np.allclose(absolute_chunk(state, relative, "relative"), chunk, atol=1e-10)
    assert np.allclose(relative[0, 3:9], [1, 0, 0, 0, 1, 0], atol=1e-9)  # row 0 is the state's orientation
    assert np.allclose(relative[10, 3:9], [np.cos(0.6), np.sin(0.6), 0, -np.sin(0.6), np.cos(0.6), 0], atol=1e-9)
    turn = exp3(np.array([0.0, 0.0, 1.2]))  # the same scene turned about the vertical: the same relative rows
    turned_state = np.concatenate([state[:3], log3(turn @ exp3(state[3:6])), state[6:]])
    turned = chunk.copy()
    turned[:, 3:6] = np.stack([log3(turn @ r) for r in turns])
    assert np.allclose(relative_chunk(turned_state, turned, "relative")[:, 3:9], relative[:, 3:9], atol=1e-9)
    assert not np.allclose(relative_chunk(turned_state, turned)[:, 3:9], relative_chunk(state, chunk)[:, 3:9])
    with pytest.raises(ValueError, match="chunk rotation 'tcp', allowed"):
        relative_chunk(state, chunk, "tcp")


def test_the_normalizer_fitted_on_the_training_split_inverts_exactly(tmp_path):
    _dataset(tmp_path, {"ram_000001": BagSpec(), "ram_000002": BagSpec(seed=3, wrench_gap=(1.0, 1.4))})
    normalizer = fit_normalizer(tmp_path / "ds", "all")
    assert Normalizer.from_dict(normalizer.to_dict()).to_dict() == normalizer.to_dict()
    dataset = SampleDataset(tmp_path / "ds", "all", images=False)
    raw = dataset.sample(7)
    relative = RelativeChunk()(raw)
    normalized = Normalize(normalizer)(relative)
    assert normalized["target"].shape == (50, 16)
    assert np.allclose(denormalize_chunk(normalizer, raw["state"], normalized["target"]), raw["target"], atol=1e-9)
    assert np.allclose(normalizer.denormalize("kinematic_state", normalized["state"]), raw["state"], atol=1e-12)
    assert isinstance(normalizer.stats["wrench_history"], FieldStats)


def test_the_chunk_stats_per_row_are_each_rows_valid_entries_and_pooled_ones_pool_the_rows(tmp_path):
    _dataset(tmp_path, {"ram_000001": BagSpec(), "ram_000002": BagSpec(seed=3, wrench_gap=(1.0, 1.4))})
    dataset = SampleDataset(tmp_path / "ds", "all", images=False)
    samples = [RelativeChunk()(dataset.sample(i)) for i in range(len(dataset))]
    targets, masks = np.stack([s["target"] for s in samples]), np.stack([s["action_mask"] for s in samples])
    pooled = fit_normalizer(tmp_path / "ds", "all", per_row=False).stats["relative_chunk"]
    per_row = fit_normalizer(tmp_path / "ds", "all", min_row_samples=40).stats["relative_chunk"]
    assert pooled.mean.shape == (16,) and per_row.mean.shape == (50, 16)
    assert np.allclose(pooled.mean[:10], targets[masks][:, :10].mean(axis=0), atol=1e-9)
    for row in (0, 10):
        assert masks[:, row].sum() >= 40
        assert np.allclose(per_row.mean[row, :10], targets[masks[:, row], row, :10].mean(axis=0), atol=1e-9)
        spread = np.maximum(targets[masks[:, row], row, :3].std(axis=0), ROW_STD_FLOOR * pooled.std[:3]).clip(1e-6)
        assert np.allclose(per_row.std[row, :3], spread, atol=1e-9)  # a column constant in a row: the floor
    assert per_row.std[0, :3].max() < 0.5 * per_row.std[40, :3].max()  # the near rows vary less: their own scale
    scarce = np.flatnonzero(masks.sum(axis=0) < 40)
    assert scarce.size
    assert np.allclose(per_row.mean[scarce, :10], pooled.mean[:10])  # too few valid entries: the pooled stats


def test_offsets_about_zero_keep_the_spread_and_move_only_the_position_offsets_origin(tmp_path):
    _dataset(tmp_path, {"ram_000001": BagSpec(), "ram_000002": BagSpec(seed=3, wrench_gap=(1.0, 1.4))})
    centred = fit_normalizer(tmp_path / "ds", "all").stats["relative_chunk"]
    about_zero = fit_normalizer(tmp_path / "ds", "all", centre_offsets=False)
    stats = about_zero.stats["relative_chunk"]
    assert offsets_centred(centred) and not offsets_centred(stats)
    assert np.all(stats.mean[:, :3] == 0.0) and np.array_equal(stats.mean[:, 3:], centred.mean[:, 3:])
    assert np.allclose(stats.std[:, :3] ** 2, centred.std[:, :3] ** 2 + centred.mean[:, :3] ** 2)
    assert np.array_equal(stats.std[:, 3:], centred.std[:, 3:])
    state = SampleDataset(tmp_path / "ds", "all", images=False).sample(3)["state"]
    stay = np.concatenate([np.tile(state[:6], (50, 1)), np.zeros((50, 7))], axis=1)  # every row: where the arm is
    normalised = about_zero.normalize("relative_chunk", relative_chunk(state, stay))
    assert np.all(normalised[:, :3] == 0.0)  # a normalised 0 means "stay"
    assert np.allclose(denormalize_chunk(about_zero, state, normalised), stay, atol=1e-9)


def test_per_verb_chunk_stats_are_each_verbs_own_and_a_sample_is_normalised_with_its_verbs(tmp_path):
    _dataset(tmp_path, {"ram_000001": BagSpec(), "ram_000002": BagSpec(seed=3, wrench_gap=(1.0, 1.4))})
    dataset = SampleDataset(tmp_path / "ds", "all", images=False)
    samples = [RelativeChunk()(dataset.sample(i)) for i in range(len(dataset))]
    verbs = np.array([s["verb"] for s in samples])
    normalizer = fit_normalizer(tmp_path / "ds", "all", per_row=False, min_row_samples=20, per_verb=True)
    counts = {v: int((verbs == v).sum()) for v in set(verbs.tolist()) if v}
    assert set(normalizer.groups("relative_chunk")) == {v for v, n in counts.items() if n >= 20} != set()
    pooled = normalizer.stats["relative_chunk"]
    for verb in normalizer.groups("relative_chunk"):
        members = [s for s in samples if s["verb"] == verb]
        targets = np.stack([s["target"] for s in members])
        masks = np.stack([s["action_mask"] for s in members])
        own = normalizer.field_stats("relative_chunk", verb)
        assert np.allclose(own.mean[:10], targets[masks][:, :10].mean(axis=0), atol=1e-9)
        assert not np.allclose(own.std[:3], pooled.std[:3])
        spread = targets[masks].std(axis=0)
        floor = np.maximum(0.1 * pooled.std[:10], 1e-6)  # a tenth of the all-verb spread (and FieldStats' own)
        assert np.allclose(own.std[:10], np.maximum(spread[:10], floor))
        sample = members[0]
        normalised = Normalize(normalizer)(sample)["target"]
        assert np.allclose(normalised, (sample["target"] - own.mean) / own.std)
        state = sample["state"]
        absolute = denormalize_chunk(normalizer, state, normalised, verb)
        assert np.allclose(relative_chunk(state, absolute)[masks[0]], sample["target"][masks[0]], atol=1e-9)
    assert normalizer.field_stats("relative_chunk", "no-such-verb") is pooled  # a verb without its own: the field's
    assert normalizer.field_stats("relative_chunk", None) is pooled
    loaded = Normalizer.from_dict(normalizer.to_dict())
    assert loaded.groups("relative_chunk") == normalizer.groups("relative_chunk")
    assert set(fit_normalizer(tmp_path / "ds", "all", per_row=False).stats) == {"kinematic_state", "wrench_history",
                                                                              "relative_chunk"}


def test_group_stats_need_their_fields_own_and_its_width():
    stats = FieldStats(np.zeros(16), np.ones(16))
    with pytest.raises(ValueError, match="group stats without the field's own 'relative_chunk'"):
        Normalizer({"relative_chunk@align": stats})
    with pytest.raises(ValueError, match="unknown field 'speed@align'"):
        Normalizer({"speed@align": stats})
    with pytest.raises(ValueError, match="relative_chunk@align: stats of width 7, expected 16"):
        Normalizer({"relative_chunk": stats, "relative_chunk@align": FieldStats(np.zeros(7), np.ones(7))})
