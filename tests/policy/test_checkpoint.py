"""The checkpoint folder: a bit-exact round trip, an atomic replace, a refusal naming the field for every mismatch,
and notes (never errors) for other code or a changed or vanished dataset."""
from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from facet0_policy import checkpoint as checkpoint_module
from facet0_policy.checkpoint import (
    FORMAT_VERSION,
    KINDS,
    CheckpointError,
    checkpoint_size_bytes,
    code_version,
    dataset_hash,
    load_checkpoint,
    save_checkpoint,
)
from facet0_policy.data.store import MANIFEST
from facet0_policy.interface import FieldStats, Normalizer

REPO = Path(__file__).resolve().parents[2]
MODEL_CONFIG = {"columns": ["x", "y", "z", "rx", "ry", "rz", "gripper"], "horizon": 50, "image_size": [96, 96],
                "vocabulary": ["approach", "insert", "press"], "history_length": 8, "width": 32}
TRAIN_CONFIG = {"lr": 3e-4, "batch_size": 16, "seed": 7}
EXPECT = {"columns": tuple(MODEL_CONFIG["columns"]), "horizon": 50, "image_size": (96, 96),
          "vocabulary": ["approach", "insert", "press"]}
WRONG = {"columns": ["x", "y", "z"], "horizon": 32, "image_size": [128, 128], "vocabulary": ["approach", "press"]}


def normalizer() -> Normalizer:
    return Normalizer({"kinematic_state": FieldStats(np.arange(7.0), np.linspace(0.5, 2.0, 7)),
                       "wrench_history": FieldStats(np.full(6, -1.5), np.full(6, 0.25))})


def state_dict() -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(0)
    weight = torch.randn(4, 3, generator=generator)
    return {"encoder.weight": weight, "encoder.bias": torch.randn(4, generator=generator, dtype=torch.float64),
            "head.weight": weight.t(),  # shares the encoder's storage, and is not contiguous
            "embedding": torch.arange(6, dtype=torch.int64).reshape(2, 3),
            "scale": torch.tensor([1.5], dtype=torch.bfloat16)}


def write_dataset(root: Path, content: str = '{"format": 1, "episodes": []}') -> Path:
    root.mkdir(parents=True, exist_ok=True)
    (root / MANIFEST).write_text(content, encoding="utf-8")
    return root


def save(directory: Path, *, dataset: Path | None = None, step: int = 1200, **overrides) -> Path:
    arguments = dict(kind="coarse", state_dict=state_dict(), model_config=MODEL_CONFIG, train_config=TRAIN_CONFIG,
                     normalizer=normalizer(), dataset=dataset, step=step)
    arguments.update(overrides)
    return save_checkpoint(directory, **arguments)


def edit_record(directory: Path, edit) -> None:
    path = directory / "checkpoint.json"
    record = json.loads(path.read_text(encoding="utf-8"))
    edit(record)
    path.write_text(json.dumps(record), encoding="utf-8")


def refused(directory: Path, *fragments: str, **load_arguments) -> str:
    """load_checkpoint raises a CheckpointError naming the folder and every fragment; its message."""
    with pytest.raises(CheckpointError) as caught:
        load_checkpoint(directory, **load_arguments)
    message = str(caught.value)
    assert str(directory) in message
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    return message


@pytest.fixture
def saved(tmp_path) -> Path:
    return save(tmp_path / "ckpt", dataset=write_dataset(tmp_path / "dataset"))


# The round trip.

def test_a_saved_checkpoint_loads_back_bit_equal_with_its_configs_normalizer_and_provenance(tmp_path) -> None:
    dataset = write_dataset(tmp_path / "dataset")
    tensors = state_dict()
    path = save_checkpoint(tmp_path / "ckpt", kind="refinement", state_dict=tensors, model_config=MODEL_CONFIG,
                           train_config=TRAIN_CONFIG, normalizer=normalizer(), dataset=dataset, step=1200)
    assert path == tmp_path / "ckpt" and sorted(p.name for p in path.iterdir()) == [
        "checkpoint.json", "model.safetensors", "normalizer.json"]
    loaded = load_checkpoint(path, kind="refinement", expect=EXPECT, required_stats=("kinematic_state",))
    assert loaded.path == path and loaded.kind == "refinement"
    assert sorted(loaded.state_dict) == sorted(tensors)
    for name, tensor in tensors.items():
        restored = loaded.state_dict[name]
        assert restored.dtype == tensor.dtype and restored.shape == tensor.shape and restored.device.type == "cpu"
        assert restored.is_contiguous()
        assert torch.equal(restored.flatten().view(torch.uint8), tensor.contiguous().flatten().view(torch.uint8))
    assert loaded.model_config == MODEL_CONFIG and loaded.train_config == TRAIN_CONFIG
    assert loaded.normalizer.to_dict() == normalizer().to_dict()
    provenance = loaded.provenance
    assert set(provenance) == {"dataset_hash", "dataset_path", "code_version", "step", "created"}
    assert provenance["step"] == 1200 and provenance["code_version"] == code_version()
    assert provenance["dataset_hash"] == dataset_hash(dataset) and re.fullmatch(r"[0-9a-f]{64}",
                                                                                 provenance["dataset_hash"])
    assert provenance["dataset_path"] == str(dataset.resolve())
    assert provenance["created"].endswith("+00:00") and "T" in provenance["created"]
    record = json.loads((path / "checkpoint.json").read_text(encoding="utf-8"))
    assert record["format_version"] == FORMAT_VERSION == 1 and record["kind"] == "refinement"


def test_weights_are_saved_bit_exact_even_for_nan_and_negative_zero(tmp_path) -> None:
    special = torch.tensor([float("nan"), -0.0, float("inf"), 1e-45], dtype=torch.float32)
    path = save(tmp_path / "ckpt", state_dict={"special": special})
    restored = load_checkpoint(path).state_dict["special"]
    assert restored.view(torch.int32).tolist() == special.view(torch.int32).tolist()


def test_without_a_dataset_the_provenance_records_empty_strings(tmp_path) -> None:
    provenance = load_checkpoint(save(tmp_path / "ckpt", dataset=None, step=0)).provenance
    assert provenance["dataset_hash"] == "" and provenance["dataset_path"] == "" and provenance["step"] == 0


@pytest.mark.parametrize("arguments, fragment", [
    ({"kind": "fine"}, "kind = 'fine'"), ({"step": -1}, "step = -1"),
    ({"model_config": {"path": Path("/x")}}, "not plain JSON"),
    ({"state_dict": {"w": np.zeros(3)}}, "state_dict['w'] is a ndarray"),
])
def test_save_refuses_bad_arguments_and_writes_nothing(tmp_path, arguments, fragment) -> None:
    with pytest.raises(ValueError, match=re.escape(fragment)):
        save(tmp_path / "ckpt", **arguments)
    assert list(tmp_path.iterdir()) == []


def test_save_refuses_to_replace_a_folder_that_is_not_a_checkpoint(tmp_path) -> None:
    (tmp_path / "ckpt").mkdir()
    (tmp_path / "ckpt" / "notes.txt").write_text("keep me", encoding="utf-8")
    with pytest.raises(FileExistsError, match="is not a checkpoint"):
        save(tmp_path / "ckpt")
    assert (tmp_path / "ckpt" / "notes.txt").read_text(encoding="utf-8") == "keep me"


def test_checkpoint_size_bytes_is_the_sum_of_its_files(saved) -> None:
    assert checkpoint_size_bytes(saved) == sum(p.stat().st_size for p in saved.iterdir())
    assert checkpoint_size_bytes(saved) > (saved / "model.safetensors").stat().st_size


# The atomic replace.

def test_saving_over_a_checkpoint_leaves_the_new_one_and_nothing_beside_it(tmp_path) -> None:
    save(tmp_path / "ckpt", step=100)
    save(tmp_path / "ckpt", step=200, state_dict={"w": torch.ones(2)})
    loaded = load_checkpoint(tmp_path / "ckpt")
    assert loaded.provenance["step"] == 200 and sorted(loaded.state_dict) == ["w"]
    assert [p.name for p in tmp_path.iterdir()] == ["ckpt"]


def test_a_save_failing_midway_leaves_the_old_checkpoint_intact_and_no_temporary_folder(tmp_path, monkeypatch) -> None:
    save(tmp_path / "ckpt", step=100)
    before = {p.name: p.read_bytes() for p in (tmp_path / "ckpt").iterdir()}

    def failing_save_file(tensors, filename, metadata=None):
        Path(filename).write_bytes(b"half a file")
        raise OSError("disk full")

    monkeypatch.setattr(checkpoint_module, "save_file", failing_save_file)
    with pytest.raises(OSError, match="disk full"):
        save(tmp_path / "ckpt", step=200)
    assert [p.name for p in tmp_path.iterdir()] == ["ckpt"]
    assert {p.name: p.read_bytes() for p in (tmp_path / "ckpt").iterdir()} == before
    assert load_checkpoint(tmp_path / "ckpt").provenance["step"] == 100


def test_a_failing_swap_puts_the_old_checkpoint_back(tmp_path, monkeypatch) -> None:
    save(tmp_path / "ckpt", step=100)
    rename = checkpoint_module.os.rename

    def failing_rename_into_place(source, destination):
        if Path(destination) == tmp_path / "ckpt" and Path(source).name.endswith(".tmp"):
            raise OSError("rename failed")
        rename(source, destination)

    monkeypatch.setattr(checkpoint_module.os, "rename", failing_rename_into_place)
    with pytest.raises(OSError, match="rename failed"):
        save(tmp_path / "ckpt", step=200)
    assert [p.name for p in tmp_path.iterdir()] == ["ckpt"]
    assert load_checkpoint(tmp_path / "ckpt").provenance["step"] == 100


def test_a_failing_first_save_leaves_no_folder_at_all(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(checkpoint_module, "_fsync", lambda path: (_ for _ in ()).throw(OSError("fsync failed")))
    with pytest.raises(OSError, match="fsync failed"):
        save(tmp_path / "ckpt")
    assert list(tmp_path.iterdir()) == []


# Refusals.

def test_a_missing_folder_is_refused(tmp_path) -> None:
    refused(tmp_path / "nowhere", "no checkpoint folder")


@pytest.mark.parametrize("name", ["model.safetensors", "checkpoint.json", "normalizer.json"])
def test_a_missing_file_is_refused_by_name(saved, name) -> None:
    (saved / name).unlink()
    refused(saved, f"no {name}")


@pytest.mark.parametrize("name", ["checkpoint.json", "normalizer.json"])
def test_unreadable_json_is_refused_by_file(saved, name) -> None:
    (saved / name).write_text('{"format_version": 1,', encoding="utf-8")
    refused(saved, f"{name} is not readable JSON")


def test_another_format_version_is_refused(saved) -> None:
    edit_record(saved, lambda record: record.update(format_version=2))
    refused(saved, "format_version = 2", "written by format 2, this code reads format 1")


def test_another_kind_is_refused(saved) -> None:
    load_checkpoint(saved, kind="coarse")
    refused(saved, "kind = 'coarse'", "expected 'refinement'", kind="refinement")


def test_an_unknown_kind_in_the_file_is_refused(saved) -> None:
    edit_record(saved, lambda record: record.update(kind="fine"))
    refused(saved, "kind = 'fine'", str(list(KINDS)))


def test_a_provenance_field_missing_is_refused_by_name(saved) -> None:
    edit_record(saved, lambda record: record["provenance"].pop("step"))
    refused(saved, "provenance.step")


@pytest.mark.parametrize("key", sorted(WRONG))
def test_an_expected_model_config_value_that_differs_is_refused_naming_both(saved, key) -> None:
    load_checkpoint(saved, expect={key: EXPECT[key]})
    message = refused(saved, key, repr(MODEL_CONFIG[key]), repr(WRONG[key]), expect={**EXPECT, key: WRONG[key]})
    assert [other for other in EXPECT if other != key and f"{other!r}" in message] == []


@pytest.mark.parametrize("key", sorted(WRONG))
def test_an_expected_model_config_key_missing_is_refused(saved, key) -> None:
    edit_record(saved, lambda record: record["model_config"].pop(key))
    refused(saved, f"model_config has no {key!r}", repr(EXPECT[key]), expect={key: EXPECT[key]})


def test_lists_and_tuples_compare_as_sequences_but_not_as_scalars(saved) -> None:
    load_checkpoint(saved, expect={"image_size": (96, 96), "columns": list(EXPECT["columns"])})
    refused(saved, "image_size", expect={"image_size": 96})


def test_missing_stats_are_refused_naming_them(saved) -> None:
    load_checkpoint(saved, required_stats=("kinematic_state", "wrench_history"))
    message = refused(saved, "'chunk'", "'relative_chunk'", required_stats=("kinematic_state", "chunk",
                                                                             "relative_chunk"))
    assert "no stats for ['chunk', 'relative_chunk']" in message


def test_an_unreadable_weights_file_is_refused(saved) -> None:
    (saved / "model.safetensors").write_bytes(b"\x00" * 7)
    refused(saved, "model.safetensors")


def test_a_bad_normalizer_is_refused(saved) -> None:
    (saved / "normalizer.json").write_text(json.dumps({"kinematic_state": {"mean": [0.0] * 3, "std": [1.0] * 3}}))
    refused(saved, "normalizer.json", "width 3")


# Notes: logged, never raised.

def test_a_checkpoint_from_this_code_and_dataset_loads_without_notes(tmp_path, saved) -> None:
    notes: list[str] = []
    load_checkpoint(saved, dataset=tmp_path / "dataset", log=notes.append)
    assert notes == []


def test_other_code_is_noted_naming_both_versions(saved) -> None:
    edit_record(saved, lambda record: record["provenance"].update(code_version="v0.0.1-old"))
    notes: list[str] = []
    load_checkpoint(saved, log=notes.append)
    assert len(notes) == 1 and "v0.0.1-old" in notes[0] and code_version() in notes[0] and str(saved) in notes[0]


def test_a_changed_dataset_is_noted(tmp_path, saved) -> None:
    write_dataset(tmp_path / "dataset", '{"format": 1, "episodes": ["one more"]}')
    notes: list[str] = []
    load_checkpoint(saved, dataset=tmp_path / "dataset", log=notes.append)
    assert len(notes) == 1 and dataset_hash(tmp_path / "dataset")[:12] in notes[0]


def test_a_dataset_gone_is_noted(tmp_path, saved) -> None:
    shutil.rmtree(tmp_path / "dataset")
    notes: list[str] = []
    load_checkpoint(saved, log=notes.append)
    assert len(notes) == 1 and "does not exist any more" in notes[0] and str(tmp_path / "dataset") in notes[0]


@pytest.mark.parametrize("log", [None, print])
def test_notes_never_raise(tmp_path, saved, log) -> None:
    edit_record(saved, lambda record: record["provenance"].update(code_version="v0.0.1-old"))
    write_dataset(tmp_path / "other", "{}")
    shutil.rmtree(tmp_path / "dataset")
    for dataset in (None, tmp_path / "other", tmp_path / "dataset"):
        assert load_checkpoint(saved, dataset=dataset, log=log).kind == "coarse"


# Provenance helpers.

def test_dataset_hash_is_the_sha256_of_the_manifest_bytes(tmp_path) -> None:
    root = write_dataset(tmp_path / "dataset", "abc")
    assert dataset_hash(root) == "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
    with pytest.raises(CheckpointError, match=re.escape(f"{tmp_path}: not a dataset, no readable {MANIFEST}")):
        dataset_hash(tmp_path)


def test_code_version_is_git_describe_here_and_falls_back_without_git(monkeypatch) -> None:
    try:
        described = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=REPO, capture_output=True,
                                   text=True, timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        described = None
    if described is not None and (REPO / ".git").exists():
        assert code_version() == described

    def no_git(*args, **kwargs):
        raise FileNotFoundError("git")

    monkeypatch.setattr(checkpoint_module.subprocess, "run", no_git)
    monkeypatch.setattr(checkpoint_module.metadata, "version", lambda name: f"{name}-1.2.3")
    assert code_version() == "facet0-cell-1.2.3"

    def not_installed(name):
        raise checkpoint_module.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(checkpoint_module.metadata, "version", not_installed)
    assert code_version() == "unknown"


def test_importing_the_module_loads_no_ros_or_mujoco() -> None:
    probe = "import json, sys, facet0_policy.checkpoint; print(json.dumps(sorted(sys.modules)))"
    loaded = json.loads(subprocess.run([sys.executable, "-c", probe], cwd=REPO, check=True, capture_output=True,
                                       text=True).stdout)
    assert [name for name in loaded if name.split(".")[0] in ("rclpy", "mujoco", "pinocchio")] == []
