"""The Facet-0 arm: names and limits of the one robot MJCF, and its Pinocchio kinematics/dynamics."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from facet0_sim.gripper import FINGER_MAX_TRAVEL, GRIPPER_MAX_WIDTH  # noqa: F401 (defined in the light module, kept importable here)


def _read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


ARM_JOINT_NAMES = tuple(f"joint{i}" for i in range(1, 8))
FINGER_JOINT_NAMES = ("finger_joint1", "finger_joint2")
BASE_BODY = "base_link"
HAND_BODY = "hand"
FT_BODY = HAND_BODY  # the body that carries ft_site (the sensor's tool side)
TCP_SITE = "tcp"
FT_SITE = "ft_site"
WRIST_CAMERA = "wrist"
GRIPPER_ACTUATOR = "gripper"
FT_FORCE_SENSOR = "ft_force"
FT_TORQUE_SENSOR = "ft_torque"
ARM_TORQUE_LIMITS = _read_only(np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]))  # N·m, Panda
HOME_POSTURE = _read_only(np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]))  # rad, Panda "ready"
ARM_DOF = len(ARM_JOINT_NAMES)


def robot_mjcf_path() -> Path:
    """Path of the robot MJCF (robot only: no floor, table or lights)."""
    return Path(__file__).resolve().parent / "assets" / "facet0_arm.xml"


class ArmKinematics:
    """Pinocchio model of the 7 arm joints (fingers locked closed), evaluated once per control cycle.

    ``update(q, dq)`` runs forward kinematics, the joint Jacobians, the mass matrix (CRBA), the
    nonlinear effects and the gravity torques once; the accessors then only read. Arrays returned by
    the accessors are read-only and are replaced by the next ``update``; copy one to keep it.
    Frames: everything in the base frame (= MuJoCo world), Jacobians LOCAL_WORLD_ALIGNED (rows
    [v; w] of the frame origin, in base axes).

    Args:
        model: a Pinocchio model whose configuration is the 7 arm joints in ARM_JOINT_NAMES order.
    """

    def __init__(self, model: pin.Model) -> None:
        names = tuple(model.names[1:])
        if names != ARM_JOINT_NAMES:
            raise ValueError(f"ArmKinematics needs joints {ARM_JOINT_NAMES}, got {names}")
        self.model = model
        self.data = model.createData()
        self._tcp_id = self._frame_id(TCP_SITE)
        self.lower_limits = _read_only(model.lowerPositionLimit.copy())  # (7,) rad
        self.upper_limits = _read_only(model.upperPositionLimit.copy())  # (7,) rad
        self.effort_limits = _read_only(model.effortLimit.copy())  # (7,) N·m
        self._q = np.zeros(ARM_DOF)
        self._dq = np.zeros(ARM_DOF)
        self._evaluated = False
        self._lower = np.tril_indices(model.nv, -1)
        self.update(HOME_POSTURE)

    @classmethod
    def from_mjcf(cls, path: Path | None = None) -> ArmKinematics:
        """Build from the robot MJCF (default ``robot_mjcf_path()``), finger joints locked at 0 m."""
        full = pin.buildModelFromMJCF(str(path or robot_mjcf_path()))
        locked = [full.getJointId(name) for name in FINGER_JOINT_NAMES]
        missing = [n for n, jid in zip(FINGER_JOINT_NAMES, locked) if jid >= full.njoints]
        if missing:
            raise ValueError(f"MJCF {path} lacks finger joints {missing}")
        reduced = pin.buildReducedModel(full, locked, np.zeros(full.nq))
        return cls(reduced)

    def _frame_id(self, name: str) -> int:
        if not self.model.existFrame(name):
            raise KeyError(f"no frame {name!r} in the arm model")
        return self.model.getFrameId(name)

    def update(self, q: np.ndarray, dq: np.ndarray | None = None) -> None:
        """Evaluate the model at q: (7,) rad and dq: (7,) rad/s (zero when None); a no-op at the state of the
        last update (cores that share one model in one control period evaluate it once)."""
        if self._evaluated and np.array_equal(q, self._q) and (
                not self._dq.any() if dq is None else np.array_equal(dq, self._dq)):
            return
        self._evaluated = True
        self._q[:] = q
        if dq is None:
            self._dq[:] = 0.0
        else:
            self._dq[:] = dq
        model, data = self.model, self.data
        pin.computeAllTerms(model, data, self._q, self._dq)  # FK, joint Jacobians, M (upper), nle
        pin.updateFramePlacements(model, data)
        pin.computeGeneralizedGravity(model, data, self._q)
        mass = data.M.copy()  # computeAllTerms fills the upper triangle
        mass[self._lower] = mass.T[self._lower]
        self._mass = _read_only(mass)
        self._gravity = _read_only(data.g.copy())
        self._coriolis = _read_only(data.nle - data.g)
        jac = pin.getFrameJacobian(model, data, self._tcp_id, pin.LOCAL_WORLD_ALIGNED)
        self._tcp_jacobian = _read_only(jac)
        self._tcp_velocity = _read_only(jac @ self._dq)

    def joint_positions(self) -> np.ndarray:
        """(7,) rad of the last update."""
        return _read_only(self._q.copy())

    def tcp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """TCP position (3,) m and rotation (3, 3) in the base frame."""
        return self.frame_pose(TCP_SITE)

    def frame_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) m and rotation (3, 3) of a model frame (site or body name) in the base frame."""
        placement = self.data.oMf[self._frame_id(name)]
        return _read_only(placement.translation.copy()), _read_only(placement.rotation.copy())

    def frame_jacobian(self, name: str) -> np.ndarray:
        """(6, 7) LOCAL_WORLD_ALIGNED Jacobian of a model frame's origin, rows [v; w] in base axes."""
        return _read_only(pin.getFrameJacobian(self.model, self.data, self._frame_id(name),
                                               pin.LOCAL_WORLD_ALIGNED))

    def tcp_jacobian(self) -> np.ndarray:
        """(6, 7) LOCAL_WORLD_ALIGNED TCP Jacobian, rows [v; w] in base axes."""
        return self._tcp_jacobian

    def tcp_velocity(self) -> np.ndarray:
        """(6,) TCP twist [v m/s; w rad/s] in base axes."""
        return self._tcp_velocity

    def mass_matrix(self) -> np.ndarray:
        """(7, 7) joint-space inertia M(q), kg·m², including the joints' armature (rotor inertia)."""
        return self._mass

    def coriolis_torque(self) -> np.ndarray:
        """(7,) N·m, C(q, dq) dq."""
        return self._coriolis

    def gravity_torque(self) -> np.ndarray:
        """(7,) N·m, g(q) of arm, F/T sensor and hand (what the arm's own compensation cancels)."""
        return self._gravity

    def solve_ik(self, position: np.ndarray, rotation: np.ndarray, q_init: np.ndarray,
                 frame: str = TCP_SITE, tolerance: float = 1e-7, max_iterations: int = 200,
                 damping: float = 1e-3) -> tuple[np.ndarray, bool]:
        """Joint positions (7,) rad placing a frame at a pose in the base frame (damped least squares).

        The iterate is clamped to the joint limits; the cached terms are left at the solution.

        Args:
            position: (3,) m, target origin of the frame.
            rotation: (3, 3), target orientation of the frame.
            q_init: (7,) rad, start of the iteration (the solution is the one nearest to it).
            frame: model frame to place (default the TCP site).
            tolerance: stop when the pose error norm ‖[Δp m; Δθ rad]‖ is below this.
            max_iterations: iteration limit.
            damping: λ of the damped pseudo-inverse J^T (J J^T + λ² I)^-1.

        Returns:
            (q (7,) rad, converged).
        """
        frame_id = self._frame_id(frame)
        q = np.clip(np.asarray(q_init, dtype=float), self.lower_limits, self.upper_limits)
        model, data = self.model, self.data
        regulariser = damping**2 * np.eye(6)
        for _ in range(max_iterations):
            pin.forwardKinematics(model, data, q)
            placement = pin.updateFramePlacement(model, data, frame_id)
            error = np.r_[position - placement.translation, pin.log3(rotation @ placement.rotation.T)]
            if np.linalg.norm(error) < tolerance:
                self.update(q)
                return q, True
            pin.computeJointJacobians(model, data, q)
            jac = pin.getFrameJacobian(model, data, frame_id, pin.LOCAL_WORLD_ALIGNED)
            step = jac.T @ np.linalg.solve(jac @ jac.T + regulariser, error)
            q = np.clip(q + step, self.lower_limits, self.upper_limits)
        self.update(q)
        return q, False
