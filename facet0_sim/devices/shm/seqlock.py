"""The seqlock record: a single-writer, many-reader numpy record in shared memory that never reads torn."""
from __future__ import annotations

import os
import time
from typing import Any, Mapping

import numpy as np

_SPINS_BEFORE_YIELD = 8


class SeqlockTimeout(RuntimeError):
    """No consistent copy of a record within the read timeout (writer stuck mid-write or died)."""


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
