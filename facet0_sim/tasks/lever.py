"""LEVER closure: the CPU socket lever in isolation (CPU pre-seated), closed by two sequential presses."""
from __future__ import annotations

from facet0_sim.tasks.cpu import CPU_PART, CPU_SOCKET, SOCKET_LEVER
from facet0_sim.tasks.layout import FixtureLayout
from facet0_sim.tasks.params import FixtureParams
from facet0_sim.tasks.spec import TaskSpec, contact_subgoal

F_MAX = 60.0  # N
LEVER_FRAME = "lever_lever_frame"

SPEC = TaskSpec(
    name="lever",
    instruction="close the CPU socket lever",
    subgoals=(
        contact_subgoal("press", "press the socket lever down past its first detent", F_MAX, LEVER_FRAME, 25.0),
        contact_subgoal("press", "press the socket lever until it locks into place", F_MAX, LEVER_FRAME, 45.0),
    ),
    clearance_mm=0.10,
    contact_character="two sequential lever presses",
)

LAYOUT = FixtureLayout(name="lever", part=CPU_PART, slot=CPU_SOCKET, lever=SOCKET_LEVER,
                       latch_groups=((0,), (1,)), part_starts_seated=True, feeder_nest=False)

DEFAULT_PARAMS = FixtureParams(part_mass=0.03, part_friction=0.3, latch_stiffness=1.0e4,
                               latch_thresholds=(20.0, 28.0))
