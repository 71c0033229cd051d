"""Sim benchmarks: physics speed with the arm pressing on the chassis, three-view render time, kinematics.

facet0_sim's cell is imported inside the functions: mujoco picks its GL backend when first imported, and
run() makes headless EGL the default before that happens.
"""
from __future__ import annotations

import time

import numpy as np

from facet0_sim.headless import use_headless_gl

PRESS_DEPTH = 0.01  # m below the chassis surface: the joint PD presses the fingertips onto the plate
PD_STIFFNESS = np.array([400.0, 400.0, 400.0, 400.0, 120.0, 120.0, 120.0])  # N·m/rad
PD_DAMPING = np.array([40.0, 40.0, 40.0, 40.0, 12.0, 12.0, 12.0])  # N·m·s/rad


def _pressing_target(cell, kinematics) -> np.ndarray:
    """(7,) rad placing the TCP PRESS_DEPTH below the chassis top, tool pointing down."""
    from facet0_sim.robot import HOME_POSTURE  # noqa: PLC0415 (mujoco picks its GL backend at import: after run() makes EGL the default)

    chassis, _ = cell.body_pose("chassis")
    position = chassis + [0.0, 0.05, -PRESS_DEPTH]
    q, _ = kinematics.solve_ik(position, np.diag([1.0, -1.0, -1.0]), HOME_POSTURE)
    return q


def _physics_figures(sim_seconds: float = 3.0) -> list[tuple[str, float, str]]:
    from facet0_sim.cell import Cell, CellConfig  # noqa: PLC0415 (mujoco picks its GL backend at import: after run() makes EGL the default)
    from facet0_sim.robot import ArmKinematics  # noqa: PLC0415 (mujoco picks its GL backend at import: after run() makes EGL the default)

    cell, kinematics = Cell(CellConfig()), ArmKinematics.from_mjcf()
    target = _pressing_target(cell, kinematics)
    cell.set_gripper_opening(0.0)
    periods = round(sim_seconds / cell.config.control_period)
    contact_steps = 0
    start = time.perf_counter()
    for _ in range(periods):
        q, dq = cell.true_arm_joint_positions(), cell.arm_joint_velocities()
        cell.set_arm_torque(PD_STIFFNESS * (target - q) - PD_DAMPING * dq)
        cell.step(cell.substeps)
        contact_steps += cell.data.ncon > 0
    wall = time.perf_counter() - start
    press = -cell.wrist_wrench()[2] + cell.tool_mass() * 9.81  # N the plate pushes back (tool down)
    return [
        ("physics: sim s per wall s, arm pressing on the chassis (PD)", periods * cell.config.control_period / wall,
         "x realtime (target >= 10)"),
        ("physics: control periods with contact", 100.0 * contact_steps / periods, "%"),
        ("physics: steady press force on the chassis", press, "N"),
    ]


def _render_figures(repeats: int = 200) -> list[tuple[str, float, str]]:
    from facet0_sim.cell import Cell, CellConfig  # noqa: PLC0415 (mujoco picks its GL backend at import: after run() makes EGL the default)

    cell = Cell(CellConfig())
    try:
        cell.render_frames()  # warm-up: context and buffers
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            cell.render_frames()
            times.append(time.perf_counter() - start)
    finally:
        cell.close()
    times_ms = 1e3 * np.array(times)
    return [
        ("render: three-view 96x96 frame set, p50", float(np.percentile(times_ms, 50)), "ms (target <= 3)"),
        ("render: three-view 96x96 frame set, p95", float(np.percentile(times_ms, 95)), "ms"),
    ]


def _kinematics_figures(repeats: int = 2000) -> list[tuple[str, float, str]]:
    from facet0_sim.robot import HOME_POSTURE, ArmKinematics  # noqa: PLC0415 (mujoco picks its GL backend at import: after run() makes EGL the default)

    kinematics = ArmKinematics.from_mjcf()
    q, dq = HOME_POSTURE + 0.1, np.full(7, 0.2)
    start = time.perf_counter()
    for _ in range(repeats):
        kinematics.update(q, dq)
    return [("kinematics: ArmKinematics.update (FK, J, M, C, g)", 1e6 * (time.perf_counter() - start) / repeats,
             "µs (200 Hz budget 5000)")]


def run() -> list[tuple[str, float, str]]:
    """Figures: (name, value, unit/target)."""
    use_headless_gl()
    return _physics_figures() + _render_figures() + _kinematics_figures()
