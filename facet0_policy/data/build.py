"""``facet0 dataset build``: bags -> the dataset store, incrementally (an unchanged bag is not read again).

Each bag is fingerprinted; an episode whose manifest entry and directory carry the same hash and
config is kept as it is. A bag that cannot become an episode (missing topic, corrupt or truncated
file, no finished trial) is reported by name and skipped, and the others still build. A failed trial
is kept (labelled ``success: false``) only with ``include_failed``; otherwise it is listed as
excluded and has no samples.
"""
from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterable, Iterator, Sequence

import numpy as np

from facet0_policy.data.bag import EpisodeError, read_episode
from facet0_policy.data.config import SampleConfig
from facet0_policy.data.labels import EXECUTED, chunk_labels, default_label_sources, label_version
from facet0_policy.data.privileged import read_privileged, tick_scene
from facet0_policy.data.sampling import REJECTION_REASONS, Timeline, cut_episode, with_chunk_labels
from facet0_policy.data.store import (
    BagRecord,
    Manifest,
    StoreError,
    clean_partial,
    entry_of,
    fingerprint,
    is_trusted,
    remove_episode,
    write_episode,
)


@dataclass(frozen=True)
class BuildOptions:
    """What a build makes.

    Args:
        config: how samples are cut (default: the policy nodes' K and max gap, :meth:`SampleConfig.from_params`).
        val_fraction: the share of episodes in the validation split, [0, 1) (by episode id).
        include_failed: keep failed trials, labelled, instead of excluding them.
    """

    config: SampleConfig = field(default_factory=SampleConfig.from_params)
    val_fraction: float = 0.1
    include_failed: bool = False

    def __post_init__(self) -> None:
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"BuildOptions.val_fraction = {self.val_fraction}, allowed [0, 1)")


@dataclass
class BuildReport:
    """What a build did: episodes built, kept unchanged, excluded (failed trials), removed and skipped (bag, why)."""

    built: list[str] = field(default_factory=list)
    unchanged: list[str] = field(default_factory=list)
    excluded: list[str] = field(default_factory=list)
    removed: list[str] = field(default_factory=list)
    skipped: list[tuple[str, str]] = field(default_factory=list)
    samples_built: int = 0
    rejected: Counter = field(default_factory=Counter)
    seconds: float = 0.0

    def merge(self, other: BuildReport) -> None:
        """Add ``other``'s figures (a worker's part of the build) to these."""
        for name in ("built", "unchanged", "excluded", "removed", "skipped"):
            getattr(self, name).extend(getattr(other, name))
        self.samples_built += other.samples_built
        self.rejected.update(other.rejected)

    def summary(self) -> str:
        """A few lines for the terminal."""
        rate = self.samples_built / self.seconds if self.seconds > 0 else 0.0
        lines = [f"built {len(self.built)} episode(s) ({self.samples_built} samples, {rate:.0f} samples/s), "
                 f"{len(self.unchanged)} unchanged, {len(self.excluded)} excluded (failed trial), "
                 f"{len(self.removed)} removed, {len(self.skipped)} bag(s) skipped"]
        if self.built:
            lines.append("rejected samples: " + ", ".join(f"{r} {self.rejected[r]}" for r in REJECTION_REASONS))
        lines += [f"skipped {bag}: {why}" for bag, why in self.skipped]
        return "\n".join(lines)


def find_bags(paths: Iterable[Path]) -> list[Path]:
    """Bag directories: each path that is a bag, else the bags below it (sorted; not under a hidden folder, such as
    the ``.partial/`` of a recording under way); ValueError for a path with none."""
    bags: list[Path] = []
    for path in map(Path, paths):
        if not path.exists():
            raise ValueError(f"{path}: no such bag or directory")

        def below(pattern: str, root: Path = path) -> list[Path]:
            return sorted({p.parent for p in root.rglob(pattern)
                           if not any(part.startswith(".") for part in p.relative_to(root).parts)})

        found = [path] if _is_bag(path) else below("metadata.yaml")
        found += [] if found else below("*.mcap")
        if not found:
            raise ValueError(f"{path}: no bag in it (a bag is a directory with metadata.yaml and an .mcap file)")
        bags += found
    return list(dict.fromkeys(p.resolve() for p in bags))


def _is_bag(path: Path) -> bool:
    return path.is_dir() and ((path / "metadata.yaml").is_file() or any(path.glob("*.mcap")))


def episode_ids(bags: Sequence[Path], manifest: Manifest) -> dict[Path, str]:
    """Bag -> episode id: its directory name, or ``<parent>-<name>`` where two bags share a name (a known bag keeps
    the id it was built under)."""
    known = {path: entry["id"] for path, entry in manifest.entries.items()}
    names = Counter(b.name for b in bags)
    ids = {}
    for bag in bags:
        fresh = bag.name if names[bag.name] == 1 else f"{bag.parent.name}-{bag.name}"
        ids[bag] = known.get(str(bag), fresh)
    clashes = [i for i, n in Counter(ids.values()).items() if n > 1]
    if clashes:
        raise ValueError(f"episode id(s) {clashes} would name two bags; rename one of the bag directories")
    return ids


def _open_manifest(root: Path, options: BuildOptions) -> Manifest:
    try:
        manifest = Manifest.load(root)
    except StoreError:
        if (root / "dataset.json").exists():
            raise
        root.mkdir(parents=True, exist_ok=True)
        return Manifest(options.config, options.val_fraction, options.include_failed)
    manifest.config, manifest.val_fraction = options.config, options.val_fraction
    manifest.include_failed = options.include_failed
    return manifest


def _build_one(root: Path, bag: Path, episode_id: str, record: BagRecord, options: BuildOptions,
               report: BuildReport) -> dict:
    episode = read_episode(bag, options.config.views)
    if not episode.success and not options.include_failed:
        remove_episode(root, episode_id)
        report.excluded.append(episode_id)
        return {**entry_of(record, episode_id, options.config, "excluded"), "task": episode.task,
                "seed": episode.seed, "success": False, "samples": 0}
    timeline = cut_episode(episode, options.config)
    plan = chunk_labels(options.config.labels, bag, episode, timeline, options.config.horizon)
    timeline = with_chunk_labels(timeline, plan, _scene(bag, timeline))
    entry = write_episode(root, episode_id, episode, timeline, record, options.config)
    report.built.append(episode_id)
    report.samples_built += entry["samples"]
    report.rejected.update(timeline.rejected)
    return entry


def _scene(bag: Path, timeline: Timeline) -> np.ndarray | None:
    """The privileged scene features at each tick, None for a bag without ``/sim/expert_view``."""
    try:
        stream = read_privileged(bag)
    except EpisodeError:
        return None
    return tick_scene(stream, timeline)


def build_dataset(bag_paths: Iterable[Path], root: Path, options: BuildOptions | None = None,
                  progress: Callable[[Iterable], Iterable] | None = None,
                  map_jobs: Callable[[Callable, list], Iterable] | None = None) -> BuildReport:
    """Build or update the dataset at ``root`` from the bags named (the dataset becomes exactly those bags).

    Args:
        bag_paths: bag directories, or directories holding bags.
        root: the dataset directory (created if absent).
        options: config, split fraction, failed trials.
        progress: wraps the iteration over the bags to build (e.g. ``tqdm``); None for none.
        map_jobs: ``map_jobs(function, jobs)`` yields ``function(job)`` of every job in any order, e.g. in worker
            processes (each bag's episode is its own folder; the manifest is written here, after each); None: in
            this process, in order.
    """
    options = options or BuildOptions()
    if options.config.labels != EXECUTED:
        default_label_sources().get(options.config.labels)  # an unknown source fails before any bag is read
        config = replace(options.config, label_version=label_version(options.config.labels))
        options = replace(options, config=config)
    start, root = time.perf_counter(), Path(root)
    bags = find_bags(bag_paths)
    manifest = _open_manifest(root, options)
    clean_partial(root)
    ids, report = episode_ids(bags, manifest), BuildReport()
    for stale in sorted(set(manifest.entries) - {str(b) for b in bags}):
        report.removed.append(manifest.entries.pop(stale)["id"])
        remove_episode(root, report.removed[-1])
    manifest.save(root)
    jobs = [(root, bag, ids[bag], record, options) for bag in bags
            if (record := _settle(root, bag, ids[bag], manifest, options, report)) is not None]
    results = _Sized((map_jobs or map)(_build_job, jobs), len(jobs))
    for bag, entry, part in progress(results) if progress else results:
        if entry is None:
            manifest.entries.pop(str(bag), None)
        else:
            manifest.entries[str(bag)] = entry
        report.merge(part)
        manifest.save(root)
    report.seconds = time.perf_counter() - start
    return report


class _Sized:
    """An iterator with a length (a progress bar's total)."""

    def __init__(self, items: Iterable, count: int) -> None:
        self.items, self.count = iter(items), count

    def __iter__(self) -> Iterator:
        return self.items

    def __len__(self) -> int:
        return self.count


def _build_job(job: tuple[Path, Path, str, BagRecord, BuildOptions]) -> tuple[Path, dict | None, BuildReport]:
    """One bag's episode built (in any process): (the bag, its manifest entry or None if skipped, what it did)."""
    root, bag, episode_id, record, options = job
    report = BuildReport()
    try:
        return bag, _build_one(root, bag, episode_id, record, options, report), report
    except EpisodeError as error:
        remove_episode(root, episode_id)
        report.skipped.append((bag.name, str(error)))
        return bag, None, report


def _settle(root: Path, bag: Path, episode_id: str, manifest: Manifest, options: BuildOptions,
            report: BuildReport) -> BagRecord | None:
    """The bag's fingerprint if its episode must be built; None where it is up to date or now excluded (the
    manifest saved)."""
    previous = manifest.entries.get(str(bag))
    known = None if previous is None else BagRecord(previous["path"], previous["size"], previous["mtime_ns"],
                                                     previous["sha256"])
    record = fingerprint(bag, known)
    if previous is not None and is_trusted(root, previous, record, options.config):
        keep = previous["success"] or options.include_failed
        if (previous["status"] == "built") == keep:  # built and wanted, or excluded and still not wanted
            report.unchanged.append(episode_id)
            return None
        if not keep:  # a failed trial built before, now excluded
            remove_episode(root, episode_id)
            manifest.entries[str(bag)] = {**previous, "status": "excluded", "samples": 0}
            report.excluded.append(episode_id)
            manifest.save(root)
            return None
    return record
