"""`bag plot` renders a trial (absent topics noted, not fatal); `bag info` reports a bag's contents."""
from __future__ import annotations

from pathlib import Path

import matplotlib.image
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, WrenchStamped
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from facet0_ros.bag.cdr import serialize
from facet0_ros.bag.cli import main as bag_main
from facet0_ros.bag.metadata import TopicInfo
from facet0_ros.bag.plot import load_trial
from facet0_ros.bag.writer import BagWriter
from msg_schemas.contract import load_contract

START_NS = 1_750_000_000_000_000_000
JAM_S = 2.0  # the part jams here: the target keeps descending, the pose stops, force climbs


def status(name: str, **values: object) -> DiagnosticStatus:
    return DiagnosticStatus(name=name, values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])


def write_jammed_trial(bag_dir: Path, topics: tuple[str, ...]) -> None:
    """A 3 s press that jams at JAM_S: pose, target, wrench at 100 Hz, sub-goals, phases, one event."""
    contract = load_contract()
    stamps = np.arange(0.0, 3.0, 0.01)
    with BagWriter(bag_dir, custom_data={"facet0_contract_version": str(contract.version)}) as writer:
        for name in topics:
            writer.add_topic(TopicInfo(name, contract.topic(name).type))

        def put(name: str, t: float, msg: object) -> None:
            if name in topics:
                writer.write(name, serialize(msg), START_NS + int(t * 1e9))

        put("/task/subgoal", 0.0, status("align", index=0, verb="align"))
        put("/task/subgoal", 1.0, status("press", index=1, verb="press"))
        for t in stamps:
            z_target = 0.10 - 0.01 * min(t, JAM_S + 0.5)  # 10 mm/s down until 2.5 s
            pose = PoseStamped()
            pose.pose.position.x, pose.pose.position.z = 0.4, 0.10 - 0.01 * min(t, JAM_S)
            put("/arm/ee_pose", t, pose)
            target = JointTrajectory(points=[JointTrajectoryPoint(positions=[0.4, 0.0, z_target, 0.0, 0.0, 0.0, 1.0])])
            put("/safety/target", t, target)
            wrench = WrenchStamped()
            wrench.wrench.force.z = -5.0 - (40.0 * (t - JAM_S) if t > JAM_S else 0.0)
            put("/ft/wrench", t, wrench)
            if round(t * 100) % 7 == 0:
                put("/task/judge", t, status("judge", phase="insert" if t < JAM_S else "press"))
        put(
            "/safety/events",
            JAM_S + 0.5,
            DiagnosticArray(status=[status("force_limit", field="fz", requested=-25, applied=-20)]),
        )


def test_plot_of_a_jammed_insertion_shows_every_panel(tmp_path: Path) -> None:
    topics = ("/ft/wrench", "/arm/ee_pose", "/safety/target", "/task/subgoal", "/task/judge", "/safety/events")
    write_jammed_trial(tmp_path / "trial", topics)
    series, notes = load_trial(tmp_path / "trial")
    assert notes == ["/gripper/state not in the bag; skipped", "/gripper/command not in the bag; skipped"]
    # The jam as the plot shows it: before it the pose tracks the target and the force is the
    # contact preload; after it the pose stays up to 5 mm above the target and the force climbs.
    error_z = series.pose[:, 3] - series.target[:, 3]
    before, after = series.pose[:, 0] < JAM_S, series.pose[:, 0] > JAM_S + 0.6
    assert np.abs(error_z[before]).max() < 1e-9 and error_z[after].min() > 0.004
    assert series.wrench[before, 3].min() > -5.1 and series.wrench[after, 3].max() < -25.0
    assert [label for _, label in series.subgoals] == ["0: align", "1: press"]
    assert series.events == [(JAM_S + 0.5, "force_limit")]

    png = tmp_path / "trial.png"
    assert bag_main(["plot", str(tmp_path / "trial"), "-o", str(png)]) == 0
    image = matplotlib.image.imread(png)
    assert image.shape[0] > 600 and image.shape[1] > 1200
    assert image[..., :3].std() > 0.05  # not a blank page


def test_plot_of_a_bag_without_trial_topics_fails_with_one_line(tmp_path: Path, capsys) -> None:
    with BagWriter(tmp_path / "empty") as writer:
        writer.add_topic(TopicInfo("/chatter", "std_msgs/msg/String"))
    assert bag_main(["plot", str(tmp_path / "empty"), "-o", str(tmp_path / "x.png")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("facet0 bag plot: error:") and "none of the trial topics" in err and "\n" not in err


def test_info_reports_counts_frequency_and_compression(tmp_path: Path, capsys) -> None:
    write_jammed_trial(tmp_path / "trial", ("/ft/wrench", "/task/subgoal"))
    assert bag_main(["info", str(tmp_path / "trial")]) == 0
    out = capsys.readouterr().out
    wrench_line = next(line for line in out.splitlines() if "/ft/wrench" in line)
    assert "Count:     300" in wrench_line and "Type: geometry_msgs/msg/WrenchStamped" in wrench_line
    assert abs(float(wrench_line.split("Frequency:")[1].split("Hz")[0]) - 100.0) < 1.0
    assert "Compression:       zstd (MCAP chunks)" in out and "Messages:          302" in out
    assert "Duration:          2.990000000s" in out
