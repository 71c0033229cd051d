"""The drivers' side: clients that attach to a server's segment by name and act as the cell's devices."""
from __future__ import annotations

import _posixshmem  # CPython's shm_open, as multiprocessing.shared_memory uses it; see _Attachment
import dataclasses
import mmap
import os
import time
from typing import Any, Self

import numpy as np

from facet0_sim.devices.inprocess import DeviceSet, checked_opening, checked_torque
from facet0_sim.devices.interfaces import ArmState, FrameSet, GripperState, WrenchSample
from facet0_sim.devices.layout import HEADER_DTYPE, CellLayout
from facet0_sim.devices.shm.segment import DeviceDisconnected, SegmentView, checked_name
from facet0_sim.devices.shm.seqlock import SeqlockRecord
from facet0_sim.devices.shm.signals import SampleSignal


def _sample_from(sample_type: type, snapshot: np.ndarray) -> Any:
    """The state dataclass from a record copy: float scalars -> float, uint8 flags -> bool, arrays as is."""
    values = {}
    for field in dataclasses.fields(sample_type):
        value = snapshot[field.name]
        if value.ndim:
            values[field.name] = value
        else:
            values[field.name] = bool(value) if value.dtype.kind == "u" else float(value)
    return sample_type(**values)


class _Attachment:
    """A client's mapping of a server's segment, opened without registering it with resource_tracker.

    ``SharedMemory(name)`` registers every attached segment with the process's resource tracker,
    which unlinks it when that process exits: a driver exiting would destroy the sim's segment.
    Unregistering afterwards is no cure where the tracker is shared (spawned children share their
    parent's tracker, so it would drop the server's own registration). So a client opens the segment
    with shm_open + mmap, as SharedMemory does, minus the registration (Python 3.13's track=False).
    """

    def __init__(self, name: str, attach_timeout: float) -> None:
        self.name = checked_name(name)
        deadline = time.monotonic() + attach_timeout
        while True:
            failure = self._try_open()
            if failure is None:
                return
            if time.monotonic() > deadline:
                raise failure
            time.sleep(0.005)

    def _try_open(self) -> Exception | None:
        try:
            fd = _posixshmem.shm_open("/" + self.name, os.O_RDWR, mode=0o600)
        except FileNotFoundError:
            return FileNotFoundError(f"no segment /dev/shm/{self.name}: is a ShmCellServer running under this name?")
        try:
            size = os.fstat(fd).st_size
            if size < HEADER_DTYPE.itemsize:
                return ValueError(f"segment {self.name!r}: {size} bytes, too small for a cell header")
            self._mmap = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        header = np.ndarray((), dtype=HEADER_DTYPE, buffer=self._mmap, offset=0)
        try:
            layout = CellLayout.from_header(header)
        except ValueError as error:  # the server may still be filling the segment in
            del header
            self._mmap.close()
            return ValueError(f"segment {self.name!r} is not a ready Facet-0 cell segment: {error}")
        del header
        if layout.size() > size:
            self._mmap.close()
            return ValueError(f"segment {self.name!r}: {size} bytes, its layout needs {layout.size()}")
        self.segment = SegmentView(self._mmap, layout)
        return None

    @property
    def closed(self) -> bool:
        return self._mmap.closed

    def close(self) -> None:
        if self._mmap.closed:
            return
        self.segment.release()
        self._mmap.close()


class _ShmClient:
    """Shared part of the clients: attach by name, read one state record, staleness, detach.

    Args:
        name: the server's segment name (``ShmCellServer.name``).
        attach_timeout: s to wait for the segment to appear and be ready (drivers may start first).
        read_timeout: s a read may retry before SeqlockTimeout.
    """

    _state_record: str
    _channel: str

    def __init__(self, name: str, *, attach_timeout: float = 2.0, read_timeout: float = 0.05) -> None:
        for field, value in (("attach_timeout", attach_timeout), ("read_timeout", read_timeout)):
            if not 0.0 <= value <= 60.0:
                raise ValueError(f"{field}: {value} s, allowed [0, 60]")
        self._read_timeout = read_timeout
        self._attachment = _Attachment(name, attach_timeout)
        self._segment = self._attachment.segment
        self._signal: SampleSignal | None = None

    @property
    def name(self) -> str:
        return self._attachment.name

    @property
    def read_retries(self) -> int:
        """Failed seqlock attempts of this client's state reads so far (contention diagnostics)."""
        return self._record(self._state_record).retries

    def staleness(self) -> float:
        """Age of the latest published sample, s of host (CLOCK_MONOTONIC) time; grows if the sim stalls."""
        host_time, _ = self._record(self._state_record).read(self._read_timeout, field="host_time")
        return time.monotonic() - float(host_time)

    def wait_for_sample(self, timeout: float) -> bool:
        """Block up to ``timeout`` s until the server publishes a new sample of this device; True if it did.

        The first call starts listening (a SampleSignal); samples published before it are not signalled.

        Raises:
            DeviceDisconnected: once this client is closed.
        """
        if self._attachment.closed:
            raise DeviceDisconnected(f"{type(self).__name__} of {self.name!r} is closed")
        if self._signal is None:
            self._signal = SampleSignal(self.name, self._channel)
        return self._signal.wait(timeout)

    def close(self) -> None:
        """Detach (the segment stays: only the server unlinks it) and stop listening; idempotent."""
        if self._signal is not None:
            self._signal.close()
        self._attachment.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _record(self, name: str) -> SeqlockRecord:
        if self._attachment.closed:
            raise ValueError(f"{type(self).__name__} of {self.name!r} is closed")
        if self._segment.closed():
            raise DeviceDisconnected(f"the server of segment {self.name!r} has closed")
        return self._segment.records[name]

    def _read_state(self) -> np.ndarray:
        snapshot, _ = self._record(self._state_record).read(self._read_timeout)
        return snapshot


class ShmArm(_ShmClient):
    """The cell's arm over shared memory (ArmDevice); the one process that commands the arm."""

    _state_record = "arm_state"
    _channel = "arm"

    def read_state(self) -> ArmState:
        return _sample_from(ArmState, self._read_state())

    def write_torque(self, torque: np.ndarray) -> None:
        """Command (7,) N·m on top of gravity compensation; the server applies it at its next period."""
        self._record("arm_command").write({"torque": checked_torque(torque)})


class ShmGripper(_ShmClient):
    """The cell's gripper over shared memory (GripperDevice)."""

    _state_record = "gripper_state"
    _channel = "arm"

    def read_state(self) -> GripperState:
        return _sample_from(GripperState, self._read_state())

    def command(self, opening: float) -> None:
        """Command the opening [0 closed, 1 open]; the server applies it at its next period."""
        self._record("gripper_command").write({"opening": checked_opening(opening)})


class ShmFTSensor(_ShmClient):
    """The cell's wrist F/T sensor over shared memory (FTSensorDevice)."""

    _state_record = "ft_sample"
    _channel = "ft"

    def read(self) -> WrenchSample:
        return _sample_from(WrenchSample, self._read_state())


class ShmCameras(_ShmClient):
    """The cell's cameras over shared memory (CameraDevice): the latest published frame set."""

    _state_record = "frames"
    _channel = "frames"

    def view_names(self) -> tuple[str, ...]:
        return self._segment.layout.view_names

    def read_frames(self) -> FrameSet:
        snapshot = self._read_state()
        images = snapshot["images"]
        return FrameSet(
            stamp=float(snapshot["stamp"]),
            images={view: images[i] for i, view in enumerate(self._segment.layout.view_names)},
        )


def attach_cell_devices(name: str, *, attach_timeout: float = 2.0, read_timeout: float = 0.05) -> DeviceSet:
    """Attach all four clients to the segment ``name``; ``DeviceSet.close()`` detaches them."""
    options = {"attach_timeout": attach_timeout, "read_timeout": read_timeout}
    return DeviceSet(
        arm=ShmArm(name, **options),
        gripper=ShmGripper(name, **options),
        ft_sensor=ShmFTSensor(name, **options),
        cameras=ShmCameras(name, **options),
    )
