"""The gripper's dimensions and what an opening fraction means: light (no mujoco), for the policy interface,
the dataset tools and the nodes alike."""
from __future__ import annotations

FINGER_MAX_TRAVEL = 0.04  # m per finger
GRIPPER_MAX_WIDTH = 2.0 * FINGER_MAX_TRAVEL  # m between the pads, fully open


def opening_fraction(width_m: float, max_width_m: float = GRIPPER_MAX_WIDTH) -> float:
    """The opening fraction [0 closed, 1 open] of a finger width (m), clipped to [0, 1].

    Args:
        width_m: m between the pads, as ``/gripper/state`` position[0] carries it.
        max_width_m: m, the width of a fully open gripper.
    """
    return min(max(float(width_m) / max_width_m, 0.0), 1.0)
