"""The plumbing both policy nodes share: a lifecycle node around a policy backend (its core: ``cores/policy.py``).

:class:`PolicyNode` is a lifecycle node around a :class:`~facet0_policy.interface.Policy` chosen by
name from the backend registry, built from a ``BackendConfig`` that carries the node's ``backend``,
``checkpoint`` and ``device`` parameters. Lifecycle so that a supervisor can deactivate a policy
between trials (deactivate resets the backend and forgets every input, so nothing stale is
followed on re-activate; a backend exception deactivates the node with the fault in
``/diagnostics``, and the safety operator then holds on the stale chunk). Subclasses:
``facet0_ros.nodes.coarse_policy_node`` and ``facet0_ros.nodes.refinement_expert_node``.
"""
from __future__ import annotations

from abc import abstractmethod
from typing import Any, Callable, Mapping

from facet0_policy.interface import (
    BackendEntry,
    BackendRegistry,
    Policy,
    default_backends,
)
from facet0_ros.cores.policy import PolicyDecision, PolicyParts, build_policy
from facet0_ros.observation import (
    ObservationAssembler,
    ObservationConfig,
    ObservationError,
    time_msg,
)
from facet0_ros.plumbing import topics
from facet0_ros.plumbing.diagnostics import now_seconds
from facet0_ros.plumbing.lifecycle import DriverNode
from facet0_ros.plumbing.messages import to_msg
from facet0_ros.policy_backend import TimedBackend
from msg_schemas.params import ParamSchema
from msg_schemas.wire import EXPERT_VIEW, SUBGOAL, encode_chunk

EE_POSE, GRIPPER_STATE, WRENCH = "/arm/ee_pose", "/gripper/state", "/ft/wrench"


class PolicyNode(DriverNode):
    """A lifecycle node around a policy backend: inputs -> observation -> core -> chunk.

    Subclasses give ``_make_core(config, backend)``, ``_decide(now_s)``, the chunk topic and any
    extra subscriptions (``_subscribe_extra``) and monitored inputs (``_extra_inputs``).

    Args:
        node_name: the ROS node name.
        schema: its parameter schema.
        config_type: its frozen config dataclass.
        output_topic: the chunk topic it publishes.
        context: the rclpy context (default: the global one).
        parameter_overrides: parameter values (checked against ``schema``).
        backends: where the ``backend`` parameter is looked up (default: the installed packages'
            registry, ``default_backends()``).

    Raises:
        KeyError: ``backend`` is not in ``backends`` (naming the closest name), at start-up: a
            failed lifecycle transition would only be logged.
    """

    def __init__(self, node_name: str, schema: ParamSchema, config_type: type, output_topic: str, *,
                 context: Any = None, parameter_overrides: Mapping[str, Any] | None = None,
                 backends: BackendRegistry | None = None) -> None:
        self._output_topic = output_topic
        self.backends = backends if backends is not None else default_backends()
        self.backend_entry: BackendEntry | None = None
        self.backend: TimedBackend | None = None
        self.assembler: ObservationAssembler | None = None
        self.core: Any = None
        self.last_decision: PolicyDecision | None = None
        self.published = 0
        self.holds = 0
        self.rejected_messages = 0
        self._input_subscriptions: list[Any] = []
        self._monitored: frozenset[str] = frozenset()
        self._parts: PolicyParts | None = None
        self._starting = False
        try:
            super().__init__(node_name, schema, config_type, "rate_hz",
                             context=context, parameter_overrides=parameter_overrides)
        except Exception:
            if self._starting:  # an unknown backend or a bad checkpoint, raised by start() once the node exists
                self.destroy_node()
            raise

    # -- hooks -------------------------------------------------------------------------------------
    @abstractmethod
    def _make_core(self, config: Any, backend: Policy) -> Any:
        """The node's core."""

    @abstractmethod
    def _decide(self, now_s: float) -> PolicyDecision:
        """One decision at node time ``now_s``."""

    @abstractmethod
    def _observation_config(self, config: Any) -> ObservationConfig:
        """How this node assembles observations."""

    def _subscribe_extra(self, config: Any) -> list[Any]:
        """Subscriptions beyond state, wrench, sub-goal and expert view."""
        return []

    def _extra_inputs(self, config: Any) -> Mapping[str, float]:
        """Monitored inputs beyond state and wrench: topic -> allowed age, s."""
        return {}

    # -- DriverNode hooks ----------------------------------------------------------------------------
    def start(self) -> bool:
        """Configure (if needed) and activate. The backend is built here, before the lifecycle transition
        (which would only log an error): an unknown ``backend`` raises KeyError, a checkpoint that
        cannot be used raises ValueError (CheckpointError) naming the field, loudly, at start-up."""
        self._starting = True
        self.backend_entry = self.backends.get(self.config.backend)
        config = self.config
        if self.monitor is None:
            self._parts = build_policy(config, self.backends, self._make_core, self._observation_config(config))
        self._starting = False
        return super().start()

    def _configure(self, config: Any) -> None:
        parts = self._parts or build_policy(config, self.backends, self._make_core, self._observation_config(config))
        self._parts = None  # a later configure (after a cleanup) builds afresh
        self.backend_entry, self.backend = parts.entry, parts.backend
        self.assembler, self.core = parts.assembler, parts.core
        privileged = parts.entry.privileged
        self._monitored = frozenset(self._monitored_inputs(config))
        self._publisher = topics.create_publisher(self, self._output_topic)
        assembler = self.assembler
        self._input_subscriptions = [
            self._input(EE_POSE, assembler.on_pose, config.state_max_age_s),
            self._input(GRIPPER_STATE, assembler.on_gripper, config.state_max_age_s),
            self._input(WRENCH, assembler.on_wrench, config.wrench_max_gap_s),
            self._input(SUBGOAL, assembler.on_subgoal),
            *self._subscribe_extra(config),
        ]
        if privileged:
            self._input_subscriptions.append(self._input(
                EXPERT_VIEW, lambda msg: assembler.on_expert_view(msg, now_seconds(self))))

    def _input(self, topic: str, convert: Callable[[Any], float | None], max_age_s: float | None = None) -> Any:
        """A subscription feeding ``convert``; a bad message is logged and dropped. With ``max_age_s``
        the input counts as received for the diagnostics only when its stamp is that fresh, so
        ``/diagnostics`` names a stale input exactly when the core would hold on it."""

        def callback(msg: Any) -> None:
            try:
                stamp = convert(msg)
            except (ObservationError, ValueError) as error:
                self.rejected_messages += 1
                self.get_logger().error(f"{topic}: {error}; dropped", throttle_duration_sec=1.0)
                return
            if topic in self._monitored:
                now = now_seconds(self)
                if stamp is None or max_age_s is None or now - stamp <= max_age_s:
                    self.monitor.input_received(topic, now)

        return topics.create_subscription(self, topic, callback)

    def _monitored_inputs(self, config: Any) -> Mapping[str, float]:
        inputs = {EE_POSE: config.state_max_age_s, GRIPPER_STATE: config.state_max_age_s,
                  WRENCH: config.wrench_max_gap_s, **self._extra_inputs(config)}
        if self.backends.get(config.backend).privileged:
            inputs[EXPERT_VIEW] = config.expert_view_max_age_s
        return inputs

    def _step(self, now_s: float) -> None:
        decision = self._decide(now_s)
        self.last_decision = decision
        if decision.holds:
            self.holds += 1
            self.get_logger().warning(f"holding: {decision.reason}", throttle_duration_sec=1.0)
        if decision.chunk is None:
            return
        self._publisher.publish(to_msg(encode_chunk(decision.chunk), stamp=time_msg(decision.stamp_s)))
        self.published += 1

    def _diagnostic_values(self) -> Mapping[str, Any]:
        if self.backend is None:
            return {}
        latency = self.backend.latency_us()
        decision = self.last_decision
        return {
            "backend": self.config.backend,
            "device": self.config.device,
            "chunks_published": self.published,
            "holds": self.holds,
            "mode": decision.mode if decision else "none",
            "hold_reason": decision.reason if decision else "",
            "inference_latency_ms_last": latency["last"] / 1e3,
            "inference_latency_ms_p50": latency["p50"] / 1e3,
            "inference_latency_ms_p99": latency["p99"] / 1e3,
            "rejected_messages": self.rejected_messages,
        }

    def _safe_stop(self) -> None:
        """Forget the trial: the backend's state and every input (nothing stale on re-activate)."""
        if self.backend is not None:
            self.backend.reset()
            self.assembler.clear()
            self.core.reset()
        self.last_decision = None

    def _cleanup(self) -> None:
        for subscription in self._input_subscriptions:
            self.destroy_subscription(subscription)
        self._input_subscriptions = []
        self.destroy_lifecycle_publisher(self._publisher)
        self.backend = self.assembler = self.core = None
