"""Label sources: what the action rows of a sample's target are, chosen by ``SampleConfig.labels``.

"executed" is built in: row k is the target the safety operator applied at tick t+k, as the bag recorded it.
Any other name is a *label source* from the ``facet0.label_sources`` entry-point group: a function
``source(bag_dir, episode, timeline, horizon) -> (T, horizon, 7)`` giving each tick its own chunk of
absolute targets (NaN where it has none), stored with the episode (``Timeline.plan``) and cut by
``sample_window(..., "planned")``. ``plan`` (``facet0_ros.expert_labels:plan_labels``) is the scripted
expert's plan for each tick's recorded state: labels that are a function of the state, whoever drove.
A source may carry a ``version()`` (a fingerprint of the code and settings its labels follow): the dataset
stores it, and labels of another version are made again.
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from facet0_policy.data.bag import Episode
from facet0_policy.data.sampling import Timeline
from facet0_sim.registry import PluginRegistry

ENTRY_POINT_GROUP = "facet0.label_sources"
EXECUTED = "executed"
LabelSource = Callable[[Path, Episode, Timeline, int], np.ndarray]


def _label_source(loaded: Any) -> LabelSource:
    if not callable(loaded):
        raise TypeError(f"is a {type(loaded).__name__}, expected a function "
                        "source(bag_dir, episode, timeline, horizon) -> (T, horizon, 7) array")
    return loaded


def label_sources(entry_points: Iterable[Any] | None = None) -> PluginRegistry[LabelSource]:
    """The registry of label sources (default: the installed packages' entry points)."""
    return PluginRegistry("label source", ENTRY_POINT_GROUP, _label_source, entry_points)


@lru_cache(maxsize=1)
def default_label_sources() -> PluginRegistry[LabelSource]:
    """The installed label sources (read once per process)."""
    return label_sources()


def label_version(name: str, registry: PluginRegistry[LabelSource] | None = None) -> str:
    """The version of label source ``name``'s labels ("" for "executed" or a source without ``version()``)."""
    if name == EXECUTED:
        return ""
    version = getattr((registry or default_label_sources()).get(name), "version", None)
    return str(version()) if callable(version) else ""


def chunk_labels(name: str, bag_dir: Path, episode: Episode, timeline: Timeline, horizon: int,
                 registry: PluginRegistry[LabelSource] | None = None) -> np.ndarray | None:
    """(T, horizon, 7) float32 chunk labels of source ``name`` for one episode; None for "executed" (the timeline's
    own actions). ValueError if the source returns another shape; KeyError for an unknown name."""
    if name == EXECUTED:
        return None
    labels = np.asarray((registry or default_label_sources()).get(name)(bag_dir, episode, timeline, horizon),
                        np.float32)
    if labels.shape != (timeline.ticks, horizon, 7):
        raise ValueError(f"label source {name!r} returned shape {labels.shape} for {episode.name}, expected "
                         f"{(timeline.ticks, horizon, 7)}")
    return labels
