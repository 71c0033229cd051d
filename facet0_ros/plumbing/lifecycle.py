"""Lifecycle plumbing shared by the driver nodes: schema, config, periodic loop, fault -> deactivate, diagnostics.

A driver subclasses :class:`DriverNode` and fills four hooks: ``_configure(config)`` (create its
core, publishers and subscriptions), ``_step(now_s)`` (one loop pass), ``_safe_stop()`` (put the
device in its safe state) and ``_cleanup()``. The base declares the schema at construction,
builds the frozen config on configure, runs the loop only while active (on a timer, or once per
sample a shared-memory device signals: ``sample_trigger``), turns an exception
of a device into ``deactivate`` with the fault in ``/diagnostics``, and provides :func:`run_node`,
the body of every driver's ``main()``.
"""
from __future__ import annotations

import os
import sys
import threading
import time
from abc import ABCMeta, abstractmethod
from typing import Any, Callable, Mapping, Sequence

import rclpy
from builtin_interfaces.msg import Time
from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.signals import SignalHandlerOptions

from facet0_ros.plumbing.diagnostics import DEVICE_FAULT_KEY, DiagnosticsPublisher, RateMonitor, now_seconds
from facet0_ros.plumbing.executors import make_executor, spin
from facet0_ros.plumbing.isolation import remote_services
from facet0_ros.plumbing.ros_params import LiveConfig, declare_parameters, overrides_to_parameters
from facet0_ros.plumbing.signals import stop_on_signals
from facet0_ros.plumbing.topics import WithoutQosEventHandlers
from facet0_sim.devices.backends import default_device_backends
from msg_schemas.params import ParameterError, ParamSchema, check_node_args

_ATTACH_RETRY_S = 0.25
_ATTACH_LOG_PERIOD_S = 2.0
_SAMPLE_WAIT_S = 0.1  # how often the sample thread looks at its stop flag


def stamp_msg(node: Any, stamp_source: str, device_stamp_s: float) -> Any:
    """The ``builtin_interfaces/Time`` for a sample: the node's clock now, or the device stamp (s)."""
    if stamp_source == "device":
        nanoseconds = int(round(device_stamp_s * 1e9))
        return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)
    return node.get_clock().now().to_msg()


class DriverNode(WithoutQosEventHandlers, LifecycleNode, metaclass=ABCMeta):
    """A lifecycle node around a device: unconfigured -> inactive -> active, deactivated on a device fault.

    Args:
        node_name: the ROS node name.
        schema: its parameter schema (must include ``autostart``).
        config_type: its frozen config dataclass (fields named as parameters).
        rate_param: the parameter holding the loop rate, Hz.
        context: the rclpy context (default: the global one).
        parameter_overrides: parameter values, validated against ``schema`` before the node exists.
    """

    def __init__(
        self,
        node_name: str,
        schema: ParamSchema,
        config_type: type,
        rate_param: str,
        *,
        context: Any = None,
        parameter_overrides: Mapping[str, Any] | None = None,
    ) -> None:
        overrides = dict(parameter_overrides or {})
        schema.validate(overrides, source="parameter_overrides")
        services = remote_services(context)
        super().__init__(node_name, context=context, parameter_overrides=overrides_to_parameters(overrides),
                         start_parameter_services=services, enable_communication_interface=services)
        declare_parameters(self, schema)
        self._rate_param = rate_param
        self.live = LiveConfig(self, schema, config_type, on_change=self._on_config_change)
        self.monitor: RateMonitor | None = None
        self._diagnostics: DiagnosticsPublisher | None = None
        self._timer: Any = None
        self._sample_thread: threading.Thread | None = None
        self._sample_stop = threading.Event()
        self._fault = ""
        self._active = False
        if self.get_parameter("autostart").value:
            self.start()

    # -- hooks -----------------------------------------------------------------------------------
    @abstractmethod
    def _configure(self, config: Any) -> None:
        """Create the core, publishers and subscriptions for ``config``."""

    @abstractmethod
    def _step(self, now_s: float) -> None:
        """One pass of the loop at node time ``now_s``."""

    def _safe_stop(self) -> None:
        """Put the device in its safe state and forget any command (on deactivate and shutdown)."""

    def _cleanup(self) -> None:
        """Destroy what ``_configure`` created."""

    def _sample_device(self) -> Any:
        """The device whose new samples pace the loop (has ``wait_for_sample``), or None for the timer."""
        return None

    def _monitored_inputs(self, config: Any) -> Mapping[str, float]:
        """Input name -> allowed age, s, for the diagnostics."""
        return {}

    def _diagnostic_values(self) -> Mapping[str, Any]:
        """Node-specific counters for the diagnostics."""
        return {}

    def _diagnostic_fault(self) -> str:
        """What makes ``/diagnostics`` ERROR now ("" for none): the last device fault; a node adds its own."""
        return self._fault

    def _status_values(self) -> dict[str, Any]:
        # A latched fault left the node inactive until someone reactivates it: a run cannot go on without it.
        return {**self._diagnostic_values(), **({DEVICE_FAULT_KEY: self._fault} if self._fault else {})}

    def _on_config_change(self, config: Any) -> None:
        """A live parameter change was applied (the base already holds the new config)."""

    # -- state -----------------------------------------------------------------------------------
    @property
    def config(self) -> Any:
        return self.live.config

    @property
    def active(self) -> bool:
        return self._active

    @property
    def fault(self) -> str:
        """The last device fault ("" if none since the last activation)."""
        return self._fault

    def start(self) -> bool:
        """Configure (if needed) and activate; True if the node is active afterwards."""
        if self.monitor is None and self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            return False
        return self.trigger_activate() == TransitionCallbackReturn.SUCCESS

    def safe_stop(self) -> None:
        """Stop the loop and put the device in its safe state (used on process shutdown)."""
        self._active = False
        if self._timer is not None:
            self._timer.cancel()
        self._stop_sample_thread()
        try:
            self._safe_stop()
        except Exception as error:  # the device may be what failed; nothing more can be done here
            self.get_logger().error(f"could not put the device in its safe state: {error}")

    def report_fault(self, reason: str) -> None:
        """Record a device fault, log it and deactivate (the device is left in its safe state)."""
        self._fault = reason
        self.get_logger().error(f"device fault, deactivating: {reason}")
        if self._active:
            self.trigger_deactivate()

    # -- lifecycle transitions -------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        config = self.config
        self.monitor = RateMonitor(getattr(config, self._rate_param), self._monitored_inputs(config))
        self._diagnostics = DiagnosticsPublisher(self, self.monitor, self._diagnostic_fault, self._status_values)
        self._configure(config)
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._fault = ""
        self._active = True
        device = self._sample_device()
        if getattr(self.config, "sample_trigger", "timer") == "device" and hasattr(device, "wait_for_sample"):
            self._start_sample_thread(device)
        elif self._timer is None:
            self._timer = self.create_timer(1.0 / getattr(self.config, self._rate_param), self._on_timer)
        else:
            self._timer.reset()
        return super().on_activate(state)

    def _start_sample_thread(self, device: Any) -> None:
        """Run the loop once per signalled sample: a thread blocks on the device and hands each pass to the
        executor (``create_task`` is thread-safe; the EventsExecutor has no guard conditions), so the
        pass runs in the executor's thread like every other callback of the node."""
        self._sample_stop.clear()
        self._sample_thread = threading.Thread(target=self._wait_for_samples, args=(device,),
                                               name=f"{self.get_name()}-samples", daemon=True)
        self._sample_thread.start()

    def _wait_for_samples(self, device: Any) -> None:
        while not self._sample_stop.is_set():
            try:
                signalled = device.wait_for_sample(_SAMPLE_WAIT_S)
            except OSError as error:  # the device was closed or its signal is taken: the loop ends
                if not self._sample_stop.is_set():
                    self._fault = f"cannot wait for device samples: {error}"
                    self.get_logger().error(self._fault)
                return
            executor = self.executor
            if signalled and executor is not None and not self._sample_stop.is_set():
                try:
                    executor.create_task(self._on_timer)
                except (AttributeError, RuntimeError):  # the executor was shut down before this node
                    return

    def _stop_sample_thread(self) -> None:
        self._sample_stop.set()
        thread, self._sample_thread = self._sample_thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=2 * _SAMPLE_WAIT_S + 1.0)

    def destroy_node(self) -> None:
        self._stop_sample_thread()  # destroyed without a shutdown transition (tests, composition)
        super().destroy_node()

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.safe_stop()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.safe_stop()
        self._teardown()
        return super().on_shutdown(state)

    def _teardown(self) -> None:
        if self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = None
        self._stop_sample_thread()
        if self._diagnostics is not None:
            self._diagnostics.destroy()
            self._diagnostics = None
        self._cleanup()
        self.monitor = None

    def _on_timer(self) -> None:
        if not self._active:
            return
        now_s = now_seconds(self)
        self.monitor.tick(now_s)
        try:
            self._step(now_s)
        except Exception as error:  # a device error of any kind: fail safe, report, stay alive
            self.report_fault(f"{type(error).__name__}: {error}")


def apply_realtime_priority(priority: int, node_name: str) -> bool:
    """SCHED_FIFO at ``priority`` for this process's threads from now on; False (with a warning) if refused.

    Called before ``rclpy.init`` so the middleware's receive threads inherit the policy. Refusal
    (no CAP_SYS_NICE, a container without realtime budget) is not an error: the node runs under
    the normal scheduler, which only costs jitter.
    """
    if priority <= 0:
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as error:  # PermissionError without CAP_SYS_NICE
        print(f"[WARN] [{node_name}]: realtime_priority {priority} refused ({error}); normal scheduling",
              file=sys.stderr, flush=True)
        return False
    return True


def attach_with_retry(attach_devices: Callable[[str], Any], segment: str, timeout_s: float, node_name: str,
                      clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep,
                      stopped: Callable[[], bool] = lambda: False) -> Any:
    """``attach_devices(segment)``, retried while the segment is missing or not ready, up to ``timeout_s``;
    None once ``stopped()`` (a stop requested while the node waits for its devices).

    Logs a line every few seconds while it waits, so a slow start is visible, and raises the last
    attach error (naming the segment) when ``timeout_s`` runs out.
    """
    start = clock()
    next_log = start + _ATTACH_LOG_PERIOD_S
    while not stopped():
        try:
            return attach_devices(segment)
        except (FileNotFoundError, ValueError) as error:  # no segment yet, or one still being filled in
            waited = clock() - start
            if waited >= timeout_s:
                raise FileNotFoundError(f"{node_name}: no device segment {segment!r} after {timeout_s:g} s "
                                        f"(device_attach_timeout_s): {error}") from error
            if clock() >= next_log:
                print(f"[INFO] [{node_name}]: waiting for device segment {segment!r} ({waited:.0f} s of "
                      f"{timeout_s:g} s): {error}", file=sys.stderr, flush=True)
                next_log += _ATTACH_LOG_PERIOD_S
            sleep(_ATTACH_RETRY_S)
    return None


def run_node(
    schema: ParamSchema,
    build: Callable[..., Any],
    args: Sequence[str] | None = None,
    needs_devices: bool = False,
) -> int:
    """The body of every node's ``main()``: check params, attach devices, spin until Ctrl-C or SIGTERM.

    Args:
        schema: the node's parameter schema (checked against ``--params-file`` and ``-p`` first).
        build: devices -> the node, or () -> the node for a node without devices (parameters come
            from the command line through rclpy).
        args: the command line (default ``sys.argv``).
        needs_devices: attach the devices through the backend the ``device_backend`` parameter
            names (``facet0_sim.devices.backends``), at the ``device_segment`` address.

    Returns:
        the process exit code: 0 on a clean shutdown, 2 on bad parameters.
    """
    args = list(sys.argv if args is None else args)
    try:
        values = check_node_args(args, schema)
    except ParameterError as error:
        print(f"{schema.node_name}: {error}", file=sys.stderr)
        return 2
    try:
        attach = default_device_backends().get(values["device_backend"]) if needs_devices else None
    except (KeyError, TypeError) as error:
        print(f"{schema.node_name}: parameter 'device_backend': {error.args[0]}", file=sys.stderr)
        return 2
    apply_realtime_priority(values.get("realtime_priority", 0), schema.node_name)
    stop = stop_on_signals()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    devices = None if attach is None else attach_with_retry(
        attach, values["device_segment"], values["device_attach_timeout_s"], schema.node_name, stopped=stop.is_set)
    if stop.is_set():  # asked to stop while starting (a launcher that died): nothing to shut down but rclpy
        if devices is not None:
            devices.close()
        rclpy.try_shutdown()
        return 0
    try:
        node = build() if devices is None else build(devices)
    except BaseException:
        if devices is not None:
            devices.close()
        rclpy.try_shutdown()
        raise
    executor = make_executor()
    executor.add_node(node)
    try:
        spin(executor, stop=stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if hasattr(node, "safe_stop"):
            node.safe_stop()
        executor.shutdown()
        node.destroy_node()
        if devices is not None:
            devices.close()
        rclpy.try_shutdown()
    return 0
