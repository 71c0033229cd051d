"""GPU install: a long card edge into a PCIe-style slot, seated by a retention latch click."""
from __future__ import annotations

import math

from facet0_sim.tasks.layout import FixtureLayout, PartGeometry, PlungerLatch, SlotGeometry
from facet0_sim.tasks.params import FixtureParams
from facet0_sim.tasks.spec import TaskSpec, contact_subgoal, free_subgoal

F_MAX = 55.0  # N
SLOT = "gpu_slot"

SPEC = TaskSpec(
    name="gpu",
    instruction="pick up the graphics card and install it",
    subgoals=(
        free_subgoal("pick", "pick up the graphics card from the feeder", F_MAX),
        free_subgoal("rotate", "rotate the graphics card to match the PCIe slot", F_MAX),
        contact_subgoal("align", "align the card edge with the PCIe slot", F_MAX, SLOT, 2.0),
        contact_subgoal("place", "place the card edge into the PCIe slot", F_MAX, SLOT, 10.0),
        contact_subgoal("press", "press down the card until the latch clicks", F_MAX, SLOT, 40.0),
    ),
    clearance_mm=0.18,
    contact_character="long-edge PCIe alignment; latch click",
)

LAYOUT = FixtureLayout(
    name="gpu",
    part=PartGeometry(board=(0.120, 0.006, 0.040), tab=(0.030, 0.010, 0.016)),
    slot=SlotGeometry(position=(0.0, -0.07), yaw=0.0, clearance_y=0.00018, clearance_x=0.001,
                      depth=0.008, chamfer=0.0015),
    # One long contact bank under the card's edge: pressed at the centre, the card stays level.
    plungers=(PlungerLatch(x=0.0, length=0.080, travel=0.002),),
    latch_groups=((0,),),
    feeder_yaw=math.pi / 2.0,
)

DEFAULT_PARAMS = FixtureParams(part_mass=0.2, part_friction=0.35, latch_stiffness=2.5e4,
                               latch_thresholds=(30.0,))
