"""Faults injected into a running lockstep cell: a protective stop mid-trial, and a controller overrun."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from lockstep_helpers import start_trial
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from facet0_ros.bag.reader import BagReader
from facet0_ros.bag.recorder import Recorder
from facet0_ros.cores.safety_operator import measured_state
from facet0_ros.lockstep import LockstepCell, LockstepConfig, sim_time_node
from facet0_ros.plumbing import topics
from facet0_ros.plumbing.messages import to_msg
from msg_schemas.wire import decode_stop_state, encode_chunk, encode_target

PERIOD_S = 0.005  # the cell's control period
SWEEP_AMPLITUDE_M = 0.04
SWEEP_PERIOD_S = 2.0
HOLD_BOUND_M = 0.005  # the TCP stays within this of where it was when the stop was requested


class SweepingPolicy:
    """A stand-in for the policy nodes: once begun, every 50 ms a chunk that sweeps the TCP sinusoidally along y
    (+-SWEEP_AMPLITUDE_M over SWEEP_PERIOD_S) about the pose it had then, whatever else happens."""

    def __init__(self, context) -> None:
        self.node = sim_time_node("sweeping_policy", context)
        self.sent = 0
        self._pose = None
        self._start: tuple[float, np.ndarray] | None = None
        self._begun = False
        topics.create_subscription(self.node, "/arm/ee_pose", lambda msg: setattr(self, "_pose", msg))
        self._chunks = topics.create_publisher(self.node, "/policy/refined_chunk")
        self.node.create_timer(0.05, self._decide)

    def begin(self) -> None:
        self._begun, self._start = True, None

    def _decide(self) -> None:
        if not self._begun or self._pose is None:
            return
        now = self.node.get_clock().now()
        now_s = now.nanoseconds * 1e-9
        if self._start is None:
            p, q = self._pose.pose.position, self._pose.pose.orientation
            self._start = (now_s, measured_state([p.x, p.y, p.z], [q.x, q.y, q.z, q.w], 0.08))
        t0, start = self._start
        chunk = np.zeros((50, 13))
        chunk[:, :7] = start
        rows_s = now_s + np.arange(50) / 15.0 - t0
        chunk[:, 1] += SWEEP_AMPLITUDE_M * np.sin(2.0 * np.pi * rows_s / SWEEP_PERIOD_S)
        self._chunks.publish(to_msg(encode_chunk(chunk), now.to_msg()))
        self.sent += 1


def _cell(holder: dict) -> LockstepCell:
    def probe(context):
        holder["probe"] = sim_time_node("probe", context)
        return holder["probe"]

    def policy(context):
        holder["policy"] = SweepingPolicy(context)
        return holder["policy"].node

    return LockstepCell(LockstepConfig(task="ram", cameras=False, policy_nodes=False), extra_nodes=(probe, policy))


def _call(cell: LockstepCell, client, on_tick=None):
    """Call a Trigger service and tick the cell until the reply is in (the server runs in the cell's spin)."""
    assert cell.settle(client.service_is_ready)
    future = client.call_async(Trigger.Request())
    while not future.done():
        (on_tick or cell.tick)()
    return future.result()


def _tcp(cell: LockstepCell) -> np.ndarray:
    return cell.sim.core.cell.tcp_pose()[0].copy()


def test_a_protective_stop_mid_trial_holds_the_arm_whatever_the_policy_sends_until_reset(tmp_path: Path):
    holder: dict = {}
    with _cell(holder) as cell:
        probe, policy = holder["probe"], holder["policy"]
        controller, safety = cell.nodes["hybrid_controller"], cell.nodes["safety_operator"]
        recorder = Recorder(probe, None, tmp_path / "bag")
        recorder.start()
        events, states = [], []
        topics.create_subscription(probe, "/safety/events", events.append)
        topics.create_subscription(probe, "/safety/stop_state", states.append)
        rogue = topics.create_publisher(probe, "/safety/target", managed=False)
        start_trial(cell, probe)
        policy.begin()
        cell.run_for(1.0)
        before = _tcp(cell)
        cell.run_for(0.1)
        assert np.linalg.norm(_tcp(cell) - before) > 2e-3  # the arm is sweeping

        trace = []  # (t s of the control step, setpoint (7,), stopped, true TCP (3,) after the period)

        def tick() -> None:
            t = cell.time_s
            cell.tick()
            command = controller.last_command
            trace.append((t, command.setpoint.copy(), command.stopped, _tcp(cell)))

        tcp_at_request = _tcp(cell)
        steps_before, sent_before = safety.core.steps, policy.sent
        reply = _call(cell, topics.create_client(probe, "/safety/stop"), tick)
        assert reply.success and reply.message == "stopped (stop 1)"
        for k in range(round(1.2 / PERIOD_S)):
            if k == 100:  # a target that bypasses the safety operator is ignored too
                rogue.publish(to_msg(encode_target(trace[-1][1] + [0.0, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0]),
                                     controller.get_clock().now().to_msg()))
            tick()
        stopped_state = decode_stop_state(states[-1])
        assert stopped_state.stopped and stopped_state.stops == 1
        first = next(i for i, row in enumerate(trace) if row[2])
        latency_s = trace[first][0] - stopped_state.since_s
        assert 0.0 <= latency_s <= PERIOD_S + 1e-9  # held within one control period
        held = np.array([row[1] for row in trace[first:]])
        assert np.all(held == held[0])  # the setpoint does not move, not by one ulp
        hold_s = trace[-1][0] - trace[first][0]
        assert hold_s >= 1.0
        drift = np.array([np.linalg.norm(row[3] - tcp_at_request) for row in trace[first:]])
        settled = np.array([np.linalg.norm(row[3] - trace[-1][3]) for row in trace[first + 100:]])
        print(f"protective stop: hold latency {latency_s * 1e3:.1f} ms; over {hold_s:.2f} s the TCP stayed within "
              f"{drift.max() * 1e3:.2f} mm of its pose at the request (setpoint - request "
              f"{np.linalg.norm(held[0][:3] - tcp_at_request) * 1e3:.2f} mm), and within "
              f"{settled.max() * 1e3:.3f} mm after the first 0.5 s")
        assert drift.max() < HOLD_BOUND_M
        assert policy.sent - sent_before >= 20 and safety.core.steps == steps_before  # chunks kept coming, none passed
        assert controller.core.ignored_targets == 1
        kinds = [(s.name, s.message) for e in events for s in e.status]
        assert kinds.count(("protective_stop", "requested")) == 1
        assert kinds.count(("protective_stop", "chunk")) == safety.core.withheld_chunks >= 20

        hold_pose = _tcp(cell)
        reply = _call(cell, topics.create_client(probe, "/safety/reset"))
        assert reply.success and reply.message == "released"
        cell.run_for(1.0)
        assert not controller.last_command.stopped and not decode_stop_state(states[-1]).stopped
        assert np.linalg.norm(_tcp(cell) - hold_pose) > 5e-3  # the trial goes on: the arm sweeps again
        assert cell.nodes["task_supervisor"].core.state == "running"
        recorder.stop()
    recorded = [decode_stop_state(msg) for message, msg in BagReader(tmp_path / "bag").decoded(["/safety/stop_state"])]
    assert [(s.stopped, s.reason) for s in recorded] == [
        (False, "configured"), (True, "requested on /safety/stop"), (False, "reset on /safety/reset")]


def test_a_controller_overrun_keeps_the_torque_rate_limit_and_counts_the_missed_deadlines():
    stall_periods = 8
    holder: dict = {}
    with _cell(holder) as cell:
        probe, policy = holder["probe"], holder["policy"]
        controller = cell.nodes["hybrid_controller"]
        commands, diagnostics = [], []
        probe.create_subscription(Float64MultiArray, "/arm/effort_command",
                                  lambda msg: commands.append(np.array(msg.data)), 1000)
        topics.create_subscription(probe, "/diagnostics", lambda msg: diagnostics.extend(
            s for s in msg.status if s.name == "hybrid_controller"))  # 1 Hz: one report after the stall at least
        start_trial(cell, probe)
        policy.begin()
        cell.run_for(1.0)
        misses_before = controller.control_monitor.stats(cell.time_s).deadline_misses
        applied = []
        for _ in range(stall_periods):
            cell.executor.remove_node(controller)
            cell.tick()
            applied.append(cell.sim.core.cell.arm_applied_torque())
        cell.executor.add_node(controller)
        for _ in range(round(1.5 / PERIOD_S)):
            cell.tick()
            applied.append(cell.sim.core.cell.arm_applied_torque())
        steps = np.abs(np.diff(np.array(commands), axis=0)).max()
        arm_steps = np.abs(np.diff(np.array(applied), axis=0)).max()
        misses = controller.control_monitor.stats(cell.time_s).deadline_misses - misses_before
        last = {kv.key: kv.value for kv in diagnostics[-1].values}
        print(f"overrun {stall_periods} periods: {len(commands)} commands, largest step between commands "
              f"{steps:.3f} N·m, at the arm {arm_steps:.3f} N·m; missed deadlines {misses} (diagnostics "
              f"{last['control_deadline_misses']}), watchdog misses {last['watchdog_misses']}")
        assert steps <= controller.config.max_torque_step + 1e-9
        assert arm_steps <= controller.config.max_torque_step + 1e-9  # per period as the arm applied it, too
        assert misses == 1  # the one late step: its period was (stall_periods + 1) control periods
        assert int(last["control_deadline_misses"]) == misses_before + 1
