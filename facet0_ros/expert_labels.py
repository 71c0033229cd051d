"""Expert-plan labels: every tick of a recorded episode labelled with the scripted expert's plan for that tick's state.

The expert is a function of its observation (:meth:`facet0_sim.expert.ScriptedExpert.plan`), so its plan can
be evaluated at any tick of a bag that recorded ``/sim/expert_view``, whoever drove the arm: the expert
(its own decisions, made at its decision rate), a perturbed expert, or a student. At tick t the observation
is the tick's state (TCP pose and opening, as :mod:`facet0_policy.data.sampling` cuts them) and the latest
view at or before t; a held part moves with the TCP, so its pose is the TCP's at t composed with its
pose in the gripper at the view's stamp (the TCP then: the latest ``/arm/ee_pose`` at or before it).

``facet0 dataset build --labels plan`` reaches this through the ``facet0.label_sources`` entry point, so
that :mod:`facet0_policy` imports nothing of the expert.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from facet0_policy.data.bag import Episode
from facet0_policy.data.privileged import read_views
from facet0_policy.data.sampling import Timeline, latest_at
from facet0_policy.interface import exp3
from facet0_ros.expert_view import expert_observation
from facet0_sim.expert import ExpertConfig, ScriptedExpert
from facet0_sim.fixtures import make_fixture
from msg_schemas.wire import ExpertView


def _part_at(view: ExpertView, tcp_then: tuple[np.ndarray, np.ndarray] | None,
             tcp: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The part's pose at the tick: carried along with the TCP while held, the view's otherwise."""
    if not view.part_held or tcp_then is None:
        return view.part_pose
    (p0, r0), (p1, r1) = tcp_then, tcp
    grip_p, grip_r = r0.T @ (view.part_pose[0] - p0), r0.T @ view.part_pose[1]
    return p1 + r1 @ grip_p, r1 @ grip_r


def plan_labels(bag_dir: Path, episode: Episode, timeline: Timeline, horizon: int,
                config: ExpertConfig | None = None) -> np.ndarray:
    """(T, horizon, 7) the expert's plan at each tick, float32; NaN where it has no label (no view yet, or
    no sub-goal in force: the time before the first).

    Args:
        bag_dir: the episode's bag (read for ``/sim/expert_view`` and ``/arm/ee_pose``).
        episode: the episode read from it (its task).
        timeline: its ticks (state and sub-goal per tick).
        horizon: rows per plan (the store's H).
        config: the expert's configuration (default: the one the scripted backend runs).
    """
    views, pose_s, pose, pose_rotation = read_views(bag_dir)
    expert = ScriptedExpert(make_fixture(episode.task), replace(config or ExpertConfig(), horizon=horizon))
    times = np.asarray(timeline.tick_time(np.arange(timeline.ticks)), np.float64)
    view_index = latest_at(np.array([v.stamp_s for v in views]), times)
    view_tcp = latest_at(pose_s, np.array([v.stamp_s for v in views]))  # the TCP when each view was read out
    labels = np.full((timeline.ticks, horizon, 7), np.nan, np.float32)
    for tick in np.flatnonzero((view_index >= 0) & (timeline.subgoal_index >= 0)):
        view, then = views[view_index[tick]], view_tcp[view_index[tick]]
        state = timeline.state[tick]
        tcp = (state[:3].copy(), exp3(state[3:6]))
        observed = expert_observation(view, int(timeline.subgoal_index[tick]), tcp, float(times[tick]),
                                      gripper_opening=float(state[6]))
        tcp_then = None if then < 0 else (pose[then], pose_rotation[then])
        labels[tick] = expert.plan(replace(observed, part_pose=_part_at(view, tcp_then, tcp)))
    return labels


def plan_labels_version() -> str:
    """A fingerprint of what a plan label follows: the expert's, the view reader's and this module's code and the
    expert's default settings (a dataset labelled by another version is labelled again)."""
    import hashlib  # noqa: PLC0415
    import inspect  # noqa: PLC0415
    import sys  # noqa: PLC0415

    from facet0_ros import expert_view  # noqa: PLC0415
    from facet0_sim import expert  # noqa: PLC0415

    digest = hashlib.sha256()
    for module in (expert, expert_view, sys.modules[__name__]):
        digest.update(inspect.getsource(module).encode())
    digest.update(repr(ExpertConfig()).encode())
    return digest.hexdigest()[:16]


plan_labels.version = plan_labels_version  # type: ignore[attr-defined]  (facet0_policy.data.labels.label_version)
