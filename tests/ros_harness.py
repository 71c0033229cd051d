"""ROS test harness (a pytest plugin, loaded by tests/conftest.py): each test owns its rclpy Context,
executor and nodes, on a per-process domain id, and its teardown cannot block for ever."""
from __future__ import annotations

import faulthandler
import gc
import os
import sys
import threading
import time
from typing import Any, Callable, Iterator

import pytest

from facet0_ros.plumbing import topics

# Fast DDS's default shared-memory transport leaves /dev/shm segments behind when a test process
# dies; UDP loopback keeps nothing on disk and is as fast for these tests.
TEST_ENV = {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
TEARDOWN_TIMEOUT_S = 20.0


class TeardownBlocked(RuntimeError):
    """Destroying a test's nodes or context did not return within TEARDOWN_TIMEOUT_S."""


def domain_id_for_process(pid: int | None = None) -> int:
    """A ROS_DOMAIN_ID in 1..101 derived from the test process id, so parallel test runs do not meet."""
    return 1 + (os.getpid() if pid is None else pid) % 101


class RosHarness:
    """One test's rclpy world: context, executor, nodes it tears down, and helpers to drive them.

    Args:
        context: an initialised rclpy Context.
        executor: an executor bound to ``context``.
    """

    def __init__(self, context: Any, executor: Any) -> None:
        self.context = context
        self.executor = executor
        self.nodes: list[Any] = []
        self._probe: Any = None
        self._publishers: dict[str, Any] = {}

    def add(self, node: Any) -> Any:
        """Put ``node`` on the executor; it is destroyed at teardown."""
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    @property
    def probe(self) -> Any:
        """A plain helper node that publishes test inputs and collects outputs."""
        if self._probe is None:
            import rclpy  # noqa: PLC0415 (conftest loads this for every test: ROS only for the tests that use a harness)

            self._probe = self.add(rclpy.create_node("test_probe", context=self.context))
        return self._probe

    def publisher(self, topic_name: str) -> Any:
        """The probe's publisher on a contract topic (created once)."""
        if topic_name not in self._publishers:
            self._publishers[topic_name] = topics.create_publisher(self.probe, topic_name, managed=False)
        return self._publishers[topic_name]

    def publish(self, topic_name: str, msg: Any) -> None:
        """Publish ``msg`` on a contract topic from the probe node."""
        self.publisher(topic_name).publish(msg)

    def collect(self, topic_name: str) -> list[Any]:
        """A list that fills with every message arriving on a contract topic."""
        received: list[Any] = []
        topics.create_subscription(self.probe, topic_name, received.append)
        return received

    def spin_until(self, predicate: Callable[[], bool], timeout_s: float = 5.0) -> bool:
        """Spin the executor until ``predicate()`` is true (True) or ``timeout_s`` wall time passes (False)."""
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.01)
        return True

    def spin_for(self, seconds: float) -> None:
        """Spin the executor for ``seconds`` of wall time."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.005)

    def wait_for_subscribers(self, topic_name: str, count: int = 1, timeout_s: float = 5.0) -> bool:
        """Spin until the probe's publisher on ``topic_name`` has matched ``count`` subscriptions."""
        publisher = self.publisher(topic_name)
        return self.spin_until(lambda: publisher.get_subscription_count() >= count, timeout_s)

    def close(self, timeout_s: float = TEARDOWN_TIMEOUT_S) -> None:
        """Shut the executor down, destroy the nodes (newest first) and the context, within ``timeout_s``.

        The destruction runs in a worker thread: a middleware deadlock in a destroy (Fast DDS has had
        several) then fails this test's teardown with every thread's stack, instead of hanging the suite.

        Raises:
            TeardownBlocked: the destruction had not returned after ``timeout_s``.
        """
        nodes, self.nodes = list(reversed(self.nodes)), []
        errors: list[BaseException] = []

        def destroy() -> None:
            try:
                self.executor.shutdown(timeout_sec=1.0)
                for node in nodes:
                    node.destroy_node()
                self.context.try_shutdown()
            except BaseException as error:  # reported in the test's thread below
                errors.append(error)

        worker = threading.Thread(target=destroy, name="ros-harness-teardown", daemon=True)
        worker.start()
        worker.join(timeout_s)
        if worker.is_alive():
            faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
            raise TeardownBlocked(f"destroying nodes {[n.get_name() for n in nodes]} blocked for over {timeout_s} s "
                                  f"(stacks of every thread above; the blocked thread is 'ros-harness-teardown')")
        if errors:
            raise errors[0]
        nodes.clear()
        # A node or executor caught in a reference cycle keeps its context, and with it a Fast DDS participant (its
        # threads, its discovery), alive until the collector runs: 8 of them had piled up by test_topics in a full
        # run, and participants of one process in one domain is where Fast DDS deadlocks.
        gc.collect()


def _make_harness(executor_type: str) -> RosHarness:
    import rclpy  # noqa: PLC0415 (conftest loads this for every test: ROS only for the tests that use a harness)
    from rclpy.context import Context  # noqa: PLC0415 (conftest loads this for every test: ROS only for the tests that use a harness)
    from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor  # noqa: PLC0415 (conftest loads this for every test: ROS only for the tests that use a harness)

    context = Context()
    rclpy.init(context=context, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
    if executor_type == "events":  # what the node processes spin (facet0_ros.plumbing.executors)
        from rclpy.experimental import EventsExecutor  # noqa: PLC0415 (conftest loads this for every test: ROS only for the tests that use a harness)

        return RosHarness(context, EventsExecutor(context=context))
    executor_cls = MultiThreadedExecutor if executor_type == "multi" else SingleThreadedExecutor
    return RosHarness(context, executor_cls(context=context))


@pytest.fixture(autouse=True)
def ros_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    """Domain id and transport for every ROS test, set before any context initialises."""
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id_for_process()))
    for key, value in TEST_ENV.items():
        monkeypatch.setenv(key, value)


@pytest.fixture
def ros() -> Iterator[RosHarness]:
    """A fresh context with a SingleThreadedExecutor; every node added is destroyed afterwards."""
    harness = _make_harness("single")
    try:
        yield harness
    finally:
        harness.close()


@pytest.fixture
def ros_multi() -> Iterator[RosHarness]:
    """As ``ros`` with a MultiThreadedExecutor, for tests that block in a callback (service calls)."""
    harness = _make_harness("multi")
    try:
        yield harness
    finally:
        harness.close()


@pytest.fixture
def ros_events() -> Iterator[RosHarness]:
    """As ``ros`` with rclpy's EventsExecutor, the executor of every node process."""
    harness = _make_harness("events")
    try:
        yield harness
    finally:
        harness.close()


@pytest.fixture
def cell() -> Iterator[Any]:
    """A real MuJoCo cell (no task fixture) reset with seed 0; closed afterwards."""
    from facet0_sim.cell import Cell, CellConfig  # noqa: PLC0415 (conftest loads this for every test: mujoco only for the cell fixture)

    sim = Cell(CellConfig())
    sim.reset(seed=0)
    try:
        yield sim
    finally:
        sim.close()


def step_cell(ros: RosHarness, sim: Any, sim_seconds: float, until: Callable[[], bool] | None = None) -> bool:
    """Step ``sim`` one control period at a time, spinning ``ros`` in between (paced near real time).

    Returns True as soon as ``until()`` holds (or after ``sim_seconds`` when there is no predicate).
    """
    period = sim.config.control_period
    for _ in range(max(1, int(round(sim_seconds / period)))):
        sim.step(sim.substeps)
        ros.spin_for(period)
        if until is not None and until():
            return True
    return until is None


@pytest.fixture
def run_cell() -> Callable[..., bool]:
    """``run_cell(ros, cell, sim_seconds, until=None) -> bool``: step the cell while spinning (step_cell)."""
    return step_cell
