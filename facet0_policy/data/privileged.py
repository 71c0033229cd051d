"""The privileged state at each stored sample: the bag's ``/sim/expert_view`` and TCP poses at the sample's tick.

The dataset store keeps what a policy sees (frames, state, wrench) and the labels; the privileged view the
scripted expert decided on is read back from the episode's bag (``facet0 demos record`` records it). At
tick t a sample takes the latest view stamped at or before t, never a later one. While the part is held
it moves with the TCP, so its pose at t is the TCP's pose at t composed with the part's pose in the
gripper at the view's stamp (the TCP then: the latest ``/arm/ee_pose`` at or before it); otherwise the
view's part pose. The state stamp of a sample is the header stamp of the latest ``/arm/ee_pose`` at or
before t (the one :mod:`facet0_policy.data.sampling` puts in the state); its image stamp that of the
oldest of its views' frames.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from facet0_policy.data.bag import POSE, EpisodeError, decoded_messages, stamp_seconds
from facet0_policy.data.sampling import Timeline, latest_at, sample_window
from facet0_policy.data.store import StoredEpisode
from facet0_policy.interface import exp3, quaternion_matrix
from facet0_policy.interface.scene import SCENE_WIDTH, scene_features
from msg_schemas.wire import EXPERT_VIEW, ExpertView, decode_expert_view

LABEL_ROWS = (0, 7, 49)  # the chunk rows the learnability report scores
STATIONARY_M = 1e-4  # m: row 0 within 0.1 mm of the TCP ...
STATIONARY_GRIPPER = 1e-3  # ... and its gripper command within this of the previous tick's: a stationary sample


@dataclass(frozen=True, eq=False)
class PrivilegedStream:
    """One bag's privileged view and TCP poses, sorted by stamp.

    Args:
        view_s: (M,) s, the views' stamps (sim time of each read-out).
        part: (M, 3) m and part_rotation (M, 3, 3): the part's pose in the base frame.
        held: (M,) the gripper holds the part.
        slot: (M, 3) m and slot_rotation (M, 3, 3): the task frame at the slot entrance.
        press: (M, P, 3) m, the TCP positions to press each latch stage.
        latches: (M, L) 1.0 per latch stage clicked.
        pose_s: (N,) s, header stamps of ``/arm/ee_pose``; pose: (N, 3) m and pose_rotation (N, 3, 3).
    """

    view_s: np.ndarray
    part: np.ndarray
    part_rotation: np.ndarray
    held: np.ndarray
    slot: np.ndarray
    slot_rotation: np.ndarray
    press: np.ndarray
    latches: np.ndarray
    pose_s: np.ndarray
    pose: np.ndarray
    pose_rotation: np.ndarray


def _views(views: list[ExpertView]) -> dict[str, np.ndarray]:
    views = sorted(views, key=lambda v: v.stamp_s)
    return {
        "view_s": np.array([v.stamp_s for v in views]),
        "part": np.array([v.part_pose[0] for v in views]), "part_rotation": np.array([v.part_pose[1] for v in views]),
        "held": np.array([v.part_held for v in views], bool),
        "slot": np.array([v.slot_frame[0] for v in views]), "slot_rotation": np.array([v.slot_frame[1] for v in views]),
        "press": np.array([[p[0] for p in v.press_points] for v in views]).reshape(len(views), -1, 3),
        "latches": np.array([v.latches_clicked for v in views], np.float64).reshape(len(views), -1),
    }


def read_views(bag_dir: Path) -> tuple[list[ExpertView], np.ndarray, np.ndarray, np.ndarray]:
    """(the decoded ``/sim/expert_view`` messages by stamp, (N,) ``/arm/ee_pose`` header stamps s, (N, 3) m and
    (N, 3, 3) TCP poses by stamp) of a bag; EpisodeError if it holds no view or no pose.

    Args:
        bag_dir: the episode's bag directory.
    """
    views, poses = [], []
    for topic, _, msg in decoded_messages(bag_dir, (EXPERT_VIEW, POSE)):
        if topic == EXPERT_VIEW:
            views.append(decode_expert_view(msg))
        else:
            p, q = msg.pose.position, msg.pose.orientation
            poses.append((stamp_seconds(msg.header.stamp), p.x, p.y, p.z, q.x, q.y, q.z, q.w))
    if not views or not poses:
        raise EpisodeError(f"{Path(bag_dir).name}: no {EXPERT_VIEW if not views else POSE} recorded (bags of "
                           f"`facet0 demos record` carry {EXPERT_VIEW} since the learnability report came in)")
    rows = np.array(sorted(poses, key=lambda r: r[0]))
    return sorted(views, key=lambda v: v.stamp_s), rows[:, 0], rows[:, 1:4], quaternion_matrix(rows[:, 4:8])


def read_privileged(bag_dir: Path) -> PrivilegedStream:
    """The privileged view and TCP poses a bag recorded as arrays (:func:`read_views`)."""
    views, pose_s, pose, pose_rotation = read_views(bag_dir)
    return PrivilegedStream(**_views(views), pose_s=pose_s, pose=pose, pose_rotation=pose_rotation)


@dataclass(frozen=True, eq=False)
class Samples:
    """Samples with their privileged features, label rows and stamps (N samples, R = len(rows) label rows).

    Args:
        episode: (N,) episode ids; task: (N,) task names; subgoal: (N,) sub-goal index; verb: (N,) its verb.
        features: (N, F) the privileged features (:func:`privileged_features`).
        tcp: (N, 3) m and tcp_rotation (N, 3, 3): the state's TCP pose at t.
        label: (N, R, 3) m and label_rotation (N, R, 3, 3): the target's rows, as ``sample_window`` cuts them.
        label_valid: (N, R) the row's action mask.
        stationary: (N,) row 0 within STATIONARY_M of the TCP and its gripper command unchanged since t - 1.
        lag_s: (N,) s, state stamp minus image stamp (how much older the oldest frame is than the state).
    """

    episode: np.ndarray
    task: np.ndarray
    subgoal: np.ndarray
    verb: np.ndarray
    features: np.ndarray
    tcp: np.ndarray
    tcp_rotation: np.ndarray
    label: np.ndarray
    label_rotation: np.ndarray
    label_valid: np.ndarray
    stationary: np.ndarray
    lag_s: np.ndarray

    def __len__(self) -> int:
        return int(self.episode.shape[0])

    def select(self, mask: np.ndarray) -> Samples:
        """The samples where ``mask`` (N,) holds."""
        return Samples(**{name: getattr(self, name)[mask] for name in self.__dataclass_fields__})

    @staticmethod
    def concatenate(parts: list[Samples]) -> Samples:
        """All samples of ``parts``, in order (ValueError for none)."""
        if not parts:
            raise ValueError("no samples to concatenate")
        return Samples(**{name: np.concatenate([getattr(p, name) for p in parts])
                          for name in Samples.__dataclass_fields__})


def _in_frame(position: np.ndarray, rotation: np.ndarray, other: np.ndarray, other_rotation: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """``other``'s pose in the frame (position, rotation): R^T (p_o - p), R^T R_o."""
    transpose = np.swapaxes(rotation, -1, -2)
    return np.einsum("...ij,...j->...i", transpose, other - position), transpose @ other_rotation


def _carried(stream: PrivilegedStream, view: np.ndarray, tcp: np.ndarray, tcp_rotation: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(part in the gripper at the view: position, rotation; the part's pose at the TCP pose given: position,
    rotation): a held part moves with the TCP since the view (the TCP then: the latest pose at or before it)."""
    pose = np.maximum(latest_at(stream.pose_s, stream.view_s[view]), 0)
    grip, grip_rotation = _in_frame(stream.pose[pose], stream.pose_rotation[pose], stream.part[view],
                                    stream.part_rotation[view])
    held = stream.held[view]
    part = np.where(held[:, None], tcp + np.einsum("nij,nj->ni", tcp_rotation, grip), stream.part[view])
    part_rotation = np.where(held[:, None, None], tcp_rotation @ grip_rotation, stream.part_rotation[view])
    return grip, grip_rotation, part, part_rotation


def tick_scene(stream: PrivilegedStream, timeline: Timeline) -> np.ndarray:
    """(T, SCENE_WIDTH) float32, the scene features (:func:`facet0_policy.interface.scene.scene_features`) at each
    tick: the latest view at or before it, seen from the tick's TCP; NaN before the first view."""
    times = np.asarray(timeline.tick_time(np.arange(timeline.ticks)), np.float64)
    view = latest_at(stream.view_s, times)
    out = np.full((timeline.ticks, SCENE_WIDTH), np.nan, np.float32)
    ticks, view = np.flatnonzero(view >= 0), view[view >= 0]
    if ticks.size:
        tcp, tcp_rotation = timeline.state[ticks, :3], exp3(timeline.state[ticks, 3:6])
        _, _, part, part_rotation = _carried(stream, view, tcp, tcp_rotation)
        out[ticks] = scene_features(tcp, tcp_rotation, part, part_rotation, stream.held[view], stream.slot[view],
                                    stream.slot_rotation[view], stream.press[view], stream.latches[view])
    return out


def privileged_features(tcp: np.ndarray, tcp_rotation: np.ndarray, opening: np.ndarray, stream: PrivilegedStream,
                        view: np.ndarray, subgoal: np.ndarray) -> np.ndarray:
    """(N, F) features: TCP pose and opening, part pose, held flag, part in the gripper, slot frame, slot in the
    TCP frame, part in the slot frame, press points in the TCP frame, latch flags, sub-goal index
    (rotations as 9 matrix entries).

    Args:
        tcp: (N, 3) m and tcp_rotation (N, 3, 3), the TCP pose at each sample's tick; opening: (N,) fraction.
        stream: the bag's privileged stream; view: (N,) index of each sample's view in it (>= 0).
        subgoal: (N,) the sub-goal in force.
    """
    grip, grip_rotation, part, part_rotation = _carried(stream, view, tcp, tcp_rotation)
    held = stream.held[view]
    slot, slot_rotation = stream.slot[view], stream.slot_rotation[view]
    slot_tcp, slot_tcp_rotation = _in_frame(tcp, tcp_rotation, slot, slot_rotation)
    part_slot, part_slot_rotation = _in_frame(slot, slot_rotation, part, part_rotation)
    press = np.einsum("nji,npj->npi", tcp_rotation, stream.press[view] - tcp[:, None, :])
    n = tcp.shape[0]
    blocks = [tcp, tcp_rotation, opening[:, None], part, part_rotation, held[:, None], grip, grip_rotation, slot,
              slot_rotation, slot_tcp, slot_tcp_rotation, part_slot, part_slot_rotation, press, stream.latches[view],
              subgoal[:, None]]
    return np.concatenate([np.asarray(b, np.float64).reshape(n, -1) for b in blocks], axis=1)


def label_target(stored: StoredEpisode) -> str:
    """The action target of the episode's labels: its chunk labels where it carries them, else the executed targets."""
    return "commanded" if stored.timeline.plan is None else "planned"


def _labels(stored: StoredEpisode, ticks: np.ndarray, rows: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """((N, R, 7) target rows ``rows`` of each sample, (N, R) their action masks), cut by ``sample_window``."""
    windows = [sample_window(stored.timeline, int(t), max(rows) + 1, label_target(stored)) for t in ticks]
    target = np.array([w["target"][list(rows), :7] for w in windows]).reshape(len(ticks), len(rows), 7)
    valid = np.array([w["action_mask"][list(rows)] for w in windows], bool).reshape(len(ticks), len(rows))
    return target, valid


def _stationary(stored: StoredEpisode, ticks: np.ndarray) -> np.ndarray:
    """(N,) row 0's position within STATIONARY_M of the TCP and its gripper command unchanged since t - 1."""
    (row, valid), (previous, _) = _labels(stored, ticks, (0,)), _labels(stored, np.maximum(ticks - 1, 0), (0,))
    still = np.linalg.norm(row[:, 0, :3] - stored.timeline.state[ticks, :3], axis=1) < STATIONARY_M
    return valid[:, 0] & still & (np.abs(row[:, 0, 6] - previous[:, 0, 6]) < STATIONARY_GRIPPER)


def _lag(stored: StoredEpisode, stream: PrivilegedStream, ticks: np.ndarray, times: np.ndarray) -> np.ndarray:
    """(N,) s, state stamp minus the oldest frame's stamp of each sample."""
    image = np.min([stored.arrays[f"frame_stamps.{v}"][stored.arrays[f"frame_index.{v}"][ticks]]
                    for v in stored.config.views], axis=0)
    return stream.pose_s[np.maximum(latest_at(stream.pose_s, times), 0)] - image


def episode_samples(stored: StoredEpisode, rows: tuple[int, ...] = LABEL_ROWS,
                    stream: PrivilegedStream | None = None) -> tuple[Samples, int]:
    """(the episode's accepted samples that have a privileged view at or before their tick, how many had none).

    Args:
        stored: the built episode.
        rows: the target rows to keep (each below the store's horizon).
        stream: its privileged stream (default: read from the bag the store names).
    """
    stream = read_privileged(Path(stored.info["bag"])) if stream is None else stream
    timeline, chain = stored.timeline, stored.info["subgoals"]
    accepted = timeline.accepted
    times = np.asarray(timeline.tick_time(accepted), np.float64)
    view = latest_at(stream.view_s, times)
    ticks, times, view = accepted[view >= 0], times[view >= 0], view[view >= 0]
    state, subgoal = timeline.state[ticks], timeline.subgoal_index[ticks]
    tcp_rotation = exp3(state[:, 3:6])
    target, valid = _labels(stored, ticks, rows)
    n = ticks.size
    samples = Samples(
        episode=np.full(n, stored.id, object), task=np.full(n, stored.info["task"], object), subgoal=subgoal,
        verb=np.array([chain[i][0] if 0 <= i < len(chain) else "none" for i in subgoal], object),
        features=privileged_features(state[:, :3], tcp_rotation, state[:, 6], stream, view, subgoal),
        tcp=state[:, :3], tcp_rotation=tcp_rotation, label=target[:, :, :3], label_rotation=exp3(target[:, :, 3:6]),
        label_valid=valid, stationary=_stationary(stored, ticks), lag_s=_lag(stored, stream, ticks, times))
    return samples, int(accepted.size - n)
