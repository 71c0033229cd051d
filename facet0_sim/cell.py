"""The MuJoCo cell: the robot MJCF, a table, a feeder area, the mocap chassis and a task fixture in one model.

World frame = robot base frame, z up; the table top is z = 0. The chassis (mocap body ``chassis``,
origin at its top surface centre) sits in front of the robot near x = 0.5 m; its pose is drawn per
trial from the seed. The feeder area is beside it near (0.45, -0.25). Physics runs at 1 kHz.

Contacts: every geom left at MuJoCo's default solver parameters gets the cell's contact model
(``CellConfig.contact_*``: time constant 2 ms, impedance 0.9995-0.9999), stiff enough for
sub-millimetre work: a 50 g box pressed at 70 N onto the chassis sinks 0.7 µm (measured by
tests/sim/test_cell.py, which bounds it at 10 µm; the task clearances are 100-300 µm). Penetration
scales as F / m of the lighter body in contact. Geoms a fixture gives explicit solref/solimp keep them.

Grasp stand-in: when the gripper is closing and both fingers touch the same body listed in
``FixtureMJCF.graspable_bodies``, the cell activates a weld equality (hand <- part) at the current
relative pose, so sub-millimetre work is not spoiled by finger slip that a simulated grasp would
show and a real, firm grasp would not; the weld is released as soon as the gripper is commanded to
open beyond the width it grasped at. While welded the gripper servo holds the grasp width (less
GRASP_SQUEEZE): squeezing further would only make the stiff finger contacts fight the weld. The gripper's servo
set point moves toward the commanded opening at ``CellConfig.gripper_speed`` (0.05 m/s per finger).

Stepping: each physics step runs ``fixture.apply_passive_forces`` (on a zeroed
``data.qfrc_applied``), the grasp logic, then ``mj_step``. After ``step()``, ``qpos``/``qvel``
describe ``time``, while the contacts, their constraint forces, the F/T reading and the body poses
(``xpos``, ``site_xpos``) are those the last step computed, one timestep (1 ms) earlier, and
consistent with each other. (Running ``mj_step1`` last instead would give fresh contacts whose
constraint forces had not been solved yet: ``mj_contactForce`` would read another row's force.)
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from facet0_sim.cameras import CameraRig
from facet0_sim.devices.interfaces import FrameSet, WrenchSample
from facet0_sim.fixtures.contract import FIXTURE_ON_ROBOT_SENSOR, FixtureMJCF, TaskFixture
from facet0_sim.robot import (
    ARM_DOF,
    ARM_JOINT_NAMES,
    ARM_TORQUE_LIMITS,
    BASE_BODY,
    FINGER_JOINT_NAMES,
    FINGER_MAX_TRAVEL,
    FT_BODY,
    FT_FORCE_SENSOR,
    FT_SITE,
    FT_TORQUE_SENSOR,
    GRIPPER_ACTUATOR,
    GRIPPER_MAX_WIDTH,
    HAND_BODY,
    HOME_POSTURE,
    TCP_SITE,
    WRIST_CAMERA,
    robot_mjcf_path,
)
from facet0_sim.sensors import EncoderConfig, FTSensorConfig, FTSensorModel, JointEncoderModel

CAMERA_NAMES = ("scene_left", "scene_right", WRIST_CAMERA)
CHASSIS_BODY = "chassis"
CHASSIS_PLATE_HALF_SIZE = (0.12, 0.15, 0.006)  # m; the plate's top surface is the chassis origin
FEEDER_POSITION = (0.45, -0.25, 0.008)  # m, centre of the feeder tray's top surface
FEEDER_TRAY_HALF_SIZE = (0.06, 0.045, 0.004)  # m
ROBOT_ASSET = "facet0_arm.xml"
FIXTURE_SECTIONS = ("default", "asset", "equality", "contact", "sensor", "tendon")
GRASP_WELD_PREFIX = "grasp_"
_SCENE_CAMERAS = {  # name: (position m, look-at point m, vertical fov deg)
    "scene_left": ((0.86, 0.2, 0.46), (0.48, -0.1, 0.0), 45.0),
    "scene_right": ((0.8, -0.55, 0.42), (0.48, -0.1, 0.0), 45.0),
}
_MUJOCO_DEFAULT_SOLREF = (0.02, 1.0)
_MUJOCO_DEFAULT_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)
MIN_GRASP_WIDTH = 0.002  # m between the pads: narrower, the fingers can only push on a part, not hold it
GRASP_SQUEEZE = 2e-4  # m per finger the servo set point stays inside the grasp width while welded
_CLOSING_EPS = 1e-4  # m: the gripper counts as closing when commanded this far inside the fingers


def _check(name: str, value: float, low: float, high: float, unit: str) -> None:
    if not (math.isfinite(value) and low <= value <= high):
        raise ValueError(f"CellConfig.{name} = {value} {unit} out of range [{low}, {high}] {unit}")


@dataclass(frozen=True)
class CellConfig:
    """Physics timing, cameras, sensor models, chassis randomisation and the contact model.

    Args:
        timestep: physics step, s (1 kHz: 0.001).
        control_period: period of one control cycle, s; must be a whole number of timesteps.
        camera_width, camera_height: rendered image size, px.
        ft_sensor: the wrist F/T sensor model.
        encoder: the joint encoder model.
        chassis_position: (3,) m, nominal chassis origin (top surface centre) in the world.
        chassis_xy_range: m, the chassis origin is drawn uniformly within ± this in x and y.
        chassis_yaw_range: rad, the chassis yaw is drawn uniformly within ± this.
        contact_timeconst: s, MuJoCo solref time constant of contacts (at least 2 timesteps).
        contact_dampratio: MuJoCo solref damping ratio of contacts.
        contact_impedance: (d0, dwidth, width m), MuJoCo solimp of contacts; the steady penetration
            under force F on a body of mass m is about (1 - d0) / d0 · F / (m k),
            k = 1 / (dwidth · timeconst · dampratio)².
        grasp_release_margin: m, the weld releases when the commanded finger position exceeds the
            one it grasped at by this much.
        gripper_speed: m/s per finger; the gripper servo's set point moves toward the commanded
            opening at this rate (Franka hand: 0.05 m/s).
    """

    timestep: float = 0.001
    control_period: float = 0.005
    camera_width: int = 96
    camera_height: int = 96
    ft_sensor: FTSensorConfig = field(default_factory=FTSensorConfig)
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    chassis_position: tuple[float, float, float] = (0.5, 0.0, 2 * CHASSIS_PLATE_HALF_SIZE[2])
    chassis_xy_range: float = 0.004
    chassis_yaw_range: float = 0.05
    contact_timeconst: float = 0.002
    contact_dampratio: float = 1.0
    contact_impedance: tuple[float, float, float] = (0.9995, 0.9999, 0.001)
    grasp_release_margin: float = 0.0005
    gripper_speed: float = 0.05

    def __post_init__(self) -> None:
        _check("timestep", self.timestep, 1e-4, 0.01, "s")
        _check("control_period", self.control_period, self.timestep, 0.1, "s")
        steps = self.control_period / self.timestep
        if abs(steps - round(steps)) > 1e-6:
            raise ValueError(f"CellConfig.control_period = {self.control_period} s is not a whole number "
                             f"of timesteps ({self.timestep} s): {steps:.4f} steps")
        _check("camera_width", self.camera_width, 16, 1024, "px")
        _check("camera_height", self.camera_height, 16, 1024, "px")
        if len(self.chassis_position) != 3:
            raise ValueError(f"CellConfig.chassis_position = {self.chassis_position} must be (x, y, z) m")
        _check("chassis_position[0]", self.chassis_position[0], 0.3, 0.7, "m")
        _check("chassis_position[1]", self.chassis_position[1], -0.3, 0.3, "m")
        _check("chassis_position[2]", self.chassis_position[2], 0.0, 0.2, "m")
        _check("chassis_xy_range", self.chassis_xy_range, 0.0, 0.05, "m")
        _check("chassis_yaw_range", self.chassis_yaw_range, 0.0, 0.5, "rad")
        _check("contact_timeconst", self.contact_timeconst, 2 * self.timestep, 0.1, "s")
        _check("contact_dampratio", self.contact_dampratio, 0.1, 10.0, "")
        d0, dwidth, width = self.contact_impedance
        _check("contact_impedance[0]", d0, 0.5, 0.99999, "")
        _check("contact_impedance[1]", dwidth, d0, 0.99999, "")
        _check("contact_impedance[2]", width, 1e-5, 0.01, "m")
        _check("grasp_release_margin", self.grasp_release_margin, 0.0, 0.01, "m")
        _check("gripper_speed", self.gripper_speed, 1e-3, 1.0, "m/s")

    @property
    def substeps(self) -> int:
        """Physics steps per control period."""
        return round(self.control_period / self.timestep)

    @property
    def contact_solref(self) -> tuple[float, float]:
        return (self.contact_timeconst, self.contact_dampratio)

    @property
    def contact_solimp(self) -> tuple[float, float, float, float, float]:
        return (*self.contact_impedance, 0.5, 2.0)


def _vec(values) -> str:
    return " ".join(f"{v:.9g}" for v in values)


def _camera_xml(name: str, position, target, fovy: float) -> str:
    """A fixed camera at position looking at target (MuJoCo cameras look along -z, y up)."""
    forward = np.subtract(target, position, dtype=float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return f'<camera name="{name}" pos="{_vec(position)}" xyaxes="{_vec(right)} {_vec(up)}" fovy="{fovy}"/>'


def compose_cell_mjcf(config: CellConfig, fixture: FixtureMJCF | None = None) -> str:
    """The cell's MJCF: the robot file (included as ROBOT_ASSET), scene, chassis and fixture fragments."""
    fixture = fixture or FixtureMJCF(chassis="")
    unknown = set(fixture.sections) - set(FIXTURE_SECTIONS)
    if unknown:
        raise ValueError(f"FixtureMJCF.sections {sorted(unknown)} not among {FIXTURE_SECTIONS}")
    sections = dict(fixture.sections)
    sections["sensor"] = sections.get("sensor", "") + (
        f'<contact name="{FIXTURE_ON_ROBOT_SENSOR}" subtree1="{CHASSIS_BODY}" subtree2="{BASE_BODY}" '
        'data="force" reduce="netforce"/>')
    sections = "\n".join(f"<{tag}>{inner}</{tag}>" for tag, inner in sections.items())
    welds = "\n".join(f'<weld name="{GRASP_WELD_PREFIX}{body}" body1="{HAND_BODY}" body2="{body}" '
                      f'active="false"/>' for body in fixture.graspable_bodies)
    cameras = "\n".join(_camera_xml(name, *spec) for name, spec in _SCENE_CAMERAS.items())
    plate = CHASSIS_PLATE_HALF_SIZE
    tray = FEEDER_TRAY_HALF_SIZE
    return f"""<mujoco model="facet0_cell">
  <include file="{ROBOT_ASSET}"/>
  <visual>
    <global offwidth="{max(640, config.camera_width)}" offheight="{max(480, config.camera_height)}"/>
    <quality shadowsize="0" offsamples="0" numslices="12" numstacks="6" numquads="1"/>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.35 0.35 0.35" specular="0.05 0.05 0.05"/>
  </visual>
  {sections}
  <worldbody>
    <light name="key" pos="0.9 -0.6 1.6" dir="-0.35 0.35 -1" directional="true" castshadow="false"
           diffuse="0.55 0.55 0.55" specular="0.2 0.2 0.2"/>
    <light name="fill" pos="-0.1 0.7 1.4" dir="0.4 -0.5 -1" directional="true" castshadow="false"
           diffuse="0.3 0.3 0.3" specular="0 0 0"/>
    <geom name="table" type="box" size="0.8 0.8 0.02" pos="0.4 0 -0.02" rgba="0.74 0.7 0.62 1"/>
    <geom name="feeder_tray" type="box" size="{_vec(tray)}"
          pos="{_vec((FEEDER_POSITION[0], FEEDER_POSITION[1], FEEDER_POSITION[2] - tray[2]))}"
          rgba="0.28 0.34 0.5 1"/>
    <site name="feeder" pos="{_vec(FEEDER_POSITION)}" size="0.005" group="4"/>
    {cameras}
    <body name="{CHASSIS_BODY}" mocap="true" pos="{_vec(config.chassis_position)}">
      <geom name="chassis_plate" type="box" size="{_vec(plate)}" pos="0 0 {-plate[2]:.9g}"
            rgba="0.08 0.3 0.16 1"/>
      {fixture.chassis}
    </body>
    {fixture.worldbody}
  </worldbody>
  <equality>{welds}</equality>
</mujoco>
"""


def _name_id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    index = mujoco.mj_name2id(model, kind, name)
    if index < 0:
        raise KeyError(f"no {kind.name.removeprefix('mjOBJ_').lower()} {name!r} in the cell model")
    return index


def _rotation(xmat: np.ndarray) -> np.ndarray:
    return xmat.reshape(3, 3).copy()


class Cell:
    """The simulated cell behind the device interfaces; see the module docstring for its conventions.

    Args:
        config: timing, sensor, camera and randomisation settings.
        fixture: the task fixture spliced onto the chassis, or None for robot + table + chassis only.
    """

    def __init__(self, config: CellConfig | None = None, fixture: TaskFixture | None = None) -> None:
        self.config = config or CellConfig()
        self.fixture = fixture
        self._fixture_mjcf = fixture.mjcf() if fixture is not None else FixtureMJCF(chassis="")
        self.model = mujoco.MjModel.from_xml_string(
            compose_cell_mjcf(self.config, self._fixture_mjcf),
            assets={ROBOT_ASSET: robot_mjcf_path().read_bytes()})
        self.model.opt.timestep = self.config.timestep
        self.substeps = self.config.substeps
        self._apply_contact_model()
        self.data = mujoco.MjData(self.model)
        self._bind_ids()
        self._ft_model = FTSensorModel(self.config.ft_sensor, np.random.default_rng(0))
        self._encoder = JointEncoderModel(self.config.encoder, np.random.default_rng(0))
        self._cameras: CameraRig | None = None
        self._arm_torque = np.zeros(ARM_DOF)
        self._grasped = -1  # body id, -1 when nothing is held
        self._gripper_target = FINGER_MAX_TRAVEL  # m per finger, the commanded opening
        self._gripper_slew = self.config.gripper_speed * self.config.timestep  # m per physics step
        self._grasp_finger_position = 0.0
        self._mean_sensordata = self.data.sensordata.copy()
        self.chassis_offset = np.zeros(3)  # (dx m, dy m, yaw rad) drawn at the last reset
        if fixture is not None:
            fixture.bind(self.model, self.data)
        self.reset(0)

    # -- construction -------------------------------------------------------------------------

    def _apply_contact_model(self) -> None:
        model, config = self.model, self.config
        untouched = (np.all(np.isclose(model.geom_solref, _MUJOCO_DEFAULT_SOLREF), axis=1)
                     & np.all(np.isclose(model.geom_solimp, _MUJOCO_DEFAULT_SOLIMP), axis=1))
        model.geom_solref[untouched] = config.contact_solref
        model.geom_solimp[untouched] = config.contact_solimp

    def _bind_ids(self) -> None:
        model = self.model
        joint = mujoco.mjtObj.mjOBJ_JOINT
        arm_joints = [_name_id(model, joint, name) for name in ARM_JOINT_NAMES]
        finger_joints = [_name_id(model, joint, name) for name in FINGER_JOINT_NAMES]
        self._arm_qpos = model.jnt_qposadr[arm_joints].copy()
        self._arm_dof = model.jnt_dofadr[arm_joints].copy()
        self._finger_qpos = model.jnt_qposadr[finger_joints].copy()
        self._arm_actuators = np.array([_name_id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{name}_motor")
                                        for name in ARM_JOINT_NAMES])
        self._gripper_actuator = _name_id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, GRIPPER_ACTUATOR)
        sensor = mujoco.mjtObj.mjOBJ_SENSOR
        self._ft_force_adr = model.sensor_adr[_name_id(model, sensor, FT_FORCE_SENSOR)]
        self._ft_torque_adr = model.sensor_adr[_name_id(model, sensor, FT_TORQUE_SENSOR)]
        site, body = mujoco.mjtObj.mjOBJ_SITE, mujoco.mjtObj.mjOBJ_BODY
        self._tcp_site = _name_id(model, site, TCP_SITE)
        self._ft_site = _name_id(model, site, FT_SITE)
        self._hand_body = _name_id(model, body, HAND_BODY)
        self._ft_body = _name_id(model, body, FT_BODY)
        self._chassis_mocap = model.body_mocapid[_name_id(model, body, CHASSIS_BODY)]
        self._left_finger = _name_id(model, body, "left_finger")
        self._right_finger = _name_id(model, body, "right_finger")
        graspable = self._fixture_mjcf.graspable_bodies
        self._graspable = np.array([_name_id(model, body, name) for name in graspable], dtype=int)
        self._grasp_welds = {
            body_id: _name_id(model, mujoco.mjtObj.mjOBJ_EQUALITY, GRASP_WELD_PREFIX + name)
            for body_id, name in zip(self._graspable.tolist(), graspable)}
        for weld in self._grasp_welds.values():
            model.eq_solref[weld] = self.config.contact_solref
            model.eq_solimp[weld] = self.config.contact_solimp
        self._ids: dict[tuple[int, str], int] = {}

    # -- trial and time -------------------------------------------------------------------------

    @property
    def time(self) -> float:
        """Simulated time since the last reset, s."""
        return float(self.data.time)

    def reset(self, seed: int) -> None:
        """Start a trial: home posture, gripper open, chassis pose and fixture drawn from seed."""
        chassis_rng, fixture_rng, ft_rng, encoder_rng = (
            np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4))
        model, data = self.model, self.data
        mujoco.mj_resetData(model, data)
        data.qpos[self._arm_qpos] = HOME_POSTURE
        data.qpos[self._finger_qpos] = FINGER_MAX_TRAVEL
        data.ctrl[self._gripper_actuator] = FINGER_MAX_TRAVEL
        self._gripper_target = FINGER_MAX_TRAVEL
        self._arm_torque[:] = 0.0
        self._grasped = -1
        self._place_chassis(chassis_rng)
        mujoco.mj_forward(model, data)
        if self.fixture is not None:
            self.fixture.reset(model, data, fixture_rng)
            mujoco.mj_forward(model, data)
        self._ft_model.reset(ft_rng)
        self._encoder.reset(encoder_rng)
        self._mean_sensordata = data.sensordata.copy()

    def _place_chassis(self, rng: np.random.Generator) -> None:
        xy = rng.uniform(-self.config.chassis_xy_range, self.config.chassis_xy_range, 2)
        yaw = rng.uniform(-self.config.chassis_yaw_range, self.config.chassis_yaw_range)
        self.chassis_offset = np.array([xy[0], xy[1], yaw])
        self.data.mocap_pos[self._chassis_mocap] = np.asarray(self.config.chassis_position) + np.r_[xy, 0.0]
        self.data.mocap_quat[self._chassis_mocap] = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))

    def step(self, n_steps: int = 1) -> None:
        """Advance n_steps physics steps (fixture forces and grasp logic before each)."""
        model, data = self.model, self.data
        sensor_sum = np.zeros_like(data.sensordata)
        for _ in range(n_steps):
            data.qfrc_applied[:] = 0.0
            if self.fixture is not None:
                self.fixture.apply_passive_forces(model, data)
            self._update_grasp()
            self._slew_gripper()
            mujoco.mj_step(model, data)
            sensor_sum += data.sensordata
        self._mean_sensordata = sensor_sum / max(n_steps, 1)

    def mean_sensordata(self) -> np.ndarray:
        """Every sensor's reading averaged over the physics steps of the last step() call."""
        return self._mean_sensordata.copy()

    # -- arm ----------------------------------------------------------------------------------

    def arm_joint_positions(self) -> np.ndarray:
        """(7,) rad, through the encoder model."""
        return self._encoder.positions(self.data.qpos[self._arm_qpos])

    def arm_joint_velocities(self) -> np.ndarray:
        """(7,) rad/s, through the encoder model."""
        return self._encoder.velocities(self.data.qvel[self._arm_dof])

    def true_arm_joint_positions(self) -> np.ndarray:
        """(7,) rad, ground truth (privileged)."""
        return self.data.qpos[self._arm_qpos].copy()

    def arm_applied_torque(self) -> np.ndarray:
        """(7,) N·m, the commanded torque after clipping (excluding the arm's gravity compensation)."""
        return self._arm_torque.copy()

    def set_arm_torque(self, torque: np.ndarray) -> None:
        """Command (7,) N·m on top of the gravity compensation, clipped to ARM_TORQUE_LIMITS; held."""
        torque = np.asarray(torque, dtype=float)
        if torque.shape != (ARM_DOF,) or not np.all(np.isfinite(torque)):
            raise ValueError(f"arm torque must be {ARM_DOF} finite values in N·m, got {torque}")
        np.clip(torque, -ARM_TORQUE_LIMITS, ARM_TORQUE_LIMITS, out=self._arm_torque)
        self.data.ctrl[self._arm_actuators] = self._arm_torque

    def set_arm_configuration(self, positions: np.ndarray, opening: float | None = None) -> None:
        """Place the arm at positions (7,) rad at rest (and the fingers at opening), without physics.

        Refused while a part is held: the weld would yank it across the jump.
        """
        if self.is_grasping():
            raise RuntimeError(f"set_arm_configuration while holding {self.grasped_body()!r}; open first")
        data = self.data
        data.qpos[self._arm_qpos] = positions
        data.qvel[self._arm_dof] = 0.0
        if opening is not None:
            self.set_gripper_opening(opening)
            data.ctrl[self._gripper_actuator] = self._gripper_target
            data.qpos[self._finger_qpos] = self._gripper_target
        mujoco.mj_forward(self.model, data)

    # -- gripper and grasp ----------------------------------------------------------------------

    def set_gripper_opening(self, opening: float) -> None:
        """Command the opening, a fraction [0 closed, 1 open] (clipped); held until the next command."""
        if not math.isfinite(opening):
            raise ValueError(f"gripper opening must be finite, got {opening}")
        self._gripper_target = min(max(opening, 0.0), 1.0) * FINGER_MAX_TRAVEL

    def _slew_gripper(self) -> None:
        target = self._gripper_target
        if self._grasped >= 0:  # squeezing a welded part further only fights the weld: hold the grasp width
            target = max(target, self._grasp_finger_position - GRASP_SQUEEZE)
        ctrl = self.data.ctrl[self._gripper_actuator]
        self.data.ctrl[self._gripper_actuator] = ctrl + min(max(target - ctrl, -self._gripper_slew), self._gripper_slew)

    def gripper_width(self) -> float:
        """m between the finger pads."""
        return float(self.data.qpos[self._finger_qpos].sum())

    def gripper_opening(self) -> float:
        """The width as a fraction [0, 1] of GRIPPER_MAX_WIDTH."""
        return min(max(self.gripper_width() / GRIPPER_MAX_WIDTH, 0.0), 1.0)

    def is_grasping(self) -> bool:
        return self._grasped >= 0

    def grasped_body(self) -> str | None:
        """Name of the welded part, or None."""
        return self.model.body(self._grasped).name if self._grasped >= 0 else None

    def _update_grasp(self) -> None:
        command = self._gripper_target
        if self._grasped >= 0:
            if command > self._grasp_finger_position + self.config.grasp_release_margin:
                self.data.eq_active[self._grasp_welds[self._grasped]] = 0
                self._grasped = -1
            return
        closing = command < self.data.qpos[self._finger_qpos[0]] - _CLOSING_EPS
        open_enough = self.gripper_width() > MIN_GRASP_WIDTH  # closed fingers pressing on a part do not grasp it
        if closing and open_enough and self._graspable.size and self.data.ncon:
            body = self._pinched_body()
            if body >= 0:
                self._attach(body)

    def _pinched_body(self) -> int:
        """Id of a graspable body both fingers touch, or -1."""
        bodies = self.model.geom_bodyid[self.data.contact.geom[: self.data.ncon]]  # (ncon, 2)
        touched = []
        for finger in (self._left_finger, self._right_finger):
            touched.append(np.concatenate([bodies[bodies[:, 0] == finger, 1], bodies[bodies[:, 1] == finger, 0]]))
        pinched = np.intersect1d(np.intersect1d(touched[0], touched[1]), self._graspable)
        return int(pinched[0]) if pinched.size else -1

    def _attach(self, body: int) -> None:
        """Activate the weld hand <- body at the current relative pose (anchor at the body origin)."""
        data, weld = self.data, self._grasp_welds[body]
        hand_rotation = data.xmat[self._hand_body].reshape(3, 3)
        relative_quat = np.zeros(4)
        hand_inverse = np.zeros(4)
        mujoco.mju_negQuat(hand_inverse, data.xquat[self._hand_body])
        mujoco.mju_mulQuat(relative_quat, hand_inverse, data.xquat[body])
        eq = self.model.eq_data[weld]
        eq[0:3] = 0.0
        eq[3:6] = hand_rotation.T @ (data.xpos[body] - data.xpos[self._hand_body])
        eq[6:10] = relative_quat
        eq[10] = 1.0  # torquescale
        data.eq_active[weld] = 1
        self._grasped = body
        self._grasp_finger_position = float(data.qpos[self._finger_qpos[0]])

    # -- poses (ground truth) -------------------------------------------------------------------

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """TCP position (3,) m and rotation (3, 3) in the base frame (ground truth)."""
        return self.data.site_xpos[self._tcp_site].copy(), _rotation(self.data.site_xmat[self._tcp_site])

    def body_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) m and rotation (3, 3) of a body's frame in the world (privileged)."""
        index = self._id(mujoco.mjtObj.mjOBJ_BODY, name)
        return self.data.xpos[index].copy(), _rotation(self.data.xmat[index])

    def site_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) m and rotation (3, 3) of a site in the world (privileged)."""
        index = self._id(mujoco.mjtObj.mjOBJ_SITE, name)
        return self.data.site_xpos[index].copy(), _rotation(self.data.site_xmat[index])

    def _id(self, kind: mujoco.mjtObj, name: str) -> int:
        key = (int(kind), name)
        if key not in self._ids:
            self._ids[key] = _name_id(self.model, kind, name)
        return self._ids[key]

    # -- wrist F/T ------------------------------------------------------------------------------

    def wrist_wrench(self) -> np.ndarray:
        """(6,) [f N; tau N·m], the true load on the F/T sensor in the ft_site frame, about ft_site.

        It is the wrench the tool side (sensor tool side, hand, fingers, a held part) applies to the
        sensor: its weight, its inertia and every contact on it. Tared and gravity-compensated, it
        is the wrench the environment applies to the tool (the /ft/wrench convention).
        """
        sensordata = self.data.sensordata
        force = sensordata[self._ft_force_adr:self._ft_force_adr + 3]
        torque = sensordata[self._ft_torque_adr:self._ft_torque_adr + 3]
        # MuJoCo reports the force the parent (the flange) applies to the tool side; negate it.
        return -np.concatenate([force, torque])

    def ft_sample(self) -> WrenchSample:
        """The wrist wrench through the sensor model (bias, noise, saturation), stamped now."""
        return self._ft_model.sample(self.wrist_wrench(), self.time)

    def tool_mass(self) -> float:
        """kg distal of the F/T sensor (sensor tool side, hand, fingers; no held part)."""
        return float(self.model.body_subtreemass[self._ft_body])

    def tool_com(self) -> np.ndarray:
        """(3,) m, centre of mass of the tool (as tool_mass) in the ft_site frame."""
        data = self.data
        rotation = data.site_xmat[self._ft_site].reshape(3, 3)
        return rotation.T @ (data.subtree_com[self._ft_body] - data.site_xpos[self._ft_site])

    # -- cameras --------------------------------------------------------------------------------

    def camera_names(self) -> tuple[str, ...]:
        return CAMERA_NAMES

    def render_frames(self) -> FrameSet:
        """The three RGB views (H, W, 3) uint8 of the current state, stamped now."""
        return self._camera_rig().render(self.data)

    def camera_intrinsics(self, name: str) -> np.ndarray:
        """(3, 3) K of a view at camera_width x camera_height."""
        if name not in CAMERA_NAMES:
            raise KeyError(f"unknown camera {name!r} (known: {CAMERA_NAMES})")
        return self._camera_rig().intrinsics(name)

    def camera_optical_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) m and rotation (3, 3) of a view's optical frame (z forward, x right, y down)."""
        index = self._id(mujoco.mjtObj.mjOBJ_CAMERA, name)
        rotation = self.data.cam_xmat[index].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
        return self.data.cam_xpos[index].copy(), rotation

    def _camera_rig(self) -> CameraRig:
        if self._cameras is None:
            self._cameras = CameraRig(self.model, CAMERA_NAMES, self.config.camera_width,
                                      self.config.camera_height)
        return self._cameras

    def close(self) -> None:
        """Release the rendering context, if one was made."""
        if self._cameras is not None:
            self._cameras.close()
            self._cameras = None
