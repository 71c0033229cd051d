"""Sample signals: the server wakes a driver per publication with a datagram on an abstract UNIX socket."""
from __future__ import annotations

import select
import socket

from facet0_sim.devices.shm.segment import DeviceDisconnected, checked_name

SAMPLE_CHANNELS = ("arm", "ft", "frames")  # arm: arm + gripper states; ft: the F/T sample; frames: a frame set


def sample_address(name: str, channel: str) -> str:
    """The abstract UNIX socket address (Linux) at which a driver hears of new ``channel`` samples of ``name``."""
    if channel not in SAMPLE_CHANNELS:
        raise ValueError(f"channel: {channel!r}, allowed {SAMPLE_CHANNELS}")
    return f"\0{checked_name(name)}.{channel}"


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


class SampleNotifier:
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
