"""Realtime smoke test: the launched cell (one process per node) publishes every contract topic at its rate,
a trial starts through the supervisor, the recorder's bag of the window passes the strict reader (`facet0 bag
check`), a lost F/T stream mid-place and mid-press (``fault_ft`` set live by a plain rclpy client) ends each
trial as ft_fault without an F_max violation, and shutdown leaves no process and nothing in /dev/shm."""
from __future__ import annotations

import os
import time
from pathlib import Path

import pytest
import yaml
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters

from facet0_ros.bag.check import check_bag
from facet0_ros.bag.recorder import Recorder
from facet0_ros.commands.run import (
    RunOptions,
    TrialClient,
    realtime_description,
    release_stop,
    start_trial,
)
from facet0_ros.launch.launcher import Launcher, load_cell_description
from facet0_ros.plumbing import topics
from msg_schemas.contract import load_contract
from msg_schemas.share import params_dir
from msg_schemas.wire import decode_judge, decode_subgoal

# Topics that only appear with events (trial start, interventions), only in lockstep or only in recovery demos.
_EVENT_OR_LOCKSTEP = {"/clock", "/safety/events", "/task/trial", "/task/instruction", "/task/subgoal",
                      "/sim/task_frames", "/demo/perturbation", "/demo/intervention"}
WINDOW_S = 4.0
SIM_STATE_RATE_HZ = 200.0  # the sim serves a new device state once per control period: no topic exceeds it
PLACE, PRESS = 3, 4  # the RAM chain: pick, hold, align, place, press
FT_LOST_S = 3.0  # each lost F/T stream lasts this long (wall clock)
STATE_MAX_AGE_S = 0.25  # the policy nodes' state_max_age_s here (shipped: 0.05; see the test)


def _accept_older_state(work_dir: Path, max_age_s: float) -> None:
    """The policy nodes' params files of the run in ``work_dir`` with ``state_max_age_s`` raised to ``max_age_s``."""
    for node in ("coarse_policy", "refinement_expert"):
        path = work_dir / f"{node}.yaml"
        values = yaml.safe_load(path.read_text(encoding="utf-8"))
        values[node]["ros__parameters"]["state_max_age_s"] = max_age_s
        path.write_text(yaml.safe_dump(values), encoding="utf-8")


def _set_fault_ft(ros, client, kind: str) -> None:
    """``ros2 param set /cell_sim fault_ft KIND`` (the window's defaults, 0 s and 600 s: in force at once)."""
    request = SetParameters.Request(parameters=[ParameterMsg(
        name="fault_ft", value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=kind))])
    future = client.call_async(request)
    assert ros.spin_until(future.done, 10.0) and future.result().results[0].successful


def _lose_ft_in(ros, client: TrialClient, params, subgoals: list[int], index: int, after_s: float,
                violations: list[float]) -> None:
    """Once sub-goal ``index`` is in force, wait ``after_s``, lose the F/T stream for FT_LOST_S, restore it;
    ``violations`` holds what the judge counts from the loss on."""
    ended = len(client.results)
    ros.spin_until(lambda: index in subgoals or len(client.results) > ended, 90.0)
    assert index in subgoals, f"sub-goal {index} never began: {[r.reason for r in client.results[ended:]]}"
    ros.spin_for(after_s)
    violations.clear()
    _set_fault_ft(ros, params, "nan")
    ros.spin_for(FT_LOST_S)
    _set_fault_ft(ros, params, "none")


@pytest.mark.slow
def test_every_contract_topic_at_its_rate_and_a_clean_shutdown(tmp_path, ros):
    segment = f"facet0_smoke_{os.getpid()}"
    # The control chain under SCHED_FIFO, as `facet0 run` starts it: under the normal scheduler, with this test's
    # subscriber on every topic, the chain fell behind (3,340 missed periods a minute) and the pick never ended in
    # 90 s (2026-12-24, 2 cores, with the code that had passed here before). With the chain first, the policy nodes
    # get what is left and their observation lags the state (62 ms at the median): at the shipped 50 ms they held
    # for a stale state and the coarse policy published nothing in the window, so here they accept older state.
    # This test is about the topics and the shutdown; bench_cell measures the schedule.
    # A generous trial timeout: on a loaded machine the sim runs below realtime, and the press must be reached.
    options = RunOptions(task="ram", mode="realtime", trial_timeout_s=90.0, realtime_priority=True)
    description = realtime_description(options, tmp_path, params_dir() / "cell.yaml", segment)
    _accept_older_state(tmp_path, STATE_MAX_AGE_S)
    description = load_cell_description(description)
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
        # A lost F/T stream 0.3 s into the place of trial 1, and 5 s into the press of trial 2.
        subgoals: list[int] = []
        violations: list[float] = []
        topics.create_subscription(ros.probe, "/task/subgoal", lambda m: subgoals.append(decode_subgoal(m).index))
        topics.create_subscription(ros.probe, "/task/judge", lambda m: (lambda v: v.violation and violations.append(
            v.wrench_norm))(decode_judge(m)))
        params = ros.probe.create_client(SetParameters, "/cell_sim/set_parameters")
        assert ros.spin_until(params.service_is_ready, 10.0)
        _lose_ft_in(ros, client, params, subgoals, PLACE, 0.3, violations)
        assert ros.spin_until(lambda: client.results, 10.0)
        after_loss = list(violations)
        subgoals.clear()
        release_stop(client, ros.spin_until, 2)
        start_trial(client, ros.spin_until, 2)
        _lose_ft_in(ros, client, params, subgoals, PRESS, 5.0, violations)
        assert ros.spin_until(lambda: len(client.results) == 2, 10.0)
        after_loss += violations
        reasons = [r.reason for r in client.results]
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
    assert reasons == ["ft_fault", "ft_fault"], reasons
    # From each loss to its trial's end no step is above F_max. (Elsewhere in a trial a loaded 2-core machine can
    # let the realtime sim fall behind the controller, and the judge count a step: that is the machine, not the
    # fault, and bench_cell measures it.)
    assert not after_loss, after_loss
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    assert not any(name.startswith(segment) for name in os.listdir("/dev/shm"))
    assert not Path(f"/dev/shm/{segment}").exists()
