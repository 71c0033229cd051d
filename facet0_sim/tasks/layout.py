"""A task fixture's geometry as validated frozen dataclasses: the part, the slot, plunger latches, the lever.

Frames are described in ``facet0_sim.fixtures.frames``.
"""
from __future__ import annotations

from dataclasses import dataclass

from facet0_sim.tasks.params import check_range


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
            check_range("PartGeometry", f"board[{i}]", v, 0.001, 0.3)
        for i, v in enumerate(self.tab):
            check_range("PartGeometry", f"tab[{i}]", v, 0.002, 0.07)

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
        check_range(owner, "clearance_y", self.clearance_y, 1e-5, 0.005)
        check_range(owner, "clearance_x", self.clearance_x, 1e-5, 0.005)
        check_range(owner, "depth", self.depth, 0.001, 0.05)
        check_range(owner, "chamfer", self.chamfer, 0.0, self.depth)
        check_range(owner, "floor_height", self.floor_height, 0.001, 0.05)
        check_range(owner, "wall_thickness", self.wall_thickness, 0.001, 0.02)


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
        check_range("PlungerLatch", "length", self.length, 0.002, 0.2)
        check_range("PlungerLatch", "travel", self.travel, 0.0005, 0.01)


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
        check_range("LeverGeometry", "length", self.length, 0.01, 0.2)
        check_range("LeverGeometry", "open_angle", self.open_angle, 0.05, 1.5)
        check_range("LeverGeometry", "press_radius", self.press_radius, 0.005, self.length)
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
            raise ValueError(
                f"FixtureLayout.latch_groups {self.latch_groups} must cover stages 0..{self.n_stages - 1} once"
            )
