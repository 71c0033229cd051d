"""The coarse action–wrench policy: a vision–language prefix, an action expert that generates the H x 16
relative chunk [A | W_hat] by flow matching, and a semantic path that answers "current sub-task" and
"next instruction" from the prefix alone.

Streams and what each reads (the paper's Fig. 1(b)):

- **prefix**: the three views' tokens and the task instruction's tokens, bidirectional;
- **condition** (action expert): W_h = E_w(history), E_s(state) and the current sub-goal, reading the prefix;
- **chunk** (action expert): the noised chunk X_tau with the flow time, reading prefix and condition;
- **answer** (semantic path): the answer tokens, reading the prefix and, causally, earlier answer tokens.

The prefix never reads the other streams, and the two paths never read each other's targets; the
state and the wrench reach the action expert only. Per decision the prefix and condition are
encoded once (:meth:`CoarsePolicyModel.context`); each flow step runs only the chunk stream.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from facet0_policy.interface.scene import SCENE_GROUPS
from facet0_policy.model.config import ACTION_WIDTH, RELATIVE_WIDTH, STATE_FEATURES, CoarseModelConfig
from facet0_policy.model.flow import euler_integrate, interpolate, masked_mse, sample_tau
from facet0_policy.model.inputs import VERB_IDS
from facet0_policy.model.layers import Block, ImageEncoder, WrenchEncoder, mlp, time_embedding

Batch = dict[str, Tensor]


@dataclass
class Context:
    """What one decision's flow steps share: per depth, the keys and values the chunk stream reads."""

    keys_values: list[tuple[Tensor, Tensor]]
    valid: Tensor  # (B, M) bool, the context tokens that may be attended (instruction padding is not)

    def repeat(self, count: int) -> Context:
        """Each decision's context ``count`` times in a row (B * count): for several flows from one encoding."""
        return Context([(k.repeat_interleave(count, 0), v.repeat_interleave(count, 0)) for k, v in self.keys_values],
                       self.valid.repeat_interleave(count, 0))


@dataclass(frozen=True)
class Guidance:
    """Classifier-free guidance at inference: the instruction with the positive tag, and the scale s >= 0."""

    instruction: Tensor  # (B, L) token ids of the tagged instruction (facet0_policy.model.vocab.tagged)
    scale: float

    def combine(self, unconditional: Tensor, conditional: Tensor) -> Tensor:
        """v_u + s (v_c - v_u)."""
        return unconditional + self.scale * (conditional - unconditional)


def _kv_cat(a: tuple[Tensor, Tensor], b: tuple[Tensor, Tensor]) -> tuple[Tensor, Tensor]:
    return torch.cat([a[0], b[0]], 2), torch.cat([a[1], b[1]], 2)


def _mask(valid: Tensor, queries: int, own: Tensor | None = None) -> Tensor:
    """(B, 1, N, M [+ N]) attention mask: every query sees the valid context keys, then ``own`` (N, N) if given."""
    context = valid[:, None, None, :].expand(-1, 1, queries, -1)
    if own is None:
        return context
    return torch.cat([context, own[None, None].expand(valid.shape[0], 1, -1, -1)], -1)


class CoarsePolicyModel(nn.Module):
    """The coarse policy (see the module docstring).

    Args:
        config: the model's configuration.
    """

    def __init__(self, config: CoarseModelConfig) -> None:
        super().__init__()
        self.config = config
        width, heads, layers = config.width, config.heads, config.prefix_layers
        if config.privileged:  # one token per group of the scene features, in place of the views' tokens
            self.scene_encoders = nn.ModuleList(mlp(size, width, width) for _, size in SCENE_GROUPS)
            self.view_embedding = nn.Parameter(torch.zeros(1, len(SCENE_GROUPS), width))
        else:
            self.image_encoder = ImageEncoder(config)
            self.view_embedding = nn.Parameter(torch.zeros(len(config.views), self.image_encoder.tokens_per_view,
                                                           width))
        self.word_embedding = nn.Embedding(len(config.vocabulary), width)
        self.instruction_position = nn.Parameter(torch.zeros(config.instruction_length, width))
        self.prefix_blocks = nn.ModuleList(Block(width, heads) for _ in range(layers))
        self.state_encoder = mlp(STATE_FEATURES, width, width)
        self.wrench_encoder = WrenchEncoder(config.history_length, width) if config.wrench_input else None
        self.subgoal_embedding = nn.Embedding(config.max_subgoals, width)
        self.verb_embedding = nn.Embedding(len(VERB_IDS), width)
        self.condition_position = nn.Parameter(torch.zeros(3, width))
        self.chunk_width = RELATIVE_WIDTH if config.wrench_target else ACTION_WIDTH
        self.chunk_in = nn.Linear(self.chunk_width, width)
        self.time_mlp = mlp(2 * width, width, width)
        self.row_position = nn.Parameter(torch.zeros(config.horizon, width))
        self.expert_blocks = nn.ModuleList(Block(width, heads, config.expert_width_ratio) for _ in range(layers))
        self.expert_norm = nn.LayerNorm(width)
        self.velocity_out = nn.Linear(width, self.chunk_width)
        self.answer_position = nn.Parameter(torch.zeros(config.answer_length - 1, width))
        self.semantic_blocks = nn.ModuleList(Block(width, heads, config.expert_width_ratio) for _ in range(layers))
        self.semantic_norm = nn.LayerNorm(width)
        self.answer_out = nn.Linear(width, len(config.vocabulary))
        for p in (self.view_embedding, self.instruction_position, self.condition_position, self.row_position,
                  self.answer_position):
            nn.init.normal_(p, std=0.02)

    # ----- parameter groups (each branch has its own optimiser) -----
    def prefix_parameters(self) -> list[nn.Parameter]:
        scene = self.scene_encoders if self.config.privileged else self.image_encoder
        modules = (scene, self.word_embedding, self.prefix_blocks)
        return [self.view_embedding, self.instruction_position, *(p for m in modules for p in m.parameters())]

    def action_parameters(self) -> list[nn.Parameter]:
        """The action–wrench branch: the prefix and the action expert."""
        semantic = {id(p) for p in self.semantic_head_parameters()}
        return [p for p in self.parameters() if id(p) not in semantic]

    def semantic_head_parameters(self) -> list[nn.Parameter]:
        """The semantic path's own parameters."""
        return [self.answer_position, *self.semantic_blocks.parameters(), *self.semantic_norm.parameters(),
                *self.answer_out.parameters()]

    def semantic_parameters(self) -> list[nn.Parameter]:
        """The semantic branch: the prefix and the semantic path."""
        return self.prefix_parameters() + self.semantic_head_parameters()

    # ----- streams -----
    def prefix(self, batch: Batch) -> tuple[list[tuple[Tensor, Tensor]], Tensor]:
        """(per-depth prefix keys and values, (B, M) valid): the views (or the privileged scene) and the task
        instruction."""
        visual = self._scene_tokens(batch)
        b = visual.shape[0]
        words = batch["instruction"]
        tokens = torch.cat([visual.flatten(1, 2), self.word_embedding(words) + self.instruction_position], 1)
        valid = torch.cat([torch.ones(b, visual.shape[1] * visual.shape[2], dtype=torch.bool, device=words.device),
                           words != 0], 1)
        mask = _mask(valid, tokens.shape[1])
        keys_values = []
        for block in self.prefix_blocks:
            tokens, kv = block(tokens, mask=mask)
            keys_values.append(kv)
        return keys_values, valid

    def _scene_tokens(self, batch: Batch) -> Tensor:
        """(B, V, T, width): the views' tokens, or (B, 1, G, width) the scene feature groups' tokens."""
        if self.config.privileged:
            groups = torch.split(batch["scene"], [size for _, size in SCENE_GROUPS], dim=-1)
            tokens = torch.stack([encode(g) for encode, g in zip(self.scene_encoders, groups)], 1)
            return (tokens + self.view_embedding)[:, None]
        images = batch["images"]
        b, v = images.shape[:2]
        return self.image_encoder(images.flatten(0, 1)).view(b, v, -1, self.config.width) + self.view_embedding

    def context(self, batch: Batch, wrench: bool = True) -> Context:
        """The prefix and the action expert's condition tokens [W_h, E_s(state), sub-goal], encoded once.

        ``wrench=False`` leaves W_h out (the others keep their positions): a context that reads no wrench at all, for
        the vision-and-state critic's h; the policy itself was trained with W_h (where it has one) and acts on that.
        """
        prefix, valid = self.prefix(batch)
        condition = [self.state_encoder(batch["state"]).unsqueeze(1),
                     (self.subgoal_embedding(batch["subgoal"]) + self.verb_embedding(batch["verb"])).unsqueeze(1)]
        if self.wrench_encoder is not None and wrench:
            condition.insert(0, self.wrench_encoder(batch["wrench_history"], batch["wrench_history_mask"]))
        first = int(self.wrench_encoder is not None and not wrench)  # W_h's position left empty
        tokens = torch.cat(condition, 1) + self.condition_position[first:first + len(condition)]
        n = tokens.shape[1]
        own = torch.ones(n, n, dtype=torch.bool, device=tokens.device)
        mask = _mask(valid, n, own)
        keys_values = []
        for block, kv in zip(self.expert_blocks, prefix):
            tokens, own_kv = block(tokens, context=kv, mask=mask)
            keys_values.append(_kv_cat(kv, own_kv))
        return Context(keys_values, torch.cat([valid, torch.ones(valid.shape[0], n, dtype=torch.bool,
                                                                 device=valid.device)], 1))

    @staticmethod
    def representation(context: Context) -> Tensor:
        """h^c: (B, width), the last depth's values of the context (the views, the instruction and the condition
        tokens) averaged over its valid tokens; what the Action–Wrench critic reads (``facet0_policy.refine``)."""
        values = context.keys_values[-1][1]  # (B, heads, M, width / heads)
        tokens = values.transpose(1, 2).flatten(2)  # (B, M, width)
        weights = context.valid.to(tokens.dtype)[..., None]
        return (tokens * weights).sum(1) / weights.sum(1).clamp(min=1.0)

    def velocity(self, x: Tensor, tau: Tensor, context: Context) -> Tensor:
        """v_theta(X_tau, tau | h): (B, H, C) -> (B, H, C)."""
        time = time_embedding(tau, self.config.width)[:, None].expand(-1, x.shape[1], -1)
        tokens = self.time_mlp(torch.cat([self.chunk_in(x), time], -1)) + self.row_position
        h = tokens.shape[1]
        own = torch.ones(h, h, dtype=torch.bool, device=x.device)
        mask = _mask(context.valid, h, own)
        for block, kv in zip(self.expert_blocks, context.keys_values):
            tokens, _ = block(tokens, context=kv, mask=mask)
        return self.velocity_out(self.expert_norm(tokens))

    def answer_logits(self, batch: Batch, prefix: list[tuple[Tensor, Tensor]], valid: Tensor) -> Tensor:
        """(B, A - 1, vocabulary) next-token logits of the answer sequence (teacher forcing)."""
        inputs = batch["answer"][:, :-1]
        tokens = self.word_embedding(inputs) + self.answer_position
        n = tokens.shape[1]
        causal = torch.ones(n, n, dtype=torch.bool, device=tokens.device).tril()
        mask = _mask(valid, n, causal)
        for block, kv in zip(self.semantic_blocks, prefix):
            tokens, _ = block(tokens, context=kv, mask=mask)
        return self.answer_out(self.semantic_norm(tokens))

    # ----- losses -----
    def action_wrench_loss(self, batch: Batch, generator: torch.Generator | None = None) -> tuple[Tensor, dict]:
        """L_AW = L_act + lambda_pre L_wr (each normalised by its own mask sum) and its parts (floats); a batch's
        ``weight`` (B,), where present, scales each sample's terms."""
        target = batch["target"][..., : self.chunk_width]
        tau = sample_tau(target.shape[0], self.config.tau_alpha, self.config.tau_beta, generator, target.device)
        noise = torch.randn(target.shape, generator=generator, device=target.device, dtype=target.dtype)
        x, u = interpolate(target, noise, tau)
        v = self.velocity(x, tau, self.context(batch))
        weight = batch.get("weight")  # (B,) 1 + lambda c_t in value refinement (facet0_policy.refine)
        l_act = masked_mse(v[..., :ACTION_WIDTH], u[..., :ACTION_WIDTH], batch["action_mask"], weight)
        parts = {"action": float(l_act.detach())}
        if not self.config.wrench_target:
            return l_act, parts
        l_wr = masked_mse(v[..., ACTION_WIDTH:], u[..., ACTION_WIDTH:], batch["wrench_mask"], weight)
        parts["wrench"] = float(l_wr.detach())
        return l_act + self.config.lambda_pre * l_wr, parts

    def semantic_loss(self, batch: Batch) -> tuple[Tensor, dict]:
        """L_VQA: answer-token cross-entropy, averaged over the answer's non-padding tokens."""
        prefix, valid = self.prefix(batch)
        logits = self.answer_logits(batch, prefix, valid)
        targets = batch["answer"][:, 1:]
        mask = targets != 0
        loss = F.cross_entropy(logits.flatten(0, 1), targets.flatten(), reduction="none").view_as(targets)
        loss = (loss * mask).sum() / mask.sum().clamp(min=1)
        correct = ((logits.argmax(-1) == targets) | ~mask).all(-1).float().mean()
        return loss, {"semantic": float(loss.detach()), "answer_accuracy": float(correct)}

    # ----- inference -----
    @torch.no_grad()
    def sample(self, batch: Batch, steps: int | None = None, generator: torch.Generator | None = None,
               noise_scale: float = 1.0, guidance: Guidance | None = None) -> Tensor:
        """(B, H, 16) normalised relative chunks integrated from ``noise_scale`` times Gaussian noise; the wrench
        columns are 0 for a model without a wrench target.

        With ``guidance`` of scale s > 0, each flow step follows classifier-free guidance,
        v = v_u + s (v_c - v_u): v_u reads ``batch`` (the untagged instruction), v_c the tagged instruction, both
        in one batch of 2B. Without it, or at s = 0, the conditional branch is not computed at all: the
        unconditional policy exactly.
        """
        b = batch["state"].shape[0]
        noise = noise_scale * torch.randn(b, self.config.horizon, self.chunk_width, generator=generator,
                                          device=batch["state"].device)
        guided = guidance is not None and guidance.scale != 0.0
        if guided:
            batch = {k: torch.cat([v, guidance.instruction if k == "instruction" else v]) for k, v in batch.items()}
        context = self.context(batch)

        def velocity(x: Tensor, tau: Tensor) -> Tensor:
            if not guided:
                return self.velocity(x, tau, context)
            return guidance.combine(*self.velocity(x.repeat(2, 1, 1), tau.repeat(2), context).chunk(2))

        y = euler_integrate(velocity, noise, steps or self.config.flow_steps)
        if self.chunk_width < RELATIVE_WIDTH:
            y = torch.cat([y, torch.zeros(*y.shape[:2], RELATIVE_WIDTH - self.chunk_width, device=y.device)], -1)
        return y
