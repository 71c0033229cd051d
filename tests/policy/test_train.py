"""``facet0 train``: a short run from a tiny dataset writes a checkpoint, a log and curves, resumes where it stopped,
samples under the mixture pyramid, and runs data-parallel under torchrun (two gloo processes)."""
from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from tiny_policy import tiny_config, tiny_dataset

from facet0_policy.checkpoint import load_checkpoint
from facet0_policy.data.loader import SampleDataset
from facet0_policy.train.config import TrainConfig
from facet0_policy.train.data import ModelSamples, StateNoise, clip_rows, mixture_weights, sample_tiers
from facet0_policy.train.trainer import LOG_FILE, Trainer, branches, learning_rate
from facet0_ros.commands.cli import main as facet0


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return tiny_dataset(tmp_path_factory.mktemp("tiny"))


def _config_file(folder: Path, kind: str, steps: int, **model: object) -> Path:
    path = folder / f"{kind}.yaml"
    path.write_text(yaml.safe_dump(tiny_config(kind, steps, **model).to_dict()), encoding="utf-8")
    return path


def _log(run: Path) -> list[dict[str, str]]:
    with open(run / LOG_FILE, encoding="utf-8") as stream:
        return list(csv.DictReader(stream))


def test_a_short_run_writes_a_checkpoint_log_and_curves_and_resumes(tmp_path, dataset, capsys) -> None:
    config = _config_file(tmp_path, "coarse", 10)
    run = tmp_path / "run"
    assert facet0(["train", "coarse", "--dataset", str(dataset), "--config", str(config), "-o", str(run),
                   "--no-progress"]) == 0
    checkpoint = load_checkpoint(run / "checkpoint", kind="coarse")
    assert checkpoint.provenance["step"] == 10 and checkpoint.model_config["image_size"] == 16
    assert (run / "curves.png").stat().st_size > 1000
    rows = _log(run)
    assert [int(r["step"]) for r in rows] == [5, 10]
    for key in ("train_action", "train_wrench", "val_action", "val_wrench", "val_semantic", "val_position_mm"):
        assert np.isfinite(float(rows[-1][key])), key
    assert "coarse checkpoint at step 10" in capsys.readouterr().out

    assert facet0(["train", "coarse", "--dataset", str(dataset), "--config", str(config), "-o", str(run),
                   "--steps", "15", "--no-progress"]) == 0
    assert "resuming" in capsys.readouterr().err
    assert [int(r["step"]) for r in _log(run)] == [5, 10, 15]  # continued, not restarted
    resumed = load_checkpoint(run / "checkpoint")
    assert resumed.provenance["step"] == 15
    assert any(not np.array_equal(resumed.state_dict[k], checkpoint.state_dict[k]) for k in checkpoint.state_dict)


def test_a_refinement_run_and_an_ablation_variant(tmp_path, dataset) -> None:
    for kind, model in (("refinement", {}), ("coarse", {"variant": "action_only"})):
        config = _config_file(tmp_path, kind, 4, **model)
        run = tmp_path / f"run_{kind}"
        assert facet0(["train", kind, "--dataset", str(dataset), "--config", str(config), "-o", str(run),
                       "--no-progress"]) == 0
        saved = load_checkpoint(run / "checkpoint", kind=kind)
        assert saved.model_config.get("variant", "refinement") == model.get("variant", "refinement")
        if kind == "refinement":
            assert saved.model_config["views"] == ["wrist"] and "val_semantic" not in _log(run)[-1] or \
                _log(run)[-1]["val_semantic"] == ""


def test_bad_configs_fail_with_one_line_naming_the_field(tmp_path, dataset, capsys) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("kind: coarse\nbatch_size: 0\n", encoding="utf-8")
    assert facet0(["train", "coarse", "--dataset", str(dataset), "--config", str(bad), "-o", str(tmp_path / "r")]) == 1
    assert "TrainConfig.batch_size = 0, allowed [1, 65536]" in capsys.readouterr().err
    wrong_kind = _config_file(tmp_path, "refinement", 2)
    assert facet0(["train", "coarse", "--dataset", str(dataset), "--config", str(wrong_kind), "-o",
                   str(tmp_path / "r")]) == 1
    assert "kind 'refinement', but the command trains 'coarse'" in capsys.readouterr().err
    with pytest.raises(ValueError, match=r"unknown tier\(s\) \['transit'\]"):
        TrainConfig(kind="coarse", mixture={"transit": 1.0})
    with pytest.raises(ValueError, match=r"unknown field\(s\) \['epochs'\]"):
        TrainConfig.from_dict({"kind": "coarse", "epochs": 3})
    with pytest.raises(ValueError, match=r"action_target = 'executed', allowed \('commanded', 'reached', 'planned'\)"):
        TrainConfig(kind="coarse", action_target="executed")


def test_the_mixture_pyramid_weights_tiers_not_durations(dataset) -> None:
    samples = SampleDataset(dataset, "all", images=False)
    tiers = sample_tiers(samples)
    counts = np.bincount(tiers, minlength=3)
    assert counts[1] == 0 and counts[0] > 0 and counts[2] > 0  # pick and hold only; one perturbed episode
    perturbed = [e.info["perturbations"] > 0 for e in samples.episodes]
    assert counts[2] == sum(e.timeline.accepted.size for e, p in zip(samples.episodes, perturbed) if p)
    weights = mixture_weights(tiers, {"fundamental": 1.0, "precision": 2.0, "recovery": 3.0})
    assert weights.sum() == pytest.approx(1.0)
    assert weights[tiers == 2].sum() == pytest.approx(3.0 * weights[tiers == 0].sum())  # per tier, not per sample
    with pytest.raises(ValueError, match="no sample has a tier with weight > 0"):
        mixture_weights(tiers[tiers == 0], {"fundamental": 0.0, "precision": 1.0, "recovery": 0.0})


def test_branches_alternate_four_to_one_and_the_learning_rate_warms_up_then_decays() -> None:
    config = TrainConfig(kind="coarse", steps=100, warmup_steps=10)
    assert [branches(config)(k) for k in range(10)] == ["action"] * 4 + ["semantic"] + ["action"] * 4 + ["semantic"]
    assert set(branches(TrainConfig(kind="refinement"))(k) for k in range(10)) == {"action"}
    rates = [learning_rate(config, 1.0, k) for k in range(100)]
    assert rates[0] == pytest.approx(0.1) and rates[9] == pytest.approx(1.0) and rates[-1] == pytest.approx(0.1, 0.01)
    assert all(a >= b for a, b in zip(rates[10:], rates[11:]))


def test_two_gloo_processes_under_torchrun_train_one_model(tmp_path, dataset) -> None:
    config = _config_file(tmp_path, "coarse", 6)
    run = tmp_path / "ddp"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    result = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", "2",
         "--master-port", str(29500 + os.getpid() % 500),
         "-m", "facet0_policy.train.cli", "coarse", "--dataset", str(dataset), "--config", str(config), "-o", str(run),
         "--no-progress"], env=env, capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stderr[-3000:]
    assert load_checkpoint(run / "checkpoint").provenance["step"] == 6
    assert [int(r["step"]) for r in _log(run)] == [5, 6]  # one log: rank 0 writes it


@pytest.mark.parametrize("name", ["align_coarse_stage1", "align_coarse", "align_refine_stage1", "align_refine",
                                  "action_only_coarse", "wrench_input_coarse"])
def test_the_shipped_training_configs_load_and_build_their_model(name: str) -> None:
    from facet0_policy.data.config import SampleConfig  # noqa: PLC0415 (only this test)
    from facet0_policy.train.trainer import build_model, model_config  # noqa: PLC0415 (as above)

    config = TrainConfig.load(Path(__file__).resolve().parents[2] / "params" / "train" / f"{name}.yaml")
    assert config.kind == ("refinement" if "refine" in name else "coarse")
    model = build_model(model_config(config, SampleConfig()))
    size_mb = sum(p.numel() for p in model.parameters()) * 4 / 1e6
    assert size_mb < 10.0, size_mb  # the shipped checkpoints stay well under 30 MB together


@pytest.mark.parametrize("model", ["align_coarse", "align_refine"])
def test_the_two_stages_of_make_train_differ_in_the_statistics_layout_the_budget_and_the_coarse_error(model) -> None:
    folder = Path(__file__).resolve().parents[2] / "params" / "train"
    first, second = (TrainConfig.load(folder / f"{model}{stage}.yaml").to_dict() for stage in ("_stage1", ""))
    assert (first["per_row_stats"], second["per_row_stats"]) == (False, True)
    assert {k for k in first if first[k] != second[k]} == {"per_row_stats", "steps"} | (
        {"model"} if model == "align_refine" else set())
    if model == "align_refine":  # the simulated coarse error is in std units, and a pooled std is wider
        assert {k for k in first["model"] if first["model"][k] != second["model"][k]} == {"coarse_noise"}


def test_state_noise_offsets_the_state_and_the_relative_target_together(tmp_path, dataset) -> None:
    config = TrainConfig.from_dict({**tiny_config("coarse", 2).to_dict(), "state_noise_m": 0.02,
                                    "state_noise_probability": 1.0})
    trainer = Trainer(config, dataset, tmp_path / "run", progress=False)
    assert trainer.train_set.state_noise == StateNoise(0.02, 1.0) and trainer.val_set.state_noise is None
    clean = ModelSamples(dataset, "train", trainer.model_config, trainer.normalizer, trainer.tokenizer,
                         trainer.train_set.lengths)
    stats = trainer.normalizer.stats
    torch.manual_seed(3)
    offsets = []
    for index in range(0, len(clean), max(1, len(clean) // 12)):
        noisy, plain = trainer.train_set[index], clean[index]
        state_shift = ((noisy["state"][:3] - plain["state"][:3]).numpy() * stats["kinematic_state"].std[:3])
        row_std = stats["relative_chunk"].std[..., :3] * np.ones((noisy["target"].shape[0], 1))
        target_shift = (noisy["target"][:, :3] - plain["target"][:, :3]).numpy() * row_std
        mask = plain["action_mask"].numpy()
        np.testing.assert_allclose(target_shift[mask], np.broadcast_to(-state_shift, target_shift[mask].shape),
                                   atol=1e-5)  # the absolute target stays where it was
        assert torch.equal(noisy["images"], plain["images"]) and torch.equal(noisy["state"][3:], plain["state"][3:])
        offsets.append(state_shift)
    offsets = np.array(offsets)
    assert np.all(np.abs(offsets) <= 0.06 + 1e-6) and 0.005 < offsets.std() < 0.04
    assert np.array_equal(StateNoise(0.02, 0.0)(np.ones(7)), np.ones(7))  # probability 0: untouched
    with pytest.raises(ValueError, match=r"TrainConfig.state_noise_m = 0.5, allowed \[0.0, 0.1\]"):
        TrainConfig(kind="coarse", state_noise_m=0.5)


def test_target_rows_beyond_the_clip_train_neither_their_action_nor_their_wrench() -> None:
    target = np.zeros((4, 16), np.float32)
    target[1, 2] = 12.0  # an action column far off the statistics
    target[2, 12] = -11.0  # a wrench column
    target[3, :] = 9.9
    features = {"target": target, "action_mask": np.array([True, True, True, False]),
                "wrench_mask": np.ones(4, bool)}
    clip_rows(features, 10.0)
    assert features["action_mask"].tolist() == [True, False, True, False]  # row 3 stays masked as it was
    assert features["wrench_mask"].tolist() == [True, True, False, True]


def test_per_verb_stats_are_saved_and_the_align_probe_reports_the_lateral_error_of_its_samples(tmp_path,
                                                                                              monkeypatch) -> None:
    from facet0_policy.train.data import verb_samples  # noqa: PLC0415 (only this test)

    dataset = tiny_dataset(tmp_path / "tiny", episodes=12)  # a verb needs 100 samples for stats of its own
    config = tiny_config("coarse", 2)
    config = TrainConfig(**{**config.to_dict(), "per_verb_stats": True, "normalizer_samples": 10**4})
    trainer = Trainer(config, dataset, tmp_path / "run", progress=False)
    checkpoint = load_checkpoint(trainer.run(), kind="coarse")
    assert set(checkpoint.normalizer.groups("relative_chunk")) == {"pick", "hold"}  # the tiny episodes' verbs
    assert trainer.align_probe == {}  # the tiny episodes have no align
    probe = verb_samples(trainer.val_set.samples, "hold", 5)
    assert list(probe) == ["ram"] and len(probe["ram"]) == 5
    assert all(trainer.val_set.samples.sample(int(i))["verb"] == "hold" for i in probe["ram"])
    trainer.align_probe = probe
    error = trainer.align_lateral_mm()["val_align_lateral_mm_ram"]
    assert np.isfinite(error) and error > 0.0
    monkeypatch.setattr(trainer.model, "sample", lambda batch: batch["target"].clone())
    assert trainer.align_lateral_mm() == {"val_align_lateral_mm_ram": 0.0}  # the labels themselves: no error


def test_the_log_has_an_align_lateral_column_for_every_task_with_an_align() -> None:
    from facet0_policy.train.trainer import ALIGN_TASKS, LOG_FIELDS  # noqa: PLC0415 (only this test)
    from facet0_sim.tasks import TASKS  # noqa: PLC0415 (as above)

    with_align = {name for name in TASKS.names() if any(g.verb == "align" for g in TASKS.get(name).subgoals)}
    assert set(ALIGN_TASKS) == with_align
    assert {f"val_align_lateral_mm_{task}" for task in with_align} <= set(LOG_FIELDS)


def test_a_log_begun_with_other_columns_is_continued_in_its_own(tmp_path) -> None:
    from facet0_policy.train.trainer import TrainLog  # noqa: PLC0415 (only this test)

    path = tmp_path / LOG_FILE
    path.write_text("step,wall_s,val_action\n500,10.0,0.5\n", encoding="utf-8")  # an earlier version's columns
    log = TrainLog(path)
    log.append({"step": 1000.0, "wall_s": 20.0, "val_action": 0.25, "val_align_lateral_mm_ram": 0.4})
    assert log.rows() == [{"step": 500.0, "wall_s": 10.0, "val_action": 0.5},
                          {"step": 1000.0, "wall_s": 20.0, "val_action": 0.25}]
    log.plot(tmp_path / "curves.png")
    assert (tmp_path / "curves.png").stat().st_size > 1000
