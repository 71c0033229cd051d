"""The learned policy's cost: backend infer() latency, training steps/s (fp32 vs bf16), and the realtime cell
with the scripted and the learned policy side by side.

Inference and training use the models of ``params/train/align_coarse.yaml`` / ``align_refine.yaml`` (the
``learned`` policy's): the shipped checkpoints when they exist, else an untrained checkpoint of the same
configuration (full size, random weights: the cost of a decision does not depend on the weights).
Training steps run the trainer's own update on synthetic batches of the yaml's batch size. The realtime
cell is bench_cell's run, once per policy; the learned one only with shipped checkpoints.

Shorten a run with FACET0_BENCH_DECISIONS (decisions timed per model, default 200),
FACET0_BENCH_TRAIN_STEPS (timed updates per case, default 10) and FACET0_BENCH_SECONDS (the cell's window).
"""
from __future__ import annotations

import dataclasses
import math
import os
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Mapping

import numpy as np

from bench.bench_cell import CPU_NODES, CellBenchConfig, Figure, run_realtime_cell
from bench.timing import time_us
from facet0_policy.interface import (
    FIELD_WIDTHS,
    VIEWS,
    BackendConfig,
    FieldStats,
    Normalizer,
    PolicyObservation,
    data_ticks,
    make_backend,
)
from facet0_policy.interface.scene import SCENE_WIDTH
from facet0_policy.presets import BUILD_HINT, DEFAULT_LEARNED, POLICIES, resolve_checkpoint, resolve_policy
from facet0_sim.tasks import TASKS
from msg_schemas.share import params_dir

DECISIONS_ENV = "FACET0_BENCH_DECISIONS"
TRAIN_STEPS_ENV = "FACET0_BENCH_TRAIN_STEPS"
DECISIONS = 200
DECISION_WARMUP = 3
THREADS_BUDGET_S = 30.0  # s of timed decisions at 2 threads at most (seen: seconds per decision on a busy machine)
TRAIN_STEPS = 10
TRAIN_WARMUP = 3
TRAIN_BUDGET_S = 30.0  # s of timed updates per case at most
TARGET_MS = {"coarse": 100.0, "refinement": 25.0}  # a decision's budget per slot
SUBGOAL = 2  # RAM's align: the contact-critical sub-goal both models serve
FLIP = np.diag([1.0, -1.0, -1.0])  # the slot's z-down task frame
STATE = np.array([0.5, 0.07, 0.12, math.pi, 0.0, 0.0, 0.3])  # tool down above the slot, the RAM held


def _count(name: str, default: int, environ: Mapping[str, str] = os.environ) -> int:
    """A count from the environment variable ``name`` (``default`` when unset), [1, 100000]."""
    text = environ.get(name)
    if text is None:
        return default
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"{name} = {text!r}, expected a whole number in [1, 100000]") from None
    if not 1 <= value <= 100_000:
        raise ValueError(f"{name} = {value}, allowed [1, 100000]")
    return value


# ----- the models and their checkpoints ---------------------------------------------------------------------

def _slots() -> dict[str, tuple[str, str]]:
    """Slot -> (backend, checkpoint name) of the policy ``learned`` stands for; the checkpoint name is also its
    training config's (``params/train/NAME.yaml``, as ``make train`` builds it)."""
    preset = POLICIES.get(DEFAULT_LEARNED)
    return {"coarse": (preset.coarse_backend, preset.coarse_checkpoint),
            "refinement": (preset.refinement_backend, preset.refinement_checkpoint)}


def _train_config(name: str) -> Any:
    from facet0_policy.train.config import TrainConfig  # noqa: PLC0415 (torch stays out of the module import)

    return TrainConfig.load(params_dir() / "train" / f"{name}.yaml")


def _model_config(train_config: Any) -> Any:
    from facet0_policy.data.config import SampleConfig  # noqa: PLC0415 (torch stays out of the module import)
    from facet0_policy.train.trainer import model_config  # noqa: PLC0415

    return model_config(train_config, SampleConfig())


def unit_normalizer() -> Normalizer:
    """Zero mean, unit std for every field a learned model normalises."""
    from facet0_policy.model.inputs import REQUIRED_STATS  # noqa: PLC0415 (torch stays out of the module import)

    return Normalizer({name: FieldStats(np.zeros(FIELD_WIDTHS[name]), np.ones(FIELD_WIDTHS[name]))
                       for name in REQUIRED_STATS})


def untrained_checkpoint(name: str, folder: Path) -> Path:
    """A checkpoint of ``params/train/NAME.yaml``'s model with random weights and a unit normalizer."""
    import torch  # noqa: PLC0415 (torch stays out of the module import)

    from facet0_policy.checkpoint import save_checkpoint  # noqa: PLC0415
    from facet0_policy.train.trainer import build_model  # noqa: PLC0415

    config = _train_config(name)
    model_config = _model_config(config)
    torch.manual_seed(0)
    model = build_model(model_config)
    return save_checkpoint(folder / name, kind=config.kind, state_dict=model.state_dict(),
                           model_config=model_config.to_dict(), train_config=config.to_dict(),
                           normalizer=unit_normalizer(), dataset=None, step=0)


def checkpoint_for(name: str, work: Path) -> tuple[str, str]:
    """(checkpoint folder, what it is): the shipped one, else an untrained one written under ``work``."""
    try:
        return resolve_checkpoint(name), "shipped checkpoint"
    except FileNotFoundError:
        return str(untrained_checkpoint(name, work)), "untrained: random weights, same config"


# ----- inference ------------------------------------------------------------------------------------------

def decision_observation(history_length: int, image_size: int = 96,
                         coarse_chunk: np.ndarray | None = None) -> PolicyObservation:
    """A decision at RAM's align sub-goal: three fresh frames of noise, the task instruction, 20 N of push held
    over the wrench history, the tool down above the slot (and the coarse chunk to refine, if given)."""
    rng = np.random.default_rng(0)
    now = 100.0
    task = TASKS.get("ram")
    wrench = np.array([0.0, 0.0, -20.0, 0.1, -0.1, 0.0]) + rng.normal(0.0, 0.2, (history_length, 6))
    return PolicyObservation(
        time_s=now, images={v: rng.integers(0, 256, (image_size, image_size, 3), np.uint8) for v in VIEWS},
        image_age_s={v: 0.02 for v in VIEWS}, image_mask=np.ones(len(VIEWS), bool), instruction=task.instruction,
        subgoal=task.subgoals[SUBGOAL], subgoal_index=SUBGOAL, task_rotation=FLIP.copy(),
        kinematic_state=STATE.copy(), state_valid=True, wrench_ticks_s=data_ticks(now, history_length),
        wrench_history=wrench, wrench_mask=np.ones(history_length, bool), coarse_chunk=coarse_chunk, views=VIEWS)


def _latency_figures(label: str, times_us: np.ndarray, target_ms: float, note: str = "") -> list[Figure]:
    target = f"ms (target <= {target_ms:g} ms{note})"
    return [(f"{label} p50", 1e-3 * float(np.median(times_us)), target),
            (f"{label} p99", 1e-3 * float(np.percentile(times_us, 99)), target)]


def inference_figures(decisions: int) -> list[Figure]:
    """Construction, first decision and steady infer() latency of both learned backends at batch 1 on CPU;
    the coarse model also on two torch threads."""
    import torch  # noqa: PLC0415 (torch stays out of the module import)

    from facet0_policy.flow_backend import INFERENCE_THREADS  # noqa: PLC0415

    figures: list[Figure] = []
    coarse_chunk: np.ndarray | None = None
    with tempfile.TemporaryDirectory(prefix="facet0_bench_learned_") as work:
        for slot, (backend_name, checkpoint_name) in _slots().items():
            path, source = checkpoint_for(checkpoint_name, Path(work))
            start = time.perf_counter()
            backend = make_backend(backend_name, BackendConfig(task="ram", checkpoint=path))
            built_ms = 1e3 * (time.perf_counter() - start)
            observation = decision_observation(backend.model_config.history_length, backend.model_config.image_size,
                                               coarse_chunk)
            start = time.perf_counter()
            chunk = backend.infer(observation)
            first_ms = 1e3 * (time.perf_counter() - start)
            decide = lambda _, infer=backend.infer, observation=observation: infer(observation)  # noqa: E731
            times = time_us(decide, decisions, DECISION_WARMUP)
            name = f"{backend_name} ({checkpoint_name})"
            figures += [(f"{name}: construction (load + warm-up)", built_ms, f"ms ({source})"),
                        (f"{name}: first infer() after construction", first_ms, "ms"),
                        *_latency_figures(f"{name}: infer() at {INFERENCE_THREADS} thread", times, TARGET_MS[slot],
                                          f", {times.size} decisions")]
            if slot == "coarse":
                coarse_chunk = chunk  # the refinement refines what the coarse model decided
                torch.set_num_threads(2)
                try:
                    two = time_us(decide, decisions, DECISION_WARMUP, THREADS_BUDGET_S)
                finally:
                    torch.set_num_threads(INFERENCE_THREADS)
                figures += [*_latency_figures(f"{name}: infer() at 2 threads", two, TARGET_MS[slot],
                                              f", {two.size} decisions"),
                            (f"{name}: infer() p50, 2 threads / {INFERENCE_THREADS}",
                             float(np.median(two) / np.median(times)), "(< 1: the second thread helps)")]
        figures += state_student_figures(decisions, Path(work))
    return figures


def state_student_figures(decisions: int, work: Path) -> list[Figure]:
    """infer() latency of the privileged-state student (``--policy state``: the scene features, no views) at batch 1,
    beside the image policy's coarse figures above."""
    preset = POLICIES.get("state")
    path, source = checkpoint_for(preset.coarse_checkpoint, work)
    backend = make_backend(preset.coarse_backend, BackendConfig(task="ram", checkpoint=path))
    scene = np.random.default_rng(0).normal(size=SCENE_WIDTH).astype(np.float32)
    observation = dataclasses.replace(decision_observation(backend.model_config.history_length), images={},
                                      image_age_s={}, image_mask=np.zeros(0, bool), views=(), scene_features=scene)
    times = time_us(lambda _: backend.infer(observation), decisions, DECISION_WARMUP)
    return _latency_figures(f"{preset.coarse_backend} ({preset.coarse_checkpoint}, {source}): infer() at "
                            f"{backend.model_config.flow_steps} flow steps", times, TARGET_MS["coarse"],
                            f", {times.size} decisions")


# ----- training -------------------------------------------------------------------------------------------

def synthetic_batch(model_config: Any, batch_size: int) -> dict[str, Any]:
    """A training batch of ``batch_size`` align samples built through the dataset's own feature path
    (sample_features, to_tensors, the DataLoader's collate): random frames, a chunk that descends 2 cm."""
    from torch.utils.data import default_collate  # noqa: PLC0415 (torch stays out of the module import)

    from facet0_policy.data.loader import to_tensors  # noqa: PLC0415
    from facet0_policy.model.inputs import sample_features  # noqa: PLC0415
    from facet0_policy.model.vocab import Tokenizer  # noqa: PLC0415
    from facet0_policy.train.trainer import _LENGTH_FIELDS  # noqa: PLC0415 (the trainer's own length fields)

    rng = np.random.default_rng(0)
    task = TASKS.get("ram")
    tokenizer, normalizer = Tokenizer(model_config.vocabulary), unit_normalizer()
    lengths = {k: getattr(model_config, k) for k in _LENGTH_FIELDS if hasattr(model_config, k)}
    horizon, history, size = model_config.horizon, model_config.history_length, model_config.image_size
    rows = np.tile(np.concatenate([STATE, [0.0, 0.0, -20.0, 0.0, 0.0, 0.0]]), (horizon, 1))
    rows[:, 2] -= np.linspace(0.0, 0.02, horizon)
    samples = []
    for _ in range(batch_size):
        sample = {"images": {v: rng.integers(0, 256, (size, size, 3), np.uint8) for v in model_config.views},
                  "state": STATE + rng.normal(0.0, 1e-3, 7), "wrench_history": rng.normal(0.0, 5.0, (history, 6)),
                  "wrench_history_mask": np.ones(history, bool), "target": rows + rng.normal(0.0, 1e-3, rows.shape),
                  "action_mask": np.ones(horizon, bool), "wrench_mask": np.ones(horizon, bool),
                  "subgoal_index": SUBGOAL, "verb": task.subgoals[SUBGOAL].verb, "instruction": task.instruction,
                  "subgoal_instruction": task.subgoals[SUBGOAL].instruction,
                  "next_instruction": task.subgoals[SUBGOAL + 1].instruction}
        samples.append(to_tensors(sample_features(model_config, normalizer, tokenizer, sample, **lengths)))
    return default_collate(samples)


def training_figures(steps: int) -> list[Figure]:
    """Updates per second of both models at the yaml's batch size, fp32 against bf16 autocast, each coarse branch
    on its own; at the trainer's thread count (threads: 0 is every core) and, where that is more, at one."""
    import torch  # noqa: PLC0415 (torch stays out of the module import)

    from facet0_policy.train.trainer import Objective, Trainer, build_model, optimizers  # noqa: PLC0415

    figures: list[Figure] = []
    previous_threads = torch.get_num_threads()
    try:
        for slot, (_, name) in _slots().items():
            config = _train_config(name)
            trainer_threads = config.threads or os.cpu_count() or 1  # as the trainer sets them
            model_config = _model_config(config)
            torch.manual_seed(0)
            model = build_model(model_config)
            batch = synthetic_batch(model_config, config.batch_size)
            # The attributes Trainer.update reads, so that the timed step is the trainer's own (autocast, loss,
            # backward, clipping, AdamW) without a dataset behind it.
            trainer = SimpleNamespace(model=model, objective=Objective(model), optimizers=optimizers(model, config),
                                      device=torch.device("cpu"), step=0)
            for branch in ("action", "semantic") if slot == "coarse" else ("action",):
                trainer.branch = lambda _, branch=branch: branch
                rates = {}
                for threads in dict.fromkeys((trainer_threads, 1)):
                    torch.set_num_threads(threads)
                    on = f"{threads} thread{'s' if threads > 1 else ''}"
                    for precision in ("fp32", "bf16"):
                        trainer.config = dataclasses.replace(config, bf16=precision == "bf16")
                        times = time_us(lambda _: Trainer.update(trainer, batch), steps, min(TRAIN_WARMUP, steps),
                                        TRAIN_BUDGET_S)
                        rates[threads, precision] = 1e6 / float(np.median(times))
                        figures.append((f"train {name} {branch}, {precision}, {on}",
                                        rates[threads, precision],
                                        f"steps/s (batch {config.batch_size}, median of {times.size})"))
                    figures.append((f"train {name} {branch}, {on}: bf16 / fp32",
                                    rates[threads, "bf16"] / rates[threads, "fp32"], "(> 1: bf16 autocast is faster)"))
                if trainer_threads > 1:
                    figures.append((f"train {name} {branch}, fp32: {trainer_threads} threads / 1",
                                    rates[trainer_threads, "fp32"] / rates[1, "fp32"],
                                    f"(> 1: the trainer's {trainer_threads} threads help)"))
    finally:
        torch.set_num_threads(previous_threads)
    return figures


# ----- the realtime cell, scripted and learned ------------------------------------------------------------

CELL_FIGURES = {  # bench_cell's figure -> its name here
    "observation -> executed command latency p50": "obs -> command latency p50",
    "controller period p99 (node, median of its 1 Hz reports)": "controller period p99",
    "controller missed deadlines in the window": "controller missed deadlines",
    "CPU, whole machine busy": "CPU, whole machine busy",
    "CPU, the cell's nodes": "CPU, the cell's nodes",
    **{f"CPU, {node}": f"CPU, {node}" for node in CPU_NODES},
    "measured window": "measured window",
}


def cell_rows(figures: list[Figure]) -> dict[str, tuple[float, str]]:
    """The figures of CELL_FIGURES from one bench_cell run (missed deadlines per minute of its window)."""
    found = {name: (value, unit) for name, value, unit in figures}
    missing = sorted(set(CELL_FIGURES) - set(found))
    if missing:
        raise KeyError(f"bench_cell gave no {missing}; it gave {sorted(found)}")
    rows = {short: found[name] for name, short in CELL_FIGURES.items()}
    misses, unit = rows.pop("controller missed deadlines")
    window_s = rows["measured window"][0]
    condition = unit.removeprefix("count (").removesuffix(")")
    rows["controller missed deadlines"] = (60.0 * misses / window_s,
                                           f"per minute ({misses:g} in the window, {condition})")
    return rows


def cell_figures(config: CellBenchConfig) -> list[Figure]:
    """bench_cell's realtime run with ``scripted`` and with ``learned``, each figure's rows side by side."""
    runs = {"scripted": cell_rows(run_realtime_cell(config, "scripted"))}
    try:
        resolve_policy("learned")
    except FileNotFoundError:
        skipped = True
    else:
        skipped = False
        runs["learned"] = cell_rows(run_realtime_cell(config, "learned"))
    figures: list[Figure] = []
    for short in CELL_FIGURES.values():
        figures += [(f"{policy}: {short}", *rows[short]) for policy, rows in runs.items()]
    if skipped:
        figures.append(("learned: realtime cell skipped: no shipped checkpoint", math.nan, f"({BUILD_HINT})"))
    return figures


def run() -> list[Figure]:
    return [*inference_figures(_count(DECISIONS_ENV, DECISIONS)),
            *training_figures(_count(TRAIN_STEPS_ENV, TRAIN_STEPS)),
            *cell_figures(CellBenchConfig.from_environment())]
