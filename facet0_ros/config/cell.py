"""The whole cell's parameters, loaded from one folder of params files: what every mode runs.

Realtime passes ``params/<node>.yaml`` to each process (``params/cell.yaml``), lockstep gives each
in-process node the same file's values, and the plain-Python loop builds its cores from
:class:`CellParams`; so a recording made in one mode meets the same configuration in another.
"""
from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from facet0_policy.presets import ResolvedPolicy
from facet0_ros.config.arm_driver import ArmDriverConfig
from facet0_ros.config.camera_driver import CameraDriverConfig
from facet0_ros.config.cell_sim import CellSimConfig
from facet0_ros.config.coarse_policy import CoarsePolicyConfig
from facet0_ros.config.ft_driver import FTDriverConfig
from facet0_ros.config.hybrid_controller import HybridControllerNodeConfig
from facet0_ros.config.refinement_expert import RefinementConfig
from facet0_ros.config.safety_operator import SafetyOperatorNodeConfig
from facet0_ros.config.task_supervisor import TaskSupervisorConfig
from msg_schemas.params import ParamSchema, load_config, load_params_file, schema_of
from msg_schemas.share import params_dir


@dataclass(frozen=True)
class CellParams:
    """Each node's config, by node name (the field names are the node names)."""

    cell_sim: CellSimConfig
    arm_driver: ArmDriverConfig
    ft_driver: FTDriverConfig
    camera_driver: CameraDriverConfig
    coarse_policy: CoarsePolicyConfig
    refinement_expert: RefinementConfig
    safety_operator: SafetyOperatorNodeConfig
    hybrid_controller: HybridControllerNodeConfig
    task_supervisor: TaskSupervisorConfig

    @staticmethod
    def node_names() -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(CellParams))

    @staticmethod
    def schema(node: str) -> ParamSchema:
        """The parameter schema of ``node`` (the same one the node declares)."""
        return schema_of(node, _config_type(node))

    @classmethod
    def load(cls, directory: Path | str | None = None) -> CellParams:
        """Every node's config from ``directory/<node>.yaml`` (default: the shipped ``params/``).

        Raises:
            ParameterError: naming the file, the node, the key and the allowed range.
        """
        folder = Path(directory) if directory is not None else params_dir()
        return cls(**{node: load_config(_config_type(node), cls.schema(node), folder / f"{node}.yaml")
                      for node in cls.node_names()})

    def for_task(self, task: str, **backends: str) -> CellParams:
        """These configs with ``task`` set on every node that names one (as the lockstep and realtime runs
        pass it), and optionally another backend per policy node (``coarse_policy="scripted"``)."""
        replaced = {node: dataclasses.replace(getattr(self, node), task=task)
                    for node in ("cell_sim", "task_supervisor", "coarse_policy", "refinement_expert")}
        for node, backend in backends.items():
            replaced[node] = dataclasses.replace(replaced[node], backend=backend)
        return dataclasses.replace(self, **replaced)

    def with_policy(self, policy: ResolvedPolicy) -> CellParams:
        """These configs with the policy nodes' ``backend`` and ``checkpoint`` from ``policy`` (a named policy)."""
        return dataclasses.replace(self, **{node: dataclasses.replace(getattr(self, node), **values)
                                            for node, values in policy_parameters(policy).items()})


def policy_parameters(policy: ResolvedPolicy) -> dict[str, dict[str, Any]]:
    """The policy nodes' parameters a named policy sets: node -> {"backend", "checkpoint"} (and the coarse node's
    "execution_horizon_s" and "guidance_scale"). Every mode takes
    them from here: the plain loop (:meth:`CellParams.with_policy`), lockstep and realtime (node overrides)."""
    return {"coarse_policy": {"backend": policy.coarse_backend, "checkpoint": policy.coarse_checkpoint,
                              "execution_horizon_s": policy.execution_horizon_s,
                              "guidance_scale": policy.guidance_scale},
            "refinement_expert": {"backend": policy.refinement_backend, "checkpoint": policy.refinement_checkpoint}}


def _config_type(node: str) -> type:
    """The config class CellParams declares for ``node``."""
    types = typing.get_type_hints(CellParams)
    try:
        return types[node]
    except KeyError:
        raise KeyError(f"no node {node!r} in the cell; nodes: {list(types)}") from None


def file_values(node: str, directory: Path | str | None = None) -> dict[str, Any]:
    """The values ``<node>.yaml`` sets, as a node's ``parameter_overrides`` (what ``--params-file`` passes)."""
    folder = Path(directory) if directory is not None else params_dir()
    path = folder / f"{node}.yaml"
    values = load_params_file(path, node)
    CellParams.schema(node).validate(values, source=str(path))
    return values
