"""Training the FACET bottleneck and the local actor on adaptation data, and the adapted actor's folder.

An adapted folder (what the ``local-actor`` backend loads) holds ``adapt.json`` (the actor's config, the task box,
the frozen coarse checkpoint it reads h^c and the normalisation from, the exploration noise), ``actor.safetensors``
and ``bottleneck.safetensors``; the TD3 critics are saved beside them for the next online batch
(``critics.safetensors``) but are not part of the deployed policy.

The bottleneck is the refined coarse checkpoint's where a ``facet0 refine`` round saved one beside it
(:func:`save_frozen_bottleneck`: fitted at the end of refinement, frozen); adaptation then trains the actor alone.
Without one it is fitted on the adaptation's demonstrations and counts among the trained parameters.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from facet0_policy.adapt.actor import ActorInput, Batch, FacetBottleneck, LocalActor, LocalActorConfig, from_box
from facet0_policy.adapt.data import TASK_MASK, AdaptationData
from facet0_policy.adapt.td3 import LocalAdaptation

ADAPT_FILE = "adapt.json"
FROZEN_BOTTLENECK, FROZEN_BOTTLENECK_CONFIG = "bottleneck.safetensors", "bottleneck.json"  # in a coarse checkpoint


@dataclass(frozen=True)
class AdaptedActor:
    """The deployable parts: the bottleneck, the actor, the box and where h^c comes from."""

    config: LocalActorConfig
    bottleneck: FacetBottleneck
    actor: LocalActor
    a_min: np.ndarray
    a_max: np.ndarray
    coarse_checkpoint: str
    exploration_std: float = 0.0  # Gaussian noise on the normalised action while collecting (0: deployment)
    bottleneck_frozen: bool = False  # the coarse checkpoint's (refinement's), not fitted by this adaptation

    def save(self, folder: Path, learner: LocalAdaptation | None = None) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        save_file({k: v.contiguous() for k, v in self.actor.state_dict().items()}, str(folder / "actor.safetensors"))
        save_file({k: v.contiguous() for k, v in self.bottleneck.state_dict().items()},
                  str(folder / "bottleneck.safetensors"))
        if learner is not None:
            critics = {f"critic.{k}": v for k, v in learner.critic.state_dict().items()}
            critics.update({f"target_critic.{k}": v for k, v in learner.target_critic.state_dict().items()})
            critics.update({f"target_actor.{k}": v for k, v in learner.target_actor.state_dict().items()})
            save_file({k: v.contiguous() for k, v in critics.items()}, str(folder / "critics.safetensors"))
        meta = {"config": asdict(self.config), "a_min": self.a_min.tolist(), "a_max": self.a_max.tolist(),
                "coarse_checkpoint": self.coarse_checkpoint, "exploration_std": self.exploration_std,
                "bottleneck_frozen": self.bottleneck_frozen}
        (folder / ADAPT_FILE).write_text(json.dumps(meta, indent=1) + "\n", encoding="utf-8")

    @classmethod
    def load(cls, folder: Path) -> AdaptedActor:
        folder = Path(folder)
        if not (folder / ADAPT_FILE).is_file():
            raise FileNotFoundError(f"{folder}: no {ADAPT_FILE}: not an adapted actor's folder (facet0 adapt)")
        meta = json.loads((folder / ADAPT_FILE).read_text(encoding="utf-8"))
        config = LocalActorConfig(**meta["config"])
        actor, bottleneck = LocalActor(config), FacetBottleneck(config.representation_width, config.facet_width)
        actor.load_state_dict(load_file(str(folder / "actor.safetensors")))
        bottleneck.load_state_dict(load_file(str(folder / "bottleneck.safetensors")))
        return cls(config, bottleneck.eval(), actor.eval(), np.array(meta["a_min"]), np.array(meta["a_max"]),
                   meta["coarse_checkpoint"], float(meta.get("exploration_std", 0.0)),
                   bool(meta.get("bottleneck_frozen", False)))

    def with_exploration(self, std: float) -> AdaptedActor:
        return replace(self, exploration_std=std)

    @property
    def trained_modules(self) -> list[torch.nn.Module]:
        """What the adaptation trained: the actor, and the bottleneck unless it came frozen with the checkpoint."""
        return [self.actor] if self.bottleneck_frozen else [self.actor, self.bottleneck]

    @property
    def frozen_modules(self) -> list[torch.nn.Module]:
        """What it deploys untrained besides the coarse model: the bottleneck where it came frozen."""
        return [self.bottleneck] if self.bottleneck_frozen else []


def save_frozen_bottleneck(bottleneck: FacetBottleneck, checkpoint: Path) -> None:
    """E_z beside a coarse checkpoint's files (its widths in FROZEN_BOTTLENECK_CONFIG), for adaptation to read."""
    widths = {"representation_width": bottleneck.encoder[1].in_features,
              "facet_width": bottleneck.encoder[-1].out_features}
    save_file({k: v.contiguous() for k, v in bottleneck.state_dict().items()}, str(checkpoint / FROZEN_BOTTLENECK))
    (checkpoint / FROZEN_BOTTLENECK_CONFIG).write_text(json.dumps(widths) + "\n", encoding="utf-8")


def load_frozen_bottleneck(checkpoint: Path, config: LocalActorConfig) -> FacetBottleneck | None:
    """The coarse checkpoint's frozen E_z, or None where it has none; ValueError if its widths are not
    ``config``'s."""
    checkpoint = Path(checkpoint)
    if not (checkpoint / FROZEN_BOTTLENECK).is_file():
        return None
    widths = json.loads((checkpoint / FROZEN_BOTTLENECK_CONFIG).read_text(encoding="utf-8"))
    wanted = {"representation_width": config.representation_width, "facet_width": config.facet_width}
    if widths != wanted:
        raise ValueError(f"{checkpoint}: its frozen bottleneck is {widths}, the local actor's config wants {wanted}")
    bottleneck = FacetBottleneck(config.representation_width, config.facet_width)
    bottleneck.load_state_dict(load_file(str(checkpoint / FROZEN_BOTTLENECK)))
    return bottleneck.eval().requires_grad_(False)


def load_learner(folder: Path, adapted: AdaptedActor, seed: int = 0) -> LocalAdaptation:
    """The TD3 learner of ``adapted``, its critics and targets restored from ``folder`` where saved."""
    learner = LocalAdaptation(adapted.config, seed)
    learner.actor.load_state_dict(adapted.actor.state_dict())
    learner.target_actor.load_state_dict(adapted.actor.state_dict())
    path = folder / "critics.safetensors"
    if path.is_file():
        saved = load_file(str(path))
        for prefix, module in (("critic.", learner.critic), ("target_critic.", learner.target_critic),
                               ("target_actor.", learner.target_actor)):
            module.load_state_dict({k[len(prefix):]: v for k, v in saved.items() if k.startswith(prefix)})
    return learner


def train_bottleneck(representation: np.ndarray, config: LocalActorConfig, steps: int = 500, seed: int = 0
                     ) -> FacetBottleneck:
    """E_z fitted by reconstruction on ``representation`` (N, D), then frozen."""
    torch.manual_seed(seed)
    bottleneck = FacetBottleneck(config.representation_width, config.facet_width)
    optimiser = torch.optim.Adam(bottleneck.parameters(), lr=1e-3)
    h = torch.from_numpy(np.asarray(representation, np.float32))
    generator = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        rows = torch.randint(0, len(h), (min(256, len(h)),), generator=generator)
        loss = bottleneck.reconstruction_loss(h[rows])
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()
    return bottleneck.eval().requires_grad_(False)


def _inputs(data: AdaptationData, rows: np.ndarray, facet: torch.Tensor, box: tuple[torch.Tensor, torch.Tensor]
            ) -> ActorInput:
    t = torch.from_numpy
    return ActorInput(facet[rows], t(data.state[rows]).float(), t(data.wrench[rows]).float(),
                      from_box(t(data.reference[rows]).float(), *box))


def train_actor(data: AdaptationData, adapted: AdaptedActor, learner: LocalAdaptation, updates: int,
                batch_size: int = 128, seed: int = 0) -> list[dict[str, float]]:
    """``updates`` TD3 updates of ``learner`` on ``data`` (the BC term on its behaviour-cloning rows); the actor's
    weights are copied into ``adapted.actor``. Returns the loss log (one row per 100 updates)."""
    with torch.no_grad():
        facet = adapted.bottleneck(torch.from_numpy(data.representation).float())
    box = (torch.from_numpy(adapted.a_min).float(), torch.from_numpy(adapted.a_max).float())
    trainable = np.flatnonzero((data.next_row >= 0) | data.done)
    cloned = np.flatnonzero(data.behaviour_cloning)
    rng = np.random.default_rng(seed)
    mask = torch.from_numpy(TASK_MASK)
    log, window = [], {}
    for step in range(updates):
        rows = rng.choice(trainable, batch_size)
        after = np.where(data.next_row[rows] >= 0, data.next_row[rows], rows)
        bc = rng.choice(cloned, batch_size) if len(cloned) else None
        batch = Batch(_inputs(data, rows, facet, box), _inputs(data, after, facet, box),
                      from_box(torch.from_numpy(data.applied[rows]).float(), *box),
                      torch.from_numpy(data.reward[rows]).float(), torch.from_numpy(data.done[rows]),
                      torch.from_numpy(data.next_wrench[rows]).float(),
                      bc_inputs=_inputs(data, bc, facet, box) if bc is not None else None,
                      bc_action=from_box(torch.from_numpy(data.applied[bc]).float(), *box) if bc is not None else None,
                      bc_mask=mask)
        for key, value in learner.update(batch).items():
            window.setdefault(key, []).append(value)
        if (step + 1) % 100 == 0 or step + 1 == updates:
            log.append({"update": learner.updates, **{k: float(np.mean(v)) for k, v in window.items()}})
            window = {}
    adapted.actor.load_state_dict(learner.actor.state_dict())
    return log
