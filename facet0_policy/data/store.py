"""The dataset directory: a manifest of the bags it was built from, one directory per episode, written atomically.

Layout (docs/data.md)::

    DATASET/dataset.json              format, SampleConfig, val_fraction, include_failed, one entry per bag
    DATASET/episodes/<id>/episode.json  the episode's labels, sub-goal chain, counts, its bag's hash
    DATASET/episodes/<id>/arrays.npz    the Timeline's per-tick arrays (physical units) and the frame index
    DATASET/episodes/<id>/frames.<view>.zst  that view's frames, one zstd blob each, back to back

An episode is written into a temporary directory and renamed into place, and the manifest is
replaced (write, fsync, rename) after every episode: an interrupted build leaves no half-written
episode that a later build trusts, and rerunning it resumes where it stopped. An episode is trusted
only when its manifest entry and its ``episode.json`` carry the bag's current hash and the config.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from facet0_policy.data.bag import Episode, decompress_frame
from facet0_policy.data.config import SampleConfig
from facet0_policy.data.sampling import Timeline, subgoal_chain

FORMAT_VERSION = 1
MANIFEST = "dataset.json"
EPISODES = "episodes"
EPISODE_FILE = "episode.json"
ARRAYS_FILE = "arrays.npz"
_HASH_BLOCK = 1 << 20
_TIMELINE_ARRAYS = ("action", "action_valid", "action_time_s", "wrench", "wrench_valid", "state", "subgoal_index",
                    "phase_id", "contact", "accepted")


class StoreError(ValueError):
    """A dataset directory that cannot be read (no manifest, another format)."""


@dataclass(frozen=True)
class BagRecord:
    """A bag as the store last saw it: its resolved path, size and mtime of its files, and their SHA-256."""

    path: str
    size: int
    mtime_ns: int
    sha256: str


def _bag_files(bag_dir: Path) -> list[Path]:
    return sorted(p for p in Path(bag_dir).iterdir() if p.is_file() and p.suffix in (".mcap", ".yaml"))


def fingerprint(bag_dir: Path, known: BagRecord | None = None) -> BagRecord:
    """The bag's record; its hash is reused from ``known`` when size and mtime are unchanged (as ``git`` does).

    Args:
        bag_dir: the bag directory.
        known: the record of a previous build, or None.
    """
    files = _bag_files(bag_dir)
    stats = [f.stat() for f in files]
    size, mtime = sum(s.st_size for s in stats), max((s.st_mtime_ns for s in stats), default=0)
    path = str(Path(bag_dir).resolve())
    if known is not None and (known.path, known.size, known.mtime_ns) == (path, size, mtime):
        return known
    digest = hashlib.sha256()
    for file in files:
        digest.update(file.name.encode())
        with open(file, "rb") as stream:
            while block := stream.read(_HASH_BLOCK):
                digest.update(block)
    return BagRecord(path, size, mtime, digest.hexdigest())


def split_of(episode_id: str, val_fraction: float) -> str:
    """"val" or "train", fixed by the episode id (a hash), so an episode keeps its split as the set grows."""
    value = int.from_bytes(hashlib.sha256(episode_id.encode()).digest()[:8], "big") / 2.0 ** 64
    return "val" if value < val_fraction else "train"


def _write_json(path: Path, data: Any) -> None:
    """Write, fsync and rename into place."""
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(temporary, "w", encoding="utf-8") as stream:
        json.dump(data, stream, indent=1, sort_keys=True)
        stream.flush()
        os.fsync(stream.fileno())
    os.replace(temporary, path)


@dataclass
class Manifest:
    """``dataset.json``: the build's settings and one entry per bag (keyed by resolved path)."""

    config: SampleConfig
    val_fraction: float = 0.1
    include_failed: bool = False
    entries: dict[str, dict[str, Any]] | None = None

    def __post_init__(self) -> None:
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction = {self.val_fraction}, allowed [0, 1)")
        self.entries = dict(self.entries or {})

    @classmethod
    def load(cls, root: Path) -> Manifest:
        path = Path(root) / MANIFEST
        if not path.is_file():
            raise StoreError(f"{root}: not a dataset (no {MANIFEST}); build one with `facet0 dataset build`")
        raw = json.loads(path.read_text(encoding="utf-8"))
        if raw.get("format") != FORMAT_VERSION:
            raise StoreError(f"{path}: format {raw.get('format')!r}, this reader reads format {FORMAT_VERSION}")
        return cls(SampleConfig.from_dict(raw["config"]), raw["val_fraction"], raw["include_failed"],
                   {e["bag"]: e for e in raw["episodes"]})

    def save(self, root: Path) -> None:
        _write_json(Path(root) / MANIFEST, {
            "format": FORMAT_VERSION, "config": self.config.to_dict(), "val_fraction": self.val_fraction,
            "include_failed": self.include_failed, "episodes": sorted(self.entries.values(), key=lambda e: e["id"])})

    def built(self) -> list[dict[str, Any]]:
        """The entries with samples on disk, by id."""
        return sorted((e for e in self.entries.values() if e["status"] == "built"), key=lambda e: e["id"])


def episode_dir(root: Path, episode_id: str) -> Path:
    return Path(root) / EPISODES / episode_id


def is_trusted(root: Path, entry: Mapping[str, Any], record: BagRecord, config: SampleConfig) -> bool:
    """The entry is for this bag content and config, and (if built) its episode directory says the same."""
    if entry.get("sha256") != record.sha256 or entry.get("config") != config.to_dict():
        return False
    if entry["status"] != "built":
        return True
    info = episode_dir(root, entry["id"]) / EPISODE_FILE
    try:
        stored = json.loads(info.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return stored.get("sha256") == record.sha256 and stored.get("config") == config.to_dict()


def _frame_arrays(episode: Episode, timeline: Timeline, view: str) -> tuple[dict[str, np.ndarray], bytes]:
    """The frames the accepted ticks use, their offsets, shapes and stamps, and the per-tick index into them."""
    index = timeline.frame_index[view]
    used = np.unique(index[timeline.accepted]) if timeline.accepted.size else np.zeros(0, np.int64)
    used = used[used >= 0]
    remap = np.full(len(episode.frames[view].blobs) + 1, -1, np.int64)
    remap[used] = np.arange(used.size)
    per_tick = np.full(index.shape, -1, np.int64)
    per_tick[timeline.accepted] = remap[index[timeline.accepted]]
    frames = episode.frames[view]
    blobs = [frames.blobs[i] for i in used]
    offsets = np.concatenate([[0], np.cumsum([len(b) for b in blobs], dtype=np.int64)]).astype(np.int64)
    shapes = np.array([frames.shapes[i] for i in used], dtype=np.int64).reshape(-1, 3)
    arrays = {f"frame_index.{view}": per_tick, f"frame_offsets.{view}": offsets, f"frame_shapes.{view}": shapes,
              f"frame_stamps.{view}": frames.stamps_s[used]}
    return arrays, b"".join(blobs)


def _fsync_write(path: Path, data: bytes) -> None:
    with open(path, "wb") as stream:
        stream.write(data)
        stream.flush()
        os.fsync(stream.fileno())


def write_episode(root: Path, episode_id: str, episode: Episode, timeline: Timeline, record: BagRecord,
                  config: SampleConfig) -> dict[str, Any]:
    """Write one episode atomically (temporary directory, then rename) and return its manifest entry."""
    final = episode_dir(root, episode_id)
    temporary = final.with_name(f".tmp-{episode_id}-{os.getpid()}")
    shutil.rmtree(temporary, ignore_errors=True)
    temporary.mkdir(parents=True)
    arrays = {name: getattr(timeline, name) for name in _TIMELINE_ARRAYS}
    for optional in ("plan", "scene"):
        if getattr(timeline, optional) is not None:
            arrays[optional] = getattr(timeline, optional)
    for view in config.views:
        frame_arrays, blob = _frame_arrays(episode, timeline, view)
        arrays.update(frame_arrays)
        _fsync_write(temporary / f"frames.{view}.zst", blob)
    with open(temporary / ARRAYS_FILE, "wb") as stream:
        np.savez(stream, **arrays)
        stream.flush()
        os.fsync(stream.fileno())
    info = {
        "id": episode_id, "bag": record.path, "sha256": record.sha256, "config": config.to_dict(),
        "task": episode.task, "seed": episode.seed, "success": episode.success, "instruction": episode.instruction,
        "subgoals": [list(g) for g in subgoal_chain(episode)], "phases": list(timeline.phases),
        "first_tick": timeline.first_tick, "ticks": timeline.ticks, "samples": int(timeline.accepted.size),
        "rejected": dict(timeline.rejected), "dropped": dict(episode.dropped),
        "perturbations": len(episode.perturbations),
    }
    _write_json(temporary / EPISODE_FILE, info)
    _replace_dir(temporary, final)
    return {**entry_of(record, episode_id, config, "built"), "task": episode.task, "seed": episode.seed,
            "success": episode.success, "samples": info["samples"], "rejected": info["rejected"]}


def entry_of(record: BagRecord, episode_id: str, config: SampleConfig, status: str) -> dict[str, Any]:
    return {**asdict(record), "bag": record.path, "id": episode_id, "config": config.to_dict(), "status": status}


def _replace_dir(new: Path, final: Path) -> None:
    """Rename ``new`` to ``final``, moving an old ``final`` aside first (rename cannot replace a full directory)."""
    old = final.with_name(f".old-{final.name}-{os.getpid()}")
    if final.exists():
        os.replace(final, old)
    os.replace(new, final)
    shutil.rmtree(old, ignore_errors=True)


def remove_episode(root: Path, episode_id: str) -> None:
    shutil.rmtree(episode_dir(root, episode_id), ignore_errors=True)


def clean_partial(root: Path) -> int:
    """Remove what an interrupted build left (temporary and moved-aside episode directories); how many."""
    folder = Path(root) / EPISODES
    leftovers = [p for p in folder.glob(".tmp-*")] + [p for p in folder.glob(".old-*")] if folder.is_dir() else []
    for path in leftovers:
        shutil.rmtree(path, ignore_errors=True)
    return len(leftovers)


class StoredEpisode:
    """One built episode, read back: its labels, per-tick arrays (in memory) and frames (memory-mapped, lazily).

    Args:
        folder: ``DATASET/episodes/<id>``.
    """

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self.info: dict[str, Any] = json.loads((self.folder / EPISODE_FILE).read_text(encoding="utf-8"))
        self.config = SampleConfig.from_dict(self.info["config"])
        with np.load(self.folder / ARRAYS_FILE) as arrays:
            self.arrays = {name: arrays[name] for name in arrays.files}
        self._frames: dict[str, np.ndarray] = {}
        self.timeline = Timeline(
            self.info["first_tick"], self.config.data_rate_hz, self.config.history_length,
            frame_index={v: self.arrays[f"frame_index.{v}"] for v in self.config.views},
            phases=tuple(self.info["phases"]), rejected=self.info["rejected"], plan=self.arrays.get("plan"),
            scene=self.arrays.get("scene"),
            **{name: self.arrays[name] for name in _TIMELINE_ARRAYS})

    @property
    def id(self) -> str:
        return self.info["id"]

    def frame(self, view: str, index: int) -> np.ndarray:
        """(H, W, 3) uint8, stored frame ``index`` of ``view``."""
        if view not in self._frames:
            path = self.folder / f"frames.{view}.zst"
            self._frames[view] = (np.memmap(path, dtype=np.uint8, mode="r") if path.stat().st_size
                                  else np.zeros(0, np.uint8))
        offsets = self.arrays[f"frame_offsets.{view}"]
        blob = self._frames[view][offsets[index]: offsets[index + 1]]
        return decompress_frame(blob.tobytes(), tuple(int(v) for v in self.arrays[f"frame_shapes.{view}"][index]))

    def image_at(self, view: str, tick: int) -> np.ndarray:
        """The frame of ``view`` in force at tick index ``tick`` (an accepted tick always has one)."""
        return self.frame(view, int(self.arrays[f"frame_index.{view}"][tick]))

    def __getstate__(self) -> dict[str, Any]:  # DataLoader workers re-map the frame files themselves
        return {**self.__dict__, "_frames": {}}


def disk_size(root: Path) -> int:
    """Bytes of every file under ``root``."""
    return sum(p.stat().st_size for p in Path(root).rglob("*") if p.is_file())
