"""Tiny learned checkpoints trained in seconds on synthetic bags: what the learned backends' tests load.

The frames are ``IMAGE_SIZE`` px (the tests' fake camera publishes that size too); the models are
a few thousand parameters wide, trained for a handful of updates: enough to be real checkpoints
of the shipped format, not to do the task.
"""
from __future__ import annotations

from pathlib import Path

from synthetic_bags import BagSpec, write_bag

from facet0_policy.data.build import BuildOptions, build_dataset
from facet0_policy.data.config import SampleConfig

IMAGE_SIZE = 16
TINY_MODEL = {"image_size": IMAGE_SIZE, "width": 16, "heads": 2, "channels": [4, 4, 8, 8], "grid": 2}
TINY_ACTOR_FIELDS = {"representation_width": 16, "facet_width": 4, "embedding_width": 16, "hidden": 16,
                     "critic_hidden": 16}
TINY_TRAINING = {"batch_size": 4, "warmup_steps": 2, "val_every": 5, "val_batches": 1, "checkpoint_every": 5,
                 "threads": 1, "workers": 0, "normalizer_samples": 100}


def tiny_dataset(root: Path, episodes: int = 4, coarse_chunks: bool = False) -> Path:
    """A dataset of ``episodes`` synthetic RAM episodes (pick, then hold) with IMAGE_SIZE px frames; the last one
    is a recovery episode (a perturbation window); ``coarse_chunks``: the bags hold a rollout's proposals."""
    views = {"scene_left": IMAGE_SIZE, "scene_right": IMAGE_SIZE, "wrist": IMAGE_SIZE}
    bags = [write_bag(root / "bags" / f"ram_{seed:06d}",
                      BagSpec(seed=seed, views=views, perturbation=(1.0, 1.3) if seed == episodes else None,
                              coarse_chunks=coarse_chunks))
            for seed in range(1, episodes + 1)]
    build_dataset(bags, root / "dataset", BuildOptions(config=SampleConfig(), val_fraction=0.25))
    return root / "dataset"


def tiny_config(kind: str, steps: int = 10, **model: object):
    from facet0_policy.train.config import TrainConfig  # noqa: PLC0415 (torch-free, but only the learned tests)

    fields = {**TINY_MODEL, **({"prefix_layers": 1, "flow_steps": 3} if kind == "coarse" else {"layers": 1}), **model}
    mixture = {"fundamental": 1.0, "precision": 1.0, "recovery": 1.0}
    return TrainConfig(kind=kind, model=fields, steps=steps, mixture=mixture, **TINY_TRAINING)


def train_tiny(dataset: Path, output: Path, kind: str, steps: int = 10, **model: object) -> Path:
    """The checkpoint folder of a tiny model of ``kind`` trained ``steps`` updates on ``dataset``."""
    from facet0_policy.train.trainer import Trainer  # noqa: PLC0415 (torch: only the learned tests)

    return Trainer(tiny_config(kind, steps, **model), dataset, output, progress=False).run()


def tiny_adaptation_data(dataset: Path, coarse: Path):
    """The local actor's data of ``dataset``'s episodes as demonstrations, under the tiny coarse model ``coarse``."""
    from facet0_policy.adapt.data import build_adaptation_data  # noqa: PLC0415 (torch: only the learned tests)
    from facet0_policy.checkpoint import load_checkpoint  # noqa: PLC0415 (as above)
    from facet0_policy.refine.credit import CreditConfig  # noqa: PLC0415 (as above)
    from facet0_policy.refine.reward import RewardConfig  # noqa: PLC0415 (as above)
    from msg_schemas.share import params_dir  # noqa: PLC0415 (as above)

    refine = params_dir() / "refine"
    return build_adaptation_data(dataset, load_checkpoint(coarse), RewardConfig.load(refine / "reward.yaml"),
                                 CreditConfig.load(refine / "credit.yaml"), demonstrations=True)


def tiny_adapted_actor(root: Path, updates: int = 10) -> Path:
    """An adapted actor's folder (``facet0 adapt``'s format) fitted for ``updates`` on synthetic demonstrations."""
    from facet0_policy.adapt.actor import LocalActor, LocalActorConfig  # noqa: PLC0415 (torch: learned tests only)
    from facet0_policy.adapt.data import action_box  # noqa: PLC0415 (as above)
    from facet0_policy.adapt.train import AdaptedActor, load_learner, train_actor, train_bottleneck  # noqa: PLC0415

    dataset = tiny_dataset(root)
    coarse = train_tiny(dataset, root / "coarse", "coarse", steps=2)
    data = tiny_adaptation_data(dataset, coarse)
    config = LocalActorConfig(**TINY_ACTOR_FIELDS)
    adapted = AdaptedActor(config, train_bottleneck(data.representation, config, steps=20), LocalActor(config),
                           *action_box(data.applied), coarse_checkpoint=str(coarse))
    learner = load_learner(root / "none", adapted)
    train_actor(data, adapted, learner, updates=updates, batch_size=16)
    adapted.save(root / "adapted", learner)
    return root / "adapted"
