"""Demonstration recording: episodes per wall minute in the plain loop (one process, two jobs) and lockstep.

One RAM episode is about 30 s of sim time (the longest task with CPU); the rates scale with the trial
length. The plain figure with two jobs is on this machine's 2 cores, so it shows what parallel workers add
when the cores are free.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

from facet0_ros.commands.workers import run_jobs
from facet0_ros.demos.cli import record_job
from facet0_ros.demos.record import LOCKSTEP, PLAIN, EpisodePlan, plan_episodes, record_batch

PLAIN_EPISODES = 2


def _rate(episodes: int, seconds: float) -> float:
    return episodes / seconds * 60.0


def run() -> list[tuple[str, float, str]]:
    figures = []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        plans = plan_episodes(("ram",), PLAIN_EPISODES, 0, 0.0)
        start = time.perf_counter()
        outcomes = list(record_batch(plans, str(out / "serial"), PLAIN))
        serial = time.perf_counter() - start
        sim = sum(o.sim_time_s for o in outcomes)
        figures.append(("plain loop, 1 process: episodes per wall minute (RAM)", _rate(len(outcomes), serial),
                        "ep/min"))
        figures.append(("plain loop: sim seconds per wall second", sim / serial, "x realtime"))
        figures.append(("plain loop: bag size per episode", sum(o.bag_bytes for o in outcomes) / len(outcomes) / 1e6,
                        "MB"))
        jobs = [((plan,), str(out / "jobs"), PLAIN, "", 40.0)
                for plan in plan_episodes(("ram",), 2 * PLAIN_EPISODES, 0, 0.0)]
        start = time.perf_counter()
        done = sum(len(batch) for batch in run_jobs(record_job, jobs, 2))
        figures.append(("plain loop, 2 jobs: episodes per wall minute (RAM)", _rate(done, time.perf_counter() - start),
                        "ep/min"))
        start = time.perf_counter()
        lockstep = next(record_batch([EpisodePlan("ram", 0, False)], str(out / "lockstep"), LOCKSTEP))
        elapsed = time.perf_counter() - start
        figures.append(("lockstep, 1 process: episodes per wall minute (RAM)", _rate(1, elapsed), "ep/min"))
        figures.append(("lockstep: sim seconds per wall second", lockstep.sim_time_s / elapsed, "x realtime"))
    return figures
