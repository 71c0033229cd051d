"""Cross-process device transport: the cell's device states and commands as seqlock records in shared memory.

The sim process runs a ``ShmCellServer`` that owns one POSIX shared-memory segment (``/dev/shm/NAME``);
drivers in other processes attach ``ShmArm`` / ``ShmGripper`` / ``ShmFTSensor`` / ``ShmCameras`` by
that name and use them exactly as the in-process devices. Every record has a single writer (the
server for states and frames, one driver per command record) and any number of readers; a reader
never returns a torn sample (see ``SeqlockRecord``). The layouts are in ``facet0_sim.devices.layout``;
the protocol and the lifetime rules are in docs/devices.md.
"""
from __future__ import annotations

import dataclasses
import math
import mmap
import os
import re
import secrets
import select
import socket
import time
import weakref
from dataclasses import dataclass
from multiprocessing import resource_tracker, shared_memory
from typing import TYPE_CHECKING, Any, Mapping, Self

import _posixshmem  # CPython's shm_open, as multiprocessing.shared_memory uses it; see _Attachment
import numpy as np

from facet0_sim.devices.inprocess import DeviceSet, checked_opening, checked_torque, in_process_devices
from facet0_sim.devices.interfaces import ArmState, FrameSet, GripperState, WrenchSample
from facet0_sim.devices.layout import HEADER_DTYPE, CellLayout

if TYPE_CHECKING:
    from facet0_sim.cell import Cell

_NAME_PATTERN = re.compile(r"[A-Za-z0-9_.-]{1,200}")
_SPINS_BEFORE_YIELD = 8


class SeqlockTimeout(RuntimeError):
    """No consistent copy of a record within the read timeout (writer stuck mid-write or died)."""


class DeviceDisconnected(ConnectionError):
    """The server has closed the segment this client is attached to."""


def new_session_name(prefix: str = "facet0") -> str:
    """A segment name unique to this process and call: ``PREFIX_PID_HEX8``."""
    return f"{prefix}_{os.getpid()}_{secrets.token_hex(4)}"


def _checked_name(name: str) -> str:
    if not _NAME_PATTERN.fullmatch(name):
        raise ValueError(f"name: {name!r}, allowed 1..200 characters of [A-Za-z0-9_.-]")
    return name


class SeqlockRecord:
    """A single-writer, many-reader record of a fixed numpy dtype at an offset of a shared buffer.

    Write: counter -> odd, write the fields, stamp ``host_time``, counter -> next even. Read: take the
    counter; if odd the writer is mid-write, try again; else copy the record and take the counter
    again; the copy is consistent iff both counters are equal. The counter is an aligned uint64
    written with one store, and x86-64 keeps stores in order and loads in order (TSO), which is all
    the protocol needs; a weakly ordered CPU needs the same protocol with explicit fences (in C).

    Args:
        buffer: the shared buffer (the segment's memoryview or mmap).
        offset: byte offset of the record; 8-byte aligned.
        dtype: structured dtype whose first field is ``seq`` (<u8) and which has ``host_time`` (<f8).
        name: record name, for error messages.
    """

    def __init__(self, buffer: Any, offset: int, dtype: np.dtype, name: str) -> None:
        if dtype.names is None or dtype.names[0] != "seq" or dtype.fields["seq"][1] != 0:
            raise ValueError(f"dtype of record {name!r}: first field must be 'seq' at offset 0")
        self.name = name
        self.dtype = dtype
        self.retries = 0  # failed read attempts (writer mid-write or a write during the copy)
        self._record = np.ndarray((), dtype=dtype, buffer=buffer, offset=offset)
        self._seq = np.ndarray((), dtype="<u8", buffer=buffer, offset=offset)
        self._fields = {field: self._record[field] for field in dtype.names if field != "seq"}

    def sequence(self) -> int:
        """The counter: 0 before the first write, odd during a write, 2 x completed writes after."""
        return int(self._seq[()])

    def write(self, values: Mapping[str, Any]) -> int:
        """Write ``values`` (field -> value; fields left out keep their content); returns the new counter."""
        begin = (int(self._seq[()]) + 1) | 1  # odd even if a dead writer left the counter odd
        self._seq[()] = begin
        for field, value in values.items():
            self._fields[field][...] = value
        self._fields["host_time"][...] = time.monotonic()
        self._seq[()] = begin + 1
        return begin + 1

    def try_read(self, field: str | None = None) -> tuple[np.ndarray, int] | None:
        """One attempt: (a private copy of the record, or of one field; its counter), or None if torn."""
        before = int(self._seq[()])
        if before & 1:
            self.retries += 1
            return None
        copy = (self._record if field is None else self._fields[field]).copy()
        if int(self._seq[()]) != before:
            self.retries += 1
            return None
        return copy, before

    def read(self, timeout: float, field: str | None = None) -> tuple[np.ndarray, int]:
        """Retry ``try_read`` for up to ``timeout`` s; raises SeqlockTimeout with the stuck counter."""
        deadline = time.monotonic() + timeout
        attempt = 0
        while True:
            result = self.try_read(field)
            if result is not None:
                return result
            attempt += 1
            if attempt >= _SPINS_BEFORE_YIELD:
                if time.monotonic() > deadline:
                    raise SeqlockTimeout(
                        f"record {self.name!r}: no consistent copy after {attempt} attempts in "
                        f"{timeout * 1e3:.1f} ms (counter {self.sequence()}: an odd counter means the "
                        "writer stopped mid-write)"
                    )
                os.sched_yield()  # on a loaded machine the writer may need our core to finish

    def release(self) -> None:
        """Drop every view of the shared buffer so that it can be unmapped."""
        self._fields.clear()
        del self._record, self._seq


class _Segment:
    """The header and one SeqlockRecord per record of ``layout``, over one mapped buffer."""

    def __init__(self, buffer: Any, layout: CellLayout) -> None:
        self.layout = layout
        self.header = np.ndarray((), dtype=HEADER_DTYPE, buffer=buffer, offset=0)
        dtypes = layout.record_dtypes()
        self.records = {
            name: SeqlockRecord(buffer, offset, dtypes[name], name) for name, offset in layout.offsets().items()
        }

    def closed(self) -> bool:
        return bool(self.header["closed"])

    def release(self) -> None:
        for record in self.records.values():
            record.release()
        self.records.clear()
        del self.header


def _sample_values(sample: Any) -> dict[str, Any]:
    """A state dataclass as record values: record fields are named after the sample's fields."""
    return {field.name: getattr(sample, field.name) for field in dataclasses.fields(sample)}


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
        self.name = _checked_name(name)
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
        self.segment = _Segment(self._mmap, layout)
        return None

    @property
    def closed(self) -> bool:
        return self._mmap.closed

    def close(self) -> None:
        if self._mmap.closed:
            return
        self.segment.release()
        self._mmap.close()


SAMPLE_CHANNELS = ("arm", "ft", "frames")  # arm: arm + gripper states; ft: the F/T sample; frames: a frame set


def sample_address(name: str, channel: str) -> str:
    """The abstract UNIX socket address (Linux) at which a driver hears of new ``channel`` samples of ``name``."""
    if channel not in SAMPLE_CHANNELS:
        raise ValueError(f"channel: {channel!r}, allowed {SAMPLE_CHANNELS}")
    return f"\0{_checked_name(name)}.{channel}"


class SampleSignal:
    """Wakes a driver when the server publishes a new sample on ``channel``: a real driver's blocking receive.

    The server sends one datagram per publication to an abstract-namespace UNIX socket (no file to
    clean up; the address vanishes with the process) that this object binds; ``wait`` blocks until
    one arrives and drains any backlog (a driver behind by several samples reads only the latest).
    One listener per channel and segment, as one driver per device.

    Args:
        name: the server's segment name.
        channel: one of SAMPLE_CHANNELS.

    Raises:
        OSError: when another process already listens on this channel of this segment.
    """

    def __init__(self, name: str, channel: str) -> None:
        self.channel = channel
        self._socket = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        try:
            self._socket.bind(sample_address(name, channel))
        except OSError as error:
            self._socket.close()
            raise OSError(f"cannot listen for {channel!r} samples of segment {name!r}: {error} "
                          f"(is another driver attached to this device?)") from error
        self._socket.setblocking(False)

    def wait(self, timeout: float) -> bool:
        """Block up to ``timeout`` s for a new sample; True if at least one was signalled.

        Raises:
            DeviceDisconnected: once closed (also when closed from another thread while waiting), so
                a loop around ``wait`` ends instead of spinning on a dead socket.
        """
        try:
            ready, _, _ = select.select([self._socket], [], [], timeout)
        except (OSError, ValueError):  # a closed socket: fileno() is -1
            raise DeviceDisconnected(f"the {self.channel!r} sample signal is closed") from None
        if not ready:
            return False
        while True:
            try:
                self._socket.recv(64)
            except OSError:  # BlockingIOError: drained
                return True

    def close(self) -> None:
        """Stop listening; ``wait`` raises DeviceDisconnected from now on; idempotent."""
        self._socket.close()


class _SampleNotifier:
    """The server's side of SampleSignal: one datagram per publication, never blocking, never failing."""

    def __init__(self, name: str) -> None:
        self._socket = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._socket.setblocking(False)
        self._addresses = {channel: sample_address(name, channel) for channel in SAMPLE_CHANNELS}

    def notify(self, channel: str) -> None:
        try:
            self._socket.sendto(b"\x01", self._addresses[channel])
        except OSError:  # nobody listens (ConnectionRefused/FileNotFound) or the listener is behind (full)
            pass

    def close(self) -> None:
        self._socket.close()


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


@dataclass(frozen=True)
class ShmServerConfig:
    """How the server publishes frames and guards the torque command.

    Args:
        frame_period: device time between published frame sets, s (1/15: the 15 Hz cameras);
            rendering every control period would cost more than the period itself.
        torque_timeout: device time without a fresh torque command after which the server commands
            zero torque (the arm then only holds itself against gravity), s; None holds the last
            command forever, as the ArmDevice protocol states.
    """

    frame_period: float = 1.0 / 15.0
    torque_timeout: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.frame_period) and 0.0 < self.frame_period <= 10.0):
            raise ValueError(f"frame_period: {self.frame_period} s, allowed (0, 10]")
        if self.torque_timeout is not None and not (
            math.isfinite(self.torque_timeout) and 0.0 < self.torque_timeout <= 10.0
        ):
            raise ValueError(f"torque_timeout: {self.torque_timeout} s, allowed (0, 10] or None")


@dataclass(frozen=True)
class ServerHealth:
    """Counters of a server, for the sim node's diagnostics.

    Args:
        publishes: state publications (one per control period).
        frames_published: frame sets published.
        arm_commands / gripper_commands: fresh commands applied.
        rejected_commands: commands refused as malformed (non-finite, out of range); the last good one holds.
        torque_timeouts: times the torque watchdog zeroed a stale command.
        arm_command_age: device time since the last fresh torque command, s (inf before the first).
    """

    publishes: int
    frames_published: int
    arm_commands: int
    gripper_commands: int
    rejected_commands: int
    torque_timeouts: int
    arm_command_age: float


def _destroy(shm: shared_memory.SharedMemory, segment: _Segment) -> None:
    """Mark the segment closed for attached clients, unmap it and unlink it, unlinking even on error."""
    try:
        segment.header["closed"] = 1
        segment.release()
        shm.close()
    finally:
        try:
            shm.unlink()
        except FileNotFoundError:  # removed from outside (rm, or a tracker that was not ours)
            resource_tracker.unregister(shm._name, "shared_memory")


class CellSegment:
    """The owning side of one segment: creates it, exposes its records, marks it closed and unlinks it.

    Created tracked by the resource tracker (which unlinks it should this process die); unlinked by
    ``close()``, the context manager or at interpreter exit. Clients can attach once ``open()`` has
    written the header.

    Args:
        layout: the record layout.
        name: segment name clients attach by; None -> ``new_session_name()``.
    """

    def __init__(self, layout: CellLayout, name: str | None = None) -> None:
        self.layout = layout
        self.name = _checked_name(new_session_name() if name is None else name)
        try:
            self._shm = shared_memory.SharedMemory(self.name, create=True, size=layout.size())
        except FileExistsError as error:
            raise FileExistsError(
                f"segment /dev/shm/{self.name} exists: another server runs under this name, or a killed one "
                "left it (remove the file)"
            ) from error
        self._segment = _Segment(self._shm.buf, layout)
        self._finalizer = weakref.finalize(self, _destroy, self._shm, self._segment)

    @property
    def records(self) -> dict[str, SeqlockRecord]:
        """Record name -> record (the layout's names); empty once closed."""
        return self._segment.records

    @property
    def closed(self) -> bool:
        return not self._finalizer.alive

    def open(self) -> None:
        """Write the header (magic last): from here on clients may attach."""
        self.layout.write_header(self._segment.header, os.getpid())

    def close(self) -> None:
        """Mark closed, unmap, unlink; idempotent."""
        self._finalizer()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


class ShmCellServer:
    """Serves a Cell's devices over a shared-memory segment; the sim process owns and steps it.

    Per control period ``step()`` applies the latest commands, advances the cell one control period
    and publishes the device states (frames every ``frame_period``). The constructor publishes a
    first full set before clients can attach, so a client never sees an empty record. The server
    owns the ``CellSegment``: ``close()``, the context manager (also on an exception) or interpreter
    exit unlink it; nothing is left in /dev/shm after any of them.

    Args:
        cell: the simulated cell.
        name: segment name clients attach by; None -> ``new_session_name()``.
        config: frame rate and torque watchdog.
    """

    def __init__(self, cell: Cell, name: str | None = None, config: ShmServerConfig = ShmServerConfig()) -> None:
        self._cell = cell
        self._devices = in_process_devices(cell)
        self._config = config
        frames = self._devices.cameras.read_frames()
        views = tuple(self._devices.cameras.view_names())
        height, width, _ = frames.images[views[0]].shape
        self._layout = CellLayout(view_names=views, height=int(height), width=int(width))
        self._segment = CellSegment(self._layout, name)
        self._notifier = _SampleNotifier(self._segment.name)
        self._records = self._segment.records
        self._counts = dict.fromkeys(("publishes", "frames", "arm", "gripper", "rejected", "timeouts"), 0)
        self._arm_seq = self._gripper_seq = 0
        self._last_torque_time: float | None = None
        self._torque_zeroed = False
        self._next_frame_time = cell.time
        try:
            self._publish_states()
            self.publish_frames(frames)
            self._segment.open()
        except BaseException:
            self.close()
            raise

    @property
    def name(self) -> str:
        """The segment name to give clients."""
        return self._segment.name

    @property
    def layout(self) -> CellLayout:
        return self._layout

    @property
    def closed(self) -> bool:
        return self._segment.closed

    def step(self) -> None:
        """One control period: apply the latest commands, advance ``cell.substeps`` physics steps, publish."""
        self.apply_commands()
        self._cell.step(self._cell.substeps)
        self.publish()

    def apply_commands(self) -> None:
        """Apply each command record written since the last call; run the torque watchdog."""
        self._check_open()
        arm = self._records["arm_command"].try_read()
        if arm is not None and arm[1] != self._arm_seq:
            self._arm_seq = arm[1]
            if self._apply(self._devices.arm.write_torque, arm[0]["torque"], "arm"):
                self._last_torque_time, self._torque_zeroed = self._cell.time, False
        gripper = self._records["gripper_command"].try_read()
        if gripper is not None and gripper[1] != self._gripper_seq:
            self._gripper_seq = gripper[1]
            self._apply(self._devices.gripper.command, float(gripper[0]["opening"]), "gripper")
        self._watch_torque()

    def _apply(self, command: Any, value: Any, count: str) -> bool:
        try:
            command(value)
        except ValueError:  # a malformed command from a foreign writer: keep the last good one
            self._counts["rejected"] += 1
            return False
        self._counts[count] += 1
        return True

    def _watch_torque(self) -> None:
        timeout = self._config.torque_timeout
        if timeout is None or self._last_torque_time is None or self._torque_zeroed:
            return
        if self._cell.time - self._last_torque_time > timeout:
            self._devices.arm.write_torque(np.zeros(7))
            self._torque_zeroed = True
            self._counts["timeouts"] += 1

    def publish(self) -> None:
        """Publish the arm, gripper and F/T states; and a frame set when one is due."""
        self._check_open()
        self._publish_states()
        if self._cell.time >= self._next_frame_time - 1e-9:
            self.publish_frames()

    def reset(self, seed: int) -> None:
        """Reset the cell (``cell.reset(seed)``) and publish its new states and frames at once.

        Device time restarts with the cell; the frame schedule and the torque watchdog's clock restart with it.
        """
        self._check_open()
        self._cell.reset(seed)
        self._next_frame_time = self._cell.time
        if self._last_torque_time is not None:  # the watchdog keeps guarding a command the cell still holds
            self._last_torque_time = self._cell.time
        self._publish_states()
        self.publish_frames()

    def _publish_states(self) -> None:
        devices = self._devices
        self._records["arm_state"].write(_sample_values(devices.arm.read_state()))
        self._records["gripper_state"].write(_sample_values(devices.gripper.read_state()))
        self._records["ft_sample"].write(_sample_values(devices.ft_sensor.read()))
        self._counts["publishes"] += 1
        self._notifier.notify("arm")
        self._notifier.notify("ft")

    def publish_frames(self, frames: FrameSet | None = None) -> None:
        """Render (or take ``frames``) and publish a frame set now.

        Frames fall due on a fixed grid of ``frame_period`` (at the first control period at or past
        each grid point), so the average rate is exactly 1 / frame_period even when the period is
        not a whole number of control periods; an extra call does not shift the grid.
        """
        self._check_open()
        frames = self._devices.cameras.read_frames() if frames is None else frames
        images = np.stack([frames.images[view] for view in self._layout.view_names])
        self._records["frames"].write({"stamp": frames.stamp, "images": images})
        while self._next_frame_time <= frames.stamp + 1e-9:
            self._next_frame_time += self._config.frame_period
        self._counts["frames"] += 1
        self._notifier.notify("frames")

    def health(self) -> ServerHealth:
        counts = self._counts
        last = self._last_torque_time
        return ServerHealth(
            publishes=counts["publishes"],
            frames_published=counts["frames"],
            arm_commands=counts["arm"],
            gripper_commands=counts["gripper"],
            rejected_commands=counts["rejected"],
            torque_timeouts=counts["timeouts"],
            arm_command_age=math.inf if last is None else self._cell.time - last,
        )

    def close(self) -> None:
        """Mark the segment closed, unmap and unlink it; idempotent."""
        self._notifier.close()
        self._segment.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _check_open(self) -> None:
        if self.closed:
            raise ValueError(f"ShmCellServer {self.name!r} is closed")
