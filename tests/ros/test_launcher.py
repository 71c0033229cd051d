"""Launcher: real node processes with prefixed logs; SIGINT stops all with no orphans; a dying node is reported."""
from __future__ import annotations

import io
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import yaml

from facet0_ros.launch.launcher import (
    CellDescription,
    Launcher,
    NodeSpec,
    clean_exit,
    load_cell_description,
)

# A tiny rclpy node: logs a tick at 20 Hz, spawns a child process (to prove the group is stopped),
# writes that child's pid to a file, and exits with code 3 after `die_after_s` if it is set.
TINY_NODE = textwrap.dedent('''
    import subprocess, sys, time
    import rclpy
    from rclpy.executors import ExternalShutdownException
    rclpy.init(args=sys.argv)
    node = rclpy.create_node("tiny", parameter_overrides=[])
    node.declare_parameter("label", "none")
    node.declare_parameter("die_after_s", 0.0)
    node.declare_parameter("pid_file", "")
    label = node.get_parameter("label").value
    die_after = node.get_parameter("die_after_s").value
    helper = subprocess.Popen(["sleep", "120"])
    open(node.get_parameter("pid_file").value, "w").write(str(helper.pid))
    start = time.monotonic()
    def tick():
        node.get_logger().info(f"tick from {label}")
        if die_after and time.monotonic() - start > die_after:
            print(f"{label} failing on purpose", flush=True)
            sys.exit(3)
    node.create_timer(0.05, tick)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        print(f"{label} shutting down cleanly", flush=True)
    finally:
        helper.terminate()
''')


def tiny_spec(tmp_path: Path, label: str, die_after_s: float = 0.0) -> NodeSpec:
    script = tmp_path / "tiny_node.py"
    script.write_text(TINY_NODE)
    params = tmp_path / f"{label}.yaml"
    params.write_text(f"tiny:\n  ros__parameters:\n    label: {label}\n    die_after_s: {die_after_s}\n"
                      f"    pid_file: {tmp_path / (label + '.pid')}\n")
    return NodeSpec(name=label, executable=sys.executable, params_file=params, args=(str(script),))


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is dead for our purpose
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except FileNotFoundError:
        return False


def wait_for(predicate, timeout_s: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def write_description(tmp_path: Path, specs: list[NodeSpec]) -> Path:
    path = tmp_path / "cell.yaml"
    nodes = [{"name": s.name, "executable": s.executable, "params_file": str(s.params_file), "args": list(s.args)}
             for s in specs]
    path.write_text(yaml.safe_dump({"cell": {"shutdown_timeout_s": 5.0, "nodes": nodes}}))
    return path


def test_two_nodes_log_with_prefix_and_stop_on_sigint_without_orphans(tmp_path: Path) -> None:
    path = write_description(tmp_path, [tiny_spec(tmp_path, "alpha"), tiny_spec(tmp_path, "beta")])
    log = tmp_path / "launcher.log"
    with open(log, "w") as stream:
        launcher = subprocess.Popen([sys.executable, "-m", "facet0_ros.commands.cli", "launch", str(path)],
                                    stdout=stream, stderr=subprocess.STDOUT)
    try:
        assert wait_for(lambda: "tick from alpha" in log.read_text() and "tick from beta" in log.read_text())
        assert wait_for(lambda: all((tmp_path / f"{n}.pid").exists() for n in ("alpha", "beta")))
        lines = log.read_text().splitlines()
        assert any(line.startswith("[alpha] ") and "tick from alpha" in line for line in lines)
        assert any(line.startswith("[beta] ") and "tick from beta" in line for line in lines)
        nodes = [int(m) for m in re.findall(r"started \w+ \(pid (\d+)\)", log.read_text())]
        helpers = [int((tmp_path / f"{n}.pid").read_text()) for n in ("alpha", "beta")]
        launcher.send_signal(signal.SIGINT)  # Ctrl-C
        assert launcher.wait(timeout=30.0) == 0
    finally:
        if launcher.poll() is None:
            launcher.kill()
    text = log.read_text()
    assert "[alpha] alpha shutting down cleanly" in text and "[beta] beta shutting down cleanly" in text
    assert len(nodes) == 2 and not any(alive(pid) for pid in [*nodes, *helpers])


def test_a_dying_node_is_reported_with_its_exit_code_and_stops_the_cell(tmp_path: Path) -> None:
    output = io.StringIO()
    description = CellDescription((tiny_spec(tmp_path, "steady"), tiny_spec(tmp_path, "fragile", 0.5)), 5.0)
    launcher = Launcher(description, output=output)
    report = launcher.run()
    assert report.failed_node == "fragile" and report.exit_codes["fragile"] == 3
    log = output.getvalue()
    assert "node fragile died (exit code 3); the last lines of its log:" in log
    assert "  fragile failing on purpose\nstopping the cell" in log
    assert clean_exit(report.exit_codes["steady"])
    assert not any(alive(pid) for pid in launcher.pids().values())


def test_cell_description_loads_and_rejects_unknown_keys(tmp_path: Path) -> None:
    description = load_cell_description(Path(__file__).resolve().parents[2] / "params" / "cell.yaml")
    assert [n.name for n in description.nodes] == [
        "cell_sim", "arm_driver", "ft_driver", "camera_driver", "coarse_policy", "refinement_expert",
        "safety_operator", "hybrid_controller", "task_supervisor"]  # the sim first: it serves the devices
    assert all(n.params_file.is_file() for n in description.nodes)
    assert all(n.executable == n.name for n in description.nodes)  # each node its own console script
    bad = tmp_path / "params" / "cell.yaml"
    bad.parent.mkdir()
    bad.write_text("cell:\n  nodes:\n    - {name: a, executable: a, param_file: x.yaml}\n")
    with pytest.raises(ValueError, match="unknown keys \\['param_file'\\]"):
        load_cell_description(bad)
