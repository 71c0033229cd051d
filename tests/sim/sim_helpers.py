"""Sim test helpers: a peg-on-chassis task fixture, a joint-space PD and TCP inverse kinematics."""
from __future__ import annotations

import mujoco
import numpy as np

from facet0_sim.cell import FEEDER_POSITION, Cell
from facet0_sim.fixtures.contract import FixtureMJCF
from facet0_sim.robot import ArmKinematics
from facet0_sim.tasks.spec import SubGoal, TaskSpec

PEG_HALF_SIZE = (0.01, 0.01, 0.025)  # m
PEG_MASS = 0.05  # kg
HOLE_CLEARANCE = 0.0003  # m, per side
DOWN = np.diag([1.0, -1.0, -1.0])  # tool z pointing down, x along world x (the home orientation)


class PegFixture:
    """A square peg fed at the feeder and a square hole (four walls) on the chassis.

    Args:
        hover_force: N, an upward force on the peg applied through apply_passive_forces (a fixture law
            the cell must call every physics step); 0 for none.
    """

    spec = TaskSpec(
        name="peg",
        instruction="pick up the peg and insert it",
        subgoals=(SubGoal("pick", "pick up the peg"), SubGoal("place", "place the peg in the hole")),
        clearance_mm=HOLE_CLEARANCE * 1e3,
    )

    def __init__(self, hover_force: float = 0.0) -> None:
        self.hover_force = hover_force
        self.peg_dof = -1

    def mjcf(self) -> FixtureMJCF:
        hx, hy, hz = PEG_HALF_SIZE
        gap = hx + HOLE_CLEARANCE
        wall = 0.01
        walls = "".join(
            f'<geom name="hole_wall_{i}" type="box" size="{sx} {sy} 0.012" pos="{px} {py} 0.012" '
            f'rgba="0.85 0.85 0.2 1"/>'
            for i, (sx, sy, px, py) in enumerate([
                (wall, gap + 2 * wall, gap + wall, 0.0), (wall, gap + 2 * wall, -gap - wall, 0.0),
                (gap, wall, 0.0, gap + wall), (gap, wall, 0.0, -gap - wall)]))
        return FixtureMJCF(
            chassis=f'<site name="hole" pos="0.06 0 0" size="0.004"/>'
                    f'<body name="hole_block" pos="0.06 0 0">{walls}</body>',
            worldbody=f'<body name="peg" pos="{FEEDER_POSITION[0]} {FEEDER_POSITION[1]} {FEEDER_POSITION[2] + hz}">'
                      f'<freejoint name="peg_joint"/>'
                      f'<geom name="peg_geom" type="box" size="{hx} {hy} {hz}" mass="{PEG_MASS}" '
                      f'rgba="0.9 0.15 0.1 1"/></body>',
            graspable_bodies=("peg",),
        )

    def bind(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        joint = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "peg_joint")
        self.peg_qpos = model.jnt_qposadr[joint]
        self.peg_dof = model.jnt_dofadr[joint]

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        noise = rng.uniform(-0.005, 0.005, 2)
        data.qpos[self.peg_qpos:self.peg_qpos + 3] = (
            FEEDER_POSITION[0] + noise[0], FEEDER_POSITION[1] + noise[1], FEEDER_POSITION[2] + PEG_HALF_SIZE[2])
        data.qpos[self.peg_qpos + 3:self.peg_qpos + 7] = (1.0, 0.0, 0.0, 0.0)

    def apply_passive_forces(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        data.qfrc_applied[self.peg_dof + 2] += self.hover_force


def joint_pd_torque(cell: Cell, target: np.ndarray, stiffness: float = 400.0, damping: float = 40.0) -> np.ndarray:
    """(7,) N·m, joint-space PD toward target (7,) rad; gravity is the arm's own compensation."""
    gains = np.array([1.0, 1.0, 1.0, 1.0, 0.3, 0.3, 0.3])
    q, dq = cell.true_arm_joint_positions(), cell.arm_joint_velocities()
    return gains * (stiffness * (target - q) - damping * dq)


def run_pd(cell: Cell, target: np.ndarray, seconds: float) -> None:
    """Track target (7,) rad under joint PD for seconds of sim time, updating torque every control period."""
    for _ in range(round(seconds / cell.config.control_period)):
        cell.set_arm_torque(joint_pd_torque(cell, target))
        cell.step(cell.substeps)


def tcp_ik(kinematics: ArmKinematics, position: np.ndarray, q_init: np.ndarray) -> np.ndarray:
    """(7,) rad placing the TCP at position (3,) m, pointing down."""
    q, converged = kinematics.solve_ik(np.asarray(position, dtype=float), DOWN, q_init)
    assert converged, f"IK did not converge for {position}"
    return q
