"""The dataset store: no-op and incremental rebuilds, an interrupted build resumes, bad bags are skipped by name,
and the ``facet0 dataset`` commands."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from synthetic_bags import BagSpec, write_bag

from facet0_policy.data import build as build_module
from facet0_policy.data.build import BuildOptions, build_dataset, find_bags
from facet0_policy.data.config import SampleConfig
from facet0_policy.data.loader import SampleDataset
from facet0_policy.data.store import MANIFEST, Manifest, split_of

OPTIONS = BuildOptions(config=SampleConfig())


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("bags")
    return [write_bag(root / f"ram_{seed:06d}", BagSpec(seed=seed)) for seed in (1, 2, 3)]


def test_a_rebuild_on_the_same_bags_is_a_no_op_and_a_changed_bag_rebuilds_alone(tmp_path, bags):
    first = build_dataset(bags, tmp_path / "ds", OPTIONS)
    assert sorted(first.built) == ["ram_000001", "ram_000002", "ram_000003"] and first.samples_built > 0
    stamp = (tmp_path / "ds" / "episodes" / "ram_000002" / "arrays.npz").stat().st_mtime_ns
    again = build_dataset(bags, tmp_path / "ds", OPTIONS)
    assert again.built == [] and sorted(again.unchanged) == sorted(first.built)
    changed = tmp_path / "changed" / "ram_000001"
    write_bag(changed, BagSpec(seed=1, stop_s=2.0))
    (tmp_path / "swap").mkdir()
    os.replace(bags[0], tmp_path / "swap" / "old")
    os.replace(changed, bags[0])
    try:
        third = build_dataset(bags, tmp_path / "ds", OPTIONS)
    finally:
        os.replace(bags[0], changed)
        os.replace(tmp_path / "swap" / "old", bags[0])
    assert third.built == ["ram_000001"] and sorted(third.unchanged) == ["ram_000002", "ram_000003"]
    assert (tmp_path / "ds" / "episodes" / "ram_000002" / "arrays.npz").stat().st_mtime_ns == stamp
    fewer = build_dataset(bags[1:], tmp_path / "ds", OPTIONS)
    assert fewer.removed == ["ram_000001"] and not (tmp_path / "ds" / "episodes" / "ram_000001").exists()


def test_an_interrupted_build_leaves_nothing_trusted_half_written_and_resumes(tmp_path, bags, monkeypatch):
    real = build_module.write_episode
    calls = []

    def dies_on_the_second(root, episode_id, *args):
        calls.append(episode_id)
        if len(calls) == 2:
            (root / "episodes" / f".tmp-{episode_id}-1").mkdir(parents=True)  # what a kill mid-write leaves
            raise KeyboardInterrupt
        return real(root, episode_id, *args)

    monkeypatch.setattr(build_module, "write_episode", dies_on_the_second)
    with pytest.raises(KeyboardInterrupt):
        build_dataset(bags, tmp_path / "ds", OPTIONS)
    manifest = Manifest.load(tmp_path / "ds")
    assert [e["id"] for e in manifest.built()] == [calls[0]]
    assert len(SampleDataset(tmp_path / "ds", "all")) > 0  # what is there reads
    monkeypatch.setattr(build_module, "write_episode", real)
    resumed = build_dataset(bags, tmp_path / "ds", OPTIONS)
    assert resumed.unchanged == [calls[0]] and len(resumed.built) == 2
    assert not list((tmp_path / "ds" / "episodes").glob(".tmp-*"))


def test_an_episode_directory_that_does_not_match_its_manifest_entry_is_rebuilt(tmp_path, bags):
    build_dataset(bags[:1], tmp_path / "ds", OPTIONS)
    info = tmp_path / "ds" / "episodes" / "ram_000001" / "episode.json"
    info.write_text(json.dumps({**json.loads(info.read_text()), "sha256": "0" * 64}))
    assert build_dataset(bags[:1], tmp_path / "ds", OPTIONS).built == ["ram_000001"]
    other = BuildOptions(config=SampleConfig(image_tolerance_s=0.05))
    assert build_dataset(bags[:1], tmp_path / "ds", other).built == ["ram_000001"]  # a new config rebuilds


def _truncated(source, target):
    target.mkdir(parents=True)
    for file in source.iterdir():
        data = file.read_bytes()
        (target / file.name).write_bytes(data[: len(data) // 2] if file.suffix == ".mcap" else data)
    return target


def _corrupted(source, target):
    target.mkdir(parents=True)
    for file in source.iterdir():
        data = bytearray(file.read_bytes())
        if file.suffix == ".mcap":
            middle = len(data) // 2
            data[middle: middle + 4096] = os.urandom(4096)
        (target / file.name).write_bytes(bytes(data))
    return target


def test_corrupt_truncated_and_incomplete_bags_are_skipped_by_name_and_the_rest_builds(tmp_path, bags):
    bad = [_truncated(bags[0], tmp_path / "bad" / "ram_000101"), _corrupted(bags[0], tmp_path / "bad" / "ram_000102"),
           write_bag(tmp_path / "bad" / "ram_000103", BagSpec(skip=("/ft/wrench",))),
           write_bag(tmp_path / "bad" / "ram_000104", BagSpec(skip=("/camera/wrist/image_raw", "/task/instruction")))]
    report = build_dataset([*bad, bags[1]], tmp_path / "ds", OPTIONS)
    reasons = dict(report.skipped)
    assert report.built == ["ram_000002"] and len(report.skipped) == 4
    assert "truncated" in reasons["ram_000101"]
    assert "corrupt" in reasons["ram_000102"] or "missing" in reasons["ram_000102"]
    assert "/ft/wrench" in reasons["ram_000103"]
    assert "/camera/wrist/image_raw" in reasons["ram_000104"] and "/task/instruction" in reasons["ram_000104"]
    assert "4 bag(s) skipped" in report.summary() and "ram_000103" in report.summary()


def test_a_build_in_worker_processes_makes_the_same_dataset_as_one_in_order(tmp_path, bags):
    from facet0_ros.commands.workers import run_jobs  # noqa: PLC0415 (the spawned pool the batch commands use)

    bad = _truncated(bags[0], tmp_path / "bad" / "ram_000101")
    serial = build_dataset([*bags, bad], tmp_path / "serial", OPTIONS)
    pooled = build_dataset([*bags, bad], tmp_path / "pooled", OPTIONS,
                           map_jobs=lambda function, jobs: run_jobs(function, jobs, 2))
    assert sorted(pooled.built) == sorted(serial.built) and pooled.samples_built == serial.samples_built
    assert [name for name, _ in pooled.skipped] == ["ram_000101"] and pooled.rejected == serial.rejected
    ids = [e["id"] for e in Manifest.load(tmp_path / "serial").built()]
    assert sorted(e["id"] for e in Manifest.load(tmp_path / "pooled").built()) == sorted(ids)
    for episode_id in ids:
        one, other = (tmp_path / root / "episodes" / episode_id / "arrays.npz" for root in ("serial", "pooled"))
        assert one.read_bytes() == other.read_bytes()
    assert build_dataset([*bags, bad], tmp_path / "pooled", OPTIONS,
                         map_jobs=lambda function, jobs: run_jobs(function, jobs, 2)).built == []  # up to date


def test_the_split_is_fixed_by_the_episode_id():
    ids = [f"ram_{i:06d}" for i in range(2000)]
    val = [i for i in ids if split_of(i, 0.1) == "val"]
    assert 150 < len(val) < 250 and val == [i for i in ids if split_of(i, 0.1) == "val"]
    assert all(split_of(i, 0.2) == "val" for i in val)  # growing the fraction only moves episodes into val


def test_the_dataset_commands_build_report_and_plot(tmp_path, bags):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    command = [sys.executable, "-m", "facet0_ros.commands.cli", "dataset"]
    built = subprocess.run([*command, "build", str(bags[0].parent), "-o", str(tmp_path / "ds"), "--no-progress"],
                           capture_output=True, text=True, env=env, timeout=120)
    assert built.returncode == 0, built.stderr
    assert "built 3 episode(s)" in built.stdout and "rejected samples: image_skew 0" in built.stdout
    shown = subprocess.run([*command, "info", str(tmp_path / "ds"), "--plot", str(tmp_path / "s.png")],
                           capture_output=True, text=True, env=env, timeout=120)
    assert shown.returncode == 0, shown.stderr
    for text in ("3 episode(s)", "samples per sub-goal", "ram 1 hold", "samples per phase", "contact fraction",
                 "rejected samples by reason", "wrench_skew", "gripper", "kB/sample"):
        assert text in shown.stdout
    assert (tmp_path / "s.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    missing = subprocess.run([*command, "info", str(tmp_path / "nothing")], capture_output=True, text=True, env=env,
                             timeout=60)
    assert missing.returncode == 1 and "not a dataset" in missing.stderr and MANIFEST in missing.stderr


def test_bags_under_a_hidden_folder_are_not_found(tmp_path):
    """A recording under way stages its unfinished bags in ``.partial/``: a build never reads them."""
    write_bag(tmp_path / "ram_000001", BagSpec())
    write_bag(tmp_path / ".partial" / "ram_000002", BagSpec())
    assert find_bags([tmp_path]) == [(tmp_path / "ram_000001").resolve()]
