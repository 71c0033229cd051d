"""Named policies: which backend and checkpoint each policy slot (coarse, refinement) runs, picked by one name.

``facet0 cell check --policy NAME`` and ``facet0 run --policy NAME`` resolve a name of :data:`POLICIES`
with :func:`resolve_policy` into a :class:`ResolvedPolicy` (backends by registry name, checkpoints as
absolute paths); the runtime turns that into the policy nodes' ``backend`` / ``checkpoint`` parameters.
A checkpoint is a folder: a path, or the name of one shipped under :func:`checkpoints_dir`. Loads no
torch, rclpy or mujoco: listing or resolving a policy imports no backend.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from facet0_sim.registry import Registry

DEFAULT_POLICY = "scripted"  # what the commands run without --policy (flipped to "learned" once checkpoints ship)
DEFAULT_LEARNED = "align"  # the policy "learned" stands for
BUILD_HINT = "build it with `make train`"
SLOTS = ("coarse", "refinement")
# s each learned coarse chunk runs before the next: replaced at every 10 Hz decision, the chunks' slow first rows
# stalled the arm above the part in closed loop (docs/policy.md)
LEARNED_EXECUTION_HORIZON_S = 0.5
RL_GUIDANCE_SCALE = 1.0  # s the value-refined policies run at (params/refine/update.yaml's guidance_scale)


@dataclass(frozen=True)
class PolicyPreset:
    """A named policy: a backend and checkpoint per slot.

    Args:
        name: the name ``--policy`` takes.
        coarse_backend, refinement_backend: registry names (entry-point group facet0.policy_backends).
        coarse_checkpoint, refinement_checkpoint: "" for a backend without weights, else a shipped
            checkpoint folder's name (under :func:`checkpoints_dir`) or a path.
        description: one line for listings.
        alias_of: the preset this name stands for ("" for none); an alias carries its target's slots.
        execution_horizon_s: s each coarse chunk runs before the next replaces it (the coarse node's
            ``execution_horizon_s``; 0: a new chunk at every decision).
        guidance_scale: s of classifier-free guidance (the coarse node's ``guidance_scale``; 0: unguided).
        privileged: a learned policy that reads the privileged ``/sim/expert_view`` (the state student): an upper
            bound for the image policy, marked so in every report, never the default or ``learned``.
    """

    name: str
    coarse_backend: str
    coarse_checkpoint: str
    refinement_backend: str
    refinement_checkpoint: str
    description: str
    alias_of: str = ""
    execution_horizon_s: float = 0.0
    guidance_scale: float = 0.0
    privileged: bool = False

    def __post_init__(self) -> None:
        for field in ("name", "coarse_backend", "refinement_backend"):
            if not getattr(self, field):
                raise ValueError(f"PolicyPreset.{field} is empty")


@dataclass(frozen=True)
class ResolvedPolicy:
    """A policy ready to run: backends by registry name, checkpoints as absolute paths ("" for none).

    Args:
        name: the name asked for; alias_of: the preset it stands for ("" when it is one itself).
        execution_horizon_s: s each coarse chunk runs before the next replaces it.
        guidance_scale: s of classifier-free guidance of the coarse policy (0: unguided).
    """

    name: str
    alias_of: str
    coarse_backend: str
    coarse_checkpoint: str
    refinement_backend: str
    refinement_checkpoint: str
    description: str = ""
    execution_horizon_s: float = 0.0
    guidance_scale: float = 0.0
    privileged: bool = False

    @property
    def label(self) -> str:
        """The name as reports print it: ``learned -> align`` for an alias, `` (s = 1.5)`` for a guided one,
        `` [privileged]`` for a learned policy on the privileged view."""
        name = f"{self.name} -> {self.alias_of}" if self.alias_of else self.name
        name = f"{name} (s = {self.guidance_scale:g})" if self.guidance_scale else name
        return f"{name} [privileged]" if self.privileged else name

    def backends(self) -> dict[str, str]:
        """Slot -> backend name."""
        return {"coarse": self.coarse_backend, "refinement": self.refinement_backend}

    def report_fields(self) -> dict[str, Any]:
        """What a results table or JSON says about the policy: its label and both checkpoints."""
        return {"policy": self.label, "checkpoint": self.coarse_checkpoint,
                "refinement_checkpoint": self.refinement_checkpoint, "privileged": self.privileged}


def _alias(name: str, target: PolicyPreset, description: str) -> PolicyPreset:
    return dataclasses.replace(target, name=name, description=description, alias_of=target.name)


def _presets() -> Registry[PolicyPreset]:
    registry: Registry[PolicyPreset] = Registry("policy")
    learned = {"execution_horizon_s": LEARNED_EXECUTION_HORIZON_S}
    for preset in (
        PolicyPreset("scripted", "scripted", "", "scripted", "",
                     "the force-aware scripted expert in both slots (privileged /sim/expert_view)"),
        PolicyPreset("align", "flow", "align_coarse", "flow-refine", "align_refine",
                     "the learned coarse flow policy and the learned refinement", **learned),
        PolicyPreset("align-coarse-only", "flow", "align_coarse", "passthrough", "",
                     "ablation: the learned coarse policy, its chunk passed through unrefined", **learned),
        PolicyPreset("align-action-only", "flow", "action_only_coarse", "flow-refine", "align_refine",
                     "ablation: a coarse policy trained on the action columns only, then the learned refinement",
                     **learned),
        PolicyPreset("align-wrench-input", "flow", "wrench_input_coarse", "flow-refine", "align_refine",
                     "ablation: a coarse policy given the wrench history as input, then the learned refinement",
                     **learned),
        PolicyPreset("rl", "flow", "rl_coarse", "flow-refine", "align_refine",
                     "align after a round of value-guided refinement (contact-selective credit, guided at s = 1)",
                     **learned, guidance_scale=RL_GUIDANCE_SCALE),
        PolicyPreset("rl-awr", "flow", "rl_awr_coarse", "flow-refine", "align_refine",
                     "baseline: align refined on the same rollouts by advantage-weighted regression", **learned),
        PolicyPreset("state", "flow-state", "state_coarse", "passthrough", "",
                     "privileged learned: the state student on the privileged /sim/expert_view (no views), its "
                     "chunk passed through; an upper bound for the image policy", privileged=True),
        PolicyPreset("rl-vision-critic", "flow", "rl_vision_critic_coarse", "flow-refine", "align_refine",
                     "baseline: as rl, its critic reading vision and state but not the wrench columns",
                     **learned, guidance_scale=RL_GUIDANCE_SCALE),
    ):
        registry.register(preset.name, preset)
    if registry.get(DEFAULT_LEARNED).privileged:
        raise ValueError(f"DEFAULT_LEARNED = {DEFAULT_LEARNED!r} is privileged: `learned` names a deployable policy")
    registry.register("learned", _alias("learned", registry.get(DEFAULT_LEARNED),
                                        f"the default learned policy (an alias of {DEFAULT_LEARNED!r})"))
    return registry


POLICIES: Registry[PolicyPreset] = _presets()


def checkpoints_dir() -> Path:
    """The shipped checkpoint folders (package data of facet0_policy)."""
    return Path(__file__).resolve().parent / "checkpoints"


def resolve_checkpoint(value: str, policy: str = "", slot: str = "") -> str:
    """The absolute path of a checkpoint: "" stays "", an existing path is used, else a shipped folder's name.

    Args:
        value: "", a path (absolute, or relative to the working directory), or a name under checkpoints_dir().
        policy, slot: for the error message.

    Raises:
        FileNotFoundError: neither a path nor a shipped checkpoint; names the policy, the slot, where it
            looked and how to build it.
    """
    if not value:
        return ""
    path = Path(value).expanduser()
    if path.exists():
        return str(path.resolve())
    shipped = checkpoints_dir() / value
    if shipped.exists():
        return str(shipped.resolve())
    owner = f"policy {policy!r}, {slot} slot" if policy else f"{slot} slot" if slot else "checkpoint"
    available = sorted(p.name for p in checkpoints_dir().iterdir()) if checkpoints_dir().is_dir() else []
    have = f"shipped: {', '.join(available)}" if available else "none are shipped yet"
    raise FileNotFoundError(
        f"{owner}: checkpoint {value!r} not found: no such path ({path.absolute()}) and no shipped checkpoint "
        f"{shipped} ({have}); {BUILD_HINT}, or pass its folder with --{_flag(slot)}")


def _flag(slot: str) -> str:
    return "refinement-checkpoint" if slot == "refinement" else "checkpoint"


def resolve_policy(name: str, checkpoint: str | None = None,
                   refinement_checkpoint: str | None = None) -> ResolvedPolicy:
    """The policy ``name`` with its checkpoints found.

    Args:
        name: a name of POLICIES (an alias resolves to its target's slots and keeps its own name).
        checkpoint: replaces the coarse slot's checkpoint (None: the preset's).
        refinement_checkpoint: replaces the refinement slot's checkpoint (None: the preset's).

    Raises:
        KeyError: an unknown name (listing the names, suggesting the closest).
        ValueError: a checkpoint given for a slot whose backend has no weights.
        FileNotFoundError: a checkpoint that is neither a path nor shipped (see resolve_checkpoint).
    """
    preset = POLICIES.get(name)
    values = {}
    for slot, override in (("coarse", checkpoint), ("refinement", refinement_checkpoint)):
        backend, own = getattr(preset, f"{slot}_backend"), getattr(preset, f"{slot}_checkpoint")
        if override is not None and override != "" and not own:
            raise ValueError(f"policy {name!r}: the {slot} slot's backend {backend!r} takes no checkpoint "
                             f"(--{_flag(slot)} {override!r}); pick a learned policy ({_learned_names()})")
        values[slot] = resolve_checkpoint(own if override is None else override, name, slot)
    return ResolvedPolicy(name=preset.name, alias_of=preset.alias_of,
                          coarse_backend=preset.coarse_backend, coarse_checkpoint=values["coarse"],
                          refinement_backend=preset.refinement_backend, refinement_checkpoint=values["refinement"],
                          description=preset.description, execution_horizon_s=preset.execution_horizon_s,
                          guidance_scale=preset.guidance_scale, privileged=preset.privileged)


def _learned_names() -> str:
    return ", ".join(n for n in POLICIES.names() if POLICIES.get(n).coarse_checkpoint)


def require_backends(policy: ResolvedPolicy, registered: Any) -> None:
    """Refuse a policy whose backends are not registered, before anything is built.

    Args:
        policy: the resolved policy.
        registered: the registered backend names (a BackendRegistry, or any container of names).

    Raises:
        KeyError: naming the policy, the slot, the backend and the registered names.
    """
    for slot, backend in policy.backends().items():
        if backend not in registered:
            names = ", ".join(sorted(registered.names() if hasattr(registered, "names") else registered))
            raise KeyError(f"policy {policy.label!r}: the {slot} slot's backend {backend!r} is not registered "
                           f"(registered: {names or 'none'}); install the package that provides it "
                           "(entry-point group facet0.policy_backends, then pip install -e .)")

