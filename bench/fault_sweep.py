"""Fault windows swept over the contact-critical sub-goals, in the plain-Python loop (the nodes' own cores).

``python -m bench.fault_sweep [--task ram] [--seed 11] [--faults ft,stall,crash]`` prints, per window, where it
started, its peak contact force against F_max and how the trial ended. F/T windows (``nan``, ``stop``,
``saturate``) of 0.1 s share one trial; each window past ``ft_loss_stop_s`` (0.5 s, 3 s) gets its own trial and
must end it as ``ft_fault`` with the arm held. A camera stall (``stall``, 3 s) and a policy crash (``crash``: both
policy slots stop deciding for the rest of the trial, which is aborted once the held chunk has run out) each get a
trial per window.
"""
from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field
from typing import Iterable

import numpy as np

from facet0_ros.cell_loop import CellLoop
from facet0_sim.devices.faults import FaultConfig

FT_FAULTS = ("nan", "stop", "saturate")
SHORT_S = 0.1  # below ft_loss_stop_s: the trial goes on
LONG_S = (0.5, 3.0)  # past it: the trial ends as ft_fault
SHORT_FRACTIONS = (0.15, 0.45, 0.75)  # where in a contact-critical sub-goal a short window starts
LONG_FRACTIONS = (0.25, 0.7)
SETTLE_S, HOLD_CHECK_S = 0.25, 0.5  # after an ft_fault stop the arm comes to rest, then the TCP must hold this long
CRASH_RUN_OUT_S = 50 / 15 + 1.0  # the held chunk's H rows, then a second of holding


@dataclass(frozen=True)
class Window:
    """One fault window: its kind, the sub-goal and the fraction of it where it starts, its length."""

    fault: str  # "nan" | "stop" | "saturate" | "stall" | "crash"
    subgoal: int
    fraction: float
    duration_s: float


@dataclass
class WindowResult:
    """What one window did: peak contact force (N), the peak of force / F_max of the sub-goal in force, and steps
    above F_max, from its start until the next window (or the trial's end); the trial's end; for an ft_fault,
    how long after the start it came and how far the TCP moved while held (m: the motion over HOLD_CHECK_S,
    once SETTLE_S after the stop has brought it to rest)."""

    window: Window
    start_s: float  # device time since the trial's reset
    f_max: float
    peak_n: float = 0.0
    peak_share: float = 0.0  # max |F| / F_max of the sub-goal in force
    over_f_max: int = 0
    reason: str = ""
    ended_after_s: float = math.nan
    held_drift_m: float = math.nan


@dataclass
class _Trial:
    """Per-tick bookkeeping of one trial with its windows (sorted by start)."""

    loop: CellLoop
    results: list[WindowResult]
    current: int = -1
    crashed_at: float = math.nan
    silenced: dict = field(default_factory=dict)

    def on_tick(self, loop: CellLoop) -> bool:
        now = loop.sim.cell.time
        while self.current + 1 < len(self.results) and now >= self.results[self.current + 1].start_s - 0.01:
            self.current += 1
            self._open(self.results[self.current])
        if self.current >= 0:
            _record(self.results[self.current], loop)
        return math.isfinite(self.crashed_at) and now >= self.crashed_at + CRASH_RUN_OUT_S

    def _open(self, result: WindowResult) -> None:
        window, faults = result.window, self.loop.sim.faults
        if window.fault == "crash":
            self.crashed_at = result.start_s
            for slot in (self.loop.coarse, self.loop.refinement):
                self.silenced[slot.name] = slot.grid.due
                slot.grid.due = lambda now_s, at=result.start_s: self.loop.sim.cell.time < at
        elif window.fault == "stall":
            faults.config = FaultConfig(camera="stall", start_s=result.start_s, duration_s=window.duration_s)
        else:
            faults.config = FaultConfig(ft=window.fault, start_s=result.start_s, duration_s=window.duration_s)

    def close(self) -> None:
        self.loop.sim.faults.config = FaultConfig()
        for slot in (self.loop.coarse, self.loop.refinement):
            if slot.name in self.silenced:
                slot.grid.due = self.silenced[slot.name]


def _record(result: WindowResult, loop: CellLoop) -> None:
    judge = loop.last_step.judge
    result.peak_n = max(result.peak_n, judge.contact_force)
    result.peak_share = max(result.peak_share, judge.normalized_force)
    result.over_f_max += int(judge.violation)


def contact_spans(loop: CellLoop, seed: int) -> dict[int, tuple[float, float]]:
    """Device-time spans [start, end) of the contact-critical sub-goals in a fault-free trial of ``seed``."""
    starts: dict[int, float] = {}
    loop.run_trial(seed, on_tick=lambda lp: starts.setdefault(lp.sim.subgoal_index, lp.sim.cell.time) and None)
    end = loop.sim.cell.time
    goals = loop.spec.subgoals
    bounds = sorted(starts.items()) + [(len(goals), end)]
    return {index: (start, min(bounds[k + 1][1], end)) for k, (index, start) in enumerate(bounds[:-1])
            if index < len(goals) and goals[index].contact_critical}


def run_windows(loop: CellLoop, seed: int, windows: Iterable[Window],
                spans: dict[int, tuple[float, float]]) -> list[WindowResult]:
    """One trial of ``seed`` with ``windows`` opened in turn; the results, the trial's end on each."""
    goals = loop.spec.subgoals
    results = sorted((WindowResult(w, spans[w.subgoal][0] + w.fraction * (spans[w.subgoal][1] - spans[w.subgoal][0]),
                                   goals[w.subgoal].f_max) for w in windows), key=lambda r: r.start_s)
    trial = _Trial(loop, results)
    try:
        report = loop.run_trial(seed, on_tick=trial.on_tick)
    finally:
        trial.close()
    for result in results:
        result.reason = report.record.reason
    if report.record.reason == "ft_fault" and trial.current >= 0:
        last = results[trial.current]
        last.ended_after_s = loop.sim.cell.time - last.start_s
        tcp = []

        def held(lp: CellLoop) -> None:
            tcp.append(lp.sim.cell.tcp_pose()[0].copy())
            _record(last, lp)

        loop.idle(SETTLE_S + HOLD_CHECK_S, on_tick=held)
        last.held_drift_m = float(np.ptp(np.array(tcp[round(SETTLE_S / loop.sim.control_period):]), axis=0).max())
    return results


def ft_sweep(loop: CellLoop, seed: int, spans: dict[int, tuple[float, float]]) -> list[WindowResult]:
    """Every F/T fault kind, short windows in one trial, each long window (0.5 s and 3 s, kinds in turn) in its own."""
    short = [Window(FT_FAULTS[k % len(FT_FAULTS)], index, fraction, SHORT_S)
             for k, (index, fraction) in enumerate((i, f) for i in spans for f in SHORT_FRACTIONS)]
    results = run_windows(loop, seed, short, spans)
    for k, (index, fraction) in enumerate((i, f) for i in spans for f in LONG_FRACTIONS):
        window = Window(FT_FAULTS[k % len(FT_FAULTS)], index, fraction, LONG_S[k % len(LONG_S)])
        results += run_windows(loop, seed, [window], spans)
    return results


def policy_sweep(loop: CellLoop, seed: int, spans: dict[int, tuple[float, float]], fault: str,
                 duration_s: float = 3.0) -> list[WindowResult]:
    """A camera stall or a policy crash at each long-window start, one trial each."""
    results = []
    for index, fraction in ((i, f) for i in spans for f in LONG_FRACTIONS):
        results += run_windows(loop, seed, [Window(fault, index, fraction, duration_s)], spans)
    return results


def format_table(task: str, results: Iterable[WindowResult]) -> str:
    """One line per window (sub-goal as index and the fraction of it where the window started; F_max that
    sub-goal's, peak/F_max against the sub-goal in force at each step)."""
    lines = [f"{'task':<6} {'fault':<9} {'window s':>8} {'sub-goal':<10} {'start s':>8} {'peak N':>7} {'F_max':>6} "
             f"{'peak/F_max':>10} {'> F_max':>7} {'trial':<9} {'stop after s':>12} {'held mm':>8}"]
    for r in results:
        w = r.window
        lines.append(f"{task:<6} {w.fault:<9} {w.duration_s:>8.1f} {w.subgoal:>2} {w.fraction:>5.2f}   "
                     f"{r.start_s:>8.2f} {r.peak_n:>7.1f} {r.f_max:>6.0f} {r.peak_share:>10.2f} {r.over_f_max:>7d} "
                     f"{r.reason:<9} "
                     f"{r.ended_after_s:>12.3f} {1e3 * r.held_drift_m:>8.3f}")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.fault_sweep", description=__doc__)
    parser.add_argument("--task", default="ram")
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--faults", default="ft,stall,crash", help="comma-separated: ft, stall, crash")
    args = parser.parse_args()
    loop = CellLoop(args.task)
    try:
        spans = contact_spans(loop, args.seed)
        print(f"{args.task} seed {args.seed}: contact-critical sub-goals (device s) "
              + ", ".join(f"{i} {loop.spec.subgoals[i].verb} {a:.2f}-{b:.2f}" for i, (a, b) in spans.items()))
        results: list[WindowResult] = []
        for fault in args.faults.split(","):
            sweep = ft_sweep(loop, args.seed, spans) if fault == "ft" else policy_sweep(loop, args.seed, spans, fault)
            results += sweep
        print(format_table(args.task, results), flush=True)
    finally:
        loop.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
