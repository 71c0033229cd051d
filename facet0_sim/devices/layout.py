"""Fixed numpy record layouts of the cell's shared-memory segment (header, state and command records)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from facet0_sim.devices.interfaces import ARM_DOF

MAGIC = b"FACET0SH"
LAYOUT_VERSION = 1
MAX_VIEWS = 8
VIEW_NAME_BYTES = 32
RECORD_ALIGN = 64  # one cache line: the client-written command records never share a line with state

# Every record starts with a uint64 seqlock counter ``seq`` (odd while its writer is mid-write) and
# carries ``host_time``: CLOCK_MONOTONIC (time.monotonic(), s) when it was written, comparable
# across processes on one machine; staleness is measured against it.
_SEQ = ("seq", "<u8")
_HOST_TIME = ("host_time", "<f8")

HEADER_DTYPE = np.dtype(
    [
        ("magic", "S8"),  # written last by the server: a client that reads MAGIC sees a full segment
        ("version", "<u4"),
        ("n_views", "<u4"),
        ("height", "<u4"),
        ("width", "<u4"),
        ("server_pid", "<i8"),
        ("closed", "<u8"),  # 1 once the server has closed: clients then raise DeviceDisconnected
        ("view_names", f"S{VIEW_NAME_BYTES}", (MAX_VIEWS,)),
    ],
    align=True,
)

ARM_STATE_DTYPE = np.dtype(
    [
        _SEQ,
        _HOST_TIME,
        ("stamp", "<f8"),  # device (sim) time, s
        ("position", "<f8", (ARM_DOF,)),  # rad
        ("velocity", "<f8", (ARM_DOF,)),  # rad/s
        ("effort", "<f8", (ARM_DOF,)),  # N·m, excluding the arm's own gravity compensation
    ],
    align=True,
)

GRIPPER_STATE_DTYPE = np.dtype(
    [
        _SEQ,
        _HOST_TIME,
        ("stamp", "<f8"),  # s
        ("width", "<f8"),  # m
        ("opening", "<f8"),  # [0 closed, 1 open]
        ("grasping", "<u8"),  # 0 / 1
    ],
    align=True,
)

FT_SAMPLE_DTYPE = np.dtype(
    [
        _SEQ,
        _HOST_TIME,
        ("stamp", "<f8"),  # s
        ("force", "<f8", (3,)),  # N, sensor frame
        ("torque", "<f8", (3,)),  # N·m, sensor frame
        ("saturated", "<u8"),  # 0 / 1
    ],
    align=True,
)

ARM_COMMAND_DTYPE = np.dtype(
    [_SEQ, _HOST_TIME, ("torque", "<f8", (ARM_DOF,))],  # N·m on top of gravity compensation
    align=True,
)

GRIPPER_COMMAND_DTYPE = np.dtype(
    [_SEQ, _HOST_TIME, ("opening", "<f8")],  # [0 closed, 1 open]
    align=True,
)


def frames_dtype(n_views: int, height: int, width: int) -> np.dtype:
    """The image record: seq, host_time, stamp (s) and ``images``: (n_views, height, width, 3) uint8."""
    return np.dtype(
        [_SEQ, _HOST_TIME, ("stamp", "<f8"), ("images", "u1", (n_views, height, width, 3))],
        align=True,
    )


def _aligned(offset: int) -> int:
    return -(-offset // RECORD_ALIGN) * RECORD_ALIGN


@dataclass(frozen=True)
class CellLayout:
    """Where each record of one cell's segment lies; derived from the camera views alone.

    Args:
        view_names: camera view names in image-record order (1..MAX_VIEWS, each < 32 bytes ASCII).
        height: image height, px.
        width: image width, px.
    """

    view_names: tuple[str, ...]
    height: int
    width: int

    def __post_init__(self) -> None:
        if not 1 <= len(self.view_names) <= MAX_VIEWS:
            raise ValueError(f"view_names: {len(self.view_names)} views, allowed 1..{MAX_VIEWS}")
        for view in self.view_names:
            if not view or not view.isascii() or len(view) >= VIEW_NAME_BYTES:
                raise ValueError(f"view_names: {view!r} must be 1..{VIEW_NAME_BYTES - 1} ASCII characters")
        if len(set(self.view_names)) != len(self.view_names):
            raise ValueError(f"view_names: {self.view_names} has duplicates")
        for field, value in (("height", self.height), ("width", self.width)):
            if not 1 <= value <= 4096:
                raise ValueError(f"{field}: {value} px, allowed 1..4096")

    def record_dtypes(self) -> dict[str, np.dtype]:
        """Record name -> dtype, in segment order after the header."""
        return {
            "arm_state": ARM_STATE_DTYPE,
            "gripper_state": GRIPPER_STATE_DTYPE,
            "ft_sample": FT_SAMPLE_DTYPE,
            "frames": frames_dtype(len(self.view_names), self.height, self.width),
            "arm_command": ARM_COMMAND_DTYPE,
            "gripper_command": GRIPPER_COMMAND_DTYPE,
        }

    def offsets(self) -> dict[str, int]:
        """Record name -> byte offset in the segment (the header sits at 0); each 64-byte aligned."""
        offsets, cursor = {}, _aligned(HEADER_DTYPE.itemsize)
        for name, dtype in self.record_dtypes().items():
            offsets[name] = cursor
            cursor = _aligned(cursor + dtype.itemsize)
        return offsets

    def size(self) -> int:
        """Total segment size, bytes."""
        name, dtype = list(self.record_dtypes().items())[-1]
        return _aligned(self.offsets()[name] + dtype.itemsize)

    def write_header(self, header: np.ndarray, server_pid: int) -> None:
        """Fill a HEADER_DTYPE view, magic last so that a reader never trusts a half-written header."""
        header["version"] = LAYOUT_VERSION
        header["n_views"] = len(self.view_names)
        header["height"] = self.height
        header["width"] = self.width
        header["server_pid"] = server_pid
        header["closed"] = 0
        names = np.zeros(MAX_VIEWS, dtype=f"S{VIEW_NAME_BYTES}")
        names[: len(self.view_names)] = [v.encode("ascii") for v in self.view_names]
        header["view_names"] = names
        header["magic"] = MAGIC

    @classmethod
    def from_header(cls, header: np.ndarray) -> CellLayout:
        """Rebuild the layout a server wrote; raises ValueError on a foreign or newer segment."""
        magic = header["magic"].item()
        if magic != MAGIC:
            raise ValueError(f"magic {magic!r} is not {MAGIC!r}")
        if int(header["version"]) != LAYOUT_VERSION:
            raise ValueError(f"layout version {int(header['version'])}, this client reads {LAYOUT_VERSION}")
        n_views = int(header["n_views"])
        names = tuple(v.decode("ascii") for v in header["view_names"][:n_views].tolist())
        return cls(view_names=names, height=int(header["height"]), width=int(header["width"]))
