"""A trained policy's checkpoint: one folder holding its weights, its configs and provenance, and its normalizer.

Layout::

    CKPT/model.safetensors   the weights (safetensors, never pickle), contiguous cpu tensors
    CKPT/checkpoint.json     format_version, kind ("coarse" | "refinement"), model_config, train_config and the
                             provenance (dataset_hash, dataset_path, code_version, step, created)
    CKPT/normalizer.json     Normalizer.to_dict(): the stats the model was trained under

:func:`save_checkpoint` writes the folder beside its destination under a dot name, fsyncs it and
renames it into place, so a reader never sees a half-written checkpoint and an existing one is
replaced only once the new one is complete. :func:`load_checkpoint` refuses (:class:`CheckpointError`)
a checkpoint the caller's model cannot use: another format, another kind, a ``model_config`` that
differs on a key the model depends on (columns, horizon, image size, vocabulary ...), missing stats.
What does not stop a model from running (other code, a dataset changed or gone) is only noted.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from facet0_policy.data.store import MANIFEST
from facet0_policy.interface import Normalizer

FORMAT_VERSION = 1
KINDS = ("coarse", "refinement")
WEIGHTS_FILE = "model.safetensors"
CHECKPOINT_FILE = "checkpoint.json"
NORMALIZER_FILE = "normalizer.json"
FILES = (WEIGHTS_FILE, CHECKPOINT_FILE, NORMALIZER_FILE)
DISTRIBUTION = "facet0-cell"
_PROVENANCE = {"dataset_hash": str, "dataset_path": str, "code_version": str, "step": int, "created": str}
_GIT_TIMEOUT_S = 5.0


class CheckpointError(ValueError):
    """A checkpoint that cannot be used; the message names the folder, the field, what it holds, what was expected."""


@dataclass(frozen=True, eq=False)
class Checkpoint:
    """A loaded checkpoint (compared by identity: tensors have no single truth value).

    Args:
        path: the checkpoint folder.
        kind: one of KINDS.
        model_config: what the model is built from (JSON values: tuples come back as lists).
        train_config: how it was trained.
        normalizer: the stats its inputs and outputs are normalised with.
        state_dict: name -> cpu tensor, as saved.
        provenance: dataset_hash, dataset_path, code_version, step, created (ISO 8601, UTC).
    """

    path: Path
    kind: str
    model_config: dict[str, Any]
    train_config: dict[str, Any]
    normalizer: Normalizer
    state_dict: dict[str, torch.Tensor]
    provenance: dict[str, Any]

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"Checkpoint.kind = {self.kind!r}, allowed {list(KINDS)}")
        if not isinstance(self.normalizer, Normalizer):
            raise ValueError(f"Checkpoint.normalizer: a {type(self.normalizer).__name__}, expected a Normalizer")
        bad = sorted(name for name, tensor in self.state_dict.items() if not isinstance(tensor, torch.Tensor))
        if bad:
            raise ValueError(f"Checkpoint.state_dict: {bad} are not tensors")
        for name in ("model_config", "train_config", "state_dict", "provenance"):
            object.__setattr__(self, name, dict(getattr(self, name)))
        object.__setattr__(self, "path", Path(self.path))


def code_version() -> str:
    """The version of the code running now, for a checkpoint's provenance.

    ``git describe --always --dirty`` of the source tree when ``facet0_policy`` lives at the root of
    a git checkout (an editable install included), else the installed distribution's version, else
    ``"unknown"``. Never raises: a missing or hanging git falls through to the next answer.
    """
    source = Path(__file__).resolve().parents[1]
    # Only the package's own checkout: a wheel in a venv that sits inside some repository is not that repository.
    if (source / ".git").exists():
        try:
            described = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=source, capture_output=True,
                                       text=True, timeout=_GIT_TIMEOUT_S, check=False)
        except (OSError, subprocess.SubprocessError):
            described = None
        if described is not None and described.returncode == 0 and described.stdout.strip():
            return described.stdout.strip()
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return "unknown"


def dataset_hash(root: Path) -> str:
    """SHA-256 (hex) of the dataset's manifest (``root/dataset.json``), which names every bag by its hash.

    Args:
        root: the dataset directory (facet0_policy.data.store).
    """
    manifest = Path(root) / MANIFEST
    try:
        return hashlib.sha256(manifest.read_bytes()).hexdigest()
    except OSError as error:
        raise CheckpointError(f"{root}: not a dataset, no readable {MANIFEST} ({error.strerror})") from None


def checkpoint_size_bytes(directory: Path) -> int:
    """Bytes of every file in the checkpoint folder.

    Args:
        directory: the checkpoint folder.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise CheckpointError(f"{directory}: no checkpoint folder there")
    return sum(path.stat().st_size for path in directory.rglob("*") if path.is_file())


def _json_text(value: Any, what: str) -> str:
    try:
        return json.dumps(value, indent=1, sort_keys=True, allow_nan=False) + "\n"
    except (TypeError, ValueError) as error:
        raise ValueError(f"save_checkpoint: {what} is not plain JSON ({error})") from None


def _cpu_tensors(state_dict: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Detached contiguous cpu copies, each with its own storage (safetensors refuses tied or shared tensors)."""
    tensors = {}
    for name, tensor in state_dict.items():
        if not isinstance(name, str) or not isinstance(tensor, torch.Tensor):
            raise ValueError(f"save_checkpoint: state_dict[{name!r}] is a {type(tensor).__name__}, "
                             "expected str -> torch.Tensor")
        tensors[name] = tensor.detach().to("cpu").clone(memory_format=torch.contiguous_format)
    return tensors


def _fsync(path: Path) -> None:
    descriptor = os.open(path, os.O_RDONLY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)


def save_checkpoint(directory: Path, *, kind: str, state_dict: Mapping[str, torch.Tensor],
                    model_config: Mapping[str, Any], train_config: Mapping[str, Any], normalizer: Normalizer,
                    dataset: Path | None, step: int) -> Path:
    """Write a checkpoint folder atomically and return its path.

    The folder is written beside ``directory`` under a dot name, fsynced, and renamed into place; an
    existing checkpoint there is moved aside first and removed once the new one is in. A failed save
    leaves the old checkpoint as it was and no temporary folder. A crash between the two renames
    leaves both complete folders beside ``directory`` under dot names.

    Args:
        directory: the checkpoint folder; an existing checkpoint there is replaced, any other
            non-empty folder is refused (FileExistsError).
        kind: one of KINDS.
        state_dict: name -> tensor, any device; saved as contiguous cpu copies.
        model_config: what the model is built from, plain JSON.
        train_config: how it was trained, plain JSON.
        normalizer: the stats the model was trained under.
        dataset: the dataset directory it was trained on (its manifest's hash is recorded), or None.
        step: optimizer steps taken, >= 0.
    """
    directory = Path(directory)
    if kind not in KINDS:
        raise ValueError(f"save_checkpoint: kind = {kind!r}, allowed {list(KINDS)}")
    if isinstance(step, bool) or not isinstance(step, int) or step < 0:
        raise ValueError(f"save_checkpoint: step = {step!r}, expected an int >= 0")
    if directory.exists() and not (directory / CHECKPOINT_FILE).is_file() and (
            not directory.is_dir() or any(directory.iterdir())):
        raise FileExistsError(f"save_checkpoint: {directory} exists and is not a checkpoint; not replacing it")
    provenance = {"dataset_hash": "" if dataset is None else dataset_hash(dataset),
                  "dataset_path": "" if dataset is None else str(Path(dataset).resolve()),
                  "code_version": code_version(), "step": step,
                  "created": datetime.now(timezone.utc).isoformat(timespec="seconds")}
    record = _json_text({"format_version": FORMAT_VERSION, "kind": kind, "model_config": dict(model_config),
                         "train_config": dict(train_config), "provenance": provenance}, "model_config or train_config")
    stats = _json_text(normalizer.to_dict(), "the normalizer")
    tensors = _cpu_tensors(state_dict)

    directory.parent.mkdir(parents=True, exist_ok=True)
    temporary = Path(tempfile.mkdtemp(prefix=f".{directory.name}.", suffix=".tmp", dir=directory.parent))
    try:
        save_file(tensors, str(temporary / WEIGHTS_FILE))
        (temporary / CHECKPOINT_FILE).write_text(record, encoding="utf-8")
        (temporary / NORMALIZER_FILE).write_text(stats, encoding="utf-8")
        for name in FILES:
            _fsync(temporary / name)
        _fsync(temporary)
        old = temporary.with_name(temporary.name + ".old")
        if directory.exists():
            os.rename(directory, old)
        try:
            os.rename(temporary, directory)
        except BaseException:
            if old.exists():
                os.rename(old, directory)
            raise
    except BaseException:
        shutil.rmtree(temporary, ignore_errors=True)
        raise
    shutil.rmtree(old, ignore_errors=True)
    _fsync(directory.parent)
    return directory


def _read_json(directory: Path, name: str) -> Any:
    path = directory / name
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise CheckpointError(f"{directory}: {name} is not readable JSON ({error})") from None


def _field(directory: Path, raw: Mapping[str, Any], name: str, kind_of: type, expected: str,
           within: str = "") -> Any:
    """``raw[name]``, of type ``kind_of``; CheckpointError naming ``within`` + ``name`` otherwise."""
    if name not in raw:
        raise CheckpointError(f"{directory}: {CHECKPOINT_FILE} has no {within}{name}, expected {expected}")
    value = raw[name]
    if not isinstance(value, kind_of) or (isinstance(value, bool) and kind_of is not bool):
        raise CheckpointError(f"{directory}: {CHECKPOINT_FILE} {within}{name} = {value!r}, expected {expected}")
    return value


def _comparable(value: Any) -> Any:
    """Lists and tuples as tuples, at any depth: JSON gives back lists where the caller may hold tuples."""
    if isinstance(value, (list, tuple)):
        return tuple(_comparable(item) for item in value)
    if isinstance(value, Mapping):
        return {key: _comparable(item) for key, item in value.items()}
    return value


def _notes(directory: Path, provenance: Mapping[str, Any], dataset: Path | None) -> list[str]:
    """What differs from when the checkpoint was written without stopping it from being used."""
    notes = []
    now = code_version()
    if provenance["code_version"] != now:
        notes.append(f"{directory}: written by code {provenance['code_version']}, running code {now}")
    saved_path = provenance["dataset_path"]
    if saved_path and not Path(saved_path).exists():
        notes.append(f"{directory}: trained on {saved_path}, which does not exist any more")
    if dataset is not None:
        try:
            current = dataset_hash(dataset)
        except CheckpointError as error:
            notes.append(f"{directory}: cannot compare with the dataset ({error})")
        else:
            if current != provenance["dataset_hash"]:
                saved = provenance["dataset_hash"][:12] or "none recorded"
                notes.append(f"{directory}: dataset {dataset} has manifest hash {current[:12]}, the checkpoint was "
                             f"trained on {saved} ({saved_path or 'no path recorded'})")
    return notes


def load_checkpoint(directory: Path, *, kind: str | None = None, expect: Mapping[str, Any] | None = None,
                    required_stats: Sequence[str] = (), dataset: Path | None = None,
                    log: Callable[[str], None] | None = None) -> Checkpoint:
    """Read a checkpoint folder, refusing one the caller's model cannot use (CheckpointError).

    Args:
        directory: the checkpoint folder.
        kind: the kind the caller builds (one of KINDS), or None for any.
        expect: model_config key -> the value the caller's model depends on (columns, horizon,
            image_size, vocabulary, history_length ...); each must be in the checkpoint's
            model_config and equal (lists and tuples compare as sequences).
        required_stats: normalizer fields the caller normalises with; each must have stats.
        dataset: the dataset the caller means, to note when its manifest differs from the one trained on.
        log: called with each note (other code, a dataset changed or gone); notes never raise.
    """
    directory = Path(directory)
    if kind is not None and kind not in KINDS:
        raise ValueError(f"load_checkpoint: kind = {kind!r}, allowed {list(KINDS)} or None")
    if not directory.is_dir():
        raise CheckpointError(f"{directory}: no checkpoint folder there")
    missing = [name for name in FILES if not (directory / name).is_file()]
    if missing:
        raise CheckpointError(f"{directory}: no {', '.join(missing)}; a checkpoint folder holds {', '.join(FILES)}")

    raw = _read_json(directory, CHECKPOINT_FILE)
    if not isinstance(raw, dict):
        raise CheckpointError(f"{directory}: {CHECKPOINT_FILE} holds a {type(raw).__name__}, expected an object")
    version = raw.get("format_version")
    if version != FORMAT_VERSION or isinstance(version, bool):
        raise CheckpointError(f"{directory}: {CHECKPOINT_FILE} format_version = {version!r}: written by format "
                              f"{version}, this code reads format {FORMAT_VERSION}")
    saved_kind = _field(directory, raw, "kind", str, f"one of {list(KINDS)}")
    if saved_kind not in KINDS:
        raise CheckpointError(f"{directory}: {CHECKPOINT_FILE} kind = {saved_kind!r}, expected one of {list(KINDS)}")
    if kind is not None and saved_kind != kind:
        raise CheckpointError(f"{directory}: {CHECKPOINT_FILE} kind = {saved_kind!r}, expected {kind!r}")
    model_config = _field(directory, raw, "model_config", dict, "an object")
    train_config = _field(directory, raw, "train_config", dict, "an object")
    provenance = _field(directory, raw, "provenance", dict, f"an object with {sorted(_PROVENANCE)}")
    for name, kind_of in _PROVENANCE.items():
        _field(directory, provenance, name, kind_of, f"a {kind_of.__name__}", within="provenance.")

    mismatches = []
    for key, expected in (expect or {}).items():
        if key not in model_config:
            mismatches.append(f"model_config has no {key!r}, expected {expected!r}")
        elif _comparable(model_config[key]) != _comparable(expected):
            mismatches.append(f"model_config[{key!r}] = {model_config[key]!r}, expected {expected!r}")
    if mismatches:
        raise CheckpointError(f"{directory}: {'; '.join(mismatches)}")

    stats = _read_json(directory, NORMALIZER_FILE)
    if not isinstance(stats, dict):
        raise CheckpointError(f"{directory}: {NORMALIZER_FILE} holds a {type(stats).__name__}, expected an object")
    try:
        normalizer = Normalizer.from_dict(stats)
    except (ValueError, TypeError) as error:
        raise CheckpointError(f"{directory}: {NORMALIZER_FILE}: {error}") from None
    absent = [name for name in required_stats if name not in normalizer.stats]
    if absent:
        raise CheckpointError(f"{directory}: {NORMALIZER_FILE} has no stats for {absent}; it holds "
                              f"{sorted(normalizer.stats)}, expected {list(required_stats)}")

    try:
        state_dict = load_file(str(directory / WEIGHTS_FILE), device="cpu")
    except (SafetensorError, OSError, ValueError, RuntimeError) as error:
        raise CheckpointError(f"{directory}: {WEIGHTS_FILE} is not readable safetensors ({error})") from None

    if log is not None:
        for note in _notes(directory, provenance, dataset):
            log(note)
    return Checkpoint(directory, saved_kind, model_config, train_config, normalizer, state_dict, provenance)
