"""The bag-only topics (``/tf``, ``/tf_static``, ``/viewer/scene``, ``/viewer/plan``) from the contract topics' CDR.

:class:`SceneTopics` (no rclpy) takes each contract message as the CDR a subscription takes off the wire, decodes
the few it needs with ``rosbags`` (``/joint_states``, ``/gripper/state``, ``/sim/expert_view``, ``/sim/task_frames``,
``/task/subgoal``, ``/policy/refined_chunk``, ``/safety/target``), and returns the derived messages as CDR, encoded
by ``rosbags`` from their message definitions (``tf2_msgs/msg/TFMessage`` has no Python type in the ROS wheels, so
it cannot go over DDS: the contract lists these as ``bag_topics``). The recorder's writer thread and the viewer node
both run it, so a bag and a live view show the same frames and shapes.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Iterable, Sequence

import numpy as np
from rosbags.serde import SerdeError

from facet0_ros.bag.typestore import typestore
from facet0_ros.viewer.frames import (
    CellGeometry,
    FrameTransform,
    FrameTree,
    GeomShape,
    contract_frame,
    ground_truth_transforms,
)
from msg_schemas.wire.expert import ExpertViewError, decode_expert_view
from msg_schemas.wire.fields import status_values
from msg_schemas.wire.task import decode_task_frames

TF = "/tf"
TF_STATIC = "/tf_static"
SCENE = "/viewer/scene"
PLAN = "/viewer/plan"
FORCE = "/viewer/force"
FORCE_LABELS = ("contact_force", "f_max", "ft_force")  # N: the judge's contact force, the sub-goal's F_max, |f| F/T
FORCE_TYPE = "std_msgs/msg/Float64MultiArray"
TF_TYPE = "tf2_msgs/msg/TFMessage"
MARKERS_TYPE = "visualization_msgs/msg/MarkerArray"
SCENE_PERIOD_NS = 1_000_000_000  # the shapes and static frames again every second of the cell's clock
TARGET_TRAIL = 60  # safety targets kept in the trail (3 s at 20 Hz)
_MARKER = {"box": 1, "sphere": 2, "cylinder": 3, "line_strip": 4, "ellipsoid": 2}
_PROPOSED_RGBA = (0.2, 0.6, 1.0, 1.0)
_TARGET_RGBA = (1.0, 0.3, 0.2, 1.0)

Output = tuple[str, bytes, int]  # (topic, serialised message, log time ns)


def make(type_name: str, **fields: Any) -> Any:
    """A ``rosbags`` message of ``type_name`` with ``fields`` set and every other field zero/empty."""
    from rosbags.interfaces import Nodetype  # noqa: PLC0415 (with the type store, built on first use)

    store = typestore()
    values: dict[str, Any] = {}
    for name, (kind, detail) in store.get_msgdef(type_name).fields:
        if name in fields:
            values[name] = fields[name]
        elif kind == Nodetype.NAME:
            values[name] = make(detail)
        elif kind == Nodetype.BASE:
            values[name] = "" if detail[0] in ("string", "wstring") else (False if detail[0] == "bool" else 0)
        else:
            (item_kind, item), _ = detail
            values[name] = [] if item_kind == Nodetype.NAME or item[0] in ("string", "wstring") else np.zeros(
                0, dtype={"bool": "bool", "char": "uint8", "byte": "int8"}.get(item[0], item[0]))
    return store.types[type_name](**values)


def _stamp(stamp_ns: int) -> Any:
    return make("builtin_interfaces/msg/Time", sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)


def _header(frame_id: str, stamp_ns: int) -> Any:
    return make("std_msgs/msg/Header", stamp=_stamp(stamp_ns), frame_id=frame_id)


def _quaternion(xyzw: Sequence[float]) -> Any:
    x, y, z, w = (float(v) for v in xyzw)
    return make("geometry_msgs/msg/Quaternion", x=x, y=y, z=z, w=w)


def _vector(kind: str, values: Sequence[float]) -> Any:
    x, y, z = (float(v) for v in values)
    return make(kind, x=x, y=y, z=z)


def encode_tf(transforms: Iterable[FrameTransform], stamp_ns: int) -> bytes:
    """``tf2_msgs/msg/TFMessage`` CDR of ``transforms``, all stamped ``stamp_ns``."""
    stamped = [make("geometry_msgs/msg/TransformStamped", header=_header(t.parent, stamp_ns), child_frame_id=t.child,
                    transform=make("geometry_msgs/msg/Transform",
                                   translation=_vector("geometry_msgs/msg/Vector3", t.translation),
                                   rotation=_quaternion(t.quaternion())))
               for t in transforms]
    return bytes(typestore().serialize_cdr(make(TF_TYPE, transforms=stamped), TF_TYPE))


def decode_tf(data: bytes) -> list[tuple[FrameTransform, int]]:
    """Each transform of a ``tf2_msgs/msg/TFMessage`` CDR with its stamp (ns): :func:`encode_tf` undone."""
    out = []
    for t in typestore().deserialize_cdr(data, TF_TYPE).transforms:
        q, v = t.transform.rotation, t.transform.translation
        transform = FrameTransform(t.header.frame_id, t.child_frame_id, np.array([v.x, v.y, v.z]),
                                   FrameTransform.from_quaternion((q.x, q.y, q.z, q.w)))
        out.append((transform, _ns(t.header.stamp)))
    return out


@dataclass(frozen=True)
class FrameTopics:
    """Where the transform tree goes and how it is serialised.

    Args:
        dynamic: the topic of the moving frames; static: the topic of the fixed ones (may be the same).
        encode: ``(transforms, stamp ns) -> bytes``, every transform stamped ``stamp ns``.
    """

    dynamic: str
    static: str
    encode: Callable[[Iterable[FrameTransform], int], bytes]

    @property
    def topics(self) -> tuple[str, ...]:
        """The one or two topics the tree goes on."""
        return tuple(dict.fromkeys((self.dynamic, self.static)))


BAG_FRAMES = FrameTopics(TF, TF_STATIC, encode_tf)  # the bags' /tf and /tf_static


def _color(rgba: Sequence[float]) -> Any:
    r, g, b, a = (float(v) for v in rgba)
    return make("std_msgs/msg/ColorRGBA", r=r, g=g, b=b, a=a)


def _marker(ns: str, marker_id: int, kind: str, frame: str, stamp_ns: int, *, position: Sequence[float] = (0, 0, 0),
            quaternion: Sequence[float] = (0, 0, 0, 1), scale: Sequence[float] = (1, 1, 1),
            rgba: Sequence[float] = (1, 1, 1, 1), points: Sequence[Sequence[float]] = ()) -> Any:
    pose = make("geometry_msgs/msg/Pose", position=_vector("geometry_msgs/msg/Point", position),
                orientation=_quaternion(quaternion))
    return make("visualization_msgs/msg/Marker", header=_header(frame, stamp_ns), ns=ns, id=marker_id,
                type=_MARKER[kind], action=0, pose=pose, scale=_vector("geometry_msgs/msg/Vector3", scale),
                color=_color(rgba), frame_locked=True,
                points=[_vector("geometry_msgs/msg/Point", p) for p in points])


def geom_markers(geom: GeomShape, first_id: int, stamp_ns: int) -> list[Any]:
    """The markers of one geom (a capsule is a cylinder and two spheres), ids from ``first_id``."""
    position, rotation = geom.pose
    quaternion = FrameTransform("", "", position, rotation).quaternion()
    size = geom.size
    common = {"quaternion": quaternion, "rgba": geom.rgba}
    if geom.kind == "box":
        return [_marker("cell", first_id, "box", geom.frame, stamp_ns, position=position, scale=2 * size, **common)]
    if geom.kind in ("sphere", "ellipsoid"):
        scale = 2 * (np.full(3, size[0]) if geom.kind == "sphere" else size)
        return [_marker("cell", first_id, "sphere", geom.frame, stamp_ns, position=position, scale=scale, **common)]
    radius, half = size[0], size[1]
    markers = [_marker("cell", first_id, "cylinder", geom.frame, stamp_ns, position=position,
                       scale=(2 * radius, 2 * radius, 2 * half), **common)]
    if geom.kind == "capsule":
        for k, sign in enumerate((-1.0, 1.0), start=1):
            markers.append(_marker("cell", first_id + k, "sphere", geom.frame, stamp_ns,
                                   position=position + sign * half * rotation[:, 2], scale=np.full(3, 2 * radius),
                                   **common))
    return markers


def encode_markers(markers: list[Any]) -> bytes:
    return bytes(typestore().serialize_cdr(make(MARKERS_TYPE, markers=markers), MARKERS_TYPE))


def encode_scene(geoms: Sequence[GeomShape], stamp_ns: int) -> bytes:
    """``visualization_msgs/msg/MarkerArray`` CDR of every geom (namespace ``cell``), frame-locked to its frame."""
    markers: list[Any] = []
    for geom in geoms:
        markers += geom_markers(geom, len(markers), stamp_ns)
    return encode_markers(markers)


def encode_plan(proposed: np.ndarray | None, targets: Sequence[np.ndarray], base: str, stamp_ns: int) -> bytes:
    """The policy's proposed chunk (``proposed``: (H, 3) m) and the safety operator's last targets ((3,) m each) as
    two line strips in ``base`` (namespaces ``proposed`` and ``safety_targets``)."""
    markers = []
    for ns, points, rgba in (("proposed", proposed, _PROPOSED_RGBA), ("safety_targets", targets, _TARGET_RGBA)):
        if points is not None and len(points) >= 2:
            markers.append(_marker(ns, 0, "line_strip", base, stamp_ns, scale=(0.002, 0, 0), rgba=rgba,
                                   points=[np.asarray(p, dtype=float)[:3] for p in points]))
    return encode_markers(markers)


def _deserialize(data: bytes, type_name: str) -> Any:
    return typestore().deserialize_cdr(data, type_name)


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class SceneTopics:
    """Derives the bag-only topics from contract messages (CDR in, CDR out but for ``frames``; see the module
    docstring).

    Args:
        geometry: the task's cell geometry (:meth:`CellGeometry.for_task`).
        frames: where and how the transform tree goes (the bags' ``/tf`` and ``/tf_static`` by default).
    """

    def __init__(self, geometry: CellGeometry, frames: FrameTopics = BAG_FRAMES) -> None:
        self.geometry = geometry
        self.frames = frames
        self.tree = FrameTree(geometry)
        self.base = contract_frame("base")
        self._gripper_width = 0.0
        self._task_frames: dict[str, Any] = {}
        self._chassis: Any = None
        self._subgoal_frame = ""
        self._static_sent = False
        self._next_scene_ns = 0
        self._proposed: np.ndarray | None = None
        self._targets: list[np.ndarray] = []
        self._f_max = float("nan")
        self._wrench: bytes | None = None  # the latest /ft/wrench, decoded only when a judge step needs it
        self.errors = 0
        self._handlers: dict[str, Callable[[bytes, int], list[Output]]] = {
            "/joint_states": self._on_joint_states, "/gripper/state": self._on_gripper,
            "/sim/expert_view": self._on_expert_view, "/sim/task_frames": self._on_task_frames,
            "/task/subgoal": self._on_subgoal, "/policy/refined_chunk": self._on_chunk,
            "/safety/target": self._on_target, "/task/judge": self._on_judge, "/ft/wrench": self._on_wrench,
        }
        self._only_output = {"/joint_states": (*frames.topics, SCENE), "/sim/expert_view": (frames.dynamic,),
                             "/task/judge": (FORCE,), "/policy/refined_chunk": (PLAN,)}

    @property
    def inputs(self) -> tuple[str, ...]:
        """The contract topics it reads."""
        return tuple(self._handlers)

    def only_output(self, topic: str) -> tuple[str, ...]:
        """The derived topics that are all an input is read for (empty: it also keeps state another needs), so a
        viewer with no client for them need not read it."""
        return self._only_output.get(topic, ())

    def on_message(self, topic: str, data: bytes, log_time_ns: int) -> list[Output]:
        """The derived messages one contract message gives (none for a topic it does not read, or a bad message)."""
        handler = self._handlers.get(topic)
        if handler is None:
            return []
        try:
            return handler(data, log_time_ns)
        except (SerdeError, ValueError, KeyError, IndexError, ExpertViewError):
            self.errors += 1  # a message that breaks the contract costs the view a frame, never the recording
            return []

    def _static(self, stamp_ns: int, log_time_ns: int | None = None) -> list[Output]:
        extra = ground_truth_transforms(self.base, chassis=self._chassis,
                                        subgoal_frame=self._task_frames.get(self._subgoal_frame))
        self._static_sent = True
        log_time_ns = stamp_ns if log_time_ns is None else log_time_ns
        return [(self.frames.static, self.frames.encode((*self.geometry.static, *extra), stamp_ns), log_time_ns)]

    def _on_joint_states(self, data: bytes, log_time_ns: int) -> list[Output]:
        msg = _deserialize(data, "sensor_msgs/msg/JointState")
        stamp_ns = _ns(msg.header.stamp)
        links = self.tree.links(msg.position, self._gripper_width)
        out = [(self.frames.dynamic, self.frames.encode(links, stamp_ns), log_time_ns)]
        if not self._static_sent or log_time_ns >= self._next_scene_ns:  # again each period: a late client, a seek
            self._next_scene_ns = log_time_ns + SCENE_PERIOD_NS
            out += self._static(stamp_ns, log_time_ns)
            out.append((SCENE, encode_scene(self.geometry.geoms, stamp_ns), log_time_ns))
        return out

    def _on_gripper(self, data: bytes, log_time_ns: int) -> list[Output]:
        self._gripper_width = float(_deserialize(data, "sensor_msgs/msg/JointState").position[0])
        return []

    def _on_expert_view(self, data: bytes, log_time_ns: int) -> list[Output]:
        view = decode_expert_view(_deserialize(data, "std_msgs/msg/Float64MultiArray"))
        stamp_ns = round(view.stamp_s * 1e9)
        transforms = ground_truth_transforms(self.base, slot=view.slot_frame, part=view.part_pose)
        return [(self.frames.dynamic, self.frames.encode(transforms, stamp_ns), log_time_ns)]

    def _on_task_frames(self, data: bytes, log_time_ns: int) -> list[Output]:
        frames = decode_task_frames(_deserialize(data, "diagnostic_msgs/msg/DiagnosticStatus"))
        self._task_frames = dict(frames.frames)
        self._chassis = self._task_frames.get("chassis")
        return self._static(log_time_ns)

    def _on_subgoal(self, data: bytes, log_time_ns: int) -> list[Output]:
        values = status_values(_deserialize(data, "diagnostic_msgs/msg/DiagnosticStatus"))
        self._f_max = float(values.get("f_max", "nan"))
        name = values.get("task_frame", "")
        if name == self._subgoal_frame:
            return []
        self._subgoal_frame = name
        return self._static(log_time_ns)

    def _on_chunk(self, data: bytes, log_time_ns: int) -> list[Output]:
        msg = _deserialize(data, "trajectory_msgs/msg/JointTrajectory")
        self._proposed = np.array([np.asarray(p.positions[:3], dtype=float) for p in msg.points]).reshape(-1, 3)
        return [(PLAN, encode_plan(self._proposed, self._targets, self.base, _ns(msg.header.stamp)), log_time_ns)]

    def _on_target(self, data: bytes, log_time_ns: int) -> list[Output]:
        msg = _deserialize(data, "trajectory_msgs/msg/JointTrajectory")
        if msg.points:
            self._targets = [*self._targets[-(TARGET_TRAIL - 1):], np.asarray(msg.points[0].positions[:3], float)]
        return []

    def _on_wrench(self, data: bytes, log_time_ns: int) -> list[Output]:
        self._wrench = data
        return []

    def _on_judge(self, data: bytes, log_time_ns: int) -> list[Output]:
        contact = float(status_values(_deserialize(data, "diagnostic_msgs/msg/DiagnosticStatus"))["wrench_norm"])
        ft = float("nan")
        if self._wrench is not None:
            force = _deserialize(self._wrench, "geometry_msgs/msg/WrenchStamped").wrench.force
            ft = float(np.linalg.norm([force.x, force.y, force.z]))
        return [(FORCE, encode_force((contact, self._f_max, ft)), log_time_ns)]


def encode_force(values: Sequence[float]) -> bytes:
    """``/viewer/force``: ``std_msgs/msg/Float64MultiArray`` of FORCE_LABELS (N), one dimension each, so a plot
    panel draws the contact force against F_max (the contract carries both as text in DiagnosticStatus values)."""
    dims = [make("std_msgs/msg/MultiArrayDimension", label=label, size=1, stride=1) for label in FORCE_LABELS]
    msg = make(FORCE_TYPE, layout=make("std_msgs/msg/MultiArrayLayout", dim=dims, data_offset=0),
               data=np.asarray(values, dtype=np.float64))
    return bytes(typestore().serialize_cdr(msg, FORCE_TYPE))
