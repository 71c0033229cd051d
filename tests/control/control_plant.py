"""A MuJoCo plant for the controller tests: the robot MJCF plus a low-friction rigid surface box.

Contacts use the cell's contact model (CellConfig.contact_*: 2 ms time constant, stiff impedance)
and the F/T reading goes through the cell's sensor model (bias, noise, saturation; the "load"
convention of Cell.wrist_wrench), so the force loop is tested against what it will meet in the cell.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import pinocchio as pin

from facet0_ros.control.hybrid_controller import (
    ControllerOutput,
    ControlMode,
    HybridController,
)
from facet0_ros.drivers.ft_processing import FTConfig, FTProcessor
from facet0_sim.cell import CellConfig
from facet0_sim.devices.interfaces import WrenchSample
from facet0_sim.robot import (
    ARM_DOF,
    FT_FORCE_SENSOR,
    FT_SITE,
    FT_TORQUE_SENSOR,
    HAND_BODY,
    HOME_POSTURE,
    TCP_SITE,
    robot_mjcf_path,
)
from facet0_sim.sensors import FTSensorModel

SURFACE_TOP = 0.30  # m, z of the surface box's top face
SURFACE_CENTRE = (0.42, 0.0)  # m, xy of the box
PHYSICS_PER_CONTROL = 5  # 1 kHz physics under a 200 Hz controller


def build_model() -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_file(str(robot_mjcf_path()))
    body = spec.worldbody.add_body(name="surface", pos=[*SURFACE_CENTRE, SURFACE_TOP - 0.02])
    body.add_geom(name="surface_geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.12, 0.12, 0.02],
                  friction=[0.1, 0.005, 0.0001], priority=1)  # priority: its friction wins in a contact
    model = spec.compile()
    cell = CellConfig()
    model.geom_solref[:] = cell.contact_solref
    model.geom_solimp[:] = cell.contact_solimp
    return model


@dataclass
class Trace:
    """Per control step: TCP position (N, 3) m, rotation vectors (N, 3), outputs, true contact normal force (N,)."""

    positions: np.ndarray
    rotvecs: np.ndarray
    outputs: list[ControllerOutput]
    contact_force: np.ndarray

    @property
    def torques(self) -> np.ndarray:
        return np.array([o.torque for o in self.outputs])


class Plant:
    """The arm on a 1 kHz MuJoCo model, stepped in 200 Hz control periods under a HybridController."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self._tcp = model.site(TCP_SITE).id
        self._ft = model.site(FT_SITE).id
        self._hand = model.body(HAND_BODY).id
        self._surface = model.geom("surface_geom").id
        self._force_adr = model.sensor(FT_FORCE_SENSOR).adr[0]
        self._torque_adr = model.sensor(FT_TORQUE_SENSOR).adr[0]
        self.reset()

    def reset(self, q: np.ndarray = HOME_POSTURE) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.sensor = FTSensorModel(CellConfig().ft_sensor, np.random.default_rng(0))
        self.data.qpos[:ARM_DOF] = q
        mujoco.mj_forward(self.model, self.data)
        self.ft = FTProcessor(self.ft_config())
        self.ft.request_tare()
        for _ in range(self.ft.config.tare_samples):
            self.data.time += self.model.opt.timestep
            self.ft.process(self.ft_sample(), self.sensor_rotation())
        self.data.time = 0.0

    def ft_config(self) -> FTConfig:
        """The hand's mass and COM (sensor frame) from the model, a 1 kHz Butterworth at 50 Hz."""
        mass = float(self.model.body_subtreemass[self._hand])
        com_world = self.data.subtree_com[self._hand]
        com = self.sensor_rotation().T @ (com_world - self.data.site_xpos[self._ft])
        return FTConfig(tool_mass=mass, tool_com=tuple(com), tare_samples=50, cutoff_hz=50.0, sample_rate_hz=1000.0)

    def sensor_rotation(self) -> np.ndarray:
        return self.data.site_xmat[self._ft].reshape(3, 3).copy()

    def ft_sample(self) -> WrenchSample:
        """The load on the sensor (MuJoCo gives the flange's force on the tool: negated) through the sensor model."""
        d = self.data.sensordata
        load = -np.concatenate([d[self._force_adr:self._force_adr + 3], d[self._torque_adr:self._torque_adr + 3]])
        return self.sensor.sample(load, self.data.time)

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return self.data.site_xpos[self._tcp].copy(), self.data.site_xmat[self._tcp].reshape(3, 3).copy()

    def tcp_target(self, offset: np.ndarray = np.zeros(3), tool_rotation: np.ndarray = np.zeros(3)) -> np.ndarray:
        """(6,) a target pose relative to the current TCP: offset in base, rotation in the tool frame."""
        position, rotation = self.tcp_pose()
        return np.concatenate([position + offset, pin.log3(rotation @ pin.exp3(tool_rotation))])

    def surface_normal_force(self) -> float:
        """N, the total normal force of the contacts between the surface box and the robot."""
        total = 0.0
        force = np.zeros(6)
        for i in range(self.data.ncon):
            contact = self.data.contact[i]
            if self._surface in (contact.geom1, contact.geom2):
                mujoco.mj_contactForce(self.model, self.data, i, force)
                total += force[0]
        return total

    def push_hand(self, force: np.ndarray) -> None:
        """Apply an external force (3,) N at the hand's centre of mass, held until changed."""
        self.data.xfrc_applied[self._hand, :3] = force

    def run(self, controller: HybridController, targets, mode: ControlMode, steps: int,
            wrench_override=None, target_twist=None) -> Trace:
        """Close the loop for ``steps`` control periods.

        Args:
            targets: a (6,) target or a callable step -> (6,) target.
            wrench_override: None, or a callable (wrench (6,), stamp) -> (wrench, stamp, valid) that
                replaces what the controller is fed.
            target_twist: None, or a (6,) velocity of the target (m/s, rad/s) fed as the interpolator would.
        """
        positions, rotvecs, outputs, contact = [], [], [], []
        processed = self.ft.process(self.ft_sample(), self.sensor_rotation())
        for k in range(steps):
            target = targets(k) if callable(targets) else targets
            wrench, stamp, valid = processed.wrench, processed.stamp, processed.usable
            if wrench_override is not None:
                wrench, stamp, valid = wrench_override(wrench, stamp)
            out = controller.step(self.data.qpos[:ARM_DOF].copy(), self.data.qvel[:ARM_DOF].copy(), target,
                                  wrench, stamp, mode, self.data.time, wrench_valid=valid, target_twist=target_twist)
            self.data.ctrl[:ARM_DOF] = out.torque
            for _ in range(PHYSICS_PER_CONTROL):
                mujoco.mj_step(self.model, self.data)
                processed = self.ft.process(self.ft_sample(), self.sensor_rotation())
            position, rotation = self.tcp_pose()
            positions.append(position)
            rotvecs.append(pin.log3(rotation))
            outputs.append(out)
            contact.append(self.surface_normal_force())
        return Trace(np.array(positions), np.array(rotvecs), outputs, np.array(contact))
