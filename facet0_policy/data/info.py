"""``facet0 dataset info``: what a built dataset holds (counts, rejections, column stats, size) and a sample plot."""
from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from facet0_policy.data.sampling import REJECTION_REASONS
from facet0_policy.data.store import Manifest, StoredEpisode, disk_size, episode_dir, split_of
from facet0_policy.interface import CHUNK_COLUMNS, EXECUTABLE_COLUMNS, KINEMATIC_STATE


def _column_stats(values: np.ndarray) -> np.ndarray:
    """(4, D) mean, std, min, max over the rows (NaN for no rows)."""
    if values.shape[0] == 0:
        return np.full((4, values.shape[1]), np.nan)
    return np.stack([values.mean(0), values.std(0), values.min(0), values.max(0)])


def dataset_info(root: Path) -> dict[str, Any]:
    """Counts per task, sub-goal and phase, contact fraction, rejections, column stats and disk size of a dataset."""
    manifest = Manifest.load(root)
    per_task, per_goal, per_phase, episodes, splits, rejected = Counter(), Counter(), Counter(), Counter(), \
        Counter(), Counter()
    actions, wrenches, states, contact = [], [], [], []
    for entry in manifest.built():
        stored = StoredEpisode(episode_dir(root, entry["id"]))
        timeline, info, kept = stored.timeline, stored.info, stored.timeline.accepted
        episodes[info["task"]] += 1
        splits[split_of(info["id"], manifest.val_fraction)] += int(kept.size)
        per_task[info["task"]] += int(kept.size)
        chain = info["subgoals"]
        for index, count in zip(*np.unique(timeline.subgoal_index[kept], return_counts=True)):
            verb = chain[index][0] if 0 <= index < len(chain) else "none"
            per_goal[f"{info['task']} {index} {verb}"] += int(count)
        for phase, count in zip(*np.unique(timeline.phase_id[kept], return_counts=True)):
            per_phase[timeline.phases[phase] if phase >= 0 else "none"] += int(count)
        rejected.update(info["rejected"])
        actions.append(timeline.action[kept][timeline.action_valid[kept]])
        wrench_rows = kept + timeline.history_length - 1
        wrenches.append(timeline.wrench[wrench_rows][timeline.wrench_valid[wrench_rows]])
        states.append(timeline.state[kept])
        contact.append(timeline.contact[kept])
    flags = np.concatenate(contact) if contact else np.zeros(0, bool)
    return {
        "episodes": dict(episodes), "samples_per_task": dict(per_task), "samples_per_subgoal": dict(per_goal),
        "samples_per_phase": dict(per_phase), "samples_per_split": dict(splits),
        "excluded": sum(1 for e in manifest.entries.values() if e["status"] == "excluded"),
        "contact_fraction": float(flags.mean()) if flags.size else float("nan"),
        "rejected": {r: int(rejected[r]) for r in REJECTION_REASONS},
        "target_stats": np.concatenate([_column_stats(np.concatenate(actions or [np.zeros((0, 7))])),
                                        _column_stats(np.concatenate(wrenches or [np.zeros((0, 6))]))], axis=1),
        "state_stats": _column_stats(np.concatenate(states or [np.zeros((0, 7))])),
        "disk_bytes": disk_size(root), "samples": int(sum(per_task.values())),
    }


def _table(title: str, columns: tuple[str, ...], stats: np.ndarray) -> list[str]:
    lines = [title, "  " + " ".join(f"{c:>9s}" for c in ("", *columns))]
    for name, row in zip(("mean", "std", "min", "max"), stats):
        lines.append("  " + " ".join([f"{name:>9s}", *(f"{v:9.4f}" for v in row)]))
    return lines


def format_info(info: dict[str, Any]) -> str:
    """The info as text for the terminal."""
    def counts(title: str, counter: dict[str, int]) -> list[str]:
        return [title] + [f"  {k:<28s} {v:>9d}" for k, v in sorted(counter.items())]

    samples = info["samples"]
    lines = [f"{sum(info['episodes'].values())} episode(s), {samples} samples, {info['excluded']} excluded "
             f"(failed trial), {info['disk_bytes'] / 1e6:.1f} MB on disk "
             f"({info['disk_bytes'] / max(samples, 1) / 1e3:.1f} kB/sample)"]
    lines += counts("episodes per task", info["episodes"]) + counts("samples per task", info["samples_per_task"])
    lines += counts("samples per split", info["samples_per_split"])
    lines += counts("samples per sub-goal", info["samples_per_subgoal"])
    lines += counts("samples per phase", info["samples_per_phase"])
    lines.append(f"contact fraction {info['contact_fraction']:.3f}")
    lines += counts("rejected samples by reason", info["rejected"])
    lines += _table("target columns (actions applied, wrench measured; m, rad, fraction, N, N·m)", CHUNK_COLUMNS,
                    info["target_stats"])
    lines += _table("state", KINEMATIC_STATE, info["state_stats"])
    return "\n".join(lines)


def plot_sample(root: Path, path: Path, index: int | None = None) -> int:
    """Write a PNG of one sample (the three views, the wrench history, the target's action and wrench columns);
    returns the sample's index.

    Args:
        root: the dataset directory.
        path: the PNG to write.
        index: the sample (of the "all" split); None: the middle one.
    """
    import matplotlib  # noqa: PLC0415 (matplotlib, ~100 ms: only when a plot is drawn)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 (after matplotlib.use("Agg"))

    from facet0_policy.data.loader import SampleDataset  # noqa: PLC0415 (torch: only for the plot)

    dataset = SampleDataset(root, "all")
    if len(dataset) == 0:
        raise ValueError(f"{root}: no samples to plot")
    index = len(dataset) // 2 if index is None else index
    sample = dataset.sample(index)
    figure = plt.figure(figsize=(14, 8))
    views = dataset.config.views
    for i, view in enumerate(views):
        axis = figure.add_subplot(3, len(views), i + 1)
        axis.imshow(sample["images"][view])
        axis.set_title(view)
        axis.axis("off")
    _lines(figure.add_subplot(3, 1, 2), sample["wrench_history"], sample["wrench_history_mask"],
           CHUNK_COLUMNS[EXECUTABLE_COLUMNS:], f"wrench history (K ticks to t), N, N·m — {sample['episode']} "
           f"t={sample['time_s']:.3f} s, {sample['verb']} / {sample['phase']}")
    axis = figure.add_subplot(3, 2, 5)
    _lines(axis, sample["target"][:, :EXECUTABLE_COLUMNS], sample["action_mask"], CHUNK_COLUMNS[:EXECUTABLE_COLUMNS],
           "target actions (rows t..t+H-1)")
    _lines(figure.add_subplot(3, 2, 6), sample["target"][:, EXECUTABLE_COLUMNS:], sample["wrench_mask"],
           CHUNK_COLUMNS[EXECUTABLE_COLUMNS:], "target wrenches (t+1..t+H)")
    figure.subplots_adjust(hspace=0.35, wspace=0.15, left=0.04, right=0.98, top=0.95, bottom=0.05)
    figure.savefig(path, dpi=80)
    plt.close(figure)
    return index


def _lines(axis: Any, values: np.ndarray, mask: np.ndarray, names: tuple[str, ...], title: str) -> None:
    masked = np.where(mask[:, None], values, np.nan)
    for column, name in enumerate(names):
        axis.plot(masked[:, column], label=name)
    axis.set_title(title, fontsize=9)
    axis.legend(fontsize=7, ncol=len(names))
