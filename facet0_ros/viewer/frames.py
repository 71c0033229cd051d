"""The cell's transform tree and the shapes MuJoCo simulates, for viewers and bags (no rclpy).

Frames use the contract's ids (``msg_schemas/topics.yaml``, ``frames``). The arm's links, its fingers, the TCP and
the F/T sensor come from the joint states by Pinocchio forward kinematics of the robot MJCF (the arm driver's model,
fingers included); the cameras' optical frames and the shapes are read once from the cell's MuJoCo model; the
chassis, the slot, the sub-goal's task frame and the part come from the sim's ground truth (``/sim/task_frames``,
``/sim/expert_view``), which no deployable learned policy reads.

Static transforms (the TCP, the F/T sensor and the wrist camera on the hand, the scene cameras on the base) are
:attr:`CellGeometry.static`; the rest :meth:`FrameTree.links` and :func:`ground_truth_transforms` give per sample.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import mujoco
import numpy as np
import pinocchio as pin

from facet0_sim.cell import CAMERA_NAMES, CHASSIS_BODY, Cell, CellConfig
from facet0_sim.fixtures import make_fixture
from facet0_sim.robot import ARM_DOF, BASE_BODY, FINGER_JOINT_NAMES, FT_SITE, HAND_BODY, TCP_SITE, robot_mjcf_path
from msg_schemas.contract import load_contract

Pose = tuple[np.ndarray, np.ndarray]  # (p (3,) m, R (3, 3))
CHASSIS_FRAME = "chassis"  # = contract_frame("chassis"), as the contract spells them (tested)
SLOT_FRAME = "slot"
PART_FRAME = "part"
SUBGOAL_FRAME = "subgoal_frame"
_GEOM_KINDS = {int(mujoco.mjtGeom.mjGEOM_BOX): "box", int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
               int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder", int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
               int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid"}


def contract_frame(key: str) -> str:
    """The contract's frame id for ``key`` (``base``, ``tcp``, ``ft``, ``chassis``, ...)."""
    return load_contract().frames[key]


@dataclass(frozen=True, eq=False)
class FrameTransform:
    """The pose of ``child`` in ``parent``: ``translation`` (3,) m, ``rotation`` (3, 3)."""

    parent: str
    child: str
    translation: np.ndarray
    rotation: np.ndarray

    def quaternion(self) -> np.ndarray:
        """(4,) [x y z w] of ``rotation``."""
        return pin.Quaternion(np.asarray(self.rotation, dtype=float)).coeffs().copy()

    @staticmethod
    def from_quaternion(xyzw: tuple[float, float, float, float]) -> np.ndarray:
        """(3, 3) rotation of a unit quaternion [x y z w]."""
        x, y, z, w = xyzw
        return pin.Quaternion(w, x, y, z).normalized().toRotationMatrix()


@dataclass(frozen=True, eq=False)
class GeomShape:
    """One geom MuJoCo simulates, fixed in a frame of the tree.

    Args:
        name: the geom's MJCF name (``geom<i>`` when unnamed); frame: the tree frame it moves with.
        kind: box | sphere | cylinder | capsule | ellipsoid.
        size: (3,) m, MuJoCo's ``geom_size`` (half extents; radius, half length).
        pose: its pose in ``frame``; rgba: (4,) colour, 0..1.
    """

    name: str
    frame: str
    kind: str
    size: np.ndarray
    pose: Pose
    rgba: np.ndarray


def _inverse(pose: Pose) -> Pose:
    return -pose[1].T @ pose[0], pose[1].T


def compose(a: Pose, b: Pose) -> Pose:
    """The pose ``b`` given in ``a``'s frame, in ``a``'s parent: a ∘ b."""
    return a[0] + a[1] @ b[0], a[1] @ b[1]


def relative(parent: Pose, child: Pose) -> Pose:
    """``child`` (in the world) expressed in ``parent`` (in the world)."""
    return compose(_inverse(parent), child)


@dataclass(frozen=True)
class CellGeometry:
    """What a task's cell model fixes: the arm's link tree, the static transforms and the shapes.

    Args:
        link_parents: link body -> its parent body, base_link the root (arm, hand, fingers).
        static: transforms that never change (TCP, F/T sensor, cameras' optical frames).
        geoms: every visible geom, in the frame it moves with (a link, the chassis, the part, or the base).
    """

    link_parents: Mapping[str, str]
    static: tuple[FrameTransform, ...]
    geoms: tuple[GeomShape, ...]

    @classmethod
    def for_task(cls, task: str, config: CellConfig | None = None) -> CellGeometry:
        """Read the geometry from the task's cell model at its nominal reset (seed 0)."""
        cell = Cell(config or CellConfig(), make_fixture(task))
        try:
            cell.reset(0)
            return cls.from_cell(cell)
        finally:
            cell.close()

    @classmethod
    def from_cell(cls, cell: Cell) -> CellGeometry:
        """Read the geometry from a cell's model in its current state (chassis and part where they are)."""
        model, data = cell.model, cell.data
        mujoco.mj_forward(model, data)
        base = model.body(BASE_BODY).id
        links = _subtree(model, base)
        link_parents = {model.body(b).name: model.body(int(model.body_parentid[b])).name
                        for b in links if b != base}
        part = getattr(cell.fixture, "part_body", None)
        anchors = {model.body(b).name: model.body(b).name for b in links}
        anchors.update({model.body(b).name: CHASSIS_FRAME for b in _subtree(model, model.body(CHASSIS_BODY).id)})
        if part is not None:
            anchors.update({model.body(b).name: PART_FRAME for b in _subtree(model, model.body(part).id)})
        anchor_pose = {BASE_BODY: cell.body_pose(BASE_BODY), CHASSIS_FRAME: cell.body_pose(CHASSIS_BODY)}
        if part is not None:
            anchor_pose[PART_FRAME] = cell.body_pose(part)
        geoms = []
        for g in range(model.ngeom):
            kind = _GEOM_KINDS.get(int(model.geom_type[g]))
            if kind is None or model.geom_rgba[g][3] <= 0.0:
                continue
            body = model.body(int(model.geom_bodyid[g])).name
            frame = anchors.get(body, BASE_BODY)
            origin = anchor_pose.get(frame) or cell.body_pose(frame)
            world = (data.geom_xpos[g].copy(), data.geom_xmat[g].reshape(3, 3).copy())
            geoms.append(GeomShape(model.geom(g).name or f"geom{g}", frame, kind, model.geom_size[g].copy(),
                                   relative(origin, world), model.geom_rgba[g].copy()))
        return cls(link_parents, _static_transforms(cell), tuple(geoms))


def _subtree(model: mujoco.MjModel, root: int) -> list[int]:
    """Body ids of ``root`` and every body below it."""
    found = [root]
    for body in range(root + 1, model.nbody):
        if int(model.body_parentid[body]) in found:
            found.append(body)
    return found


def _static_transforms(cell: Cell) -> tuple[FrameTransform, ...]:
    """TCP and F/T sensor on the hand, the wrist camera's optical frame on the hand, the scene cameras' on the base."""
    hand = cell.body_pose(HAND_BODY)
    base_id, tcp_id, ft_id = contract_frame("base"), contract_frame("tcp"), contract_frame("ft")
    static = [FrameTransform(HAND_BODY, tcp_id, *relative(hand, cell.site_pose(TCP_SITE))),
              FrameTransform(HAND_BODY, ft_id, *relative(hand, cell.site_pose(FT_SITE)))]
    for camera in CAMERA_NAMES:
        optical = cell.camera_optical_pose(camera)
        body = cell.model.body(int(cell.model.cam_bodyid[cell.model.camera(camera).id])).name
        parent = HAND_BODY if body == HAND_BODY else base_id
        static.append(FrameTransform(parent, f"{camera}_optical",
                                     *(relative(hand, optical) if parent == HAND_BODY else optical)))
    return tuple(static)


class FrameTree:
    """The arm's link transforms from joint positions, by Pinocchio FK of the robot MJCF (fingers included).

    Args:
        geometry: the link tree (which body hangs from which).
    """

    def __init__(self, geometry: CellGeometry) -> None:
        self.model = pin.buildModelFromMJCF(str(robot_mjcf_path()))
        self.data = self.model.createData()
        self._links = tuple(geometry.link_parents.items())
        self._frame_ids = {name: self.model.getFrameId(name, pin.BODY)
                           for pair in self._links for name in pair}
        self._fingers = [self.model.joints[self.model.getJointId(n)].idx_q for n in FINGER_JOINT_NAMES]
        self._q = pin.neutral(self.model)

    def links(self, arm_positions: Sequence[float], gripper_width: float = 0.0) -> tuple[FrameTransform, ...]:
        """Each link in its parent at ``arm_positions`` (7,) rad and ``gripper_width`` m between the pads."""
        q = self._q
        q[:ARM_DOF] = np.asarray(arm_positions, dtype=float)[:ARM_DOF]
        q[self._fingers] = max(float(gripper_width), 0.0) / 2.0
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        poses = {name: self.data.oMf[fid] for name, fid in self._frame_ids.items()}
        transforms = []
        for child, parent in self._links:
            placement = poses[parent].actInv(poses[child])
            transforms.append(FrameTransform(parent, child, placement.translation.copy(), placement.rotation.copy()))
        return tuple(transforms)


def ground_truth_transforms(base: str, *, chassis: Pose | None = None, slot: Pose | None = None,
                            part: Pose | None = None, subgoal_frame: Pose | None = None) -> tuple[FrameTransform, ...]:
    """The sim's ground-truth frames in ``base``, those given (poses in the base frame)."""
    given = ((CHASSIS_FRAME, chassis), (SLOT_FRAME, slot), (PART_FRAME, part), (SUBGOAL_FRAME, subgoal_frame))
    return tuple(FrameTransform(base, name, np.asarray(pose[0], dtype=float), np.asarray(pose[1], dtype=float))
                 for name, pose in given if pose is not None)


def frame_in(transforms: Sequence[FrameTransform], root: str, frame: str) -> Pose:
    """The pose of ``frame`` in ``root``, composed along the tree ``transforms`` make (KeyError if not connected)."""
    parent_of = {t.child: t for t in transforms}
    chain: list[FrameTransform] = []
    while frame != root:
        transform = parent_of[frame]
        chain.append(transform)
        frame = transform.parent
    pose: Pose = (np.zeros(3), np.eye(3))
    for transform in reversed(chain):
        pose = compose(pose, (transform.translation, transform.rotation))
    return pose
