"""Whether a dataset's labels can be learned: a fixed MLP from the privileged state to label rows, per sub-goal.

Per task and sub-goal, for each scored row k of the target chunk: the labels' spread, and the held-out
residual of a small MLP (``FitConfig``: two hidden layers of 256, standardised inputs and outputs, fixed
seed and epochs) fitted on the privileged features (:mod:`facet0_policy.data.privileged`), with folds
made of whole episodes (no episode on both sides). The MLP predicts row k relative to the TCP at t
(``p_k - p_t`` and ``log3(R_t^T R_k)``); the residual is the RMS over held-out samples of the position
error (mm) and of the rotation error's angle (degrees). The spread is the RMS distance of the absolute
row from its mean (mm; degrees from the chordal mean rotation), which is what predicting one constant
scores; ``rel`` is the same of the row relative to the TCP. Also the share of stationary samples and
the image-to-state lag per task.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from facet0_policy.data.privileged import LABEL_ROWS, STATIONARY_GRIPPER, STATIONARY_M, Samples, episode_samples
from facet0_policy.data.store import Manifest, StoredEpisode, episode_dir
from facet0_policy.interface import exp3, log3

INPUT_STD_FLOOR = 1e-3  # the smallest input std (m, rotation-matrix entries, flags): no tiny spread is blown up
INPUT_CLIP = 10.0  # standardised inputs are clipped to +-this
Progress = Callable[[Sequence[Any]], Iterable[Any]]


@dataclass(frozen=True)
class FitConfig:
    """The fixed regressor and its protocol.

    Args:
        hidden: units per hidden layer, [1, 4096]; layers: hidden layers, [1, 8].
        epochs: passes over the training folds, [1, 10000]; batch_size: [1, 65536].
        learning_rate: Adam's, cosine-annealed to 0 over the fit, (0, 1].
        folds: folds by episode, [2, 100] (fewer when there are fewer episodes).
        seed: folds, initial weights and batch order.
    """

    hidden: int = 256
    layers: int = 2
    epochs: int = 200
    batch_size: int = 256
    learning_rate: float = 1e-3
    folds: int = 4
    seed: int = 0

    def __post_init__(self) -> None:
        for name, low, high in (("hidden", 1, 4096), ("layers", 1, 8), ("epochs", 1, 10000),
                                ("batch_size", 1, 65536), ("folds", 2, 100)):
            value = getattr(self, name)
            if not low <= value <= high:
                raise ValueError(f"FitConfig.{name} = {value}, allowed [{low}, {high}]")
        if not 0.0 < self.learning_rate <= 1.0:
            raise ValueError(f"FitConfig.learning_rate = {self.learning_rate}, allowed (0, 1]")


def episode_folds(episodes: np.ndarray, folds: int, seed: int) -> np.ndarray:
    """(N,) fold of each sample: the distinct episodes shuffled by ``seed`` and dealt round-robin into
    min(folds, episodes) folds, so that every sample of an episode is in the same fold."""
    names = np.array(sorted(set(episodes.tolist())), dtype=object)
    order = np.random.default_rng(seed).permutation(names.size)
    fold_of = {names[i]: rank % min(folds, names.size) for rank, i in enumerate(order)}
    return np.array([fold_of[e] for e in episodes], np.int64)


def rotation_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(...) rad, the angle of the rotation between (..., 3, 3) rotations ``a`` and ``b``."""
    return np.linalg.norm(log3(np.swapaxes(a, -1, -2) @ b), axis=-1)


def mean_rotation(rotations: np.ndarray) -> np.ndarray:
    """(3, 3) the chordal mean of (N, 3, 3) rotations (the mean matrix projected onto SO(3))."""
    u, _, vt = np.linalg.svd(rotations.mean(axis=0))
    return u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt


def spread(position: np.ndarray, rotation: np.ndarray) -> tuple[float, float]:
    """(mm, degrees): RMS distance of (N, 3) m positions from their mean, RMS angle of (N, 3, 3) rotations from
    their chordal mean (NaN for no rows)."""
    if position.shape[0] == 0:
        return math.nan, math.nan
    metres = np.sqrt(np.mean(np.sum((position - position.mean(axis=0)) ** 2, axis=1)))
    radians = np.sqrt(np.mean(rotation_angle(mean_rotation(rotation)[None], rotation) ** 2))
    return float(metres * 1e3), float(np.degrees(radians))


def relative_rows(samples: Samples) -> tuple[np.ndarray, np.ndarray]:
    """((N, R, 3) m ``p_k - p_t``, (N, R, 3, 3) ``R_t^T R_k``): each label row relative to the TCP at t."""
    transpose = np.swapaxes(samples.tcp_rotation, -1, -2)[:, None]
    return samples.label - samples.tcp[:, None, :], transpose @ samples.label_rotation


def _standardise(values: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std) per column over the rows where ``mask`` (N, D) holds; std 1 for a constant column."""
    weight = mask.astype(np.float64)
    count = np.maximum(weight.sum(axis=0), 1.0)
    mean = (values * weight).sum(axis=0) / count
    std = np.sqrt((((values - mean) ** 2) * weight).sum(axis=0) / count)
    return mean, np.where(std > 1e-9, std, 1.0)


def fit_predict(x_train: np.ndarray, y_train: np.ndarray, mask_train: np.ndarray, x_test: np.ndarray,
                config: FitConfig, seed: int) -> np.ndarray:
    """(M, D) the MLP's predictions for ``x_test`` after fitting ``x_train`` (N, F) to ``y_train`` (N, D) by masked
    MSE (``mask_train`` (N, D): the entries that count), in ``y``'s units.

    Inputs are standardised on the training rows (std at least INPUT_STD_FLOOR) and clipped to +-INPUT_CLIP: a
    held-out episode outside the training range (a part grasped turned over, where a rotation entry that was
    1 +- 1e-9 in training reads -1) would otherwise send the MLP a billion standard deviations out. Outputs are
    standardised on the training rows' valid entries.
    """
    import torch  # noqa: PLC0415 (torch only when a fit runs: the dataset tools load without it)

    x_mean, x_std = _standardise(x_train, np.ones_like(x_train, bool))
    x_std = np.maximum(x_std, INPUT_STD_FLOOR)

    def inputs(values: np.ndarray) -> Any:
        return torch.as_tensor(np.clip((values - x_mean) / x_std, -INPUT_CLIP, INPUT_CLIP), dtype=torch.float32)

    y_mean, y_std = _standardise(y_train, mask_train)
    x = inputs(x_train)
    y = torch.as_tensor(np.where(mask_train, (y_train - y_mean) / y_std, 0.0), dtype=torch.float32)
    m = torch.as_tensor(mask_train, dtype=torch.float32)
    torch.manual_seed(seed)
    sizes = [x.shape[1]] + [config.hidden] * config.layers
    layers: list[torch.nn.Module] = []
    for width_in, width_out in zip(sizes[:-1], sizes[1:]):
        layers += [torch.nn.Linear(width_in, width_out), torch.nn.ReLU()]
    model = torch.nn.Sequential(*layers, torch.nn.Linear(sizes[-1], y.shape[1]))
    steps_per_epoch = math.ceil(x.shape[0] / config.batch_size)
    optimiser = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, config.epochs * steps_per_epoch)
    generator = torch.Generator().manual_seed(seed)
    for _ in range(config.epochs):
        for batch in torch.randperm(x.shape[0], generator=generator).split(config.batch_size):
            weight = m[batch]
            loss = (((model(x[batch]) - y[batch]) ** 2) * weight).sum() / weight.sum().clamp(min=1.0)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            schedule.step()
    with torch.no_grad():
        output = model(inputs(x_test)).numpy()
    return output.astype(np.float64) * y_std + y_mean


def _targets(samples: Samples) -> tuple[np.ndarray, np.ndarray]:
    """((N, R * 6) ``[p_k - p_t | log3(R_t^T R_k)]`` per row, (N, R * 6) the row's action mask per entry)."""
    offset, rotation = relative_rows(samples)
    values = np.concatenate([offset, log3(rotation)], axis=2)
    mask = np.repeat(samples.label_valid[:, :, None], 6, axis=2)
    return values.reshape(len(samples), -1), mask.reshape(len(samples), -1)


def _residuals(samples: Samples, predicted: np.ndarray) -> list[tuple[float, float]]:
    """Per row: (RMS position error mm, RMS rotation error degrees) of the held-out predictions (N, R * 6)."""
    offset, rotation = relative_rows(samples)
    predicted = predicted.reshape(len(samples), -1, 6)
    out = []
    for row in range(offset.shape[1]):
        valid = samples.label_valid[:, row] & np.all(np.isfinite(predicted[:, row]), axis=1)
        if not valid.any():
            out.append((math.nan, math.nan))
            continue
        position = np.linalg.norm(predicted[valid, row, :3] - offset[valid, row], axis=1)
        angle = rotation_angle(exp3(predicted[valid, row, 3:]), rotation[valid, row])
        out.append((float(np.sqrt(np.mean(position ** 2)) * 1e3), float(np.degrees(np.sqrt(np.mean(angle ** 2))))))
    return out


@dataclass(frozen=True)
class _Fit:
    """One fit: the group's key (task, sub-goal index) and the fold held out."""

    key: tuple[str, int]
    fold: int


def _groups(samples: Samples) -> dict[tuple[str, int], Samples]:
    """(task, sub-goal index) -> its samples, sorted by key."""
    keys = sorted(set(zip(samples.task.tolist(), samples.subgoal.tolist())))
    return {(t, g): samples.select((samples.task == t) & (samples.subgoal == g)) for t, g in keys}


def _row_report(group: Samples, residuals: list[tuple[float, float]], rows: tuple[int, ...]) -> dict[str, Any]:
    offset, relative = relative_rows(group)
    out = {}
    for r, row in enumerate(rows):
        valid = group.label_valid[:, r]
        absolute = spread(group.label[valid, r], group.label_rotation[valid, r])
        rel = spread(offset[valid, r], relative[valid, r])
        out[str(row)] = {"samples": int(valid.sum()), "spread_mm": absolute[0], "spread_deg": absolute[1],
                         "rel_spread_mm": rel[0], "rel_spread_deg": rel[1], "residual_mm": residuals[r][0],
                         "residual_deg": residuals[r][1],
                         "ratio_mm": _ratio(residuals[r][0], absolute[0]),
                         "ratio_deg": _ratio(residuals[r][1], absolute[1]),
                         "ratio_rel_mm": _ratio(residuals[r][0], rel[0]),
                         "ratio_rel_deg": _ratio(residuals[r][1], rel[1])}
    return out


def _ratio(residual: float, spread_: float) -> float:
    return residual / spread_ if spread_ > 0 else math.nan


def _lag_report(samples: Samples) -> dict[str, Any]:
    """Per task: the image-to-state lag (ms) over all samples and per episode (p50, max)."""
    out: dict[str, Any] = {}
    for task in sorted(set(samples.task.tolist())):
        of_task = samples.select(samples.task == task)
        per_episode = {e: of_task.lag_s[of_task.episode == e] * 1e3 for e in sorted(set(of_task.episode.tolist()))}
        medians = [float(np.median(v)) for v in per_episode.values()]
        out[task] = {"p50_ms": float(np.median(of_task.lag_s) * 1e3), "max_ms": float(of_task.lag_s.max() * 1e3),
                     "episode_p50_min_ms": min(medians), "episode_p50_max_ms": max(medians),
                     "episodes": {e: {"p50_ms": float(np.median(v)), "max_ms": float(v.max())}
                                  for e, v in per_episode.items()}}
    return out


def learnability(samples: Samples, config: FitConfig = FitConfig(), rows: tuple[int, ...] = LABEL_ROWS,
                 progress: Progress | None = None) -> dict[str, Any]:
    """The report on ``samples``: per (task, sub-goal) the spread and held-out residual of each row, the share
    of stationary samples; per task the image-to-state lag.

    Args:
        samples: the samples (all tasks); their label rows are ``rows``.
        config: the regressor and its folds.
        progress: wraps the list of fits (one per group and fold) to show progress (e.g. tqdm).
    """
    groups = _groups(samples)
    folds = {key: episode_folds(g.episode, config.folds, config.seed) for key, g in groups.items()}
    targets = {key: _targets(g) for key, g in groups.items()}
    predicted = {key: np.full(t[0].shape, np.nan) for key, t in targets.items()}
    fits = [_Fit(key, int(fold)) for key in groups for fold in np.unique(folds[key]) if np.unique(folds[key]).size > 1]
    for fit in (progress or list)(fits):
        train, test = folds[fit.key] != fit.fold, folds[fit.key] == fit.fold
        values, mask = targets[fit.key]
        features = groups[fit.key].features
        predicted[fit.key][test] = fit_predict(features[train], values[train], mask[train], features[test], config,
                                               config.seed + fit.fold)
    report = []
    for (task, index), group in groups.items():
        report.append({"task": task, "subgoal": int(index), "verb": str(group.verb[0]), "samples": len(group),
                       "episodes": len(set(group.episode.tolist())), "folds": int(np.unique(folds[task, index]).size),
                       "stationary_share": float(group.stationary.mean()),
                       "rows": _row_report(group, _residuals(group, predicted[task, index]), rows)})
    return {"config": asdict(config), "rows": list(rows), "features": int(samples.features.shape[1]),
            "stationary": {"position_mm": STATIONARY_M * 1e3, "gripper": STATIONARY_GRIPPER},
            "groups": report, "lag": _lag_report(samples)}


def dataset_samples(root: Path, rows: tuple[int, ...] = LABEL_ROWS,
                    progress: Progress | None = None) -> tuple[Samples, dict[str, int]]:
    """(every built episode's samples with their privileged features, episode id -> samples with no view yet).

    Args:
        root: the dataset directory; its manifest names each episode's bag, which must still be there.
        rows: the target rows to keep.
        progress: wraps the list of episodes.
    """
    parts, without_view = [], {}
    for entry in (progress or list)(Manifest.load(root).built()):
        part, missing = episode_samples(StoredEpisode(episode_dir(root, entry["id"])), rows)
        parts.append(part)
        without_view[entry["id"]] = missing
    if not parts:
        raise ValueError(f"{root}: no built episode to measure")
    return Samples.concatenate(parts), without_view


def _cell(value: float, digits: int = 2) -> str:
    return f"{value:.{digits}f}" if math.isfinite(value) else "-"


def format_report(report: dict[str, Any]) -> str:
    """The report as tables for the terminal (columns: ``facet0 dataset info --help``)."""
    c = report["config"]
    lines = [f"learnability: privileged state ({report['features']} features) -> label rows "
             f"{', '.join(map(str, report['rows']))}; MLP {c['layers']}x{c['hidden']}, {c['folds']} folds by "
             f"episode, {c['epochs']} epochs, seed {c['seed']}",
             f"{'task':<5} {'sub-goal':<11} {'samples':>7} {'eps':>4} {'stat%':>6} {'row':>4} "
             f"{'spread mm':>9} {'rel mm':>7} {'resid mm':>8} {'res/spr':>7} {'res/rel':>7} "
             f"{'spread °':>8} {'rel °':>6} {'resid °':>7} {'res/spr':>7} {'res/rel':>7}"]
    for group in report["groups"]:
        for i, (row, r) in enumerate(group["rows"].items()):
            head = (f"{group['task']:<5} {str(group['subgoal']) + ' ' + group['verb']:<11} {group['samples']:>7d} "
                    f"{group['episodes']:>4d} {100 * group['stationary_share']:>6.1f}") if i == 0 else " " * 37
            lines.append(f"{head} {row:>4} {_cell(r['spread_mm']):>9} {_cell(r['rel_spread_mm']):>7} "
                         f"{_cell(r['residual_mm']):>8} {_cell(r['ratio_mm']):>7} {_cell(r['ratio_rel_mm']):>7} "
                         f"{_cell(r['spread_deg']):>8} {_cell(r['rel_spread_deg']):>6} {_cell(r['residual_deg']):>7} "
                         f"{_cell(r['ratio_deg']):>7} {_cell(r['ratio_rel_deg']):>7}")
    lines.append("image-to-state lag, ms (state stamp - oldest frame's stamp)")
    lines.append(f"{'task':<5} {'episodes':>8} {'p50':>6} {'episode p50 min-max':>20} {'max':>6}")
    for task, lag in report["lag"].items():
        spread_ = f"{lag['episode_p50_min_ms']:.1f}-{lag['episode_p50_max_ms']:.1f}"
        lines.append(f"{task:<5} {len(lag['episodes']):>8d} {lag['p50_ms']:>6.1f} {spread_:>20} {lag['max_ms']:>6.1f}")
    if report.get("samples_without_view"):
        lines.append(f"{report['samples_without_view']} sample(s) left out: no /sim/expert_view yet at their tick")
    return "\n".join(lines)


def report_for_dataset(root: Path, config: FitConfig = FitConfig(), progress: Progress | None = None,
                       episode_progress: Progress | None = None) -> dict[str, Any]:
    """:func:`learnability` on every built episode of a dataset, with the samples that had no view yet."""
    samples, without_view = dataset_samples(root, progress=episode_progress)
    report = learnability(samples, config, progress=progress)
    return {**report, "dataset": str(root), "samples_without_view": int(sum(without_view.values()))}
