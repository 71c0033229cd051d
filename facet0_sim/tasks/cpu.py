"""CPU install: a pin-array package into an LGA-style socket, then the two-stage ZIF lever closure."""
from __future__ import annotations

import math

from facet0_sim.tasks.layout import FixtureLayout, LeverGeometry, PartGeometry, SlotGeometry
from facet0_sim.tasks.params import FixtureParams
from facet0_sim.tasks.spec import TaskSpec, contact_subgoal, free_subgoal

F_MAX_SEATING = 8.0  # N, fragile pin array
F_MAX_CLOSURE = 35.0  # N, ZIF lever / retention frame
SLOT = "cpu_slot"
LEVER_FRAME = "cpu_lever_frame"

# Shared with the LEVER task (the same socket, isolated).
CPU_PART = PartGeometry(board=(0.044, 0.036, 0.004), tab=(0.020, 0.010, 0.016))
CPU_SOCKET = SlotGeometry(position=(-0.03, 0.0), yaw=0.0, clearance_y=0.00010, clearance_x=0.00010,
                          depth=0.003, chamfer=0.001)
SOCKET_LEVER = LeverGeometry(hinge=(0.004, -0.030, 0.008), length=0.065, radius=0.003,
                             open_angle=math.radians(35.0),
                             stage_angles=(math.radians(15.0), math.radians(30.0)), press_radius=0.058)

SPEC = TaskSpec(
    name="cpu",
    instruction="pick up the CPU and install it in the socket",
    subgoals=(
        free_subgoal("pick", "pick up the CPU from the feeder", F_MAX_CLOSURE),
        free_subgoal("hold", "hold the CPU steady above the socket", F_MAX_CLOSURE),
        free_subgoal("rotate", "rotate the CPU to match the socket orientation", F_MAX_CLOSURE),
        contact_subgoal("align", "align the CPU with the socket", F_MAX_SEATING, SLOT, 1.0),
        contact_subgoal("place", "place the CPU gently onto the socket pins", F_MAX_SEATING, SLOT, 3.0),
        contact_subgoal("push", "push the socket lever down to close the retention frame", F_MAX_CLOSURE,
                        LEVER_FRAME, 16.0),
        contact_subgoal("press", "press the socket lever until it locks under its hook", F_MAX_CLOSURE,
                        LEVER_FRAME, 26.0),
    ),
    clearance_mm=0.10,
    contact_character="fragile pin-array seating; ZIF closure",
)

LAYOUT = FixtureLayout(name="cpu", part=CPU_PART, slot=CPU_SOCKET, lever=SOCKET_LEVER,
                       latch_groups=((0,), (1,)), feeder_yaw=math.pi / 2.0, feeder_nest=False)

DEFAULT_PARAMS = FixtureParams(part_mass=0.03, part_friction=0.3, latch_stiffness=1.0e4,
                               latch_thresholds=(12.0, 20.0))
