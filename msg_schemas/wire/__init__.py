"""The wire codecs: every message payload the cell's nodes exchange, as typed dataclasses, encoded to plain
message fields and decoded from any object with the message's fields (rclpy, rosbags, mcap-ros2).

Light: loads numpy, yaml and the contract, never rclpy, ROS message packages, mujoco or torch.
:mod:`facet0_ros.plumbing.messages` turns the encoders' fields into rclpy messages.
"""
from msg_schemas.wire.chunk import (
    COARSE_CHUNK,
    REFINED_CHUNK,
    ChunkError,
    decode_chunk,
    decode_target,
    encode_chunk,
    encode_target,
)
from msg_schemas.wire.demo import (
    INTERVENTION,
    INTERVENTION_REASONS,
    PERTURBATION,
    Intervention,
    Perturbation,
    decode_intervention,
    decode_perturbation,
    encode_intervention,
    encode_mark,
    encode_perturbation,
)
from msg_schemas.wire.expert import (
    EXPERT_VIEW,
    ExpertView,
    ExpertViewError,
    decode_expert_view,
    encode_expert_view,
)
from msg_schemas.wire.fields import (
    ArrayDim,
    Float64ArrayFields,
    StatusFields,
    TrajectoryFields,
    status_values,
)
from msg_schemas.wire.safety import (
    STOP_FT_FAULT,
    STOP_REQUESTED,
    STOP_RESET_SERVICE,
    STOP_SERVICE,
    STOP_STATE,
    StopState,
    decode_stop_state,
    encode_stop_state,
)
from msg_schemas.wire.task import (
    ABORT_SERVICE,
    INSTRUCTION,
    JUDGE,
    RESET_SERVICE,
    START_SERVICE,
    SUBGOAL,
    TARE_SERVICE,
    TASK_FRAMES,
    TRIAL,
    TRIAL_EVENTS,
    JudgeVerdict,
    ResetReply,
    SubgoalCommand,
    SubgoalResult,
    SubgoalStats,
    TaskFrames,
    TrialEvent,
    TrialMetrics,
    TrialRecord,
    decode_judge,
    decode_reset_reply,
    decode_subgoal,
    decode_task_frames,
    decode_trial_event,
    decode_trial_record,
    encode_judge,
    encode_reset_reply,
    encode_subgoal,
    encode_task_frames,
    encode_trial_event,
)

__all__ = [
    "ABORT_SERVICE", "COARSE_CHUNK", "PERTURBATION", "Perturbation", "decode_perturbation", "encode_perturbation",
    "INTERVENTION", "INTERVENTION_REASONS", "Intervention", "decode_intervention", "encode_intervention", "encode_mark",
    "REFINED_CHUNK", "EXPERT_VIEW", "INSTRUCTION", "JUDGE", "RESET_SERVICE",
    "START_SERVICE", "SUBGOAL",
    "STOP_FT_FAULT", "STOP_REQUESTED",
    "STOP_RESET_SERVICE", "STOP_SERVICE", "STOP_STATE", "TARE_SERVICE", "TASK_FRAMES", "TRIAL", "TRIAL_EVENTS",
    "ArrayDim", "ChunkError", "ExpertView", "ExpertViewError", "Float64ArrayFields", "JudgeVerdict", "ResetReply",
    "StatusFields", "StopState", "SubgoalCommand", "SubgoalResult", "SubgoalStats", "TaskFrames", "TrajectoryFields",
    "TrialEvent", "TrialMetrics", "TrialRecord",
    "decode_chunk", "decode_expert_view", "decode_judge", "decode_reset_reply", "decode_subgoal", "decode_target",
    "decode_stop_state", "decode_task_frames", "decode_trial_event", "decode_trial_record",
    "encode_chunk", "encode_expert_view", "encode_judge", "encode_reset_reply", "encode_subgoal", "encode_target",
    "encode_stop_state", "encode_task_frames", "encode_trial_event", "status_values",
]
