"""Per-step cost of the 200 Hz control path: hybrid controller, safety operator, setpoint interpolator."""
from __future__ import annotations

from typing import Callable

import numpy as np
import pinocchio as pin

from bench.timing import time_us
from facet0_ros.control.hybrid_controller import (
    ControlMode,
    HybridController,
    HybridControllerConfig,
)
from facet0_ros.control.interpolation import SetpointInterpolator
from facet0_ros.safety.safety_operator import SafetyConfig, SafetyOperator
from facet0_sim.robot import HOME_POSTURE, ArmKinematics

STEPS = 2000
WARMUP = 100


def _time_us(step: Callable[[int], object], steps: int = STEPS) -> np.ndarray:
    return time_us(step, steps, WARMUP)


def _controller_times(rng: np.random.Generator) -> np.ndarray:
    kinematics = ArmKinematics.from_mjcf()
    controller = HybridController(HybridControllerConfig(), kinematics)
    kinematics.update(HOME_POSTURE)
    position, rotation = kinematics.tcp_pose()
    target = np.concatenate([position + [0.01, 0.0, -0.01], pin.log3(rotation)])
    press = ControlMode(selection=np.array([0, 0, 1.0, 0, 0, 0]), force_setpoint=np.array([0, 0, -10.0, 0, 0, 0]))
    qs = HOME_POSTURE + rng.normal(0.0, 0.01, size=(STEPS + WARMUP, 7))
    dqs = rng.normal(0.0, 0.05, size=(STEPS + WARMUP, 7))
    wrenches = rng.normal(0.0, 1.0, size=(STEPS + WARMUP, 6))

    free = ControlMode()

    def step(i: int) -> object:
        mode = press if (i // 50) % 2 else free  # a mode switch (and a blend) every 50 steps
        return controller.step(qs[i], dqs[i], target, wrenches[i], i * 0.005, mode, i * 0.005)

    return _time_us(step)


def _safety_times(rng: np.random.Generator) -> np.ndarray:
    operator = SafetyOperator(SafetyConfig(keep_out_min=(0.4, -0.1, 0.0), keep_out_max=(0.6, 0.1, 0.15)))
    state = np.array([0.5, 0.0, 0.3, np.pi, 0.0, 0.0, 1.0])
    targets = state + np.hstack(
        [rng.normal(0.0, 0.02, size=(STEPS + WARMUP, 6)), rng.uniform(-0.2, 0.2, (STEPS + WARMUP, 1))]
    )
    return _time_us(lambda i: operator.step(targets[i], state))


def _interpolator_times(rng: np.random.Generator) -> np.ndarray:
    interpolator = SetpointInterpolator(SafetyConfig().smoothing)
    start = np.array([0.5, 0.0, 0.3, np.pi, 0.0, 0.0, 1.0])
    interpolator.reset(start)
    targets = start + np.hstack([rng.normal(0.0, 0.01, size=(STEPS + WARMUP, 6)), np.zeros((STEPS + WARMUP, 1))])

    def step(i: int) -> object:
        if i % 10 == 0:  # a new safe target every 10 control periods (20 Hz decisions, 200 Hz loop)
            interpolator.set_target(targets[i])
        return interpolator.step()

    return _time_us(step)


def run() -> list[tuple[str, float, str]]:
    rng = np.random.default_rng(0)
    controller = _controller_times(rng)
    safety = _safety_times(rng)
    interpolator = _interpolator_times(rng)
    together = np.median(controller) + np.median(safety)
    return [
        ("hybrid controller step p50 (FK, J, M, law)", float(np.median(controller)), "µs"),
        ("hybrid controller step p99", float(np.percentile(controller, 99)), "µs"),
        ("safety operator step p50 (box, gate, limits)", float(np.median(safety)), "µs"),
        ("safety operator step p99", float(np.percentile(safety, 99)), "µs"),
        ("controller + safety p50", float(together), "µs (target <= 500)"),
        ("setpoint interpolator step p50 (ruckig, 20 Hz retarget)", float(np.median(interpolator)), "µs"),
        ("setpoint interpolator step p99", float(np.percentile(interpolator, 99)), "µs"),
    ]
