"""The shared-memory segment: session names, the view of its header and records, the owning CellSegment."""
from __future__ import annotations

import os
import re
import secrets
import weakref
from multiprocessing import resource_tracker, shared_memory
from typing import Any, Self

import numpy as np

from facet0_sim.devices.layout import HEADER_DTYPE, CellLayout
from facet0_sim.devices.shm.seqlock import SeqlockRecord

_NAME_PATTERN = re.compile(r"[A-Za-z0-9_.-]{1,200}")


class DeviceDisconnected(ConnectionError):
    """The server has closed the segment this client is attached to."""


def new_session_name(prefix: str = "facet0") -> str:
    """A segment name unique to this process and call: ``PREFIX_PID_HEX8``."""
    return f"{prefix}_{os.getpid()}_{secrets.token_hex(4)}"


def checked_name(name: str) -> str:
    """``name`` if it is a valid segment name (1..200 of [A-Za-z0-9_.-]); ValueError otherwise."""
    if not _NAME_PATTERN.fullmatch(name):
        raise ValueError(f"name: {name!r}, allowed 1..200 characters of [A-Za-z0-9_.-]")
    return name


class SegmentView:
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


def _destroy(shm: shared_memory.SharedMemory, segment: SegmentView) -> None:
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
        self.name = checked_name(new_session_name() if name is None else name)
        try:
            self._shm = shared_memory.SharedMemory(self.name, create=True, size=layout.size())
        except FileExistsError as error:
            raise FileExistsError(
                f"segment /dev/shm/{self.name} exists: another server runs under this name, or a killed one "
                "left it (remove the file)"
            ) from error
        self._segment = SegmentView(self._shm.buf, layout)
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
