"""Dataset build samples/s, bytes per sample, frame decode speed, and training batches/s (batch 64, three views)
from the store against the same batches decoded from the bags on the fly."""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from facet0_policy.data.bag import camera_topic, mcap_path, read_episode, stamp_seconds
from facet0_policy.data.build import BuildOptions, build_dataset
from facet0_policy.data.loader import SampleDataset, make_loader, to_tensors
from facet0_policy.data.sampling import cut_episode, sample_window
from facet0_policy.data.store import disk_size

BAGS, SECONDS, BATCH, BATCHES, WORKERS = 4, 20.0, 64, 12, 2  # 2 workers: the machine has 2 cores


def _synthetic_bags(folder: Path) -> list[Path]:
    """Episode bags of the tests' synthetic kind (every stream at its cell rate, three views)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "policy"))  # the tests' bag writer
    from synthetic_bags import BagSpec, write_bag  # noqa: PLC0415 (a test helper, on the path just above)

    spec = BagSpec(stop_s=SECONDS - 0.2, end_s=SECONDS, views={"scene_left": 96, "scene_right": 96, "wrist": 96})
    return [write_bag(folder / f"ram_{seed:06d}", spec) for seed in range(BAGS)]


class OnTheFly(Dataset):
    """The same samples decoded from the bags at every access (frames read and deserialised per sample)."""

    def __init__(self, bags: list[Path], config) -> None:
        self.config, self.items, self.frames = config, [], []
        for bag in bags:
            episode = read_episode(bag)
            timeline = cut_episode(episode, config)
            self.frames.append({v: episode.frames[v].stamps_s for v in config.views})
            self.items += [(bag, timeline, int(t), len(self.frames) - 1) for t in timeline.accepted]

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, index: int) -> dict:
        from mcap.reader import SeekingReader  # noqa: PLC0415 (worker-local)
        from rosbags.typesys import Stores, get_typestore  # noqa: PLC0415 (worker-local)

        store = get_typestore(Stores.ROS2_JAZZY)
        bag, timeline, tick, which = self.items[index]
        sample = sample_window(timeline, tick, self.config.horizon)
        images = {}
        with open(mcap_path(bag), "rb") as stream:
            reader = SeekingReader(stream)
            for view in self.config.views:
                stamp = self.frames[which][view][timeline.frame_index[view][tick]]
                start = int(round(stamp * 1e9))
                for schema, _, message in reader.iter_messages([camera_topic(view)], start, start + 1_000_000):
                    msg = store.deserialize_cdr(message.data, schema.name)
                    if abs(stamp_seconds(msg.header.stamp) - stamp) < 1e-9:
                        images[view] = np.asarray(msg.data, np.uint8).reshape(msg.height, msg.width, 3)
        sample["images"] = images
        return to_tensors(sample)


def _batches_per_s(dataset: Dataset) -> float:
    loader = make_loader(dataset, batch_size=BATCH, workers=WORKERS)
    batches = iter(loader)
    next(batches)  # workers started, first batch ready
    start = time.perf_counter()
    for _ in range(BATCHES):
        batch = next(batches)
    assert batch["images"]["wrist"].shape[0] == BATCH
    return BATCHES / (time.perf_counter() - start)


def _decode_rate(bag: Path) -> float:
    from mcap.reader import SeekingReader  # noqa: PLC0415
    from rosbags.typesys import Stores, get_typestore  # noqa: PLC0415

    store = get_typestore(Stores.ROS2_JAZZY)
    with open(mcap_path(bag), "rb") as stream:
        raw = [(s.name, m.data) for s, _, m in SeekingReader(stream).iter_messages([camera_topic("wrist")])]
    start = time.perf_counter()
    for name, data in raw:
        np.asarray(store.deserialize_cdr(data, name).data)
    return len(raw) / (time.perf_counter() - start)


def run() -> list[tuple[str, float, str]]:
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as folder:
        bags = _synthetic_bags(Path(folder) / "bags")
        options = BuildOptions()
        report = build_dataset(bags, Path(folder) / "ds", options)
        size = disk_size(Path(folder) / "ds")
        stored = _batches_per_s(SampleDataset(Path(folder) / "ds", "all"))
        fly = _batches_per_s(OnTheFly(bags, options.config))
        return [
            ("image decode from a bag (rosbags CDR)", _decode_rate(bags[0]), "frames/s"),
            ("dataset build", report.samples_built / report.seconds, "samples/s (one process)"),
            ("store size (synthetic one-colour frames; a recorded sample is ~5.6 kB)", size / report.samples_built,
             "bytes/sample"),
            (f"loader from the store (batch {BATCH}, 3 views, {WORKERS} workers)", stored, "batches/s"),
            (f"same batches decoded from the bags on the fly ({WORKERS} workers)", fly, "batches/s"),
        ]
