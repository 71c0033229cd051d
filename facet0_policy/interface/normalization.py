"""Per-field normalisation, ``(x - mean) / std`` over the last axis, applied identically in training and in the cell.

A learned backend loads the :class:`Normalizer` saved with its checkpoint (``to_dict`` /
``from_dict``: plain lists, for YAML or JSON beside the weights) and calls
:meth:`Normalizer.observation` on every observation, as the training pipeline does on every
sample, and :meth:`Normalizer.denormalize` on its ``"chunk"`` output, so what the model saw in
training is what it sees in the cell. Fields without stats pass through unchanged.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from facet0_policy.interface.chunk import CHUNK_WIDTH
from facet0_policy.interface.observation import PolicyObservation

# field -> width of its last axis. "chunk" covers the coarse chunk in an observation and a model's output;
# "relative_chunk" the chunk relative to the current position (facet0_policy.data.transforms.RelativeChunk:
# position offset 3, 6-D rotation 6, gripper 1, wrench 6).
RELATIVE_CHUNK_WIDTH = 16
FIELD_WIDTHS: Mapping[str, int] = {"kinematic_state": 7, "wrench_history": 6, "chunk": CHUNK_WIDTH,
                                   "relative_chunk": RELATIVE_CHUNK_WIDTH}
PER_ROW_FIELDS = frozenset({"chunk", "relative_chunk"})  # fields whose stats may be (H, D), one row per chunk row
GROUP_SEPARATOR = "@"  # "relative_chunk@align": a field's stats for one group of samples (a sub-goal's verb)


def group_field(name: str, group: str) -> str:
    """The stats name of field ``name`` for samples of ``group`` (e.g. ``relative_chunk@align``)."""
    return f"{name}{GROUP_SEPARATOR}{group}"


@dataclass(frozen=True, eq=False)
class FieldStats:
    """Mean and standard deviation of one field, per element of its last axis (and, for a chunk, per row).

    Args:
        mean: (D,) in the field's units, or (H, D): one row of stats per chunk row (broadcast against
            (..., H, D) values; a chunk's near rows vary far less than its far ones).
        std: same shape and units, > 0 (a constant element gets ``std_floor`` from :meth:`from_samples`).
    """

    mean: np.ndarray
    std: np.ndarray

    def __post_init__(self) -> None:
        mean, std = np.asarray(self.mean, dtype=np.float64), np.asarray(self.std, dtype=np.float64)
        if mean.ndim not in (1, 2) or mean.shape != std.shape:
            raise ValueError(f"FieldStats: mean {mean.shape}, std {std.shape}, expected the same (D,) or (H, D)")
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(std)) and np.all(std > 0.0)):
            raise ValueError(f"FieldStats: mean {mean.tolist()}, std {std.tolist()}: expected finite, std > 0")
        mean.flags.writeable = std.flags.writeable = False
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "std", std)

    @classmethod
    def from_samples(cls, samples: np.ndarray, std_floor: float = 1e-6) -> FieldStats:
        """Stats over every sample of ``samples`` (..., D): all leading axes are pooled.

        Args:
            samples: (..., D) values, finite.
            std_floor: the smallest std kept (an element constant in the data).
        """
        flat = np.asarray(samples, dtype=np.float64).reshape(-1, np.shape(samples)[-1])
        if flat.shape[0] == 0:
            raise ValueError("FieldStats.from_samples: no samples")
        return cls(flat.mean(axis=0), np.maximum(flat.std(axis=0), std_floor))


@dataclass(frozen=True)
class Normalizer:
    """Field name (of FIELD_WIDTHS) -> stats; ``normalize`` and ``denormalize`` are exact inverses.

    Args:
        stats: the normalised fields; a field may also have stats per group of samples, named
            ``FIELD@GROUP`` (:func:`group_field`; the relative chunk per sub-goal verb, so an align's
            sub-millimetre rows are scaled by their own spread, not a pick's), used where a caller names the group.
    """

    stats: Mapping[str, FieldStats] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        for name, field_stats in self.stats.items():
            field_name = name.split(GROUP_SEPARATOR, 1)[0]
            if field_name not in FIELD_WIDTHS:
                raise ValueError(f"Normalizer: unknown field {name!r}, known: {sorted(FIELD_WIDTHS)} "
                                 f"(each optionally {GROUP_SEPARATOR}GROUP)")
            if field_name != name and field_name not in self.stats:
                raise ValueError(f"Normalizer.{name}: group stats without the field's own {field_name!r}")
            if field_stats.mean.shape[-1] != FIELD_WIDTHS[field_name]:
                raise ValueError(f"Normalizer.{name}: stats of width {field_stats.mean.shape[-1]}, "
                                 f"expected {FIELD_WIDTHS[field_name]}")
            if field_stats.mean.ndim == 2 and field_name not in PER_ROW_FIELDS:
                raise ValueError(f"Normalizer.{name}: per-row stats {field_stats.mean.shape}, allowed only for "
                                 f"{sorted(PER_ROW_FIELDS)}")
        object.__setattr__(self, "stats", dict(self.stats))

    def field_stats(self, name: str, group: str | None = None) -> FieldStats | None:
        """The stats of ``name`` for samples of ``group`` where it has its own, else the field's (None: none)."""
        if group:
            grouped = self.stats.get(group_field(name, group))
            if grouped is not None:
                return grouped
        return self.stats.get(name)

    def groups(self, name: str) -> tuple[str, ...]:
        """The groups ``name`` has stats of its own for."""
        prefix = f"{name}{GROUP_SEPARATOR}"
        return tuple(k[len(prefix):] for k in self.stats if k.startswith(prefix))

    def normalize(self, name: str, values: np.ndarray, group: str | None = None) -> np.ndarray:
        """``(values - mean) / std`` along the last axis (a new array), with ``group``'s stats where it has its own;
        unchanged copy if ``name`` has no stats."""
        values = np.array(values, dtype=np.float64)
        stats = self.field_stats(name, group)
        return values if stats is None else (values - stats.mean) / stats.std

    def denormalize(self, name: str, values: np.ndarray, group: str | None = None) -> np.ndarray:
        """``values * std + mean`` along the last axis (a new array), the inverse of :meth:`normalize`."""
        values = np.array(values, dtype=np.float64)
        stats = self.field_stats(name, group)
        return values if stats is None else values * stats.std + stats.mean

    def observation(self, observation: PolicyObservation) -> PolicyObservation:
        """The observation with its state, wrench history (masked ticks stay 0) and coarse chunk normalised."""
        history = np.where(observation.wrench_mask[:, None],
                           self.normalize("wrench_history", observation.wrench_history), 0.0)
        coarse = observation.coarse_chunk
        return dataclasses.replace(
            observation, kinematic_state=self.normalize("kinematic_state", observation.kinematic_state),
            wrench_history=history, coarse_chunk=None if coarse is None else self.normalize("chunk", coarse))

    def to_dict(self) -> dict[str, dict[str, list[float]]]:
        """{field: {"mean": [...], "std": [...]}}, plain (nested, for per-row stats) lists."""
        return {name: {"mean": s.mean.tolist(), "std": s.std.tolist()} for name, s in self.stats.items()}

    @classmethod
    def from_dict(cls, raw: Mapping[str, Mapping[str, Any]]) -> Normalizer:
        """The inverse of :meth:`to_dict` (ValueError naming a bad field)."""
        stats = {}
        for name, values in raw.items():
            if set(values) != {"mean", "std"}:
                raise ValueError(f"Normalizer.{name}: keys {sorted(values)}, expected ['mean', 'std']")
            stats[name] = FieldStats(np.asarray(values["mean"], dtype=np.float64),
                                     np.asarray(values["std"], dtype=np.float64))
        return cls(stats)
