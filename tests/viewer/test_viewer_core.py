"""The viewer's rules without ROS: the camera throttle, what is served, the bind address, the realtime cell's entry."""
from __future__ import annotations

import warnings

import pytest

from facet0_ros.commands.cli import main as cli_main
from facet0_ros.cores.viewer import ViewerCore, served_topics
from facet0_ros.launch.launcher import load_cell_description
from facet0_ros.viewer.launching import ViewerError, ViewOptions, viewer_params_file, with_viewer
from facet0_ros.viewer.layout import layout_topics
from facet0_ros.viewer.live_frames import FRAMES, FRAMES_TYPE, LIVE_FRAMES
from facet0_ros.viewer.scene_topics import FORCE, FORCE_TYPE, MARKERS_TYPE, PLAN, SCENE, TF, TF_STATIC, TF_TYPE
from facet0_ros.viewer.server import CAPABILITIES, ExposedViewerWarning, ServedTopic, ViewerServer, exposure_warning
from msg_schemas.contract import load_contract
from msg_schemas.share import params_dir


def test_cameras_pass_once_per_tick_and_other_topics_always():
    core = ViewerCore(scene=None)
    image = "/camera/wrist/image_raw"
    assert core.on_message(image, b"a", 1) == []  # no tick yet
    core.cameras.tick()
    assert core.on_message(image, b"b", 2) == [(image, b"b", 2)]
    assert core.on_message(image, b"c", 3) == []
    assert core.on_message("/camera/scene_left/image_raw", b"d", 3) == [("/camera/scene_left/image_raw", b"d", 3)]
    assert [core.on_message("/ft/wrench", b"w", t) for t in range(3)] == [[("/ft/wrench", b"w", t)] for t in range(3)]
    assert core.on_message("/ft/wrench", b"w", 9, wanted=lambda topic: False) == []
    assert core.counters.throttled == 2


def test_the_layout_names_only_served_topics():
    served = {t.name for t in ViewerCore(scene=None).topics} | {t.name for t in load_contract().bag_topics}
    assert set(layout_topics()) <= served


def test_the_live_tree_is_one_frame_transforms_channel_not_tf():
    assert FRAMES not in {t.name for t in served_topics(scene=False)}  # no scene, no tree
    served = {t.name: t.type for t in served_topics()}
    assert served[FRAMES] == FRAMES_TYPE and not {TF, TF_STATIC} & set(served)
    assert {SCENE, PLAN, FORCE} <= set(served)
    server = ViewerServer([ServedTopic(FRAMES, FRAMES_TYPE)], port=0)
    try:
        schema = server.channels[FRAMES].schema()
        assert (schema.name, schema.encoding, server.channels[FRAMES].message_encoding) == (
            FRAMES_TYPE, "protobuf", "protobuf")
    finally:
        server.stop()


def test_only_localhost_is_quiet_and_no_client_capability_is_offered():
    assert exposure_warning("127.0.0.1") is None and "anyone" in exposure_warning("0.0.0.0")
    assert {c.name for c in CAPABILITIES} == {"Time"}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        server = ViewerServer([ServedTopic("/ft/wrench", "geometry_msgs/msg/WrenchStamped")], port=0)
        server.stop()
    with pytest.warns(ExposedViewerWarning, match="anyone who reaches this port"):
        ViewerServer([], host="0.0.0.0", port=0).stop()


def test_the_realtime_cell_gets_the_viewer_with_the_runs_options(tmp_path):
    cell = load_cell_description(params_dir() / "cell.yaml")
    params = viewer_params_file(tmp_path, "gpu", ViewOptions("127.0.0.1", 9000))
    viewed = with_viewer(cell, params)
    assert [n.name for n in viewed.nodes] == [*(n.name for n in cell.nodes), "viewer"]
    assert viewed.nodes[-1].command()[-2:] == ["--params-file", str(params)]
    text = params.read_text(encoding="utf-8")
    assert "task: gpu" in text and "port: 9000" in text
    with pytest.raises(ValueError, match="--view-port"):
        ViewOptions(port=70000)


def test_a_taken_port_is_a_clear_error_not_a_traceback():
    first = ViewerServer([], port=0)
    try:
        with pytest.raises(ViewerError, match=f"cannot listen on 127.0.0.1:{first.port}.*choose another port"):
            ViewerServer([ServedTopic("/ft/wrench", "geometry_msgs/msg/WrenchStamped")], port=first.port)
    finally:
        first.stop()


def test_the_derived_topics_are_the_contracts_bag_topics():
    bag_topics = {spec.name: spec.type for spec in load_contract().bag_topics}
    assert bag_topics == {TF: TF_TYPE, TF_STATIC: TF_TYPE, SCENE: MARKERS_TYPE, PLAN: MARKERS_TYPE, FORCE: FORCE_TYPE}
    assert not set(bag_topics) & set(load_contract().topic_names())


@pytest.mark.parametrize("argv", [["view"], ["view", "bag", "--domain", "3"], ["view", "--domain", "999"]])
def test_facet0_view_wants_a_bag_or_a_domain(argv, capsys):
    assert cli_main(argv) == 2
    assert "facet0 view: error:" in capsys.readouterr().err


def test_facet0_view_of_a_missing_bag_says_so(tmp_path, capsys):
    assert cli_main(["view", str(tmp_path / "nope")]) == 1
    assert "facet0 view: error:" in capsys.readouterr().err


def test_no_client_for_the_3d_panel_means_no_kinematics():
    from sensor_msgs.msg import JointState  # noqa: PLC0415 (this test only)

    from facet0_ros.bag.cdr import serialize  # noqa: PLC0415 (this test only)
    from facet0_ros.viewer.frames import CellGeometry  # noqa: PLC0415 (this test only)
    from facet0_ros.viewer.scene_topics import SceneTopics  # noqa: PLC0415 (this test only)

    core = ViewerCore(SceneTopics(CellGeometry.for_task("ram"), LIVE_FRAMES))
    joints = serialize(JointState(name=[f"joint{i}" for i in range(1, 8)], position=[0.0] * 7))
    assert core.on_message("/joint_states", joints, 0, wanted=lambda topic: False) == []
    # Had the scene read that first message, it would not send the shapes again for a second: it did not.
    assert {t for t, _, _ in core.on_message("/joint_states", joints, 0)} == {"/joint_states", FRAMES, SCENE}
