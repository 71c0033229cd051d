"""The viewer on a lockstep cell: a Foxglove WebSocket client decodes what it serves with the advertised schemas (the
tree as Foxglove FrameTransforms, protobuf), and a trial's bag carries /tf, /tf_static and the scene, which rosbags
decodes (one short cell for the module)."""
from __future__ import annotations

import base64
import json
import socket
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from foxglove import messages
from lockstep_helpers import probe, start_trial
from rosbags.highlevel import AnyReader

from facet0_ros.bag.check import check_bag
from facet0_ros.bag.definitions import message_definition
from facet0_ros.bag.recorder import Recorder
from facet0_ros.lockstep import LockstepCell, LockstepConfig
from facet0_ros.nodes.viewer_node import lockstep_viewer
from facet0_ros.plumbing import topics
from facet0_ros.viewer.bag_view import BagPlayback
from facet0_ros.viewer.client import FoxgloveClient
from facet0_ros.viewer.frames import FrameTransform, frame_in
from facet0_ros.viewer.layout import layout_topics
from facet0_ros.viewer.live_frames import FRAMES, FRAMES_TYPE
from facet0_ros.viewer.recording import scene_deriver
from msg_schemas.contract import load_contract

pytestmark = pytest.mark.slow
WATCHED = ("/ft/wrench", "/camera/wrist/image_raw", "/arm/ee_pose")
SUBSCRIBED = [*WATCHED, FRAMES, "/viewer/scene", "/viewer/plan"]
TRIAL_S = 2.0
TOLERANCE_M = 1e-6


def _wall_wait(predicate, timeout_s: float = 30.0) -> bool:  # generous: a loaded CI machine
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    holder: dict = {}
    cell = LockstepCell(LockstepConfig(), extra_nodes=(lockstep_viewer(holder, port=0), probe(holder)))
    client = None
    try:
        node, viewer = holder["node"], holder["viewer"]
        published = {name: [] for name in WATCHED}
        for name in WATCHED:
            topics.create_subscription(node, name, published[name].append)
        client = FoxgloveClient(f"ws://127.0.0.1:{viewer.port}")
        assert client.wait_for(SUBSCRIBED)
        client.subscribe(SUBSCRIBED)
        assert _wall_wait(lambda: all(viewer.server.wanted(t) for t in SUBSCRIBED))
        bag_dir = tmp_path_factory.mktemp("viewer") / "bag"
        recorder = Recorder(node, None, bag_dir, derive=scene_deriver("ram")())
        plain = Recorder(node, None, bag_dir.with_name("plain_bag"))  # as facet0 demos record writes them: no /tf
        recorder.start()
        plain.start()
        start_trial(cell, node)
        cell.run_for(TRIAL_S)
        recorder.stop()
        plain.stop()
        count = len(published["/ft/wrench"])
        assert _wall_wait(lambda: len(client.messages("/ft/wrench")) >= count)
        yield SimpleNamespace(cell=cell, viewer=viewer, node=node, client=client, published=published, bag=bag_dir,
                              plain_bag=bag_dir.with_name("plain_bag"))
    finally:
        if client is not None:
            client.close()
        cell.close()


Stamped = list[tuple[FrameTransform, int]]  # one message's transforms, each with its stamp (ns)


def _transform(parent: str, child: str, v, q) -> FrameTransform:
    """A transform of a translation ``v`` and a quaternion ``q`` (both formats name their fields x, y, z, w)."""
    rotation = FrameTransform.from_quaternion((q.x, q.y, q.z, q.w))
    return FrameTransform(parent, child, np.array([v.x, v.y, v.z]), rotation)


def _from_tf(messages) -> list[Stamped]:
    """rosbags-decoded ``tf2_msgs/msg/TFMessage`` messages."""
    return [[(_transform(t.header.frame_id, t.child_frame_id, t.transform.translation, t.transform.rotation),
              _stamp(t.header)) for t in message.transforms] for message in messages]


def _from_frame_transforms(messages) -> list[Stamped]:
    """protobuf-decoded ``foxglove.FrameTransforms`` messages."""
    return [[(_transform(t.parent_frame_id, t.child_frame_id, t.translation, t.rotation),
              t.timestamp.seconds * 1_000_000_000 + t.timestamp.nanos) for t in message.transforms]
            for message in messages]


def _stamp(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def _links(messages: list[Stamped]) -> list[Stamped]:
    """The messages of the arm's links (each /joint_states gives one)."""
    return [m for m in messages if m and m[0][0].child == "link1"]


def _assert_tcp_is_ee_pose(messages: list[Stamped], ee_poses) -> int:
    """Compose base_link -> tcp from each message of the links with the last one of the static frames; compare with
    /arm/ee_pose of the same stamp. The number compared."""
    static = [t for t, _ in [m for m in messages if any(t.child == "tcp" for t, _ in m)][-1]]
    poses = {_stamp(p.header): p.pose.position for p in ee_poses}
    compared = 0
    for message in _links(messages):
        stamp = message[0][1]
        if stamp not in poses:
            continue
        position, _ = frame_in([t for t, _ in message] + static, "base_link", "tcp")
        p = poses[stamp]
        assert np.abs(position - [p.x, p.y, p.z]).max() < TOLERANCE_M
        compared += 1
    return compared


def _bag_messages(bag: Path) -> dict[str, list]:
    """Every message of ``bag`` by topic, decoded by rosbags."""
    decoded: dict[str, list] = {}
    with AnyReader([bag]) as reader:
        for connection, _, raw in reader.messages():
            decoded.setdefault(connection.topic, []).append(reader.deserialize(raw, connection.msgtype))
    return decoded


def test_every_contract_topic_is_advertised_with_the_bags_schema(session):
    contract = load_contract()
    channels = session.client.channels
    for spec in (*contract.topics, *contract.bag_topics):
        if spec.name in ("/tf", "/tf_static"):
            assert spec.name not in channels  # the tree goes live as FrameTransforms only: never a frame twice
            continue
        channel = channels[spec.name]
        assert (channel["encoding"], channel["schemaEncoding"], channel["schemaName"]) == ("cdr", "ros2msg", spec.type)
        assert channel["schema"] == message_definition(spec.type)


def test_the_tree_is_advertised_with_the_sdks_frame_transforms_schema(session):
    channel = session.client.channels[FRAMES]
    assert (channel["encoding"], channel["schemaEncoding"], channel["schemaName"]) == (
        "protobuf", "protobuf", FRAMES_TYPE)
    assert base64.b64decode(channel["schema"]) == bytes(messages.FrameTransforms.get_schema().data)


def test_every_topic_of_the_shipped_layout_is_advertised(session):
    assert layout_topics() and set(layout_topics()) <= set(session.client.channels)


def test_wrench_decodes_to_what_the_cell_published(session):
    published = {_stamp(m.header): m.wrench for m in session.published["/ft/wrench"]}
    served = session.client.decoded("/ft/wrench")
    assert len(served) == len(published) >= 0.9 * TRIAL_S * 200
    for message in served:
        wrench = published[_stamp(message.header)]
        assert message.header.frame_id == "ft_sensor"
        assert (message.wrench.force.x, message.wrench.force.z, message.wrench.torque.y) == (
            wrench.force.x, wrench.force.z, wrench.torque.y)


def test_wrist_camera_is_throttled_and_decodes_to_the_published_image(session):
    published = {_stamp(m.header): m for m in session.published["/camera/wrist/image_raw"]}
    served = session.client.decoded("/camera/wrist/image_raw")
    rate = session.viewer.get_parameter("camera_rate_hz").value
    assert 0.5 * rate * TRIAL_S <= len(served) <= rate * TRIAL_S + 2 < len(published)
    for image in served:
        original = published[_stamp(image.header)]
        assert (image.width, image.height, image.encoding) == (original.width, original.height, "rgb8")
        assert bytes(image.data) == bytes(original.data)


def test_live_frames_compose_the_tcp_the_arm_driver_publishes(session):
    client = session.client
    frames = _from_frame_transforms(client.decoded(FRAMES))
    compared = _assert_tcp_is_ee_pose(frames, session.published["/arm/ee_pose"])
    assert compared >= 0.9 * TRIAL_S * 200
    children = {t.child for message in frames for t, _ in message}
    assert {"tcp", "ft_sensor", "wrist_optical", "scene_left_optical", "chassis", "slot", "part", "subgoal_frame",
            "left_finger"} <= children
    assert client.decoded("/viewer/scene")[-1].markers
    plan = client.decoded("/viewer/plan")[-1].markers
    assert {m.ns for m in plan} == {"proposed", "safety_targets"}


def test_the_server_offers_clients_nothing_but_to_watch(session):
    capabilities = set(session.client.server_info.get("capabilities", []))
    assert capabilities <= {"time"}
    assert session.viewer.get_parameter("host").value == "127.0.0.1"
    published = {name for name, _ in session.node.get_publisher_names_and_types_by_node("viewer", "/")}
    assert published <= {"/diagnostics", "/rosout", "/parameter_events"}  # nothing a client could drive
    services = {name for name, _ in session.node.get_service_names_and_types_by_node("viewer", "/")}
    assert services <= {"/viewer/get_type_description"}  # rcl's own, read-only


def test_a_client_sending_garbage_or_leaving_mid_message_costs_the_cell_nothing(session):
    cell, viewer = session.cell, session.viewer
    rogue = FoxgloveClient(f"ws://127.0.0.1:{viewer.port}")
    assert rogue.wait_for(["/arm/effort_command"])
    rogue.send("not json {")
    rogue.send(json.dumps({"op": "advertise", "channels": [
        {"id": 1, "topic": "/arm/effort_command", "encoding": "cdr", "schemaName": "std_msgs/msg/Float64MultiArray"}]}))
    rogue.send(b"\x01\x01\x00\x00\x00" + b"\x00\x01\x00\x00" + b"\xff" * 64)  # client message data on channel 1
    rogue.send(json.dumps({"op": "setParameters", "parameters": [{"name": "host", "value": "0.0.0.0"}]}))
    rogue.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 9, "channelId": 987654}]}))
    rogue.send(b"\x02" * 7)
    with socket.create_connection(("127.0.0.1", viewer.port)) as raw:  # a handshake cut off half-way
        raw.sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nSec-WebSocket-Ver")
    half = FoxgloveClient(f"ws://127.0.0.1:{viewer.port}")
    half._ws.socket.sendall(b"\x82\xfe\x10\x00\x00\x00\x00\x00" + b"\x01" * 100)  # a 4 KiB frame, 100 bytes sent
    half._ws.socket.close()
    before = len(session.client.messages("/ft/wrench"))
    cell.run_for(0.2)
    assert _wall_wait(lambda: len(session.client.messages("/ft/wrench")) >= before + 0.9 * 0.2 * 200)
    assert session.node.get_publishers_info_by_topic("/arm/effort_command")[0].node_name == "hybrid_controller"
    assert len(session.node.get_publishers_info_by_topic("/arm/effort_command")) == 1
    assert viewer.get_parameter("host").value == "127.0.0.1"
    rogue.close()


def test_the_bag_carries_frames_and_scene_that_rosbags_decodes(session):
    bag: Path = session.bag
    assert check_bag(bag).ok, check_bag(bag).errors
    decoded = _bag_messages(bag)
    for name in ("/tf", "/tf_static", "/viewer/scene", "/viewer/plan"):
        assert decoded.get(name), name
    compared = _assert_tcp_is_ee_pose(_from_tf(decoded["/tf"] + decoded["/tf_static"]), decoded["/arm/ee_pose"])
    assert compared == len(decoded["/arm/ee_pose"]) >= 0.9 * TRIAL_S * 200


def _play(bag: Path, topics: list[str]) -> tuple[BagPlayback, FoxgloveClient, int]:
    """Serve ``bag`` at 10 x to a client subscribed to ``topics``, to its end; (playback, client, messages sent)."""
    playback = BagPlayback(bag, port=0, speed=10.0)
    client = FoxgloveClient(f"ws://127.0.0.1:{playback.server.port}")
    playback.position.playing = False  # until the client has subscribed
    assert client.wait_for(topics)
    client.subscribe(topics)
    assert _wall_wait(lambda: all(playback.server.wanted(t) for t in topics))
    playback.position.playing = True
    return playback, client, playback.run(threading.Event())


def test_facet0_view_bag_derives_the_frames_of_a_bag_recorded_without_them(session):
    playback, client, _ = _play(session.plain_bag, [FRAMES, "/viewer/scene"])
    try:
        assert "/tf" not in playback.reader.topics() and playback.derived_topics
        assert "/tf" not in client.channels and "/tf_static" not in client.channels
        recorded = _bag_messages(session.bag)
        links = len(_links(_from_tf(recorded["/tf"])))
        assert _wall_wait(lambda: len(_links(_from_frame_transforms(client.decoded(FRAMES)))) == links)
        ee_poses = _bag_messages(session.plain_bag)["/arm/ee_pose"]
        assert _assert_tcp_is_ee_pose(_from_frame_transforms(client.decoded(FRAMES)), ee_poses) == len(ee_poses)
        assert client.decoded("/viewer/scene")[0].markers
    finally:
        client.close()
        playback.close()


def test_facet0_view_bag_serves_the_recorded_bag_on_its_timeline(session):
    playback, client, sent = _play(session.bag, [FRAMES, "/ft/wrench", "/viewer/scene"])
    try:
        assert "playbackControl" in client.server_info["capabilities"] and not playback.derived_topics
        counts = {name: info.message_count for name, info in playback.reader.topics().items()}
        assert sent == sum(counts.values())
        assert _wall_wait(lambda: len(client.messages("/ft/wrench")) == counts["/ft/wrench"])
        frames = counts["/tf"] + counts["/tf_static"]  # each recorded one as FrameTransforms, on the one channel
        assert _wall_wait(lambda: len(client.messages(FRAMES)) == frames)
        served = client.messages(FRAMES)
        assert all(a.log_time_ns <= b.log_time_ns for a, b in zip(served, served[1:]))
        assert "/tf" not in client.channels and "/tf_static" not in client.channels
        ee_poses = _bag_messages(session.bag)["/arm/ee_pose"]
        assert _assert_tcp_is_ee_pose(_from_frame_transforms(client.decoded(FRAMES)), ee_poses) == len(ee_poses)
        assert client.decoded("/viewer/scene")[0].markers
    finally:
        client.close()
        playback.close()
