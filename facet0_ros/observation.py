"""The small frozen transforms that build the policy observation from messages, and the assembler that keeps them.

What a policy sees (:class:`~facet0_policy.interface.PolicyObservation`, defined by the light policy
interface, arrays only): the latest frame of each camera view (with its age
and a validity mask), the instruction and the current sub-goal, the 7-D kinematic state
``[x y z rx ry rz gripper]`` (TCP position m and rotation vector rad in the base frame from
``/arm/ee_pose``, gripper opening fraction from ``/gripper/state``) and the causal wrench history:
the ``/ft/wrench`` sample at or before each of the last K ticks of the 15 Hz data timeline (ticks at
whole multiples of the contract's ``row_period_s``, never later than the decision time), (K, 6) N,
N·m in the sensor frame, with a mask of the ticks that have a sample no older than
``wrench_max_gap_s``.

Message -> numpy is a chain of small frozen transforms, one per message type (:class:`ImageToArray`,
:class:`PoseToTcp`, :class:`GripperToOpening`, :class:`WrenchToArray`, :class:`StatusToSubgoal`); each one's
``to_msg`` is the mirror encoding
(used by tests, benchmarks and any node that publishes the input). The interface's
:class:`~facet0_policy.interface.WrenchRing` holds the high-rate wrench stream in a buffer allocated
once and resamples it on demand (the dataset builder samples bags the same way).
:class:`ObservationAssembler` keeps the latest converted input of each kind and builds the
observation at a decision time; every array it hands out is a fresh, writable copy. No rclpy here:
messages are only read attribute by attribute.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from facet0_policy.interface import (
    DATA_RATE_HZ,
    VIEWS,
    PolicyObservation,
    WrenchRing,
    data_ticks,
    quaternion_matrix,
)
from facet0_policy.interface import kinematic_state as state_vector
from facet0_policy.interface.scene import scene_features
from facet0_sim.expert import ExpertObservation
from facet0_sim.gripper import GRIPPER_MAX_WIDTH, opening_fraction
from msg_schemas.wire import SubgoalCommand, decode_subgoal, encode_subgoal

Pose = tuple[np.ndarray, np.ndarray]  # (p (3,) m, R (3, 3)) in the base frame


class ObservationError(ValueError):
    """A message that cannot be converted (wrong encoding, size, non-finite pose)."""


def stamp_seconds(stamp: Any) -> float:
    """``builtin_interfaces/Time`` -> s."""
    return stamp.sec + stamp.nanosec * 1e-9


def time_msg(seconds: float) -> Any:
    """s -> ``builtin_interfaces/Time`` (the inverse of :func:`stamp_seconds`, 1 ns resolution)."""
    from builtin_interfaces.msg import Time  # noqa: PLC0415 (only to_msg builds a ROS message; reading one needs no message package)

    nanoseconds = int(round(seconds * 1e9))
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


# ----- transforms: one message type -> numpy each ---------------------------------------------
@dataclass(frozen=True)
class ImageToArray:
    """``sensor_msgs/Image`` -> (H, W, 3) uint8 RGB, a zero-copy view of the message's buffer.

    Args:
        encoding: the only encoding accepted (the contract's camera topics are rgb8).
    """

    encoding: str = "rgb8"

    def __call__(self, msg: Any) -> np.ndarray:
        if msg.encoding != self.encoding:
            raise ObservationError(f"image.encoding {msg.encoding!r}, expected {self.encoding!r}")
        height, width, step = int(msg.height), int(msg.width), int(msg.step)
        if step < 3 * width or len(msg.data) != height * step:
            raise ObservationError(
                f"image: {len(msg.data)} bytes with step {step} for {height}x{width} rgb8, "
                f"expected height * step bytes and step >= {3 * width}")
        rows = np.frombuffer(msg.data, dtype=np.uint8).reshape(height, step)
        image = rows[:, : 3 * width].reshape(height, width, 3)
        image.flags.writeable = False
        return image

    def to_msg(self, image: np.ndarray, stamp_s: float, frame_id: str = "") -> Any:
        """(H, W, 3) uint8 -> the message this transform reads back as ``image``."""
        from sensor_msgs.msg import Image  # noqa: PLC0415 (only to_msg builds a ROS message; reading one needs no message package)

        height, width, _ = image.shape
        msg = Image(height=height, width=width, encoding=self.encoding, is_bigendian=0, step=3 * width,
                    data=np.ascontiguousarray(image, dtype=np.uint8).tobytes())
        msg.header.stamp, msg.header.frame_id = time_msg(stamp_s), frame_id
        return msg


@dataclass(frozen=True)
class PoseToTcp:
    """``geometry_msgs/PoseStamped`` -> the TCP pose (p (3,) m, R (3, 3)); the quaternion is normalised."""

    def __call__(self, msg: Any) -> Pose:
        p, q = msg.pose.position, msg.pose.orientation
        position = np.array([p.x, p.y, p.z], dtype=np.float64)
        coeffs = np.array([q.x, q.y, q.z, q.w], dtype=np.float64)
        norm = float(np.linalg.norm(coeffs))
        if not (np.all(np.isfinite(position)) and math.isfinite(norm) and norm > 0.5):
            raise ObservationError(f"ee_pose: position {position.tolist()}, quaternion {coeffs.tolist()} "
                                   "is not a finite pose with a unit quaternion")
        return position, quaternion_matrix(coeffs)

    def to_msg(self, pose: Pose, stamp_s: float, frame_id: str = "base_link") -> Any:
        """(p, R) -> the ``PoseStamped`` this transform reads back as ``pose``."""
        from geometry_msgs.msg import PoseStamped  # noqa: PLC0415 (only to_msg builds a ROS message; reading one needs no message package)

        msg = PoseStamped()
        msg.header.stamp, msg.header.frame_id = time_msg(stamp_s), frame_id
        position, orientation = msg.pose.position, msg.pose.orientation
        position.x, position.y, position.z = (float(v) for v in pose[0])
        orientation.x, orientation.y, orientation.z, orientation.w = pin.Quaternion(pose[1]).coeffs().tolist()
        return msg


@dataclass(frozen=True)
class GripperToOpening:
    """``/gripper/state`` (``sensor_msgs/JointState``, width m) -> opening fraction [0 closed, 1 open].

    Args:
        max_width: m, the width of a fully open gripper.
    """

    max_width: float = GRIPPER_MAX_WIDTH

    def __call__(self, msg: Any) -> float:
        if len(msg.position) != 1 or not math.isfinite(msg.position[0]):
            raise ObservationError(f"gripper/state.position {list(msg.position)}, expected one finite width")
        return opening_fraction(msg.position[0], self.max_width)

    def to_msg(self, opening: float, stamp_s: float, grasping: bool = False) -> Any:
        """An opening fraction -> the ``/gripper/state`` message this transform reads back as it."""
        from sensor_msgs.msg import JointState  # noqa: PLC0415 (only to_msg builds a ROS message; reading one needs no message package)

        msg = JointState(name=["gripper_width"], position=[opening * self.max_width], velocity=[0.0],
                         effort=[1.0 if grasping else 0.0])
        msg.header.stamp = time_msg(stamp_s)
        return msg


@dataclass(frozen=True)
class WrenchToArray:
    """``geometry_msgs/WrenchStamped`` -> (stamp s, (6,) [fx fy fz N, tx ty tz N·m])."""

    def __call__(self, msg: Any) -> tuple[float, np.ndarray]:
        f, t = msg.wrench.force, msg.wrench.torque
        return stamp_seconds(msg.header.stamp), np.array([f.x, f.y, f.z, t.x, t.y, t.z], dtype=np.float64)

    def to_msg(self, stamp_s: float, wrench: np.ndarray, frame_id: str = "ft_sensor") -> Any:
        """(stamp s, (6,) wrench) -> the ``WrenchStamped`` this transform reads back as them."""
        from geometry_msgs.msg import WrenchStamped  # noqa: PLC0415 (only to_msg builds a ROS message; reading one needs no message package)

        msg = WrenchStamped()
        msg.header.stamp, msg.header.frame_id = time_msg(stamp_s), frame_id
        f, t = msg.wrench.force, msg.wrench.torque
        f.x, f.y, f.z, t.x, t.y, t.z = (float(v) for v in wrench)
        return msg


@dataclass(frozen=True)
class StatusToSubgoal:
    """``/task/subgoal`` (``diagnostic_msgs/DiagnosticStatus``) -> the sub-goal in force.

    The codec is :mod:`msg_schemas.wire` (``decode_subgoal`` / ``encode_subgoal``): index, verb,
    instruction, force axes, setpoint, F_max and the trial's task-frame rotation.

    Args:
        task: the task name ``to_msg`` writes in ``hardware_id``.
    """

    task: str = ""

    def __call__(self, msg: Any) -> SubgoalCommand:
        return decode_subgoal(msg)

    def to_msg(self, command: SubgoalCommand) -> Any:
        """The ``/task/subgoal`` message this transform reads back as ``command``."""
        from facet0_ros.plumbing import messages  # noqa: PLC0415 (only to_msg builds a ROS message; reading one needs no message package)

        return messages.to_msg(encode_subgoal(command, self.task))


def kinematic_state(tcp_pose: Pose, opening: float) -> np.ndarray:
    """(7,) [x y z m, rx ry rz rad (rotation vector), gripper opening fraction]: the interface's
    :func:`~facet0_policy.interface.kinematic_state`, the one the dataset builder uses (equal to ``pin.log3``)."""
    return state_vector(tcp_pose[0], tcp_pose[1], opening)


# ----- the observation ------------------------------------------------------------------------------
@dataclass(frozen=True)
class ObservationConfig:
    """How observations are assembled.

    Args:
        wrench_history_length: K, ticks of wrench history, [1, 100].
        wrench_max_gap_s: s, a tick whose latest sample is older than this is masked, (0, 1].
        wrench_stream_rate_hz: Hz, the highest /ft/wrench rate expected (sizes the ring), [15, 5000].
        image_max_age_s: s, a view whose latest frame is older than this is invalid, (0, 10].
        state_max_age_s: s, a TCP pose or gripper state older than this is invalid, (0, 10].
        expert_view_max_age_s: s, a privileged expert view older than this is not used, (0, 10].
        data_rate_hz: Hz, the data timeline the wrench history is sampled on.
        views: camera views, in order (none for a backend that reads no camera frames).
        gripper_max_width: m, the width of a fully open gripper.
    """

    wrench_history_length: int = 10
    wrench_max_gap_s: float = 0.02
    wrench_stream_rate_hz: float = 500.0
    image_max_age_s: float = 0.2
    state_max_age_s: float = 0.05
    expert_view_max_age_s: float = 0.1
    data_rate_hz: float = DATA_RATE_HZ
    views: tuple[str, ...] = VIEWS
    gripper_max_width: float = GRIPPER_MAX_WIDTH

    def __post_init__(self) -> None:
        if not 1 <= self.wrench_history_length <= 100:
            raise ValueError(f"ObservationConfig.wrench_history_length = {self.wrench_history_length}, "
                             "allowed [1, 100]")
        for name, low, high in (("wrench_max_gap_s", 0.0, 1.0), ("image_max_age_s", 0.0, 10.0),
                                ("state_max_age_s", 0.0, 10.0), ("expert_view_max_age_s", 0.0, 10.0)):
            value = getattr(self, name)
            if not (math.isfinite(value) and low < value <= high):
                raise ValueError(f"ObservationConfig.{name} = {value} s, allowed ({low}, {high}]")
        if not 15.0 <= self.wrench_stream_rate_hz <= 5000.0:
            raise ValueError(f"ObservationConfig.wrench_stream_rate_hz = {self.wrench_stream_rate_hz} Hz, "
                             "allowed [15, 5000]")
        if not (self.data_rate_hz > 0.0 and self.gripper_max_width > 0.0):
            raise ValueError(f"ObservationConfig: data_rate_hz = {self.data_rate_hz}, gripper_max_width = "
                             f"{self.gripper_max_width}: expected > 0, > 0")

    @property
    def ring_capacity(self) -> int:
        """Samples the wrench ring keeps: twice the stream over the history span plus one tick."""
        span_s = (self.wrench_history_length + 1) / self.data_rate_hz
        return max(16, math.ceil(2.0 * self.wrench_stream_rate_hz * span_s))


_IDENTITY_POSE: Pose = (np.zeros(3), np.eye(3))


def observed_scene(view: ExpertObservation, view_tcp: Pose | None) -> np.ndarray:
    """(SCENE_WIDTH,) the scene features of a completed view; a held part carried along with the TCP since the view
    (``view_tcp``: the TCP pose measured when it arrived), as the dataset builder carries it to each tick."""
    tcp, tcp_rotation = view.tcp_pose
    part, part_rotation = view.part_pose
    if view.part_held and view_tcp is not None:
        grip, grip_rotation = view_tcp[1].T @ (part - view_tcp[0]), view_tcp[1].T @ part_rotation
        part, part_rotation = tcp + tcp_rotation @ grip, tcp_rotation @ grip_rotation
    press = np.array([p for p, _ in view.press_points], np.float64).reshape(1, -1, 3)
    return scene_features(tcp[None], tcp_rotation[None], part[None], part_rotation[None], np.array([view.part_held]),
                          view.slot_frame[0][None], view.slot_frame[1][None], press,
                          np.array(view.latches_clicked, np.float64)[None])[0]


def decode_expert_view(msg: Any) -> ExpertObservation:
    """The static part of a ``/sim/expert_view`` message (validated); the per-decision fields
    (time, sub-goal index, TCP pose, gripper opening) are placeholders the assembler fills in."""
    from facet0_ros import expert_view  # noqa: PLC0415 (facet0_sim.expert, only for decode_expert_view)
    from msg_schemas import wire  # noqa: PLC0415 (facet0_sim.expert, only for decode_expert_view)

    return expert_view.expert_observation(wire.decode_expert_view(msg), 0, _IDENTITY_POSE, 0.0)


class ObservationAssembler:
    """Keeps the latest converted input of each kind; builds a :class:`PolicyObservation` at a decision time.

    Args:
        config: ages, history length and the data timeline.
        privileged: accept the sim's privileged ``/sim/expert_view`` (for the scripted backend);
            when False the observation never carries one.
    """

    def __init__(self, config: ObservationConfig, privileged: bool = False) -> None:
        self.config = config
        self.privileged = privileged
        self._image = ImageToArray()
        self._pose = PoseToTcp()
        self._gripper = GripperToOpening(config.gripper_max_width)
        self._wrench = WrenchToArray()
        self._subgoal = StatusToSubgoal()
        self.wrench = WrenchRing(config.ring_capacity)
        self.instruction = ""
        self.subgoal: SubgoalCommand | None = None
        self.clear()

    def clear(self) -> None:
        """Forget the streamed inputs (on deactivate): no stale reading is used after a re-activate.

        The instruction and the sub-goal stay: they arrive latched, once per change, and remain
        the task's current state (a re-activated node could otherwise wait for the next sub-goal).
        """
        self._images: dict[str, tuple[float, np.ndarray]] = {}
        self._pose_reading: tuple[float, Pose] | None = None
        self._opening: tuple[float, float] | None = None
        self._expert_view: tuple[float, ExpertObservation] | None = None
        self._view_tcp: Pose | None = None  # the TCP pose measured when the latest view arrived
        self.wrench.clear()

    # ----- inputs: each converts at arrival and returns the message's stamp (s) ------------------
    def on_image(self, view: str, msg: Any) -> float:
        if view not in self.config.views:
            raise ObservationError(f"unknown view {view!r}; known: {self.config.views}")
        stamp = stamp_seconds(msg.header.stamp)
        self._images[view] = (stamp, self._image(msg))
        return stamp

    def on_pose(self, msg: Any) -> float:
        stamp = stamp_seconds(msg.header.stamp)
        self._pose_reading = (stamp, self._pose(msg))
        return stamp

    def on_gripper(self, msg: Any) -> float:
        stamp = stamp_seconds(msg.header.stamp)
        self._opening = (stamp, self._gripper(msg))
        return stamp

    def on_wrench(self, msg: Any) -> float:
        stamp, wrench = self._wrench(msg)
        self.wrench.append(stamp, wrench)
        return stamp

    def on_instruction(self, msg: Any) -> None:
        self.instruction = str(msg.data)

    def on_subgoal(self, msg: Any) -> None:
        self.subgoal = self._subgoal(msg)

    def on_expert_view(self, msg: Any, received_s: float) -> None:
        """Decode (and so validate) a privileged view at its arrival time ``received_s`` (node clock, s).

        Its age is taken from the arrival, not its sim-time stamp: in realtime mode the policy
        nodes run on the wall clock while the view is stamped in sim time.
        """
        if not self.privileged:
            raise ObservationError("this assembler does not accept the privileged expert view")
        self._expert_view = (received_s, decode_expert_view(msg))
        self._view_tcp = None if self._pose_reading is None else self._pose_reading[1]

    # ----- the observation ---------------------------------------------------------------------
    def build(self, now_s: float, coarse_chunk: np.ndarray | None = None) -> PolicyObservation:
        """The observation at decision time ``now_s`` (s, the clock the input stamps are on).

        Every array in it is new and writable (images are copied out of the message buffers), so
        a policy may work on them in place without touching the next observation.

        Args:
            now_s: s, the decision time.
            coarse_chunk: (H, 13) the coarse chunk advanced to ``now_s`` (refinement), copied; or None.
        """
        cfg = self.config
        ages = {v: now_s - self._images[v][0] if v in self._images else math.inf for v in cfg.views}
        mask = np.array([ages[v] <= cfg.image_max_age_s for v in cfg.views])
        pose, opening = self._pose_reading, self._opening
        state_valid = (pose is not None and opening is not None
                       and max(now_s - pose[0], now_s - opening[0]) <= cfg.state_max_age_s)
        state = kinematic_state(pose[1], opening[1]) if state_valid else np.zeros(7)
        ticks = data_ticks(now_s, cfg.wrench_history_length, cfg.data_rate_hz)
        history, wrench_mask = self.wrench.resample(ticks, cfg.wrench_max_gap_s)
        command = self.subgoal
        privileged = self._privileged(now_s, (pose[1], opening[1]) if state_valid else None)
        return PolicyObservation(
            time_s=now_s, images={v: np.array(image) for v, (_, image) in self._images.items()}, image_age_s=ages,
            image_mask=mask, instruction=self.instruction,
            subgoal=command.subgoal if command is not None else None,
            subgoal_index=command.index if command is not None else -1,
            task_rotation=np.array(command.task_rotation, dtype=np.float64) if command is not None else np.eye(3),
            kinematic_state=state, state_valid=state_valid, wrench_ticks_s=ticks,
            wrench_history=history, wrench_mask=wrench_mask,
            coarse_chunk=None if coarse_chunk is None else np.array(coarse_chunk, dtype=np.float64),
            privileged=privileged, views=cfg.views,
            scene_features=None if privileged is None else observed_scene(privileged, self._view_tcp))

    def _privileged(self, now_s: float, state: tuple[Pose, float] | None) -> ExpertObservation | None:
        """The latest fresh view completed with the time, the sub-goal index and the measured TCP
        pose and gripper opening (what the node knows itself)."""
        if self._expert_view is None or state is None or self.subgoal is None:
            return None
        received, view = self._expert_view
        if now_s - received > self.config.expert_view_max_age_s:
            return None
        return dataclasses.replace(view, time=now_s, subgoal_index=self.subgoal.index, tcp_pose=state[0],
                                   gripper_opening=state[1])
