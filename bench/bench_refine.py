"""Value-guided refinement (issue #12): the critic's scoring of one proposal and of the policy's K proposals,
and supervised rollouts of the shipped policy per wall minute.

The critic is sized as the shipped coarse model's representation (128) over a 50 x 13 proposal, at batch 1 on one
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
from facet0_policy.refine.critic import ActionWrenchCritic, CriticConfig
from facet0_ros.demos.record import PLAIN, EpisodePlan, record_batch

PROPOSALS = 8  # K proposals averaged into V(h)
ROLLOUTS = 2


def run() -> list[tuple[str, float, str]]:
    torch.set_num_threads(1)
    critic = ActionWrenchCritic(CriticConfig(representation_width=128)).eval()
    h, proposal = torch.randn(1, 128), torch.randn(1, 50, 13)
    proposals = torch.randn(1, PROPOSALS, 50, 13)
    with torch.no_grad():
        one = time_us(lambda _: critic.q(h, proposal), 300, 20)
        many = time_us(lambda _: critic.value(h, proposals), 200, 20)
    figures = [("critic: Q of one proposal, p50", float(np.percentile(one, 50)) / 1e3, "ms"),
               ("critic: Q of one proposal, p99", float(np.percentile(one, 99)) / 1e3, "ms"),
               (f"critic: V(h) over {PROPOSALS} proposals, p50", float(np.percentile(many, 50)) / 1e3, "ms"),
               ("critic: parameters", sum(p.numel() for p in critic.parameters()) / 1e6, "M")]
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
