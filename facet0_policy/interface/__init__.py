"""The policy interface, the light layer the ROS nodes and the learned code share: no rclpy, mujoco, pinocchio or torch.

- :mod:`.chunk`: the chunk layout (H=50 rows x 13 columns, 7 executable, 15 Hz rows) and pure chunk helpers.
- :mod:`.observation`: :class:`PolicyObservation` (arrays only) and the data timeline its wrench history is sampled on.
- :mod:`.rotation`: quaternion -> matrix, ``log3`` (Pinocchio's, without pinocchio) and the 7-D kinematic state.
- :mod:`.normalization`: the per-field :class:`Normalizer` training and inference share.
- :mod:`.backend`: the :class:`Policy` protocol, :class:`BackendConfig` and the registry of backends by
  name, which packages join through the ``facet0.policy_backends`` entry-point group.
"""
from facet0_policy.interface.backend import (
    DEVICES,
    ENTRY_POINT_GROUP,
    BackendConfig,
    BackendEntry,
    BackendRegistry,
    MissingInput,
    Policy,
    default_backends,
    is_device,
    make_backend,
)
from facet0_policy.interface.chunk import (
    CHUNK_COLUMNS,
    CHUNK_WIDTH,
    DATA_RATE_HZ,
    EXECUTABLE_COLUMNS,
    HORIZON,
    ROW_PERIOD_S,
    WRENCH_COLUMNS,
    advance_chunk,
    check_chunk,
    check_layout,
    elapsed_rows,
)
from facet0_policy.interface.normalization import FIELD_WIDTHS, FieldStats, Normalizer
from facet0_policy.interface.observation import (
    KINEMATIC_STATE,
    VIEWS,
    WRENCH,
    PolicyObservation,
    WrenchRing,
    data_ticks,
)
from facet0_policy.interface.rotation import exp3, kinematic_state, log3, quaternion_matrix

__all__ = [
    "CHUNK_COLUMNS", "CHUNK_WIDTH", "DATA_RATE_HZ", "DEVICES", "ENTRY_POINT_GROUP", "EXECUTABLE_COLUMNS",
    "FIELD_WIDTHS", "HORIZON", "KINEMATIC_STATE", "ROW_PERIOD_S", "VIEWS", "WRENCH", "WRENCH_COLUMNS",
    "BackendConfig", "BackendEntry", "BackendRegistry", "FieldStats", "MissingInput", "Normalizer", "Policy",
    "PolicyObservation", "WrenchRing", "advance_chunk", "check_chunk", "check_layout", "data_ticks",
    "default_backends", "elapsed_rows", "exp3", "is_device", "kinematic_state", "log3", "make_backend",
    "quaternion_matrix",
]
