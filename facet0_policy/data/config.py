"""How samples are cut from an episode: history and horizon lengths, the wrench max gap and the skew tolerances."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from facet0_policy.fields import check_known_fields
from facet0_policy.interface import DATA_RATE_HZ, HORIZON, VIEWS
from msg_schemas.params import load_params_file
from msg_schemas.share import params_dir

# What a target row's action is (facet0_policy.data.sampling.sample_window): the executed target, the pose
# reached, or the label source's chunk for the tick
ACTION_TARGETS = ("commanded", "reached", "planned")
CONTROL_PERIOD_S = 1.0 / 200.0  # s, the 200 Hz controller's period (the state and wrench streams' rate)
_POLICY_NODE = "coarse_policy"  # the node whose params file holds the assembler's history settings


def policy_params() -> dict[str, Any]:
    """The coarse policy node's parameters as ``params/coarse_policy.yaml`` holds them (what the ROS assembler uses)."""
    return load_params_file(params_dir() / f"{_POLICY_NODE}.yaml", _POLICY_NODE)


@dataclass(frozen=True)
class SampleConfig:
    """How samples are cut from an episode; part of the store (a change rebuilds every episode).

    Args:
        history_length: K, ticks of wrench history, [1, 100].
        horizon: H, rows of the target chunk, [1, 1000].
        data_rate_hz: Hz, the data timeline (ticks at whole multiples of 1 / rate).
        wrench_max_gap_s: s, a tick whose latest wrench sample is older than this is masked, (0, 1]
            (the policy nodes' ``wrench_max_gap_s``: :meth:`from_params` reads it).
        image_tolerance_s: s, a sample whose latest frame of any view is older than this is rejected, (0, 1].
        state_tolerance_s: s, ... whose latest TCP pose or gripper state is older than this, (0, 1].
        wrench_tolerance_s: s, ... whose latest wrench is older than this, (0, 1].
        views: the camera views, in order.
        labels: what a target row's action is: "executed" (the target the safety operator applied, as the bag
            recorded it) or the name of a label source (entry-point group ``facet0.label_sources``:
            "plan", the scripted expert's plan for each tick's recorded state; :mod:`facet0_policy.data.labels`).
        label_version: the label source's version its episodes were labelled with (``dataset build`` sets it
            from :func:`facet0_policy.data.labels.label_version`): an episode labelled by another version of the
            source, an expert since changed, is labelled again.
    """

    history_length: int = 10
    horizon: int = HORIZON
    data_rate_hz: float = DATA_RATE_HZ
    wrench_max_gap_s: float = 0.02
    image_tolerance_s: float = 1.5 / DATA_RATE_HZ
    state_tolerance_s: float = 2.0 * CONTROL_PERIOD_S
    wrench_tolerance_s: float = 2.0 * CONTROL_PERIOD_S
    views: tuple[str, ...] = VIEWS
    labels: str = "executed"
    label_version: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "views", tuple(self.views))
        if not 1 <= self.history_length <= 100:
            raise ValueError(f"SampleConfig.history_length = {self.history_length}, allowed [1, 100]")
        if not 1 <= self.horizon <= 1000:
            raise ValueError(f"SampleConfig.horizon = {self.horizon}, allowed [1, 1000]")
        if not (math.isfinite(self.data_rate_hz) and 1.0 <= self.data_rate_hz <= 1000.0):
            raise ValueError(f"SampleConfig.data_rate_hz = {self.data_rate_hz} Hz, allowed [1, 1000]")
        for name in ("wrench_max_gap_s", "image_tolerance_s", "state_tolerance_s", "wrench_tolerance_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 < value <= 1.0):
                raise ValueError(f"SampleConfig.{name} = {value} s, allowed (0, 1]")
        if not self.views or len(set(self.views)) != len(self.views):
            raise ValueError(f"SampleConfig.views = {self.views}, expected distinct view names")
        if not self.labels or not self.labels.replace("-", "_").isidentifier():
            raise ValueError(f"SampleConfig.labels = {self.labels!r}, expected 'executed' or a label source's name")

    @classmethod
    def from_params(cls, **overrides: Any) -> SampleConfig:
        """The defaults with the K, H and wrench max gap of the policy nodes' params file, then ``overrides``."""
        params = policy_params()
        values = {"history_length": int(params["wrench_history_length"]),
                  "wrench_max_gap_s": float(params["wrench_max_gap_s"]), "horizon": int(params["horizon"])}
        return cls(**{**values, **overrides})

    @property
    def row_period_s(self) -> float:
        return 1.0 / self.data_rate_hz

    def to_dict(self) -> dict[str, Any]:
        return {**dataclasses.asdict(self), "views": list(self.views)}

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> SampleConfig:
        check_known_fields(cls, raw)
        return cls(**{**raw, "views": tuple(raw.get("views", VIEWS))})
