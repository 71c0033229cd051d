"""The privileged scene features a *privileged learned* policy reads instead of the views (arrays only).

What the scripted expert acts on, seen from the tool: the part's pose in the TCP frame (where to grasp it,
or how it sits in the gripper) and whether it is held, the slot's pose in the TCP frame, the part's pose in
the slot frame (the align's and the place's error, on a finer scale), the latch press points in the TCP
frame and which latch stages have clicked. A real cell's pose estimator would publish what these are made
from (``/sim/expert_view`` here); the dataset builder computes them from the recorded view at each tick, the
policy node from the latest view at each decision, both through :func:`scene_features`.

Rotations are the first two columns of the matrix (the 6-D form: no wrap at pi); positions are divided by
``POSITION_SCALE_M`` (the part in the slot frame by ``SLOT_SCALE_M``), so that every feature is of order 1.
"""
from __future__ import annotations

import numpy as np

MAX_PRESS_POINTS = 3  # latch stages per task at most (RAM: 2, CPU: 2 lever stages, GPU: 1, LEVER: 2)
POSITION_SCALE_M = 0.1  # m: positions in the TCP frame, over the cell's reach
SLOT_SCALE_M = 0.01  # m: the part in the slot frame, where the align and the place work
# (name, width) of each token of the scene: the model embeds each group as one token
SCENE_GROUPS = (("part", 10), ("slot", 9), ("part_in_slot", 9), ("press", 3 * MAX_PRESS_POINTS),
                ("latches", 2 * MAX_PRESS_POINTS))
SCENE_WIDTH = sum(width for _, width in SCENE_GROUPS)


def _six_d(rotation: np.ndarray) -> np.ndarray:
    """(..., 6) the first two columns of (..., 3, 3) rotations."""
    return np.concatenate([rotation[..., :, 0], rotation[..., :, 1]], axis=-1)


def _in_frame(position: np.ndarray, rotation: np.ndarray, other: np.ndarray, other_rotation: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """``other``'s pose in the frame (position, rotation): R^T (p_o - p), R^T R_o."""
    transpose = np.swapaxes(rotation, -1, -2)
    return np.einsum("...ij,...j->...i", transpose, other - position), transpose @ other_rotation


def scene_features(tcp: np.ndarray, tcp_rotation: np.ndarray, part: np.ndarray, part_rotation: np.ndarray,
                   held: np.ndarray, slot: np.ndarray, slot_rotation: np.ndarray, press: np.ndarray,
                   latches: np.ndarray) -> np.ndarray:
    """(N, SCENE_WIDTH) float32 scene features, in SCENE_GROUPS order (see the module docstring).

    Args:
        tcp: (N, 3) m and tcp_rotation (N, 3, 3): the TCP pose in the base frame.
        part: (N, 3) m and part_rotation (N, 3, 3): the part's pose in the base frame; held: (N,) bool.
        slot: (N, 3) m and slot_rotation (N, 3, 3): the task frame at the slot entrance.
        press: (N, P, 3) m, the TCP positions that press each latch stage (P <= MAX_PRESS_POINTS).
        latches: (N, P) 1.0 per latch stage clicked.
    """
    n, points = tcp.shape[0], press.shape[1]
    if points > MAX_PRESS_POINTS:
        raise ValueError(f"scene_features: {points} press points, at most {MAX_PRESS_POINTS}")
    part_tcp, part_tcp_rotation = _in_frame(tcp, tcp_rotation, part, part_rotation)
    slot_tcp, slot_tcp_rotation = _in_frame(tcp, tcp_rotation, slot, slot_rotation)
    part_slot, part_slot_rotation = _in_frame(slot, slot_rotation, part, part_rotation)
    press_tcp = np.zeros((n, MAX_PRESS_POINTS, 3))
    press_tcp[:, :points] = np.einsum("nji,npj->npi", tcp_rotation, press - tcp[:, None, :]) / POSITION_SCALE_M
    stages = np.zeros((n, 2 * MAX_PRESS_POINTS))
    stages[:, :points] = 1.0  # the stage exists ...
    stages[:, MAX_PRESS_POINTS:MAX_PRESS_POINTS + points] = latches  # ... and has clicked
    blocks = [part_tcp / POSITION_SCALE_M, _six_d(part_tcp_rotation), np.asarray(held, np.float64)[:, None],
              slot_tcp / POSITION_SCALE_M, _six_d(slot_tcp_rotation),
              part_slot / SLOT_SCALE_M, _six_d(part_slot_rotation), press_tcp.reshape(n, -1), stages]
    return np.concatenate(blocks, axis=1).astype(np.float32)
