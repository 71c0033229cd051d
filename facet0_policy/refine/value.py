"""Training the Action–Wrench critic on a round's transitions, and the values V(h) it gives them.

The critic's loss is the distributional TD term against a Polyak-averaged target critic plus its four auxiliary
heads (``params/refine/critic.yaml`` weights them): the next row's measured wrench, the contact intensity c_t,
the chain's progress and the success ranking (does the sub-goal in force complete later). The TD term reads
the proposal the rollout's policy made at each decision (recorded in its bag) and, at the successor, one of the
policy's own proposals there. The vision-and-state critic (``read_wrench: false``) reads h without the wrench
history and neither the proposal's wrench columns nor the two wrench-made auxiliary targets (the wrench, c_t).
"""
from __future__ import annotations

import copy
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from torch.nn import functional as F

from facet0_policy.fields import check_range, load_yaml_config
from facet0_policy.refine.critic import ActionWrenchCritic, CriticConfig, distributional_td_loss
from facet0_policy.refine.transitions import Transitions

CRITIC_WEIGHTS, CRITIC_CONFIG = "critic.safetensors", "critic.json"


@dataclass(frozen=True)
class CriticTrainConfig:
    """How the critic is trained (``params/refine/critic.yaml``).

    Args:
        steps: updates, [1, 10^7]; batch_size: transitions per update, [1, 65536]; lr: Adam's, (0, 1].
        gamma: the TD discount, [0, 1].
        target_rate: Polyak rate of the target critic per update, (0, 1].
        aux_weight: the weight of the four auxiliary losses against the TD term, [0, 100].
        width, atoms, v_min, v_max: the critic's size and support (CriticConfig).
        read_wrench: the critic reads the proposal's wrench columns (False: the vision-and-state baseline).
        stride: accepted ticks between decisions, [1, 49]; proposals: K per decision, [1, 64].
        seed: initialisation and sampling seed.
    """

    steps: int = 2000
    batch_size: int = 128
    lr: float = 3e-4
    gamma: float = 0.99
    target_rate: float = 0.01
    aux_weight: float = 0.5
    width: int = 256
    atoms: int = 51
    v_min: float = -5.0
    v_max: float = 15.0
    read_wrench: bool = True
    stride: int = 3
    proposals: int = 1
    seed: int = 0

    def __post_init__(self) -> None:
        for name, low, high, integral in (("steps", 1, 10**7, True), ("batch_size", 1, 65536, True),
                                          ("lr", 1e-8, 1.0, False), ("gamma", 0.0, 1.0, False),
                                          ("target_rate", 1e-6, 1.0, False), ("aux_weight", 0.0, 100.0, False),
                                          ("width", 1, 8192, True), ("atoms", 2, 1001, True),
                                          ("stride", 1, 49, True), ("proposals", 1, 64, True),
                                          ("seed", 0, 2**31 - 1, True)):
            check_range("CriticTrainConfig", name, getattr(self, name), low, high, integral=integral)
        if not self.v_max > self.v_min:
            raise ValueError(f"CriticTrainConfig: v_max = {self.v_max} must exceed v_min = {self.v_min}")

    @classmethod
    def load(cls, path: Path) -> CriticTrainConfig:
        """The config in the YAML file ``path`` (``params/refine/critic.yaml``)."""
        return load_yaml_config(cls, path)

    def critic_config(self, representation_width: int, horizon: int) -> CriticConfig:
        return CriticConfig(representation_width, horizon, self.read_wrench, self.width, self.atoms, self.v_min,
                            self.v_max)


def tensors(transitions: Transitions) -> dict[str, torch.Tensor]:
    """The transitions' columns the critic reads, as tensors (what :func:`critic_loss` indexes)."""
    names = ("representation", "proposed", "proposals", "next_wrench", "next_wrench_valid", "reward", "intensity",
             "progress", "subgoal_reached", "done", "next_row")
    return {n: torch.from_numpy(np.ascontiguousarray(getattr(transitions, n))) for n in names}


def critic_loss(critic: ActionWrenchCritic, target: ActionWrenchCritic, data: dict[str, torch.Tensor],
                rows: torch.Tensor, gamma: float, aux_weight: float, generator: torch.Generator
                ) -> tuple[torch.Tensor, dict[str, float]]:
    """The TD term on the rows with a target (a successor, or terminal) plus ``aux_weight`` times the auxiliary
    losses on all of ``rows``; and the parts as floats."""
    h, proposed = data["representation"][rows].float(), data["proposed"][rows].float()
    output = critic(h, proposed)
    reached = data["subgoal_reached"][rows].float()
    valid = data["next_wrench_valid"][rows].float()
    wrench = ((output.wrench - data["next_wrench"][rows].float()).pow(2).mean(-1) * valid).sum() / valid.sum().clamp(
        min=1.0)
    aux = {"wrench": wrench, "intensity": F.mse_loss(output.intensity, data["intensity"][rows].float()),
           "progress": F.mse_loss(output.progress, data["progress"][rows].float()),
           "success": F.binary_cross_entropy_with_logits(output.success_logit, reached)}
    if not critic.config.read_wrench:  # the vision-and-state baseline learns nothing of the wrench (c_t is made of it)
        del aux["wrench"], aux["intensity"]
    successor, done = data["next_row"][rows], data["done"][rows]
    trained = (successor >= 0) | done
    parts = {k: float(v.detach()) for k, v in aux.items()}
    loss = aux_weight * sum(aux.values())
    if trained.any():
        picked = rows[trained]
        after = successor[trained].clamp(min=0)  # terminal rows: any successor, masked by done
        k = data["proposals"].shape[1]
        choice = torch.randint(0, k, (len(picked),), generator=generator)
        td = distributional_td_loss(critic, target, data["representation"][picked].float(),
                                    data["proposed"][picked].float(), data["reward"][picked].float(),
                                    data["done"][picked], data["representation"][after].float(),
                                    data["proposals"][after, choice].float(), gamma)
        parts["td"] = float(td.detach())
        loss = loss + td
    return loss, parts


def train_critic(transitions: Transitions, config: CriticTrainConfig,
                 progress: Callable[[Iterable], Iterable] | None = None) -> tuple[ActionWrenchCritic, list[dict]]:
    """A critic trained on ``transitions``; and its loss log (one row per 100 updates and the last)."""
    if len(transitions) == 0:
        raise ValueError("train_critic: no transitions")
    torch.manual_seed(config.seed)
    data = tensors(transitions)
    critic = ActionWrenchCritic(config.critic_config(transitions.representation.shape[1],
                                                     transitions.proposed.shape[1]))
    target = copy.deepcopy(critic).requires_grad_(False)
    optimiser = torch.optim.Adam(critic.parameters(), lr=config.lr)
    generator = torch.Generator().manual_seed(config.seed)
    log, window = [], {}
    steps = range(config.steps)
    for step in progress(steps) if progress else steps:
        rows = torch.randint(0, len(transitions), (config.batch_size,), generator=generator)
        loss, parts = critic_loss(critic, target, data, rows, config.gamma, config.aux_weight, generator)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
        with torch.no_grad():
            for mine, theirs in zip(critic.parameters(), target.parameters()):
                theirs.lerp_(mine, config.target_rate)
        for key, value in parts.items():
            window.setdefault(key, []).append(value)
        if (step + 1) % 100 == 0 or step + 1 == config.steps:
            log.append({"step": step + 1, **{k: float(np.mean(v)) for k, v in window.items()}})
            window = {}
    return critic.eval(), log


@torch.no_grad()
def values(critic: ActionWrenchCritic, transitions: Transitions, batch_size: int = 512) -> np.ndarray:
    """V(h_t) of every transition: the mean of Q over the policy's own proposals at the tick."""
    data = tensors(transitions)
    out = [critic.value(data["representation"][i:i + batch_size].float(),
                        data["proposals"][i:i + batch_size].float())
           for i in range(0, len(transitions), batch_size)]
    return torch.cat(out).numpy() if out else np.zeros(0)


@torch.no_grad()
def proposed_q(critic: ActionWrenchCritic, transitions: Transitions, batch_size: int = 512) -> np.ndarray:
    """Q(h_t, Y_t) of every transition's proposal (the one its rollout made)."""
    data = tensors(transitions)
    out = [critic.q(data["representation"][i:i + batch_size].float(), data["proposed"][i:i + batch_size].float())
           for i in range(0, len(transitions), batch_size)]
    return torch.cat(out).numpy() if out else np.zeros(0)


def save_critic(critic: ActionWrenchCritic, folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    save_file({k: v.contiguous() for k, v in critic.state_dict().items()}, str(folder / CRITIC_WEIGHTS))
    (folder / CRITIC_CONFIG).write_text(json.dumps(asdict(critic.config), indent=1), encoding="utf-8")


def load_critic(folder: Path) -> ActionWrenchCritic:
    critic = ActionWrenchCritic(CriticConfig(**json.loads((folder / CRITIC_CONFIG).read_text(encoding="utf-8"))))
    critic.load_state_dict(load_file(str(folder / CRITIC_WEIGHTS)))
    return critic.eval()
