"""Disk install: a drive into a guided bay with a long lead-in, seated on the bay floor (no latch)."""
from __future__ import annotations

from facet0_sim.tasks.layout import FixtureLayout, PartGeometry, SlotGeometry
from facet0_sim.tasks.params import FixtureParams
from facet0_sim.tasks.spec import TaskSpec, contact_subgoal, free_subgoal

F_MAX = 20.0  # N
SLOT = "disk_slot"

SPEC = TaskSpec(
    name="disk",
    instruction="pick up the disk and install it in the drive bay",
    subgoals=(
        free_subgoal("pick", "pick up the disk from the feeder", F_MAX),
        free_subgoal("hold", "hold the disk steady above the drive bay", F_MAX),
        contact_subgoal("align", "align the disk with the drive bay", F_MAX, SLOT, 2.0),
        contact_subgoal("place", "slide the disk down the bay until it seats", F_MAX, SLOT, 8.0),
    ),
    clearance_mm=0.30,
    contact_character="guided bay seating",
)

LAYOUT = FixtureLayout(
    name="disk",
    part=PartGeometry(board=(0.070, 0.012, 0.050), tab=(0.030, 0.010, 0.016)),
    slot=SlotGeometry(position=(0.07, 0.0), yaw=0.0, clearance_y=0.0003, clearance_x=0.0003,
                      depth=0.015, chamfer=0.002),
)

DEFAULT_PARAMS = FixtureParams(part_mass=0.15, part_friction=0.3)
