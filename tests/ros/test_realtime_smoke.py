"""Realtime smoke test: the launched cell (one process per node) publishes every contract topic at its rate,
a trial starts through the supervisor, the recorder's bag of the window passes the strict reader (`facet0 bag
check`), and shutdown leaves no process and nothing in /dev/shm."""
from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from facet0_ros import topics
from facet0_ros.bag.check import check_bag
from facet0_ros.bag.recorder import Recorder
from facet0_ros.contract import load_contract
from facet0_ros.launch.launcher import Launcher, load_cell_description
from facet0_ros.run import (
    RunOptions,
    TrialClient,
    realtime_description,
    start_trial,
)
from facet0_ros.share import params_dir

# Topics that only appear with events (trial start, interventions), only in lockstep or only in recovery demos.
_EVENT_OR_LOCKSTEP = {"/clock", "/safety/events", "/task/trial", "/task/instruction", "/task/subgoal",
                      "/sim/task_frames", "/demo/perturbation", "/demo/intervention"}
WINDOW_S = 4.0
SIM_STATE_RATE_HZ = 200.0  # the sim serves a new device state once per control period: no topic exceeds it


@pytest.mark.slow
def test_every_contract_topic_at_its_rate_and_a_clean_shutdown(tmp_path, ros):
    segment = f"facet0_smoke_{os.getpid()}"
    # The normal scheduler for every node: on a machine too slow to hold the 200 Hz chain, SCHED_FIFO gives the
    # chain both cores and the coarse policy published nothing in the window (seen on a 2-core CI machine).
    # This test is about the topics and the shutdown; bench_cell measures the schedule.
    options = RunOptions(task="ram", mode="realtime", trial_timeout_s=30.0, realtime_priority=False)
    description = load_cell_description(realtime_description(options, tmp_path, params_dir() / "cell.yaml", segment))
    log = open(tmp_path / "cell.log", "w", encoding="utf-8")
    launcher = Launcher(description, output=log)
    counts: dict[str, list[float]] = {}
    for spec in load_contract().topics:
        if spec.name not in _EVENT_OR_LOCKSTEP:
            arrivals = counts.setdefault(spec.name, [])
            topics.create_subscription(ros.probe, spec.name, lambda msg, a=arrivals: a.append(time.monotonic()))
    launcher.start()
    try:
        client = TrialClient(ros.probe)
        assert ros.spin_until(client.ready, 60.0), (tmp_path / "cell.log").read_text()[-3000:]
        start_trial(client, ros.spin_until, 1)
        recorder = Recorder(ros.probe, None, tmp_path / "bag")  # every contract topic, as `facet0 run` records
        recorder.start()
        ros.spin_for(3.0)  # the policy nodes and the controller settle into their rates
        start = time.monotonic()
        ros.spin_for(WINDOW_S)
        rates = {name: sum(1 for t in a if t >= start) / WINDOW_S for name, a in counts.items()}
        recorder.stop()
    finally:
        launcher.shutdown()
        log.close()
    pids = launcher.pids().values()
    depth = {spec.name: spec.qos.depth for spec in load_contract().topics}
    for spec in load_contract().topics:
        if spec.name in rates and spec.rate_hz > 0 and spec.name != "/diagnostics":
            # Nine Python processes and this subscriber share 2 cores, often with other work: rates are
            # a benchmark figure (bench/bench_cell.py). Here a topic must flow, and never beyond its
            # rate by more than one queue of backlog delivered at once after a stall.
            nominal = min(spec.rate_hz, SIM_STATE_RATE_HZ)
            received = rates[spec.name] * WINDOW_S
            assert 1 <= received <= 1.3 * nominal * WINDOW_S + depth[spec.name], (spec.name, rates[spec.name])
    assert rates["/diagnostics"] > 0
    bag = check_bag(tmp_path / "bag")  # realtime's recorder writes the bytes it takes off the wire
    assert bag.ok, bag.errors
    assert {t.name for t in bag.topics if t.messages} >= {name for name, rate in rates.items() if rate > 0}
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    assert not any(name.startswith(segment) for name in os.listdir("/dev/shm"))
    assert not Path(f"/dev/shm/{segment}").exists()
