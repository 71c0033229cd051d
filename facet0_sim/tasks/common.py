"""Shared building blocks of the task fixtures: parameters, slot/latch/lever geometry, detent law, read-outs.

Every fixture is one ``AssemblyFixture``: a free part with a grip tab, a slot (box walls around a
cavity of part size + clearance, a 45-degree chamfered lead-in, a housing floor), optional plunger
latches under the part and an optional hinged socket lever. MuJoCo has no detent, so each latch or
lever is a joint whose law (``DetentLaw``) is written into ``data.qfrc_applied``: below the
threshold it resists like a stiff spring, above it the stage clicks and the mechanism is driven to
its latched position. Frames:

* chassis frame: origin at the chassis top surface centre, z up (the cell's mocap body ``chassis``).
* part frame: origin at the centre of the board's bottom (insertion) edge, x along the board
  length, y across its thickness (the gripper's closing axis), z up towards the tab.
* slot frame (the task frame, site ``<task>_slot``): origin at the centre of the slot entrance,
  x along the slot length, z along the insertion axis (pointing into the slot, i.e. down),
  y = z x x. A push along +z is a push into the slot.

Parts are symmetric under a half turn, so yaw errors are wrapped to [-pi/2, pi/2).
"""
from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import mujoco
import numpy as np
import yaml

from facet0_sim.tasks.fixture import FIXTURE_ON_ROBOT_SENSOR, FixtureMJCF
from facet0_sim.tasks.spec import SubGoal, TaskSpec

# TCP orientation relative to a z-up frame: x kept, z pointing down (approach direction).
FLIP = np.diag([1.0, -1.0, -1.0])
FEEDER_SITE = "feeder"  # the cell's site at the centre of the feeder tray's top surface
CONTACT_SOLIMP = "0.9995 0.9999 0.001 0.5 2"  # the cell's contact impedance (facet0_sim.cell.CellConfig)
GRASP_TAB_MARGIN = 0.009  # m, TCP above the tab bottom: the 16 mm pads end 1 mm above it
LATCH_ARMATURE = 0.05  # kg (slide) / scaled for hinges: keeps the explicit detent spring stable at 1 ms
PLUNGER_DAMPING = 300.0  # N·s/m: damps the drop of a part end when its plunger latch clicks
LEVER_DAMPING = 80.0  # N·s/m at the press point (about critical for the lever on its detent)
LATCH_HOLD_FORCE = 5.0  # N at the press point, retraction after a final click
LATCH_RETURN_STIFFNESS = 50.0  # N/m at the press point, light return spring between lever stages
RETENTION_STIFFNESS = 2.0e4  # N/m, latched part pulled back if it lifts above its seat
RETENTION_FORCE_MAX = 20.0  # N


def _check_range(owner: str, name: str, value: float, lo: float, hi: float) -> None:
    if not (np.isfinite(value) and lo <= value <= hi):
        raise ValueError(f"{owner}.{name} = {value!r} out of range [{lo}, {hi}]")


@dataclass(frozen=True)
class FixtureParams:
    """Physical parameters of a fixture, overridable per part (e.g. an unseen module from a file).

    Args:
        part_mass: kg, mass of the free part (board and tab together).
        part_friction: sliding friction coefficient of the part against the fixture.
        latch_stiffness: N/m at the press point, the detent's spring before it clicks.
        latch_thresholds: N at the press point, the force that clicks each latch / lever stage, in
            order (one per plunger latch, or per lever stage).
        feeder_noise_xy: m, half-range of the uniform feeder position noise on x and y.
        feeder_noise_yaw: rad, half-range of the uniform feeder yaw noise.
        contact_timeconst: s, solref time constant of part/fixture contacts (>= 2 physics steps).
    """

    part_mass: float
    part_friction: float = 0.4
    latch_stiffness: float = 2.5e4
    latch_thresholds: tuple[float, ...] = ()
    feeder_noise_xy: float = 0.003
    feeder_noise_yaw: float = math.radians(3.0)
    contact_timeconst: float = 0.002

    def __post_init__(self) -> None:
        owner = "FixtureParams"
        object.__setattr__(self, "latch_thresholds", tuple(float(t) for t in self.latch_thresholds))
        _check_range(owner, "part_mass", self.part_mass, 1e-3, 5.0)
        _check_range(owner, "part_friction", self.part_friction, 0.05, 2.0)
        _check_range(owner, "latch_stiffness", self.latch_stiffness, 1e3, 1e6)
        for i, threshold in enumerate(self.latch_thresholds):
            _check_range(owner, f"latch_thresholds[{i}]", threshold, 0.5, 400.0)
        _check_range(owner, "feeder_noise_xy", self.feeder_noise_xy, 0.0, 0.01)
        _check_range(owner, "feeder_noise_yaw", self.feeder_noise_yaw, 0.0, 0.2)
        _check_range(owner, "contact_timeconst", self.contact_timeconst, 0.002, 0.05)

    def with_overrides(self, overrides: Mapping[str, Any]) -> FixtureParams:
        """A copy with ``overrides`` applied; an unknown key raises naming the closest field."""
        names = [f.name for f in dataclasses.fields(self)]
        for key in overrides:
            if key not in names:
                close = difflib.get_close_matches(key, names, n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                raise KeyError(f"unknown FixtureParams field {key!r}{hint}")
        return dataclasses.replace(self, **dict(overrides))


def load_fixture_params(path: str | Path, base: FixtureParams) -> FixtureParams:
    """Read a YAML mapping of FixtureParams fields (e.g. an unseen module) on top of ``base``."""
    loaded = yaml.safe_load(Path(path).read_text()) or {}
    if not isinstance(loaded, Mapping):
        raise ValueError(f"{path}: expected a mapping of FixtureParams fields, got {type(loaded).__name__}")
    return base.with_overrides(loaded)


@dataclass(frozen=True)
class PartGeometry:
    """The free part: a board with a grip tab centred on its top edge.

    Args:
        board: (3,) m full size (length x, thickness y, height z).
        tab: (3,) m full size of the grip tab; its y is what the gripper closes on.
    """

    board: tuple[float, float, float]
    tab: tuple[float, float, float]

    def __post_init__(self) -> None:
        for i, v in enumerate(self.board):
            _check_range("PartGeometry", f"board[{i}]", v, 0.001, 0.3)
        for i, v in enumerate(self.tab):
            _check_range("PartGeometry", f"tab[{i}]", v, 0.002, 0.07)

    @property
    def height(self) -> float:
        return self.board[2]


@dataclass(frozen=True)
class SlotGeometry:
    """A slot, socket or bay on the chassis.

    Args:
        position: (2,) m, chassis-frame xy of the slot centre.
        yaw: rad, slot length axis relative to chassis x.
        clearance_y: m, cavity width minus part thickness (the task's tightest clearance).
        clearance_x: m, cavity length minus part length.
        depth: m, insertion depth of the part's bottom edge below the entrance when fully seated.
        chamfer: m, 45-degree lead-in on every wall (horizontal = vertical extent).
        floor_height: m, housing floor under the cavity, above the chassis top.
        wall_thickness: m.
    """

    position: tuple[float, float]
    yaw: float
    clearance_y: float
    clearance_x: float
    depth: float
    chamfer: float
    floor_height: float = 0.004
    wall_thickness: float = 0.004

    def __post_init__(self) -> None:
        owner = "SlotGeometry"
        _check_range(owner, "clearance_y", self.clearance_y, 1e-5, 0.005)
        _check_range(owner, "clearance_x", self.clearance_x, 1e-5, 0.005)
        _check_range(owner, "depth", self.depth, 0.001, 0.05)
        _check_range(owner, "chamfer", self.chamfer, 0.0, self.depth)
        _check_range(owner, "floor_height", self.floor_height, 0.001, 0.05)
        _check_range(owner, "wall_thickness", self.wall_thickness, 0.001, 0.02)


@dataclass(frozen=True)
class PlungerLatch:
    """A latch under the part's bottom edge: a spring plunger on a slide joint (the detent).

    Args:
        x: m, position along the slot length axis.
        length: m, plunger length along the slot.
        travel: m, how far it protrudes above the floor until it clicks and retracts.
    """

    x: float
    length: float
    travel: float

    def __post_init__(self) -> None:
        _check_range("PlungerLatch", "length", self.length, 0.002, 0.2)
        _check_range("PlungerLatch", "travel", self.travel, 0.0005, 0.01)


@dataclass(frozen=True)
class LeverGeometry:
    """A hinged socket lever: a rod along chassis y hinged about chassis x at one end.

    Args:
        hinge: (3,) m, chassis-frame hinge position.
        length: m, rod length.
        radius: m, rod radius.
        open_angle: rad, rod elevation above horizontal when open (q = 0).
        stage_angles: rad of closure q at which each detent stage starts to resist, increasing;
            the lever is closed (horizontal) at q = open_angle.
        press_radius: m, distance from the hinge of the press point.
    """

    hinge: tuple[float, float, float]
    length: float
    radius: float
    open_angle: float
    stage_angles: tuple[float, ...]
    press_radius: float

    def __post_init__(self) -> None:
        _check_range("LeverGeometry", "length", self.length, 0.01, 0.2)
        _check_range("LeverGeometry", "open_angle", self.open_angle, 0.05, 1.5)
        _check_range("LeverGeometry", "press_radius", self.press_radius, 0.005, self.length)
        angles = (0.0, *self.stage_angles, self.open_angle)
        if any(b <= a for a, b in zip(angles, angles[1:])):
            raise ValueError(f"LeverGeometry.stage_angles {self.stage_angles} must increase within (0, open_angle)")


@dataclass(frozen=True)
class FixtureLayout:
    """Everything geometric about one task's fixture.

    Args:
        name: task name, the prefix of every MJCF element.
        part: the free part.
        slot: where it goes.
        plungers: latches under the part, clicked in this order.
        lever: the socket lever, its stages clicked after the plungers.
        latch_groups: latch-stage indices each push/press sub-goal must click, in chain order.
        feeder_yaw: rad, nominal part yaw at the feeder relative to the world x axis.
        part_starts_seated: the part is pre-installed (no pick): reset seats it in the slot.
        feeder_nest: the part stands in a feeder nest (walls 1 mm around it); False: lies on the table.
    """

    name: str
    part: PartGeometry
    slot: SlotGeometry
    plungers: tuple[PlungerLatch, ...] = ()
    lever: LeverGeometry | None = None
    latch_groups: tuple[tuple[int, ...], ...] = ()
    feeder_yaw: float = 0.0
    part_starts_seated: bool = False
    feeder_nest: bool = True

    @property
    def n_stages(self) -> int:
        return len(self.plungers) + (len(self.lever.stage_angles) if self.lever else 0)

    def __post_init__(self) -> None:
        flat = sorted(i for group in self.latch_groups for i in group)
        if flat != list(range(self.n_stages)):
            raise ValueError(f"FixtureLayout.latch_groups {self.latch_groups} must cover stages 0..{self.n_stages - 1} once")


@dataclass(frozen=True)
class DetentLaw:
    """A detent on one joint in generalised units (m or rad, N or N·m); q grows as it is pressed.

    Before stage s clicks: tau = -stiffness * (q - stage_positions[s]) where q passed the stage
    position (the detent resisting like a stiff spring), else a light return spring to q = 0.
    The stage clicks once that spring force exceeds ``thresholds[s]``; after a click the joint is
    held past the click point, and after the last click driven to ``latched_position``.
    """

    stage_positions: tuple[float, ...]
    thresholds: tuple[float, ...]
    stiffness: float
    return_stiffness: float
    hold_force: float
    latched_position: float

    def torque(self, q: float, stage: int) -> tuple[float, int]:
        """Generalised force on the joint at position ``q`` and the stage count after this step."""
        n = len(self.stage_positions)
        if stage < n:
            overtravel = q - self.stage_positions[stage]
            if overtravel > 0.0 and self.stiffness * overtravel > self.thresholds[stage]:
                stage += 1
        if stage == n:
            return float(np.clip(self.stiffness * (self.latched_position - q), 0.0, self.hold_force)), stage
        overtravel = q - self.stage_positions[stage]
        tau = -self.stiffness * overtravel if overtravel > 0.0 else -self.return_stiffness * q
        if stage > 0:  # the clicked hook of the previous stage stops the joint springing back
            click_point = self.stage_positions[stage - 1] + self.thresholds[stage - 1] / self.stiffness
            tau += self.stiffness * max(0.0, click_point - q)
        return float(tau), stage


def _has_sensor(model: mujoco.MjModel, name: str) -> bool:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name) >= 0


def _fmt(values: Any) -> str:
    return " ".join(f"{float(v):.6g}" for v in np.atleast_1d(values))


def _quat_about(axis: str, angle: float) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation by ``angle`` rad about a coordinate axis."""
    q = np.zeros(4)
    q[0] = math.cos(angle / 2.0)
    q["xyz".index(axis) + 1] = math.sin(angle / 2.0)
    return q


def _box(name: str, half: Any, pos: Any, quat: Any = (1.0, 0.0, 0.0, 0.0), cls: str = "", extra: str = "") -> str:
    class_attr = f' class="{cls}"' if cls else ""
    return (f'<geom name="{name}" type="box" size="{_fmt(half)}" pos="{_fmt(pos)}" '
            f'quat="{_fmt(quat)}"{class_attr} {extra}/>')


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _wrap_half_turn(angle: float) -> float:
    return (angle + math.pi / 2.0) % math.pi - math.pi / 2.0


def quat_to_mat(quat: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix of a MuJoCo (w, x, y, z) quaternion."""
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=float))
    return mat.reshape(3, 3)


def mat_to_quat(mat: np.ndarray) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.asarray(mat, dtype=float).reshape(9))
    return quat


def slot_walls_xml(prefix: str, cavity: tuple[float, float], slot: SlotGeometry) -> str:
    """Housing floor, four walls and four 45-degree chamfer boxes around a (length, width) cavity.

    Geoms are in the slot's own z-up frame (a body placed at the slot centre on the chassis top).
    """
    lx, ly = cavity[0] / 2.0, cavity[1] / 2.0
    t, c, h0 = slot.wall_thickness, slot.chamfer, slot.floor_height
    top = h0 + slot.depth
    wall_h = (slot.depth - c) / 2.0
    parts = [_box(f"{prefix}_floor", (lx + t, ly + t, h0 / 2.0), (0.0, 0.0, h0 / 2.0), cls="facet0_fixture")]
    for sign, tag in ((1.0, "p"), (-1.0, "n")):
        parts.append(_box(f"{prefix}_wall_y{tag}", (lx + t, t / 2.0, wall_h),
                          (0.0, sign * (ly + t / 2.0), h0 + wall_h), cls="facet0_fixture"))
        parts.append(_box(f"{prefix}_wall_x{tag}", (t / 2.0, ly, wall_h),
                          (sign * (lx + t / 2.0), 0.0, h0 + wall_h), cls="facet0_fixture"))
        if c > 0.0:
            # The chamfer box's local z is the bevel's inward normal; its face lies on the bevel
            # from the cavity edge at (top - c) to (edge + c) at the top.
            half_len = c * math.sqrt(2.0) / 2.0
            normal_y = np.array([0.0, -sign, 1.0]) / math.sqrt(2.0)
            mid_y = np.array([0.0, sign * (ly + c / 2.0), top - c / 2.0])
            parts.append(_box(f"{prefix}_chamfer_y{tag}", (lx + t, half_len, t / 2.0), mid_y - normal_y * t / 2.0,
                              _quat_about("x", sign * math.pi / 4.0), cls="facet0_fixture"))
            normal_x = np.array([-sign, 0.0, 1.0]) / math.sqrt(2.0)
            mid_x = np.array([sign * (lx + c / 2.0), 0.0, top - c / 2.0])
            parts.append(_box(f"{prefix}_chamfer_x{tag}", (half_len, ly, t / 2.0), mid_x - normal_x * t / 2.0,
                              _quat_about("y", -sign * math.pi / 4.0), cls="facet0_fixture"))
    return "\n".join(parts)


def _pose_compose(parent: tuple[np.ndarray, np.ndarray], p_local: np.ndarray, r_local: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    p, r = parent
    return p + r @ p_local, r @ r_local


class AssemblyFixture:
    """One task's fixture: MJCF, detent laws, per-trial reset and the privileged read-outs.

    Read-outs take ``data`` only and use ``qpos`` and the chassis ``mocap_pos``/``mocap_quat``
    directly, so they are valid right after a reset or a step without an extra ``mj_forward``.
    Poses are ``(p (3,) m, R (3, 3))`` in the world (= robot base) frame.

    Args:
        spec: the task's sub-goal chain.
        layout: geometry.
        params: physical parameters; every latch threshold must sit below 80 % of the F_max of
            the push/press sub-goal that clicks it.
    """

    def __init__(self, spec: TaskSpec, layout: FixtureLayout, params: FixtureParams) -> None:
        self.spec = spec
        self.layout = layout
        self.params = params
        self._check_thresholds()
        n = layout.name
        self.part_body = f"{n}_part"
        self.slot_site = f"{n}_slot"
        self.lever_site = f"{n}_lever_frame"
        self.latch_joints = tuple(f"{n}_latch{i}" for i in range(len(layout.plungers)))
        self.lever_joint = f"{n}_lever_hinge" if layout.lever else None
        self._stages = np.zeros(len(self.latch_joints) + (1 if layout.lever else 0), dtype=int)
        self._laws = self._make_laws()
        self._on_part_sensor = f"{n}_fixture_on_part"
        self._bound = False
        self.feeder_pose: tuple[np.ndarray, np.ndarray] | None = None  # where the last reset put the part

    # ----- construction -------------------------------------------------------------------
    def _check_thresholds(self) -> None:
        thresholds = self.params.latch_thresholds
        if len(thresholds) != self.layout.n_stages:
            raise ValueError(f"FixtureParams.latch_thresholds has {len(thresholds)} values; "
                             f"task {self.layout.name!r} has {self.layout.n_stages} latch stages")
        pressing = [g for g in self.spec.subgoals if g.verb in ("push", "press")]
        if len(pressing) != len(self.layout.latch_groups):
            raise ValueError(f"task {self.layout.name!r}: {len(pressing)} push/press sub-goals but "
                             f"{len(self.layout.latch_groups)} latch groups")
        for goal, group in zip(pressing, self.layout.latch_groups):
            for i in group:
                if not thresholds[i] < 0.8 * goal.f_max:
                    raise ValueError(f"FixtureParams.latch_thresholds[{i}] = {thresholds[i]} N must be "
                                     f"below 80 % of F_max {goal.f_max} N of its {goal.verb!r} sub-goal")

    def _make_laws(self) -> tuple[DetentLaw, ...]:
        p, lay = self.params, self.layout
        laws = [DetentLaw((0.0,), (p.latch_thresholds[i],), p.latch_stiffness, 0.0, LATCH_HOLD_FORCE, plunger.travel)
                for i, plunger in enumerate(lay.plungers)]
        if lay.lever:
            r = lay.lever.press_radius  # linear (N, N/m) at the press point -> hinge (N·m, N·m/rad)
            lever_thresholds = tuple(t * r for t in p.latch_thresholds[len(lay.plungers):])
            laws.append(DetentLaw(lay.lever.stage_angles, lever_thresholds, p.latch_stiffness * r * r,
                                  LATCH_RETURN_STIFFNESS * r * r, LATCH_HOLD_FORCE * r, lay.lever.open_angle))
        return tuple(laws)

    def latch_group(self, subgoal_index: int) -> tuple[int, ...]:
        """The latch stages (indices into latches_clicked) a push/press sub-goal must click."""
        pressing = [i for i, g in enumerate(self.spec.subgoals) if g.verb in ("push", "press")]
        if subgoal_index not in pressing:
            raise ValueError(f"sub-goal {subgoal_index} of task {self.layout.name!r} is not a push/press")
        return self.layout.latch_groups[pressing.index(subgoal_index)]

    @property
    def cavity(self) -> tuple[float, float]:
        """(length, width) m of the slot cavity: part size plus clearance."""
        board, slot = self.layout.part.board, self.layout.slot
        return board[0] + slot.clearance_x, board[1] + slot.clearance_y

    @property
    def place_depth(self) -> float:
        """m, insertion depth at which ``place`` is complete: resting on unclicked plungers, else full."""
        travel = max((pl.travel for pl in self.layout.plungers), default=0.0)
        return self.layout.slot.depth - travel

    @property
    def full_depth(self) -> float:
        return self.layout.slot.depth

    # ----- MJCF ----------------------------------------------------------------------------
    def mjcf(self) -> FixtureMJCF:
        return FixtureMJCF(chassis=self._chassis_xml(), worldbody=self._worldbody_xml(),
                           sections={"default": self._default_xml(), "sensor": self._sensor_xml()},
                           graspable_bodies=() if self.layout.part_starts_seated else (self.part_body,))

    def _sensor_xml(self) -> str:
        """Net contact force (world axes) of the chassis subtree on the part (the cell adds the robot's)."""
        return (f'<contact name="{self._on_part_sensor}" subtree1="chassis" body2="{self.part_body}" '
                f'data="force" reduce="netforce"/>')

    def _default_xml(self) -> str:
        p = self.params
        solref = f'solref="{p.contact_timeconst:.6g} 1" solimp="{CONTACT_SOLIMP}"'
        return (f'<default class="facet0_fixture"><geom condim="3" friction="{p.part_friction:.6g} 0.005 0.0001" '
                f'{solref} margin="0" rgba="0.2 0.45 0.3 1"/></default>\n'
                f'<default class="{self.layout.name}_part_geom"><geom condim="3" '
                f'friction="{p.part_friction:.6g} 0.005 0.0001" {solref} margin="0" rgba="0.15 0.5 0.2 1"/></default>')

    def _slot_local(self) -> tuple[np.ndarray, np.ndarray]:
        """Slot-body pose (z up, at the slot centre on the chassis top) in the chassis frame."""
        s = self.layout.slot
        return np.array([s.position[0], s.position[1], 0.0]), _rot_z(s.yaw)

    def _chassis_xml(self) -> str:
        n, lay = self.layout.name, self.layout
        pos, rot = self._slot_local()
        entrance = lay.slot.floor_height + lay.slot.depth
        body = [f'<body name="{n}_slot_body" pos="{_fmt(pos)}" quat="{_fmt(mat_to_quat(rot))}">',
                slot_walls_xml(n, self.cavity, lay.slot),
                f'<site name="{self.slot_site}" pos="0 0 {entrance:.6g}" quat="0 1 0 0" size="0.004" group="4"/>']
        body += [self._plunger_xml(i, pl) for i, pl in enumerate(lay.plungers)]
        body.append("</body>")
        if lay.lever:
            body.append(self._lever_xml(lay.lever))
        return "\n".join(body)

    def _plunger_xml(self, i: int, plunger: PlungerLatch) -> str:
        h0, width = self.layout.slot.floor_height, self.cavity[1] - 0.0004
        half_h = (plunger.travel + 0.002) / 2.0
        return (f'<body name="{self.latch_joints[i]}_body" pos="{plunger.x:.6g} 0 {h0:.6g}">'
                f'<joint name="{self.latch_joints[i]}" type="slide" axis="0 0 -1" range="0 {plunger.travel:.6g}" '
                f'limited="true" damping="{PLUNGER_DAMPING:.6g}" armature="{LATCH_ARMATURE:.6g}"/>'
                + _box(f"{self.latch_joints[i]}_geom", (plunger.length / 2.0, width / 2.0, half_h),
                       (0.0, 0.0, plunger.travel - half_h), cls="facet0_fixture",
                       extra='mass="0.005" rgba="0.8 0.7 0.2 1"')
                + "</body>")

    def _lever_xml(self, lever: LeverGeometry) -> str:
        r = lever.press_radius
        return (f'<body name="{self.layout.name}_lever" pos="{_fmt(lever.hinge)}" '
                f'quat="{_fmt(_quat_about("x", lever.open_angle))}">'
                f'<joint name="{self.lever_joint}" type="hinge" axis="-1 0 0" range="0 {lever.open_angle:.6g}" '
                f'limited="true" damping="{LEVER_DAMPING * r * r:.6g}" armature="{LATCH_ARMATURE * r * r:.6g}"/>'
                f'<geom name="{self.layout.name}_lever_geom" type="capsule" fromto="0 0 0 0 {lever.length:.6g} 0" '
                f'size="{lever.radius:.6g}" class="facet0_fixture" mass="0.01" rgba="0.75 0.75 0.8 1"/>'
                f'</body>'
                f'<site name="{self.lever_site}" pos="{_fmt(self._lever_point_local(lever.open_angle))}" '
                f'quat="0 1 0 0" size="0.004" group="4"/>')

    def _worldbody_xml(self) -> str:
        n, part = self.layout.name, self.layout.part
        bx, by, bz = (v / 2.0 for v in part.board)
        tx, ty, tz = (v / 2.0 for v in part.tab)
        volume_board, volume_tab = np.prod(part.board), np.prod(part.tab)
        m_board = self.params.part_mass * volume_board / (volume_board + volume_tab)
        cls = f"{n}_part_geom"
        xml = [f'<body name="{self.part_body}" pos="0 0 0.1">',
               '<freejoint/>',
               _box(f"{n}_part_board", (bx, by, bz), (0.0, 0.0, bz), cls=cls, extra=f'mass="{m_board:.6g}"'),
               _box(f"{n}_part_tab", (tx, ty, tz), (0.0, 0.0, 2.0 * bz + tz), cls=cls,
                    extra=f'mass="{self.params.part_mass - m_board:.6g}" rgba="0.1 0.3 0.7 1"'),
               "</body>"]
        if self.layout.feeder_nest and not self.layout.part_starts_seated:
            xml.append(self._nest_xml())
        return "\n".join(xml)

    def _nest_xml(self) -> str:
        """A mocap feeder nest: 10 mm walls with 1 mm of play around the part's board."""
        n = self.layout.name
        lx, ly = self.layout.part.board[0] / 2.0 + 0.001, self.layout.part.board[1] / 2.0 + 0.001
        t, h = 0.003, 0.005
        walls = []
        for sign, tag in ((1.0, "p"), (-1.0, "n")):
            walls.append(_box(f"{n}_nest_y{tag}", (lx + t, t / 2.0, h), (0.0, sign * (ly + t / 2.0), h),
                              cls="facet0_fixture"))
            walls.append(_box(f"{n}_nest_x{tag}", (t / 2.0, ly, h), (sign * (lx + t / 2.0), 0.0, h),
                              cls="facet0_fixture"))
        return f'<body name="{n}_feeder" mocap="true" pos="0 0 0">' + "\n".join(walls) + "</body>"

    # ----- binding, reset, laws ---------------------------------------------------------------
    def bind(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        obj = mujoco.mjtObj
        self._chassis_mocap = int(model.body_mocapid[mujoco.mj_name2id(model, obj.mjOBJ_BODY, "chassis")])
        self._chassis_body = mujoco.mj_name2id(model, obj.mjOBJ_BODY, "chassis")
        self._part_id = mujoco.mj_name2id(model, obj.mjOBJ_BODY, self.part_body)
        if self._chassis_mocap < 0 or self._part_id < 0:
            raise ValueError(f"fixture {self.layout.name!r}: model lacks mocap body 'chassis' or {self.part_body!r}")
        free = int(model.body_jntadr[self._part_id])
        self._part_qpos = int(model.jnt_qposadr[free])
        self._part_dof = int(model.jnt_dofadr[free])
        joints = list(self.latch_joints) + ([self.lever_joint] if self.lever_joint else [])
        ids = [mujoco.mj_name2id(model, obj.mjOBJ_JOINT, j) for j in joints]
        self._joint_qpos = np.array([model.jnt_qposadr[i] for i in ids], dtype=int)
        self._joint_dof = np.array([model.jnt_dofadr[i] for i in ids], dtype=int)
        nest = mujoco.mj_name2id(model, obj.mjOBJ_BODY, f"{self.layout.name}_feeder")
        self._nest_mocap = int(model.body_mocapid[nest]) if nest >= 0 else -1
        feeder = mujoco.mj_name2id(model, obj.mjOBJ_SITE, FEEDER_SITE)
        if feeder < 0 or model.site_bodyid[feeder] != 0:
            raise ValueError(f"fixture {self.layout.name!r}: model lacks the world site {FEEDER_SITE!r}")
        self._feeder_position = model.site_pos[feeder].copy()
        self._fixture_geom = model.body_rootid[model.geom_bodyid] == self._chassis_body
        roots = model.body_rootid[model.geom_bodyid]
        self._moving_geom = (roots != 0) & (roots != self._chassis_body) & (roots != (nest if nest >= 0 else -1))
        self._part_geom = model.geom_bodyid == self._part_id
        self._geom_body = model.geom_bodyid.copy()
        sensors = [self._on_part_sensor] + ([FIXTURE_ON_ROBOT_SENSOR] if _has_sensor(model, FIXTURE_ON_ROBOT_SENSOR) else [])
        self._contact_force_adr = np.concatenate([model.sensor_adr[model.sensor(name).id] + np.arange(3)
                                                  for name in sensors])
        self._weld_eqs = np.flatnonzero((model.eq_type == mujoco.mjtEq.mjEQ_WELD)
                                        & ((model.eq_obj1id == self._part_id) | (model.eq_obj2id == self._part_id)))
        self._bound = True

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        """Part at the feeder with noise (or seated, for a pre-installed part); latches open."""
        if not self._bound:
            self.bind(model, data)
        self._stages[:] = 0
        data.qpos[self._joint_qpos] = 0.0
        data.qvel[self._joint_dof] = 0.0
        if self.layout.part_starts_seated:
            p, r = self.part_goal_pose(data)
        else:
            p, r = self._draw_feeder_pose(data, rng)
        self.set_part_pose(model, data, p, r)
        self.feeder_pose = (p.copy(), r.copy())

    def set_part_pose(self, model: mujoco.MjModel, data: mujoco.MjData, p: np.ndarray, r: np.ndarray) -> None:
        """Teleport the part (world pose, at rest) and recompute the derived state."""
        data.qpos[self._part_qpos:self._part_qpos + 3] = p
        data.qpos[self._part_qpos + 3:self._part_qpos + 7] = mat_to_quat(r)
        data.qvel[self._part_dof:self._part_dof + 6] = 0.0
        mujoco.mj_forward(model, data)

    def _draw_feeder_pose(self, data: mujoco.MjData, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        noise_xy = rng.uniform(-self.params.feeder_noise_xy, self.params.feeder_noise_xy, size=2)
        yaw = self.layout.feeder_yaw + rng.uniform(-self.params.feeder_noise_yaw, self.params.feeder_noise_yaw)
        p = self._feeder_position + np.array([noise_xy[0], noise_xy[1], 1e-5])
        if self._nest_mocap >= 0:
            data.mocap_pos[self._nest_mocap] = (p[0], p[1], self._feeder_position[2])
            data.mocap_quat[self._nest_mocap] = _quat_about("z", yaw)
        return p, _rot_z(yaw)

    def apply_passive_forces(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Detent laws into ``qfrc_applied`` of the latch joints; a latched part is retained."""
        for k, law in enumerate(self._laws):
            tau, self._stages[k] = law.torque(float(data.qpos[self._joint_qpos[k]]), int(self._stages[k]))
            data.qfrc_applied[self._joint_dof[k]] = tau
        data.qfrc_applied[self._part_dof:self._part_dof + 6] = 0.0
        if self.layout.plungers and all(self.latches_clicked(data)[:len(self.layout.plungers)]):
            self._retain_part(model, data)

    def _retain_part(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """The latch hooks: a seated part that lifts is pulled back along the insertion axis."""
        rise = self.full_depth - self.insertion_depth(data)
        if rise <= 0.0:
            return
        p_slot, r_slot = self.slot_frame(data)
        force = r_slot[:, 2] * min(RETENTION_STIFFNESS * rise, RETENTION_FORCE_MAX)
        mujoco.mj_applyFT(model, data, force, np.zeros(3), data.qpos[self._part_qpos:self._part_qpos + 3].copy(),
                          self._part_id, data.qfrc_applied)

    # ----- privileged read-outs ------------------------------------------------------------
    def chassis_pose(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        return data.mocap_pos[self._chassis_mocap].copy(), quat_to_mat(data.mocap_quat[self._chassis_mocap])

    def slot_frame(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Task frame at the slot entrance: x along the slot, z into the slot (down)."""
        p_local, r_local = self._slot_local()
        p_local = p_local + np.array([0.0, 0.0, self.layout.slot.floor_height + self.layout.slot.depth])
        return _pose_compose(self.chassis_pose(data), p_local, r_local @ FLIP)

    def lever_frame(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Task frame of the lever presses: at the closed press point, z down, x along the hinge."""
        if self.layout.lever is None:
            raise ValueError(f"task {self.layout.name!r} has no lever")
        return _pose_compose(self.chassis_pose(data), self._lever_point_local(self.layout.lever.open_angle), FLIP)

    def task_frame_pose(self, data: mujoco.MjData, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Pose of a sub-goal's ``task_frame`` ("world", the slot site or the lever site)."""
        if name == "world":
            return np.zeros(3), np.eye(3)
        if name == self.slot_site:
            return self.slot_frame(data)
        if name == self.lever_site:
            return self.lever_frame(data)
        raise KeyError(f"task {self.layout.name!r} has no task frame {name!r} "
                       f"(known: world, {self.slot_site}{', ' + self.lever_site if self.layout.lever else ''})")

    def part_pose(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        q = data.qpos[self._part_qpos:self._part_qpos + 7]
        return q[:3].copy(), quat_to_mat(q[3:])

    def part_velocity(self, data: mujoco.MjData) -> np.ndarray:
        """(6,) [v (m/s, world); w (rad/s, part frame)] of the part's free joint."""
        return data.qvel[self._part_dof:self._part_dof + 6].copy()

    def part_goal_pose(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """The part's pose when installed: bottom edge on the floor, aligned with the slot."""
        p_slot, r_slot = self.slot_frame(data)
        return p_slot + r_slot[:, 2] * self.full_depth, r_slot @ FLIP

    @property
    def grasp_pose_on_part(self) -> tuple[np.ndarray, np.ndarray]:
        """TCP pose in the part frame for a grasp across the tab (fingers close along part y)."""
        return np.array([0.0, 0.0, self.layout.part.height + GRASP_TAB_MARGIN]), FLIP.copy()

    def press_points(self, data: mujoco.MjData) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
        """TCP poses (z down) to press for each latch stage, in click order: the part's top edge
        above each plunger, then the lever at the angle where each stage begins to resist."""
        p_slot, r_slot = self.slot_frame(data)
        p_part, r_part = self.part_pose(data)
        top = p_part + r_part[:, 2] * self.layout.part.height
        top_z = float(r_slot[:, 2] @ (top - p_slot))
        points = [(p_slot + r_slot @ np.array([pl.x, 0.0, top_z]), r_slot.copy()) for pl in self.layout.plungers]
        if self.layout.lever:
            chassis = self.chassis_pose(data)
            points += [_pose_compose(chassis, self._lever_point_local(a), FLIP) for a in self.layout.lever.stage_angles]
        return tuple(points)

    def _lever_point_local(self, closure: float) -> np.ndarray:
        """Chassis-frame point on the lever's top surface at the press radius, at closure angle q."""
        lever = self.layout.lever
        elevation = lever.open_angle - closure
        along = np.array([0.0, math.cos(elevation), math.sin(elevation)])
        normal = np.array([0.0, -math.sin(elevation), math.cos(elevation)])
        return np.asarray(lever.hinge) + along * lever.press_radius + normal * lever.radius

    def insertion_depth(self, data: mujoco.MjData) -> float:
        """m, the part's bottom edge below the slot entrance along the insertion axis (< 0 above)."""
        p_slot, r_slot = self.slot_frame(data)
        return float(r_slot[:, 2] @ (self.part_pose(data)[0] - p_slot))

    def lateral_error(self, data: mujoco.MjData) -> tuple[float, float]:
        """(m, rad): the part's distance from the slot axis and its yaw error (half-turn symmetric)."""
        p_slot, r_slot = self.slot_frame(data)
        p_part, r_part = self.part_pose(data)
        offset = r_slot.T @ (p_part - p_slot)
        axis = (r_slot @ FLIP).T @ r_part[:, 0]
        return float(math.hypot(offset[0], offset[1])), _wrap_half_turn(math.atan2(axis[1], axis[0]))

    def latch_positions(self, data: mujoco.MjData) -> np.ndarray:
        """(n_joints,) m or rad, how far each plunger / the lever is pressed."""
        return data.qpos[self._joint_qpos].copy()

    def latches_clicked(self, data: mujoco.MjData) -> tuple[bool, ...]:
        """One flag per latch stage, in click order (plungers, then lever stages)."""
        flags = [bool(self._stages[k] >= 1) for k in range(len(self.layout.plungers))]
        if self.layout.lever:
            flags += [bool(self._stages[-1] > s) for s in range(len(self.layout.lever.stage_angles))]
        return tuple(flags)

    def part_held(self, data: mujoco.MjData) -> bool:
        """An active weld holds the part (the cell's grasp), or two robot bodies touch it."""
        if np.any(data.eq_active[self._weld_eqs]):
            return True
        touching = set()
        for c in data.contact[:data.ncon]:
            for mine, other in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
                if self._part_geom[mine] and self._moving_geom[other] and not self._part_geom[other]:
                    touching.add(int(self._geom_body[other]))
        return len(touching) >= 2

    def contact_wrench(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """(6,) [f N; tau N·m], world axes, torque about the slot entrance: the wrench the part and
        the robot apply to the fixture (chassis, slot, latches, lever) through contacts."""
        origin = self.slot_frame(data)[0]
        wrench, local = np.zeros(6), np.zeros(6)
        for i in range(data.ncon):
            c = data.contact[i]
            g1, g2 = c.geom1, c.geom2
            if self._fixture_geom[g2] and self._moving_geom[g1]:
                sign = 1.0
            elif self._fixture_geom[g1] and self._moving_geom[g2]:
                sign = -1.0
            else:
                continue
            mujoco.mj_contactForce(model, data, i, local)
            force = sign * (c.frame.reshape(3, 3).T @ local[:3])
            wrench[:3] += force
            wrench[3:] += np.cross(c.pos - origin, force)
        return wrench

    def contact_force(self, sensordata: np.ndarray) -> np.ndarray:
        """(3,) N, world axes: the net force the part and the robot apply to the fixture, from the
        contact sensors in ``sensordata`` (an instant's, or the mean over a control period)."""
        return -sensordata[self._contact_force_adr].reshape(-1, 3).sum(axis=0)

    def contact_count(self, data: mujoco.MjData) -> int:
        """Contacts between the moving side (part, robot) and the fixture."""
        g1 = np.array([c.geom1 for c in data.contact[:data.ncon]], dtype=int)
        g2 = np.array([c.geom2 for c in data.contact[:data.ncon]], dtype=int)
        if g1.size == 0:
            return 0
        return int(np.sum((self._fixture_geom[g1] & self._moving_geom[g2]) | (self._fixture_geom[g2] & self._moving_geom[g1])))


def standalone_mjcf(fixture_mjcf: FixtureMJCF, extra_worldbody: str = "",
                    chassis_pos: tuple[float, float, float] = (0.5, 0.0, 0.01)) -> str:
    """A minimal robot-free cell around a fixture: table (top at z = 0), the cell's feeder tray and
    site, a mocap ``chassis``, 1 ms step. For testing fixtures on their own; ``facet0_sim.cell``
    builds the full cell the same way. ``extra_worldbody`` adds test bodies (e.g. a mocap pusher).
    """
    from facet0_sim.cell import FEEDER_POSITION, FEEDER_TRAY_HALF_SIZE  # the cell imports this package

    tray_pos = (FEEDER_POSITION[0], FEEDER_POSITION[1], FEEDER_POSITION[2] - FEEDER_TRAY_HALF_SIZE[2])
    sections = dict(fixture_mjcf.sections)
    top = "\n".join(f"<{tag}>{sections.pop(tag)}</{tag}>" for tag in ("default", "asset") if tag in sections)
    rest = "\n".join(f"<{tag}>{inner}</{tag}>" for tag, inner in sections.items())
    return f"""<mujoco model="facet0_fixture_standalone">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"/>
  {top}
  <worldbody>
    <geom name="table" type="box" size="0.6 0.6 0.02" pos="0.4 0 -0.02"/>
    <geom name="feeder_tray" type="box" size="{_fmt(FEEDER_TRAY_HALF_SIZE)}" pos="{_fmt(tray_pos)}"/>
    <site name="{FEEDER_SITE}" pos="{_fmt(FEEDER_POSITION)}" size="0.005"/>
    <body name="chassis" mocap="true" pos="{_fmt(chassis_pos)}">
      <geom name="chassis_plate" type="box" size="0.15 0.12 0.005" pos="0 0 -0.005" rgba="0.3 0.3 0.32 1"/>
      {fixture_mjcf.chassis}
    </body>
    {fixture_mjcf.worldbody}
    {extra_worldbody}
  </worldbody>
  {rest}
</mujoco>"""


def free_subgoal(verb: str, instruction: str, f_max: float) -> SubGoal:
    """A free-space sub-goal (pick, hold, rotate): position control on every axis, world frame."""
    return SubGoal(verb=verb, instruction=instruction, f_max=f_max, task_frame="world")


def contact_subgoal(verb: str, instruction: str, f_max: float, task_frame: str, push: float) -> SubGoal:
    """A contact-critical sub-goal: force regulated along the insertion axis z (``push`` N into the
    slot), the other axes position-tracked (impedance: compliant enough for the chamfer to steer the
    part; 0 N force regulation laterally drifted under a residual F/T offset)."""
    return SubGoal(verb=verb, instruction=instruction, force_axes=("z",),
                   force_setpoint=(0.0, 0.0, push, 0.0, 0.0, 0.0), f_max=f_max, task_frame=task_frame)
