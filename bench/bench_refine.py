"""Value-guided refinement and local adaptation (issue #12): the critic's scoring of one proposal and of the
policy's K proposals, the coarse decision unguided and with classifier-free guidance (two branches), the local
actor's decision, and supervised rollouts of the shipped policy per wall minute.

The coarse decisions run the shipped ``align_coarse`` model at batch 1 on one torch thread (the backend's), on
synthetic inputs, the guided one with the tag appended (the tag's word embedding is the model's fresh row: the
latency does not depend on its value); the coarse node's budget is 100 ms.

The critic is sized as the shipped coarse model's representation (128) over a 50 x 16 proposal, at batch 1 on one
torch thread, as a node would score in the cell. The rollouts are RAM episodes of the shipped ``align`` through the
plain loop with ``--intervene`` (20 s of sim time each), one process.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from bench.timing import time_us
from facet0_policy.adapt.actor import ActorInput, FacetBottleneck, LocalActor, LocalActorConfig
from facet0_policy.adapt.td3 import trained_fraction
from facet0_policy.checkpoint import load_checkpoint
from facet0_policy.model.coarse import Guidance
from facet0_policy.presets import checkpoints_dir
from facet0_policy.refine.critic import ActionWrenchCritic, CriticConfig
from facet0_policy.refine.transitions import coarse_model
from facet0_ros.demos.record import PLAIN, EpisodePlan, record_batch
from msg_schemas.share import params_dir

PROPOSALS = 8  # K proposals averaged into V(h)
ROLLOUTS = 2


def run() -> list[tuple[str, float, str]]:
    torch.set_num_threads(1)
    critic = ActionWrenchCritic(CriticConfig(representation_width=128)).eval()
    h, proposal = torch.randn(1, 128), torch.randn(1, 50, 16)
    proposals = torch.randn(1, PROPOSALS, 50, 16)
    with torch.no_grad():
        one = time_us(lambda _: critic.q(h, proposal), 300, 20)
        many = time_us(lambda _: critic.value(h, proposals), 200, 20)
    figures = [("critic: Q of one proposal, p50", float(np.percentile(one, 50)) / 1e3, "ms"),
               ("critic: Q of one proposal, p99", float(np.percentile(one, 99)) / 1e3, "ms"),
               (f"critic: V(h) over {PROPOSALS} proposals, p50", float(np.percentile(many, 50)) / 1e3, "ms"),
               ("critic: parameters", sum(p.numel() for p in critic.parameters()) / 1e6, "M")]
    figures += coarse_decisions() + local_actor()
    with tempfile.TemporaryDirectory() as tmp:
        plans = [EpisodePlan("ram", 50_000 + i, False, rollout="align", intervene=True) for i in range(ROLLOUTS)]
        start = time.perf_counter()
        outcomes = list(record_batch(plans, str(Path(tmp)), PLAIN, max_trial_time=20.0))
        elapsed = time.perf_counter() - start
    figures.append(("supervised rollouts (align, RAM, 20 s): episodes per wall minute", len(outcomes) / elapsed * 60.0,
                    "ep/min"))
    figures.append(("supervised rollouts: interventions per episode",
                    sum(len(o.interventions) for o in outcomes) / len(outcomes), "count"))
    return figures


def coarse_decisions() -> list[tuple[str, float, str]]:
    """One coarse decision of the shipped model, unguided and guided (s = 1): p50 and p99, and their ratio."""
    model = coarse_model(load_checkpoint(checkpoints_dir() / "align_coarse"))
    config = model.config
    batch = {"images": torch.randint(0, 256, (1, len(config.views), config.image_size, config.image_size, 3),
                                     dtype=torch.uint8),
             "state": torch.randn(1, 10), "wrench_history": torch.randn(1, config.history_length, 6),
             "wrench_history_mask": torch.ones(1, config.history_length, dtype=torch.bool),
             "subgoal": torch.tensor([1]), "verb": torch.tensor([2]), "instruction": torch.randint(1, 20, (1, 12))}
    guidance = Guidance(batch["instruction"].clone(), 1.0)
    calls = (lambda: model.sample(batch, noise_scale=0.0),
             lambda: model.sample(batch, noise_scale=0.0, guidance=guidance))
    with torch.inference_mode():  # interleaved: measured one after the other, the first ran while torch warmed up
        times = time_us(lambda i: calls[i % 2](), 80, 10)
    plain, guided = times[0::2], times[1::2]
    return [("coarse decision, unguided, p50", float(np.percentile(plain, 50)) / 1e3, "ms"),
            ("coarse decision, unguided, p99", float(np.percentile(plain, 99)) / 1e3, "ms"),
            ("coarse decision, CFG (two branches), p50", float(np.percentile(guided, 50)) / 1e3, "ms"),
            ("coarse decision, CFG (two branches), p99", float(np.percentile(guided, 99)) / 1e3, "ms"),
            ("coarse decision: CFG over unguided, p50 ratio", float(np.median(guided) / np.median(plain)), "x")]


def local_actor() -> list[tuple[str, float, str]]:
    """The local actor's decision (projections, trunk, both heads) and its share of the deployed policy."""
    config = LocalActorConfig.load(params_dir() / "adapt" / "local_actor.yaml")
    actor = LocalActor(config).eval()
    inputs = ActorInput(torch.randn(1, config.facet_width), torch.randn(1, 7), torch.randn(1, 6), torch.randn(1, 7))
    with torch.inference_mode():
        step = time_us(lambda _: actor(actor.features(inputs)), 300, 20)
    coarse = sum(v.numel() for v in load_checkpoint(checkpoints_dir() / "align_coarse").state_dict.values())
    bottleneck = FacetBottleneck(config.representation_width, config.facet_width)
    return [("local actor decision, p50", float(np.percentile(step, 50)) / 1e3, "ms"),
            ("local actor decision, p99", float(np.percentile(step, 99)) / 1e3, "ms"),
            ("local actor: parameters", sum(p.numel() for p in actor.parameters()) / 1e6, "M"),
            ("local actor: share of the deployed policy", 100.0 * trained_fraction([actor, bottleneck], [coarse]),
             "%")]
