"""RAM install: a DIMM-like module into a memory slot, seated by two per-end latch presses."""
from __future__ import annotations

from facet0_sim.tasks.layout import FixtureLayout, PartGeometry, PlungerLatch, SlotGeometry
from facet0_sim.tasks.params import FixtureParams
from facet0_sim.tasks.spec import TaskSpec, contact_subgoal, free_subgoal

F_MAX = 70.0  # N
SLOT = "ram_slot"

SPEC = TaskSpec(
    name="ram",
    instruction="pick up the RAM and install it",
    subgoals=(
        free_subgoal("pick", "pick up the RAM module from the feeder", F_MAX),
        free_subgoal("hold", "hold the RAM module steady above the chassis", F_MAX),
        contact_subgoal("align", "align the RAM module with the memory slot", F_MAX, SLOT, 2.0),
        contact_subgoal("place", "place the RAM module into the memory slot", F_MAX, SLOT, 10.0),
        contact_subgoal("press", "press down the RAM until it locks into place", F_MAX, SLOT, 28.0),
    ),
    clearance_mm=0.18,
    contact_character="sequential per-end latch presses",
)

LAYOUT = FixtureLayout(
    name="ram",
    part=PartGeometry(board=(0.100, 0.004, 0.030), tab=(0.030, 0.010, 0.016)),
    # The length axis has 1.5 mm of play: a per-end press tilts the module about its thickness axis.
    slot=SlotGeometry(position=(0.0, 0.07), yaw=0.0, clearance_y=0.00018, clearance_x=0.0015,
                      depth=0.008, chamfer=0.0015),
    plungers=(PlungerLatch(x=-0.040, length=0.012, travel=0.002),
              PlungerLatch(x=0.040, length=0.012, travel=0.002)),
    latch_groups=((0, 1),),
)

DEFAULT_PARAMS = FixtureParams(part_mass=0.04, part_friction=0.35, latch_stiffness=1.3e4,
                               latch_thresholds=(25.0, 25.0))
