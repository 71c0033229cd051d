"""The fault matrix in a running cell (lockstep, RAM, scripted backend): faults injected through cell_sim's fault_*
parameters, as a user sets them on a running cell, and what the controller, the policy nodes and the judge then do."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
from lockstep_helpers import start_trial
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from facet0_ros.lockstep import LockstepCell, LockstepConfig, sim_time_node, spin_until_idle
from facet0_ros.plumbing import topics
from msg_schemas.wire import STOP_FT_FAULT, decode_stop_state, decode_subgoal, decode_trial_record

PLACE, PRESS = 3, 4  # the RAM chain: pick, hold, align, place, press
WINDOW_S = 1.2  # each fault's window: long enough to hold a 1 Hz /diagnostics publication
GAP_S = 0.5  # between windows: the stream recovers, the press goes on
ERROR, WARN = 2, 1
# s recorded after the last window, for a 1 Hz /diagnostics publication after it: the press must outlast it (with
# 0.8 s gaps, seed 0's ended 0.79 s after the last window once the hold ended over the nominal chassis' slot,
# 2026-12-24: the gaps are 0.5 s since)
TAIL_S = 1.0
CONTACT_N = 10.0  # the judge's contact force once the tool presses on the module (F_d 28 N, F_max 70 N)


@dataclass
class Recording:
    """What one lockstep trial showed, on the cell's clock (s since the cell started)."""

    ticks: list[tuple[float, bool, np.ndarray, float, bool]] = field(default_factory=list)  # t, fresh, tcp, N, viol.
    wrench_times: list[float] = field(default_factory=list)
    diagnostics: list[tuple[float, str, int, str, dict[str, str]]] = field(default_factory=list)
    topic_times: dict[str, list[float]] = field(default_factory=dict)
    windows: dict[str, tuple[float, float]] = field(default_factory=dict)  # fault -> [open, close)
    subgoals: list[tuple[float, int]] = field(default_factory=list)
    results: list[Any] = field(default_factory=list)

    def ticks_between(self, start: float, end: float) -> list[tuple[float, bool, np.ndarray, float, bool]]:
        return [tick for tick in self.ticks if start <= tick[0] < end]

    def statuses(self, node: str, start: float, end: float) -> list[tuple[float, str, int, str, dict[str, str]]]:
        return [d for d in self.diagnostics if d[1] == node and start <= d[0] < end]


def _probe(cell_holder: dict, recording: Recording, topics_to_time: tuple[str, ...]):
    def factory(context: Any) -> Any:
        node = sim_time_node("fault_probe", context)
        cell_holder["probe"] = node
        now = lambda: cell_holder["cell"].time_s  # noqa: E731 (the cell exists before the first callback)
        topics.create_subscription(node, "/ft/wrench", lambda m: recording.wrench_times.append(now()))
        topics.create_subscription(node, "/task/subgoal",
                                   lambda m: recording.subgoals.append((now(), decode_subgoal(m).index)))
        topics.create_subscription(node, "/task/trial",
                                   lambda m: m.name == "result" and recording.results.append(decode_trial_record(m)))

        def on_diagnostics(msg: Any) -> None:
            for status in msg.status:
                level = status.level if isinstance(status.level, int) else ord(status.level)
                recording.diagnostics.append((now(), status.name, level, status.message,
                                              {kv.key: kv.value for kv in status.values}))

        topics.create_subscription(node, "/diagnostics", on_diagnostics)
        for name in topics_to_time:
            recording.topic_times[name] = []
            topics.create_subscription(node, name, lambda m, name=name: recording.topic_times[name].append(now()))
        return node
    return factory


def _tick(cell: LockstepCell, recording: Recording) -> None:
    """One control period, recorded at the instant the controller computed it."""
    spin_until_idle(cell.executor)
    command = cell.nodes["hybrid_controller"].last_command
    step = cell.sim.advance()
    recording.ticks.append((cell.time_s - cell.sim.core.control_period, bool(command and command.wrench_fresh),
                            cell.sim.core.cell.tcp_pose()[0].copy(), step.judge.contact_force, step.judge.violation))


def _set_fault(cell: LockstepCell, **values: Any) -> None:
    """Set cell_sim's fault parameters at once (as ``ros2 param set`` does one by one, window first)."""
    results = cell.sim.set_parameters_atomically([Parameter(name, value=value) for name, value in values.items()])
    assert results.successful, results.reason


def _open_window(cell: LockstepCell, recording: Recording, kind: str, after_s: float, **fault: Any) -> None:
    since_reset = cell.sim.core.cell.time
    offset = cell.time_s - since_reset  # the cell's clock at the trial's reset
    start = since_reset + after_s
    _set_fault(cell, fault_start_s=start, fault_duration_s=WINDOW_S, **fault)
    recording.windows[kind] = (offset + start, offset + start + WINDOW_S)


@pytest.fixture(scope="module")
def press_faults() -> Recording:
    """One RAM trial: once the tool presses on the module (judge contact force > CONTACT_N in the press), the
    F/T stream stops, then reads NaN, then saturates, each for WINDOW_S with GAP_S of normal stream between;
    recorded to TAIL_S after the last window (sim ~27 s, ~100 s wall on 2 loaded cores). The safety operator's
    ft_fault stop (after ft_loss_stop_s, 0.2 s) is set back to 5 s here, so that these windows show what the
    controller and the drivers do while the wrench is missing; the stop has its own test below."""
    holder: dict = {}
    recording = Recording()
    with LockstepCell(LockstepConfig(task="ram", trial_timeout_s=60.0),
                      extra_nodes=(_probe(holder, recording, ()),)) as cell:
        holder["cell"] = cell
        results = cell.nodes["safety_operator"].set_parameters([Parameter("ft_loss_stop_s", value=5.0)])
        assert all(r.successful for r in results)
        start_trial(cell, holder["probe"])
        assert cell.run_until(lambda: any(index == PRESS for _, index in recording.subgoals), 30.0), \
            f"the press never started: sub-goals {recording.subgoals}"
        pressing = lambda: cell.sim.core._last is not None and cell.sim.core._last.contact_force > CONTACT_N  # noqa: E731
        assert cell.run_until(pressing, 20.0), "the tool never pressed on the part"
        schedule = [("stop", 0.1), ("nan", 0.1 + WINDOW_S + GAP_S), ("saturate", 0.1 + 2 * (WINDOW_S + GAP_S))]
        press_start = cell.time_s
        end = press_start + schedule[-1][1] + WINDOW_S + TAIL_S
        while cell.time_s < end and not recording.results:
            for kind, after in schedule:
                if kind not in recording.windows and cell.time_s >= press_start + after - 0.1:
                    _open_window(cell, recording, kind, 0.1, fault_ft=kind)
            _tick(cell, recording)
        recording.windows["press"] = (press_start, cell.time_s)
    return recording


@pytest.mark.slow
def test_a_stopped_ft_stream_mid_press_holds_the_force_axes_stays_below_f_max_is_an_error_and_resumes(press_faults):
    rec = press_faults
    start, end = rec.windows["stop"]
    assert not rec.results, "the trial ended inside the recorded press"
    # No wrench reaches the controller while the stream is stopped.
    last_fresh = max(t for t in rec.wrench_times if t < start + 0.02)
    assert not [t for t in rec.wrench_times if start + 0.02 <= t < end - 1e-6]
    # Hold latency: from the last fresh sample to the controller treating the wrench as missing.
    held_at = min(t for t, fresh, *_ in rec.ticks if t > last_fresh and not fresh)
    latency = held_at - last_fresh
    assert 0.05 <= latency <= 0.05 + 0.0051, f"hold latency {latency:.4f} s (wrench_timeout_s 0.05)"
    held = rec.ticks_between(held_at, end)
    assert held and not any(fresh for _, fresh, *_ in held)
    tcp = np.array([tick[2] for tick in held])
    assert np.ptp(tcp, axis=0).max() < 1e-3, f"TCP moved {np.ptp(tcp, axis=0)} m while holding"
    # The judge: no F_max violation, before, during or after.
    assert not any(tick[4] for tick in rec.ticks_between(*rec.windows["press"]))
    assert max(tick[3] for tick in rec.ticks_between(*rec.windows["press"])) < 70.0
    # /diagnostics: ft_driver ERROR naming the stopped stream; the controller ERROR naming the stale wrench.
    ft = rec.statuses("ft_driver", held_at, end)
    assert ft and all(level == ERROR and "stream stopped" in message for _, _, level, message, _ in ft)
    controller = rec.statuses("hybrid_controller", held_at, end)
    assert controller and all(level == ERROR and "/ft/wrench" in message for _, _, level, message, _ in controller)
    # It resumes when the stream returns: fresh wrenches again within a few periods, then OK.
    resumed = min(t for t, fresh, *_ in rec.ticks if t >= end and fresh)
    assert resumed - end < 0.02
    assert all(level == 0 for _, _, level, _, _ in rec.statuses("ft_driver", end + 0.1, rec.windows["nan"][0]))
    print(f"\nF/T stop: hold latency {latency * 1e3:.1f} ms, resumed {1e3 * (resumed - end):.1f} ms after the "
          f"stream returned, TCP drift while held {1e3 * np.ptp(tcp, axis=0).max():.3f} mm")


@pytest.mark.slow
@pytest.mark.parametrize("kind, counter, reason", [
    ("nan", "invalid_samples", "invalid"), ("saturate", "saturated_samples", "saturated")])
def test_a_nan_or_saturated_ft_sample_is_missing_never_zero_force_and_counted(press_faults, kind, counter, reason):
    rec = press_faults
    start, end = rec.windows[kind]
    assert not [t for t in rec.wrench_times if start + 0.01 <= t < end - 1e-6]  # nothing published: missing
    held = rec.ticks_between(start + 0.06, end)
    assert held and not any(fresh for _, fresh, *_ in held)  # the controller treats the wrench as missing
    # (These windows fall in the press's free moves between the latch ends: the force axes hold the pose the
    # tool had, the position axes keep following the targets; the stop row above shows the hold in contact.)
    assert not any(tick[4] for tick in rec.ticks_between(start, end + GAP_S))
    statuses = rec.statuses("ft_driver", start + 0.06, end)
    assert statuses and all(level == ERROR and reason in message for _, _, level, message, _ in statuses)
    before = [int(values[counter]) for t, name, _, _, values in rec.diagnostics if name == "ft_driver" and t < start]
    after = [int(values[counter]) for t, name, _, _, values in rec.diagnostics if name == "ft_driver" and t >= end]
    counted = after[0] - (before[-1] if before else 0)
    assert counted == pytest.approx(WINDOW_S / 0.005, abs=2), f"{counter}: {counted}"
    assert min(t for t, fresh, *_ in rec.ticks if t >= end and fresh) - end < 0.02  # resumes
    print(f"\nF/T {kind}: {counted} samples counted in {counter}, none published")


@pytest.mark.slow
def test_a_camera_stall_holds_the_policy_runs_out_the_held_chunk_then_the_arm_holds_and_the_trial_times_out():
    holder: dict = {}
    recording = Recording()
    timed = ("/policy/coarse_chunk", "/policy/refined_chunk", "/safety/target", "/camera/wrist/image_raw")
    with LockstepCell(LockstepConfig(task="ram", trial_timeout_s=7.0),
                      extra_nodes=(_probe(holder, recording, timed),)) as cell:
        holder["cell"] = cell
        start_trial(cell, holder["probe"])
        cell.run_until(lambda: cell.sim.core.cell.time >= 0.9, 2.0)
        _open_window(cell, recording, "stall", 0.1, fault_camera="stall")
        _set_fault(cell, fault_duration_s=600.0)  # the cameras never come back in this trial
        start = recording.windows["stall"][0]
        while not recording.results and cell.time_s < start + 8.0:
            _tick(cell, recording)
        assert recording.results, "the trial did not end at its timeout"
        ended = cell.time_s
        hold_reason = cell.nodes["coarse_policy"].last_decision.reason
    times = recording.topic_times
    last = {name: max(times[name]) for name in timed}
    assert last["/camera/wrist/image_raw"] < start + 1e-9  # no new image once the stall began
    assert start < last["/policy/coarse_chunk"] <= start + 0.2 + 0.1  # no chunk from images older than 0.2 s
    assert "images stale" in hold_reason
    assert last["/policy/refined_chunk"] <= last["/policy/coarse_chunk"] + 0.5 + 0.05  # coarse_max_age_s
    run_out = last["/safety/target"] - last["/policy/refined_chunk"]
    assert 0.0 < run_out <= 50 / 15 + 0.05, f"safety ran the held chunk {run_out:.3f} s"  # H rows of 1/15 s
    record = recording.results[0]
    assert record.reason == "timeout" and not record.metrics.success
    tcp = np.array([tick[2] for tick in recording.ticks_between(last["/safety/target"] + 0.5, ended)])
    assert len(tcp) > 100 and np.ptp(tcp, axis=0).max() < 5e-4, "the arm did not hold after the held chunk ran out"
    print(f"\ncamera stall at {start:.3f} s: last coarse chunk +{last['/policy/coarse_chunk'] - start:.3f} s, last "
          f"refined +{last['/policy/refined_chunk'] - start:.3f} s, last safe target "
          f"+{last['/safety/target'] - start:.3f} s ({run_out:.3f} s on the held chunk), trial "
          f"{record.reason} after {record.duration_s:.2f} s")


def _call(cell: LockstepCell, client: Any, on_tick: Any) -> Any:
    """Call a Trigger service, ticking the cell (``on_tick``) until the reply is in."""
    assert cell.settle(client.service_is_ready)
    future = client.call_async(Trigger.Request())
    while not future.done():
        on_tick()
    return future.result()


@pytest.mark.slow
def test_an_ft_stream_lost_past_ft_loss_stop_s_mid_place_stops_the_cell_ends_the_trial_as_ft_fault_until_reset():
    """0.3 s into the place the F/T reads NaN for 3 s: 0.2 s later (ft_loss_stop_s) the safety operator raises its
    protective stop naming the cause, the supervisor ends the trial as ft_fault (not a violation, not a timeout),
    the arm holds; /safety/reset is refused while the stream is missing and accepted once it is back."""
    holder: dict = {}
    recording = Recording()
    states: list[Any] = []
    events: list[Any] = []
    with LockstepCell(LockstepConfig(task="ram", trial_timeout_s=60.0),
                      extra_nodes=(_probe(holder, recording, ()),)) as cell:
        holder["cell"] = cell
        probe = holder["probe"]
        topics.create_subscription(probe, "/safety/stop_state", states.append)
        topics.create_subscription(probe, "/safety/events", lambda m: events.extend(m.status))
        start_trial(cell, probe)
        assert cell.run_until(lambda: any(index == PLACE for _, index in recording.subgoals), 30.0)
        cell.run_for(0.3)
        since_reset = cell.sim.core.cell.time
        _set_fault(cell, fault_start_s=since_reset, fault_duration_s=3.0, fault_ft="nan")
        opened = cell.time_s
        while not recording.results and cell.time_s < opened + 1.0:
            _tick(cell, recording)
        ended = cell.time_s
        assert recording.results, "the trial did not end on the lost wrench"
        settle_end = ended + 0.25
        while cell.time_s < ended + 0.75:
            _tick(cell, recording)
        reset = topics.create_client(probe, "/safety/reset")
        refused = _call(cell, reset, lambda: _tick(cell, recording))
        while cell.time_s < opened + 3.1:  # the window closes, the stream is back
            _tick(cell, recording)
        accepted = _call(cell, reset, lambda: _tick(cell, recording))
        cell.run_for(0.1)
        controller_stopped = cell.nodes["hybrid_controller"].core.stopped
    record = recording.results[0]
    assert record.reason == "ft_fault" and not record.metrics.success and not record.metrics.violation
    assert 0.2 <= ended - opened <= 0.2 + 0.03, f"stopped {ended - opened:.3f} s after the wrench was lost"
    stop = next(decode_stop_state(m) for m in states if decode_stop_state(m).stopped)
    assert stop.cause == STOP_FT_FAULT and stop.reason.startswith("ft_fault: /ft/wrench missing")
    assert "'place'" in stop.reason
    assert [e.message for e in events if e.name == "protective_stop"][:1] == [STOP_FT_FAULT]
    assert not any(tick[4] for tick in recording.ticks) and max(t[3] for t in recording.ticks) < 70.0
    tcp = np.array([tick[2] for tick in recording.ticks_between(settle_end, ended + 0.75)])
    assert len(tcp) > 50 and np.ptp(tcp, axis=0).max() < 1e-3, "the arm did not hold after the stop"
    assert not refused.success and "still missing" in refused.message
    assert accepted.success and accepted.message == "released"
    assert not decode_stop_state(states[-1]).stopped and not controller_stopped
    print(f"\nF/T lost 0.3 s into the place: ft_fault stop {1e3 * (ended - opened):.0f} ms later, TCP held to "
          f"{1e3 * np.ptp(tcp, axis=0).max():.3f} mm, reset refused ({refused.message}), then released")
