"""The viewer's transform tree and scene (no ROS graph): Pinocchio FK against MuJoCo, and the bag-only topics' CDR."""
from __future__ import annotations

import numpy as np
import pytest
from foxglove import messages
from sensor_msgs.msg import JointState

from facet0_ros.bag.cdr import serialize
from facet0_ros.bag.typestore import typestore
from facet0_ros.expert_view import view_of_fixture
from facet0_ros.plumbing.messages import to_msg
from facet0_ros.viewer.client import protobuf_class
from facet0_ros.viewer.frames import (
    CHASSIS_FRAME,
    PART_FRAME,
    SLOT_FRAME,
    SUBGOAL_FRAME,
    CellGeometry,
    FrameTransform,
    FrameTree,
    frame_in,
)
from facet0_ros.viewer.live_frames import FRAMES, LIVE_FRAMES, from_tf
from facet0_ros.viewer.scene_topics import FORCE, FORCE_LABELS, PLAN, SCENE, TF, TF_STATIC, SceneTopics, decode_tf
from facet0_sim.cell import Cell, CellConfig
from facet0_sim.fixtures import make_fixture
from facet0_sim.robot import ARM_JOINT_NAMES
from msg_schemas.contract import load_contract
from msg_schemas.wire import encode_expert_view, encode_task_frames
from msg_schemas.wire.task import TaskFrames

TOLERANCE_M = 1e-6


@pytest.fixture(scope="module")
def cell():
    cell = Cell(CellConfig(), make_fixture("ram"))
    cell.reset(7)
    yield cell
    cell.close()


@pytest.fixture(scope="module")
def geometry(cell):
    return CellGeometry.from_cell(cell)


def _tree_at(cell, geometry, q, opening):
    cell.set_arm_configuration(q, opening=opening)
    return [*FrameTree(geometry).links(cell.true_arm_joint_positions(), cell.gripper_width()), *geometry.static]


@pytest.mark.parametrize("seed", range(5))
def test_tcp_composed_through_the_tree_is_mujocos_tcp_site(cell, geometry, seed):
    q = cell.true_arm_joint_positions() + np.random.default_rng(seed).uniform(-0.4, 0.4, 7)
    transforms = _tree_at(cell, geometry, q, opening=seed / 4)
    for frame, (position, rotation) in (("tcp", cell.tcp_pose()), ("ft_sensor", cell.site_pose("ft_site")),
                                        ("left_finger", cell.body_pose("left_finger")),
                                        ("wrist_optical", cell.camera_optical_pose("wrist"))):
        p, r = frame_in(transforms, "base_link", frame)
        assert np.abs(p - position).max() < TOLERANCE_M, frame
        assert np.abs(r - rotation).max() < 1e-9, frame


def test_frame_ids_are_the_contracts(geometry):
    frames = load_contract().frames
    assert (frames["chassis"], frames["slot"], frames["part"], frames["subgoal"]) == (
        CHASSIS_FRAME, SLOT_FRAME, PART_FRAME, SUBGOAL_FRAME)
    children = {t.child for t in geometry.static}
    camera_frames = {spec.frame for spec in load_contract().topics if spec.name.startswith("/camera/")}
    assert {frames["tcp"], frames["ft"]} | camera_frames <= children


def test_every_geom_hangs_from_a_frame_of_the_tree(geometry):
    frames = {"base_link", CHASSIS_FRAME, PART_FRAME, *geometry.link_parents}
    assert geometry.geoms and {g.frame for g in geometry.geoms} <= frames
    assert {g.frame for g in geometry.geoms} >= {"link4", "hand", CHASSIS_FRAME, PART_FRAME}


def test_a_geom_placed_through_the_tree_is_where_mujoco_has_it(cell, geometry):
    transforms = _tree_at(cell, geometry, cell.true_arm_joint_positions(), opening=1.0)
    transforms.append(FrameTransform("base_link", PART_FRAME, *cell.body_pose(cell.fixture.part_body)))
    for index, geom in enumerate(geometry.geoms):
        if geom.frame == CHASSIS_FRAME:
            continue
        p, r = frame_in(transforms, "base_link", geom.frame) if geom.frame != "base_link" else (np.zeros(3), np.eye(3))
        g = cell.model.geom(geom.name).id if not geom.name.startswith("geom") else index
        assert np.abs(p + r @ geom.pose[0] - cell.data.geom_xpos[g]).max() < TOLERANCE_M, geom.name


def _decode(data: bytes, type_name: str):
    return typestore().deserialize_cdr(data, type_name)


def test_scene_topics_decode_with_rosbags_and_give_mujocos_poses(cell, geometry):
    core = SceneTopics(geometry)
    cell.set_arm_configuration(cell.true_arm_joint_positions() + 0.1, opening=0.3)
    joints = JointState(name=list(ARM_JOINT_NAMES), position=cell.true_arm_joint_positions().tolist())
    joints.header.stamp.sec = 2
    gripper = JointState(name=["gripper_width"], position=[cell.gripper_width()])
    frames = TaskFrames("ram", 1, 7, {"world": (np.zeros(3), np.eye(3)),
                                      "chassis": cell.fixture.chassis_pose(cell.data)})
    view = view_of_fixture(cell.fixture, cell.data, 2.0)
    out = []
    out += core.on_message("/sim/task_frames", serialize(to_msg(encode_task_frames(frames)),
                                                         "diagnostic_msgs/msg/DiagnosticStatus"), 1)
    out += core.on_message("/gripper/state", serialize(gripper), 2)
    out += core.on_message("/joint_states", serialize(joints), 2_000_000_000)
    out += core.on_message("/sim/expert_view", serialize(to_msg(encode_expert_view(view)),
                                                         "std_msgs/msg/Float64MultiArray"), 2_000_000_000)
    topics = {topic for topic, _, _ in out}
    assert topics == {TF, TF_STATIC, SCENE}
    transforms = []
    for topic, data, _ in out:
        if topic in (TF, TF_STATIC):
            for t in _decode(data, "tf2_msgs/msg/TFMessage").transforms:
                q = t.transform.rotation
                rotation = FrameTransform.from_quaternion((q.x, q.y, q.z, q.w))
                v = t.transform.translation
                transforms.append(FrameTransform(t.header.frame_id, t.child_frame_id, np.array([v.x, v.y, v.z]),
                                                 rotation))
        else:
            markers = _decode(data, "visualization_msgs/msg/MarkerArray").markers
            assert len(markers) >= len(geometry.geoms)
    for frame, (position, _) in (("tcp", cell.tcp_pose()), (CHASSIS_FRAME, cell.fixture.chassis_pose(cell.data)),
                                 (PART_FRAME, view.part_pose), (SLOT_FRAME, view.slot_frame)):
        assert np.abs(frame_in(transforms, "base_link", frame)[0] - position).max() < TOLERANCE_M, frame
    assert core.errors == 0


def test_a_bad_message_costs_a_frame_not_the_core(geometry):
    core = SceneTopics(geometry)
    assert core.on_message("/joint_states", b"\x00\x01\x00\x00garbage", 0) == []
    assert core.on_message("/ft/wrench", b"", 0) == []  # not an input
    assert core.errors == 1


def test_plan_is_two_line_strips(geometry):
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: PLC0415 (this test only)

    core = SceneTopics(geometry)
    target = JointTrajectory(points=[JointTrajectoryPoint(positions=[0.5, 0.0, 0.2, 0, 0, 0, 1])])
    for k in range(3):
        target.points[0].positions[0] = 0.5 + 0.01 * k
        assert core.on_message("/safety/target", serialize(target), k) == []
    chunk = JointTrajectory(points=[JointTrajectoryPoint(positions=[0.4 + 0.01 * i, 0, 0.3] + [0.0] * 10)
                                    for i in range(50)])
    (topic, data, _), = core.on_message("/policy/refined_chunk", serialize(chunk), 5)
    markers = _decode(data, "visualization_msgs/msg/MarkerArray").markers
    assert topic == PLAN and [m.ns for m in markers] == ["proposed", "safety_targets"]
    assert [len(m.points) for m in markers] == [50, 3] and markers[1].points[2].x == pytest.approx(0.52)


def test_force_is_the_judges_contact_force_against_the_subgoals_f_max(geometry):
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue  # noqa: PLC0415 (this test only)
    from geometry_msgs.msg import WrenchStamped  # noqa: PLC0415 (this test only)

    core = SceneTopics(geometry)
    subgoal = DiagnosticStatus(values=[KeyValue(key="f_max", value="70.0"), KeyValue(key="task_frame", value="world")])
    core.on_message("/task/subgoal", serialize(subgoal), 0)
    wrench = WrenchStamped()
    wrench.wrench.force.x, wrench.wrench.force.z = 3.0, 4.0
    assert core.on_message("/ft/wrench", serialize(wrench), 1) == []
    judge = DiagnosticStatus(values=[KeyValue(key="wrench_norm", value="12.5")])
    (topic, data, _), = core.on_message("/task/judge", serialize(judge), 2)
    msg = _decode(data, "std_msgs/msg/Float64MultiArray")
    assert topic == FORCE and [d.label for d in msg.layout.dim] == list(FORCE_LABELS)
    assert msg.data.tolist() == [12.5, 70.0, 5.0]


def _live(data: bytes) -> list[tuple[FrameTransform, int]]:
    """A ``foxglove.FrameTransforms`` decoded with the SDK's advertised schema (a FileDescriptorSet)."""
    schema = messages.FrameTransforms.get_schema()
    message = protobuf_class(schema.name, bytes(schema.data)).FromString(data)
    return [(FrameTransform(t.parent_frame_id, t.child_frame_id,
                            np.array([t.translation.x, t.translation.y, t.translation.z]),
                            FrameTransform.from_quaternion((t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w))),
             t.timestamp.seconds * 1_000_000_000 + t.timestamp.nanos) for t in message.transforms]


def _same(a: list[tuple[FrameTransform, int]], b: list[tuple[FrameTransform, int]]) -> None:
    assert [(t.parent, t.child, stamp) for t, stamp in a] == [(t.parent, t.child, stamp) for t, stamp in b]
    for (x, _), (y, _) in zip(a, b):
        assert np.abs(x.translation - y.translation).max() == 0.0
        assert np.abs(x.rotation - y.rotation).max() < 1e-12


def test_the_live_frames_are_the_bags_frames_in_foxglove_frame_transforms(cell, geometry):
    bag, live = SceneTopics(geometry), SceneTopics(geometry, LIVE_FRAMES)
    q = cell.true_arm_joint_positions() + 0.2
    joints = JointState(name=list(ARM_JOINT_NAMES), position=q.tolist())
    joints.header.stamp.sec, joints.header.stamp.nanosec = 3, 250
    recorded = bag.on_message("/joint_states", serialize(joints), 3_000_000_250)
    served = live.on_message("/joint_states", serialize(joints), 3_000_000_250)
    assert [t for t, _, _ in recorded] == [TF, TF_STATIC, SCENE]
    assert [t for t, _, _ in served] == [FRAMES, FRAMES, SCENE]
    for (_, cdr, _), (_, proto, _) in zip(recorded[:2], served[:2]):
        _same(decode_tf(cdr), _live(proto))
        _same(_live(from_tf(cdr)), _live(proto))  # a served bag's /tf: the same message
    assert recorded[2][1] == served[2][1]
    transforms = [t for _, proto, _ in served[:2] for t, _ in _live(proto)]
    cell.set_arm_configuration(q, opening=0.0)
    assert np.abs(frame_in(transforms, "base_link", "tcp")[0] - cell.tcp_pose()[0]).max() < TOLERANCE_M
