"""One bag read into one episode's streams (:class:`Episode`), no rclpy: ``mcap`` for the file, ``rosbags`` for CDR.

A bag is a rosbag2-style directory (metadata.yaml and one MCAP file, ros2msg schemas, cdr) holding one
trial. Times: header stamps for the sensor streams (capture time), the bag's log time (the cell clock)
for the events and for ``/safety/target``, whose header stamp is the chunk's observation time, not
the time the target was applied. Frames are kept zstd-compressed as they are read.
"""
from __future__ import annotations

import struct
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

import numpy as np
import yaml
import zstandard
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from rosbags.serde import SerdeError

from facet0_policy.interface import VIEWS, kinematic_state, quaternion_matrix
from facet0_sim.gripper import opening_fraction
from msg_schemas.wire import (
    COARSE_CHUNK,
    INSTRUCTION,
    INTERVENTION,
    JUDGE,
    PERTURBATION,
    SUBGOAL,
    TRIAL,
    Intervention,
    JudgeVerdict,
    Perturbation,
    decode_chunk,
    decode_intervention,
    decode_judge,
    decode_perturbation,
    decode_subgoal,
    decode_target,
    decode_trial_event,
)

POSE, GRIPPER, WRENCH, TARGET = "/arm/ee_pose", "/gripper/state", "/ft/wrench", "/safety/target"
OPTIONAL_TOPICS = (JUDGE, PERTURBATION, INTERVENTION)
FRAME_COMPRESSION_LEVEL = 3  # zstd: ~2 KB a 96x96 frame, ~25 us to decompress
# What a damaged MCAP file raises while it is read: bad records, short reads, bad compression.
_READ_ERRORS: tuple[type[BaseException], ...] = (McapError, EOFError, ValueError, KeyError, IndexError,
                                                 zstandard.ZstdError, OSError)


def camera_topic(view: str) -> str:
    return f"/camera/{view}/image_raw"


def required_topics(views: tuple[str, ...] = VIEWS) -> tuple[str, ...]:
    """The topics a bag must hold (with at least one message) to become an episode."""
    return (*(camera_topic(v) for v in views), POSE, GRIPPER, WRENCH, TARGET, SUBGOAL, TRIAL, INSTRUCTION)


class EpisodeError(ValueError):
    """A bag that cannot become an episode (missing topic, corrupt or truncated file, no finished trial)."""


@dataclass(frozen=True, eq=False)
class Frames:
    """One view's frames: capture stamps (N,) s, increasing, and zstd-compressed rgb8 pixels of ``shapes[i]``."""

    stamps_s: np.ndarray
    blobs: tuple[bytes, ...]
    shapes: tuple[tuple[int, int, int], ...]

    def image(self, index: int) -> np.ndarray:
        """(H, W, 3) uint8, frame ``index`` decompressed."""
        return decompress_frame(self.blobs[index], self.shapes[index])


@dataclass(frozen=True, eq=False)
class Stream:
    """A sampled signal: stamps (N,) s, increasing, and values (N, D)."""

    stamps_s: np.ndarray
    values: np.ndarray


@dataclass(frozen=True)
class SubgoalMark:
    """A ``/task/subgoal`` message: when it was logged (s), its index, verb, instruction and force limit (N)."""

    time_s: float
    index: int
    verb: str
    instruction: str
    f_max: float


@dataclass(frozen=True, eq=False)
class Episode:
    """One trial as its bag recorded it.

    Args:
        name: the bag directory's name (the episode id unless two bags share it).
        task, seed: from the trial's start event; success: from its result (False without one).
        instruction: the task-level instruction (``/task/instruction``).
        start_s, stop_s: log times of the trial's start and of its stop (or result) event.
        frames: view -> its frames (header stamps).
        state: (N, 6) [x y z m, rx ry rz rad] of ``/arm/ee_pose`` (header stamps).
        gripper: (N, 1) opening fraction of ``/gripper/state`` (header stamps).
        wrench: (N, 6) N, N·m of ``/ft/wrench`` (header stamps, as recorded: the ring drops bad samples later).
        targets: (N, 7) executed targets of ``/safety/target`` (log times: when each was applied).
        subgoals: the sub-goal messages, in log order.
        judge_s, judges: ``/task/judge`` log times and verdicts (``judge_phase``, ``judge_contact``: their
            contact phases and contact flags).
        perturbations: the recovery windows of ``/demo/perturbation`` (none in a plain run).
        interventions: the supervisor's segments of ``/demo/intervention`` (rollouts with interventions only).
        dropped: topic -> messages that failed to convert (non-finite pose, wrong encoding...).
        complete: the trial ended with its sub-goal chain complete (its result's reason), a violation or not;
            ``success`` is complete without one.
    """

    name: str
    task: str
    seed: int
    success: bool
    instruction: str
    start_s: float
    stop_s: float
    frames: Mapping[str, Frames]
    state: Stream
    gripper: Stream
    wrench: Stream
    targets: Stream
    subgoals: tuple[SubgoalMark, ...]
    judge_s: np.ndarray
    judges: tuple[JudgeVerdict, ...]
    perturbations: tuple[Perturbation, ...] = ()
    interventions: tuple[Intervention, ...] = ()
    dropped: Mapping[str, int] = field(default_factory=dict)
    complete: bool = False

    @property
    def judge_phase(self) -> tuple[str, ...]:
        return tuple(j.phase for j in self.judges)

    @property
    def judge_contact(self) -> np.ndarray:
        return np.array([j.contact for j in self.judges], bool)


def decompress_frame(blob: bytes, shape: tuple[int, int, int]) -> np.ndarray:
    """(H, W, 3) uint8 from one zstd frame blob."""
    pixels = bytearray(zstandard.ZstdDecompressor().decompress(blob))  # writable: the loader hands it to torch
    return np.frombuffer(pixels, dtype=np.uint8).reshape(shape)


def stamp_seconds(stamp: Any) -> float:
    """``builtin_interfaces/Time`` -> s (the ROS assembler's formula)."""
    return stamp.sec + stamp.nanosec * 1e-9


def mcap_path(bag_dir: Path) -> Path:
    """The MCAP file of a bag directory: its one ``.mcap``, else metadata.yaml's first file."""
    bag_dir = Path(bag_dir)
    candidates = sorted(bag_dir.glob("*.mcap"))
    metadata = bag_dir / "metadata.yaml"
    if len(candidates) != 1 and metadata.is_file():
        try:
            info = (yaml.safe_load(metadata.read_text(encoding="utf-8")) or {}).get("rosbag2_bagfile_information", {})
        except yaml.YAMLError as error:
            raise EpisodeError(f"{bag_dir.name}: metadata.yaml is not YAML ({error})") from None
        paths = info.get("relative_file_paths") or [f.get("path") for f in info.get("files") or ()]
        if paths and (bag_dir / paths[0]).is_file():
            return bag_dir / paths[0]
    if len(candidates) != 1:
        raise EpisodeError(f"{bag_dir.name}: {len(candidates)} .mcap files and no usable metadata.yaml: not a bag")
    return candidates[0]


class _Collector:
    """Converts each message as it is read into the lists of one episode."""

    def __init__(self, views: tuple[str, ...]) -> None:
        self.views = views
        self.compressor = zstandard.ZstdCompressor(level=FRAME_COMPRESSION_LEVEL)
        self.frames: dict[str, list[tuple[float, bytes, tuple[int, int, int]]]] = {v: [] for v in views}
        self.rows: dict[str, list[tuple[float, Any]]] = defaultdict(list)
        self.counts: dict[str, int] = defaultdict(int)
        self.dropped: dict[str, int] = defaultdict(int)
        self.handlers: dict[str, Callable[[float, Any], None]] = {
            **{camera_topic(v): self._image(v) for v in views},
            POSE: self._pose, GRIPPER: self._gripper, WRENCH: self._wrench, TARGET: self._target,
            SUBGOAL: self._event(SUBGOAL, decode_subgoal), TRIAL: self._event(TRIAL, decode_trial_event),
            INSTRUCTION: self._event(INSTRUCTION, lambda m: str(m.data)), JUDGE: self._event(JUDGE, decode_judge),
            PERTURBATION: self._event(PERTURBATION, decode_perturbation),
            INTERVENTION: self._event(INTERVENTION, decode_intervention),
        }

    def add(self, topic: str, log_s: float, raw: Callable[[], Any]) -> None:
        self.counts[topic] += 1
        try:
            self.handlers[topic](log_s, raw())
        except (SerdeError, ValueError, TypeError, AttributeError, IndexError, KeyError, struct.error,
                UnicodeDecodeError):  # SerdeError: the strict CDR reader refused it (bytes after its CDR, say)
            self.dropped[topic] += 1

    def _image(self, view: str) -> Callable[[float, Any], None]:
        def handle(_: float, msg: Any) -> None:
            height, width, step = int(msg.height), int(msg.width), int(msg.step)
            if msg.encoding != "rgb8" or step < 3 * width or len(msg.data) != height * step:
                raise ValueError(f"image {msg.encoding} {height}x{width} step {step}")
            pixels = np.asarray(msg.data, dtype=np.uint8).reshape(height, step)[:, : 3 * width]
            blob = self.compressor.compress(np.ascontiguousarray(pixels).tobytes())
            self.frames[view].append((stamp_seconds(msg.header.stamp), blob, (height, width, 3)))
        return handle

    def _pose(self, _: float, msg: Any) -> None:
        p, q = msg.pose.position, msg.pose.orientation
        row = np.array([p.x, p.y, p.z, q.x, q.y, q.z, q.w], dtype=np.float64)
        if not (np.all(np.isfinite(row)) and np.linalg.norm(row[3:]) > 0.5):
            raise ValueError("ee_pose: not a finite pose with a unit quaternion")
        self.rows[POSE].append((stamp_seconds(msg.header.stamp), row))

    def _gripper(self, _: float, msg: Any) -> None:
        if len(msg.position) != 1 or not np.isfinite(msg.position[0]):
            raise ValueError("gripper/state: expected one finite width")
        self.rows[GRIPPER].append((stamp_seconds(msg.header.stamp), [opening_fraction(msg.position[0])]))

    def _wrench(self, _: float, msg: Any) -> None:
        f, t = msg.wrench.force, msg.wrench.torque
        self.rows[WRENCH].append((stamp_seconds(msg.header.stamp), [f.x, f.y, f.z, t.x, t.y, t.z]))

    def _target(self, log_s: float, msg: Any) -> None:
        self.rows[TARGET].append((log_s, decode_target(msg)))

    def _event(self, topic: str, decode: Callable[[Any], Any]) -> Callable[[float, Any], None]:
        def handle(log_s: float, msg: Any) -> None:
            self.rows[topic].append((log_s, decode(msg)))
        return handle


def _stream(rows: list[tuple[float, Any]], width: int) -> Stream:
    """Rows sorted by stamp (stable: equal stamps keep the recorded order)."""
    stamps = np.array([r[0] for r in rows], dtype=np.float64)
    values = np.array([r[1] for r in rows], dtype=np.float64).reshape(len(rows), width)
    order = np.argsort(stamps, kind="stable")
    return Stream(stamps[order], values[order])


def _frames(rows: list[tuple[float, bytes, tuple[int, int, int]]]) -> Frames:
    rows = sorted(rows, key=lambda r: r[0])
    return Frames(np.array([r[0] for r in rows], dtype=np.float64), tuple(r[1] for r in rows),
                  tuple(r[2] for r in rows))


@dataclass(frozen=True)
class _Raw:
    """A message not decoded yet (the collector decodes it, so one bad message is dropped, not the bag)."""

    decode: Callable[[bytes, str], Any]
    data: bytes
    type_name: str

    def __call__(self) -> Any:
        return self.decode(self.data, self.type_name)


def _messages(path: Path, topics: tuple[str, ...]) -> Iterator[tuple[str, float, _Raw]]:
    """(topic, log time s, the message to decode) in file order; EpisodeError for a truncated or corrupt file."""
    from rosbags.typesys import Stores, get_typestore  # noqa: PLC0415 (builds the type store: only when a bag is read)

    decode = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr  # strict: a message with bytes after its CDR fails
    with open(path, "rb") as stream:
        reader = SeekingReader(stream, validate_crcs=True)
        try:
            summary = reader.get_summary()
        except _READ_ERRORS:
            summary = None
        if summary is None or not summary.chunk_indexes:
            raise EpisodeError(f"{path.parent.name}: truncated (no MCAP summary: the recorder did not close it; "
                               "`facet0 bag reindex` recovers what reached the disk)")
        try:
            for schema, channel, message in reader.iter_messages(topics=list(topics), log_time_order=False):
                yield channel.topic, message.log_time * 1e-9, _Raw(decode, message.data, schema.name)
        except _READ_ERRORS as error:
            raise EpisodeError(f"{path.parent.name}: corrupt ({type(error).__name__}: {error})") from None


def decoded_messages(bag_dir: Path, topics: tuple[str, ...]) -> Iterator[tuple[str, float, Any]]:
    """(topic, log time s, decoded message) of ``topics`` in file order; EpisodeError for a truncated or corrupt file.

    Args:
        bag_dir: a rosbag2-style directory (metadata.yaml and one MCAP file).
        topics: the topics to read.
    """
    for topic, log_s, raw in _messages(mcap_path(Path(bag_dir)), topics):
        yield topic, log_s, raw()


def read_chunks(bag_dir: Path, topic: str = COARSE_CHUNK) -> Stream:
    """The chunks a bag recorded on ``topic`` (the coarse policy's proposals by default): stamps (N,) s, the due time
    of each chunk's row 0 (the observation it was decided for), increasing, and values (N, H, 13); none: (0,), (0,)."""
    rows = sorted(((stamp_seconds(msg.header.stamp), decode_chunk(msg))
                   for _, _, msg in decoded_messages(bag_dir, (topic,))), key=lambda row: row[0])
    if not rows:
        return Stream(np.zeros(0), np.zeros(0))
    return Stream(np.array([t for t, _ in rows]), np.stack([c for _, c in rows]))


def _trial(name: str, events: list[tuple[float, Any]]) -> tuple[Any, float, float, bool, bool]:
    """(start event, start s, stop s, success, chain complete) of the bag's one trial."""
    starts = [(t, e) for t, e in events if e.event == "start"]
    if len(starts) != 1:
        raise EpisodeError(f"{name}: {len(starts)} trial start events on {TRIAL}, expected 1 (one bag, one trial)")
    start_s, start = starts[0]
    ends = [(t, e) for t, e in events if e.event in ("stop", "result") and t >= start_s]
    if not ends:
        raise EpisodeError(f"{name}: the trial never stopped (no stop or result event on {TRIAL})")
    result = next((e for _, e in ends if e.event == "result"), None)
    return (start, start_s, min(t for t, _ in ends), bool(result is not None and result.record.metrics.success),
            bool(result is not None and result.record.reason == "complete"))


def read_episode(bag_dir: Path, views: tuple[str, ...] = VIEWS) -> Episode:
    """The episode a bag directory holds; EpisodeError naming the bag and what is wrong.

    Args:
        bag_dir: a rosbag2-style directory (metadata.yaml and one MCAP file).
        views: the camera views to read.
    """
    bag_dir = Path(bag_dir)
    if not bag_dir.is_dir():
        raise EpisodeError(f"{bag_dir}: no such bag directory")
    collector = _Collector(tuple(views))
    wanted = (*required_topics(tuple(views)), *OPTIONAL_TOPICS)
    for topic, log_s, raw in _messages(mcap_path(bag_dir), wanted):
        collector.add(topic, log_s, raw)
    missing = [t for t in required_topics(tuple(views)) if collector.counts[t] == 0]
    if missing:
        raise EpisodeError(f"{bag_dir.name}: missing required topic(s) {', '.join(missing)}")
    return _episode(bag_dir.name, collector)


def _episode(name: str, c: _Collector) -> Episode:
    for rows in c.rows.values():
        rows.sort(key=lambda row: row[0])  # by log time (or stamp); stable, so ties keep the file order
    start, start_s, stop_s, success, complete = _trial(name, c.rows[TRIAL])
    instructions = [(t, text) for t, text in c.rows[INSTRUCTION] if t <= stop_s] or c.rows[INSTRUCTION]
    pose = _stream(c.rows[POSE], 7)
    rotations = quaternion_matrix(pose.values[:, 3:])
    state = kinematic_state(pose.values[:, :3], rotations, np.zeros(len(pose.values)))[:, :6]
    judges = c.rows[JUDGE]
    for topic in (POSE, GRIPPER, WRENCH, TARGET):
        if not c.rows[topic]:
            raise EpisodeError(f"{name}: no usable message on {topic} ({c.dropped[topic]} failed to convert)")
    return Episode(
        name=name, task=start.task, seed=start.seed, success=success, instruction=instructions[-1][1],
        start_s=start_s, stop_s=stop_s, frames={v: _frames(rows) for v, rows in c.frames.items()},
        state=Stream(pose.stamps_s, state), gripper=_stream(c.rows[GRIPPER], 1), wrench=_stream(c.rows[WRENCH], 6),
        targets=_stream(c.rows[TARGET], 7),
        subgoals=tuple(SubgoalMark(t, s.index, s.subgoal.verb, s.subgoal.instruction, s.subgoal.f_max)
                       for t, s in c.rows[SUBGOAL]),
        judge_s=np.array([t for t, _ in judges], dtype=np.float64), judges=tuple(j for _, j in judges),
        perturbations=tuple(p for _, p in c.rows[PERTURBATION]),
        interventions=tuple(m for _, m in c.rows[INTERVENTION]), dropped=dict(c.dropped), complete=complete)
