"""Shared-memory device transport: write and read cost per record, and seqlock retries under a live writer."""
from __future__ import annotations

import multiprocessing
import time
from typing import Callable

import numpy as np

from facet0_sim.cell import Cell, CellConfig
from facet0_sim.devices.layout import CellLayout
from facet0_sim.devices.shm.clients import ShmArm, ShmCameras
from facet0_sim.devices.shm.segment import CellSegment, new_session_name
from facet0_sim.devices.shm.server import ShmCellServer, ShmServerConfig

LAYOUT = CellLayout(view_names=("scene_left", "scene_right", "wrist"), height=96, width=96)
N_TIMED = 20_000
N_CONTENDED_READS = 20_000


def _arm_values(k: int) -> dict[str, object]:
    joints = np.full(7, float(k))
    return {"stamp": float(k), "position": joints, "velocity": joints, "effort": joints}


def _frame_values(k: int) -> dict[str, object]:
    return {"stamp": float(k), "images": np.full((3, 96, 96, 3), k % 256, dtype=np.uint8)}


def _us_per_call(call: Callable[[], object], n: int) -> float:
    start = time.perf_counter()
    for _ in range(n):
        call()
    return (time.perf_counter() - start) / n * 1e6


def _contended_reader(name: str, record: str, n_reads: int, results: multiprocessing.Queue) -> None:
    """Child process: ``n_reads`` client reads of one record; reports its seqlock retries."""
    client_type, read = (ShmArm, "read_state") if record == "arm_state" else (ShmCameras, "read_frames")
    with client_type(name) as client:
        results.put("ready")
        for _ in range(n_reads):
            getattr(client, read)()
        results.put(client.read_retries)


def _contention(segment: CellSegment, record: str, writer_period: float) -> tuple[float, float]:
    """(Retries, writes) per 1000 reads of ``record`` by another process while this one rewrites it
    every ``writer_period`` s (0: flat out). Writes per read tell how much the two really overlapped:
    on a loaded machine they may share a core and rarely run at the same instant."""
    values = _arm_values if record == "arm_state" else _frame_values
    context = multiprocessing.get_context("spawn")
    results = context.Queue()
    reader = context.Process(target=_contended_reader, args=(segment.name, record, N_CONTENDED_READS, results))
    reader.start()
    if results.get(timeout=60) != "ready":
        raise RuntimeError("the reader process did not attach")
    k, next_write = 0, time.perf_counter()
    while results.empty() and reader.is_alive():
        k += 1
        segment.records[record].write(values(k))
        next_write += writer_period
        pause = next_write - time.perf_counter()
        if pause > 0:
            time.sleep(pause)
    retries = results.get(timeout=60)
    reader.join(timeout=60)
    return retries / N_CONTENDED_READS * 1000.0, k / N_CONTENDED_READS * 1000.0


def _server_figures() -> list[tuple[str, float, str]]:
    """What serving a real Cell adds to each control period (physics excluded)."""
    cell = Cell(CellConfig())
    try:
        with ShmCellServer(cell, config=ShmServerConfig(frame_period=10.0)) as server:
            timed = (
                ("ShmCellServer.publish(), states only, real Cell", server.publish, 2_000),
                ("ShmCellServer.apply_commands(), no fresh command", server.apply_commands, 2_000),
                ("ShmCellServer.publish_frames() (render + write)", server.publish_frames, 100),
            )
            return [(figure, _us_per_call(call, n), "µs") for figure, call, n in timed]
    finally:
        cell.close()


def run() -> list[tuple[str, float, str]]:
    with CellSegment(LAYOUT, new_session_name("bench")) as segment:
        segment.records["arm_state"].write(_arm_values(0))
        segment.records["frames"].write(_frame_values(0))
        segment.open()
        arm_record, frame_record = segment.records["arm_state"], segment.records["frames"]
        arm_values, frame_values = _arm_values(1), _frame_values(1)
        with ShmArm(segment.name) as arm, ShmCameras(segment.name) as cameras:
            timed = (
                ("shm arm-state write (seqlock record)", lambda: arm_record.write(arm_values), N_TIMED),
                ("shm arm-state read (ShmArm.read_state)", arm.read_state, N_TIMED),
                ("shm 3-view 96x96 frame write", lambda: frame_record.write(frame_values), N_TIMED // 10),
                ("shm 3-view 96x96 frame read (ShmCameras.read_frames)", cameras.read_frames, N_TIMED // 10),
                ("shm staleness() query", arm.staleness, N_TIMED),
            )
            figures = [(figure, _us_per_call(call, n), "µs") for figure, call, n in timed]
        for record, label in (("arm_state", "arm-state"), ("frames", "frame")):
            for period, rate in ((0.0, "flat-out"), (0.001, "1 kHz")):
                retries, writes = _contention(segment, record, period)
                figures.append((f"shm {label} retries per 1000 reads, {rate} writer", retries, "retries"))
                figures.append((f"  writes during those 1000 reads ({rate})", writes, "writes"))
    return figures + _server_figures()
