"""coarse_policy: the coarse action–wrench chunk (H=50 x 13) at 5–10 Hz from images, instruction, state and wrench history.

Core (:class:`CoarsePolicyCore`, no rclpy): holds (no chunk) while a camera view is stale, the
kinematic state is stale or no sub-goal is known, else asks the backend for a chunk stamped at the
decision time. Node (:class:`CoarsePolicyNode`): subscribes the three camera views,
``/task/instruction``, ``/task/subgoal``, ``/arm/ee_pose``, ``/gripper/state``, ``/ft/wrench`` (and
``/sim/expert_view`` for a privileged backend), publishes ``/policy/coarse_chunk``.

Also the plumbing both policy nodes share: :class:`PolicyNode`, a lifecycle node around a
:class:`~facet0_policy.interface.Policy` chosen by name from the backend registry, built from a
``BackendConfig`` that carries the ``backend``'s ``checkpoint`` and ``device`` parameters. Lifecycle
so that a supervisor can deactivate a policy between trials (deactivate resets the backend and
forgets every input, so nothing stale is followed on re-activate; a backend exception deactivates
the node with the fault in ``/diagnostics``, and the safety operator then holds on the stale
chunk). ``main()`` runs it with ``facet0_ros.lifecycle.run_node`` (params checked, clean shutdown
on Ctrl-C / SIGTERM).
"""
from __future__ import annotations

import math
import sys
from abc import abstractmethod
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from facet0_policy.interface import (
    BackendEntry,
    BackendRegistry,
    MissingInput,
    Policy,
    PolicyObservation,
    check_chunk,
    default_backends,
)
from facet0_ros import topics
from facet0_ros.config.coarse_policy import CoarsePolicyConfig
from facet0_ros.config.policy import PolicyNodeConfig
from facet0_ros.contract import load_contract
from facet0_ros.diagnostics import now_seconds
from facet0_ros.lifecycle import DriverNode, run_node
from facet0_ros.messages import to_msg
from facet0_ros.nodes.camera_driver import image_topic
from facet0_ros.observation import (
    VIEWS,
    ObservationAssembler,
    ObservationConfig,
    ObservationError,
    time_msg,
)
from facet0_ros.params import ParamSchema, schema_of
from facet0_ros.policy_backend import TimedBackend
from facet0_ros.wire import encode_chunk

NODE_NAME = "coarse_policy"
COARSE_CHUNK = "/policy/coarse_chunk"
EE_POSE, GRIPPER_STATE, WRENCH = "/arm/ee_pose", "/gripper/state", "/ft/wrench"
SUBGOAL, INSTRUCTION, EXPERT_VIEW = "/task/subgoal", "/task/instruction", "/sim/expert_view"
IMAGE_TOPICS = tuple(image_topic(view) for view in VIEWS)

SCHEMA = schema_of(NODE_NAME, CoarsePolicyConfig)


def observation_config(config: PolicyNodeConfig, image_max_age_s: float = 1.0) -> ObservationConfig:
    """How a policy node assembles its observation from ``config``."""
    return ObservationConfig(wrench_history_length=config.wrench_history_length,
                             wrench_max_gap_s=config.wrench_max_gap_s, image_max_age_s=image_max_age_s,
                             state_max_age_s=config.state_max_age_s,
                             expert_view_max_age_s=config.expert_view_max_age_s,
                             data_rate_hz=1.0 / load_contract().chunk_layout.row_period_s)


@dataclass(frozen=True)
class PolicyDecision:
    """One decision of a policy node.

    Args:
        chunk: (H, 13) the chunk to publish, None when the node holds.
        stamp_s: s, the due time of row 0 (the header stamp).
        mode: "infer" (coarse), "refine" or "pass_through" (refinement), "hold".
        reason: why the node holds ("" otherwise).
    """

    chunk: np.ndarray | None
    stamp_s: float
    mode: str
    reason: str = ""


def hold(observation: PolicyObservation, reason: str) -> PolicyDecision:
    return PolicyDecision(None, observation.time_s, "hold", reason)


def infer_or_hold(backend: Policy, observation: PolicyObservation, horizon: int, mode: str
                  ) -> PolicyDecision:
    """The backend's chunk stamped at the decision time; a hold if the backend lacks an input."""
    try:
        chunk = backend.infer(observation)
    except MissingInput as missing:
        return hold(observation, str(missing))
    return PolicyDecision(check_chunk(chunk, horizon), observation.time_s, mode)


class CoarsePolicyCore:
    """The coarse policy's rules, without ROS.

    Args:
        config: the node settings.
        backend: the policy.
    """

    def __init__(self, config: CoarsePolicyConfig, backend: Policy) -> None:
        self.config = config
        self.backend = backend

    def step(self, observation: PolicyObservation) -> PolicyDecision:
        """Hold on a stale view, stale state or no sub-goal; else the backend's chunk."""
        stale = observation.stale_views()
        if stale:
            ages = ", ".join(f"{v} {observation.image_age_s[v]:.3g} s" if math.isfinite(observation.image_age_s[v])
                             else f"{v} no frame" for v in stale)
            return hold(observation, f"images stale ({ages} > {self.config.image_max_age_s} s)")
        if not observation.state_valid:
            return hold(observation, f"kinematic state stale (> {self.config.state_max_age_s} s) or missing")
        if observation.subgoal is None:
            return hold(observation, "no sub-goal yet")
        return infer_or_hold(self.backend, observation, self.config.horizon, "infer")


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
        try:
            super().__init__(node_name, schema, config_type, "rate_hz",
                             context=context, parameter_overrides=parameter_overrides)
        except KeyError:  # an unknown backend, raised by start() once the rclpy node exists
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
        """Configure (if needed) and activate; an unknown ``backend`` raises KeyError here, loudly."""
        self.backend_entry = self.backends.get(self.config.backend)
        return super().start()

    def _configure(self, config: Any) -> None:
        entry = self.backend_entry = self.backends.get(config.backend)
        self.backend = TimedBackend(self.backends.make(config.backend, config.backend_config()))
        privileged = entry.privileged
        self.assembler = ObservationAssembler(self._observation_config(config), privileged=privileged)
        self.core = self._make_core(config, self.backend)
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
        if decision.chunk is None:
            self.holds += 1
            self.get_logger().warning(f"holding: {decision.reason}", throttle_duration_sec=1.0)
            return
        self._publisher.publish(to_msg(encode_chunk(decision.chunk), stamp=time_msg(decision.stamp_s)))
        self.published += 1

    def _diagnostic_values(self) -> Mapping[str, Any]:
        if self.backend is None:
            return {}
        latency = self.backend.latency_us()
        decision = self.last_decision
        return {"backend": self.config.backend, "device": self.config.device, "chunks_published": self.published, "holds": self.holds,
                "mode": decision.mode if decision else "none", "hold_reason": decision.reason if decision else "",
                "inference_latency_ms_last": latency["last"] / 1e3, "inference_latency_ms_p50": latency["p50"] / 1e3,
                "inference_latency_ms_p99": latency["p99"] / 1e3, "rejected_messages": self.rejected_messages}

    def _safe_stop(self) -> None:
        """Forget the trial: the backend's state and every input (nothing stale on re-activate)."""
        if self.backend is not None:
            self.backend.reset()
            self.assembler.clear()
        self.last_decision = None

    def _cleanup(self) -> None:
        for subscription in self._input_subscriptions:
            self.destroy_subscription(subscription)
        self._input_subscriptions = []
        self.destroy_lifecycle_publisher(self._publisher)
        self.backend = self.assembler = self.core = None


class CoarsePolicyNode(PolicyNode):
    """The coarse policy as a lifecycle node.

    Args:
        context: the rclpy context (default: the global one).
        parameter_overrides: parameter values (checked against SCHEMA).
        backends: the backend registry (default: the installed packages').
    """

    def __init__(self, *, context: Any = None, parameter_overrides: Mapping[str, Any] | None = None,
                 backends: BackendRegistry | None = None) -> None:
        super().__init__(NODE_NAME, SCHEMA, CoarsePolicyConfig, COARSE_CHUNK,
                         context=context, parameter_overrides=parameter_overrides, backends=backends)

    def _make_core(self, config: CoarsePolicyConfig, backend: Policy) -> CoarsePolicyCore:
        return CoarsePolicyCore(config, backend)

    def _observation_config(self, config: CoarsePolicyConfig) -> ObservationConfig:
        return observation_config(config, image_max_age_s=config.image_max_age_s)

    def _subscribe_extra(self, config: CoarsePolicyConfig) -> list[Any]:
        images = [self._input(topic, lambda msg, view=view: self.assembler.on_image(view, msg),
                              config.image_max_age_s)
                  for view, topic in zip(VIEWS, IMAGE_TOPICS)]
        return [*images, self._input(INSTRUCTION, self.assembler.on_instruction)]

    def _extra_inputs(self, config: CoarsePolicyConfig) -> Mapping[str, float]:
        return {topic: config.image_max_age_s for topic in IMAGE_TOPICS}

    def _decide(self, now_s: float) -> PolicyDecision:
        return self.core.step(self.assembler.build(now_s))


def main(args: Sequence[str] | None = None) -> int:
    """``coarse_policy --ros-args --params-file params/coarse_policy.yaml``."""
    return run_node(SCHEMA, CoarsePolicyNode, args=args)


if __name__ == "__main__":
    sys.exit(main())
