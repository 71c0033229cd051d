"""``facet0 bag plot``: one trial on a page: wrench, end-effector position against the safety
target, tracking error, gripper, and the sub-goal / contact-phase timeline with safety events, so
the moment an insertion jammed is visible at a glance."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from facet0_ros.bag.errors import BagError
from facet0_ros.bag.reader import BagReader
from msg_schemas.wire import status_values

WRENCH, POSE, TARGET = "/ft/wrench", "/arm/ee_pose", "/safety/target"
GRIPPER_STATE, GRIPPER_COMMAND = "/gripper/state", "/gripper/command"
SUBGOAL, JUDGE, EVENTS = "/task/subgoal", "/task/judge", "/safety/events"
PLOTTED = (WRENCH, POSE, TARGET, GRIPPER_STATE, GRIPPER_COMMAND, SUBGOAL, JUDGE, EVENTS)
_AXIS_COLOURS = ("tab:red", "tab:green", "tab:blue")


@dataclass
class TrialSeries:
    """The plotted signals, times in s from the bag start.

    wrench: (N, 7) t, fx, fy, fz [N], tx, ty, tz [N·m]; pose/target: (N, 4) t, x, y, z [m];
    gripper_width: (N, 2) t, width [m]; gripper_command: (N, 2) t, opening fraction;
    subgoals/phases/events: (t, label) in time order.
    """

    wrench: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))
    pose: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    target: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    gripper_width: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    gripper_command: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    subgoals: list[tuple[float, str]] = field(default_factory=list)
    phases: list[tuple[float, str]] = field(default_factory=list)
    events: list[tuple[float, str]] = field(default_factory=list)
    duration_s: float = 0.0


def _row(topic: str, t: float, msg: Any) -> tuple[str, Any] | None:
    """The series a decoded message feeds and its row (None: nothing to plot)."""
    if topic == WRENCH:
        f, m = msg.wrench.force, msg.wrench.torque
        return "wrench", (t, f.x, f.y, f.z, m.x, m.y, m.z)
    if topic == POSE:
        p = msg.pose.position
        return "pose", (t, p.x, p.y, p.z)
    if topic == TARGET and msg.points and len(msg.points[0].positions) >= 3:
        x, y, z = msg.points[0].positions[:3]
        return "target", (t, x, y, z)
    if topic == GRIPPER_STATE and len(msg.position):
        return "gripper_width", (t, msg.position[0])
    if topic == GRIPPER_COMMAND:
        return "gripper_command", (t, msg.data)
    if topic == SUBGOAL:
        values = status_values(msg)
        return "subgoals", (t, f"{values.get('index', '?')}: {msg.name or values.get('verb', '?')}")
    if topic == JUDGE:
        return "phases", (t, status_values(msg).get("phase", ""))
    if topic == EVENTS and msg.status:
        return "events", (t, ", ".join(sorted({s.name for s in msg.status})))
    return None


def load_trial(bag: Path) -> tuple[TrialSeries, list[str]]:
    """The plotted signals of a bag and a note for each plotted topic it does not hold."""
    reader = BagReader(Path(bag))
    present = [t for t in PLOTTED if t in reader.topics()]
    notes = [f"{t} not in the bag; skipped" for t in PLOTTED if t not in present]
    if not present:
        raise BagError(f"{reader.bag_dir}: none of the trial topics ({', '.join(PLOTTED)}) is in the bag")
    reader.check_compatible(present)
    start = reader.metadata().starting_time_ns
    rows: dict[str, list] = {}
    for message, decoded in reader.decoded(present):
        row = _row(message.topic, (message.log_time_ns - start) * 1e-9, decoded)
        if row is not None:
            rows.setdefault(row[0], []).append(row[1])
    series = TrialSeries(duration_s=reader.metadata().duration_ns * 1e-9)
    for name, values in rows.items():
        setattr(series, name, values if name in ("subgoals", "phases", "events") else np.asarray(values, dtype=float))
    return series, notes


def _spans(changes: list[tuple[float, str]], end: float) -> list[tuple[float, float, str]]:
    """Label change points -> (start, stop, label) spans, merging repeats of one label."""
    spans: list[tuple[float, float, str]] = []
    for t, label in changes:
        if spans and spans[-1][2] == label:
            continue
        if spans:
            spans[-1] = (spans[-1][0], t, spans[-1][2])
        spans.append((t, end, label))
    return spans


def _hold(samples: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Zero-order hold of ``samples`` (t, values...) onto ``times``: (len(times), values) or NaN before the first."""
    index = np.searchsorted(samples[:, 0], times, side="right") - 1
    held = samples[np.clip(index, 0, None), 1:].copy()
    held[index < 0] = np.nan
    return held


def plot_trial(bag: Path, output: Path) -> list[str]:
    """Render a trial's bag to a PNG; returns notes on what was skipped."""
    import matplotlib  # noqa: PLC0415 (matplotlib, ~100 ms: only when a plot is drawn)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 (after matplotlib.use("Agg"))

    series, notes = load_trial(bag)
    panels = [
        (name, draw)
        for name, draw, has in (
            ("wrench", _draw_wrench, len(series.wrench)),
            ("position", _draw_position, len(series.pose) or len(series.target)),
            ("error", _draw_error, len(series.pose) and len(series.target)),
            ("gripper", _draw_gripper, len(series.gripper_width) or len(series.gripper_command)),
            ("timeline", _draw_timeline, series.subgoals or series.phases or series.events),
        )
        if has
    ]
    heights = [1.0 if name != "timeline" else 0.7 for name, _ in panels]
    fig, axes = plt.subplots(
        len(panels), 1, sharex=True, figsize=(13, 2.3 * len(panels) + 1), height_ratios=heights, squeeze=False
    )
    for ax, (_, draw) in zip(axes[:, 0], panels):
        draw(ax, series)
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("time since bag start [s]")
    axes[-1, 0].set_xlim(0.0, max(series.duration_s, 1e-3))
    fig.suptitle(
        f"trial {Path(bag).name}" + (f"   (skipped: {', '.join(n.split()[0] for n in notes)})" if notes else ""),
        fontsize=11,
    )
    fig.tight_layout()
    fig.savefig(output, dpi=110)
    plt.close(fig)
    return notes


def _draw_wrench(ax: Any, s: TrialSeries) -> None:
    t = s.wrench[:, 0]
    for i, axis in enumerate("xyz"):
        ax.plot(t, s.wrench[:, 1 + i], color=_AXIS_COLOURS[i], lw=1.0, label=f"f{axis}")
    ax.set_ylabel("force [N]")
    twin = ax.twinx()
    twin.plot(t, np.linalg.norm(s.wrench[:, 4:7], axis=1), color="0.4", lw=0.9, ls="--", label="|torque|")
    twin.set_ylabel("|torque| [N·m]", color="0.4")
    lines = ax.get_lines() + twin.get_lines()
    ax.legend(lines, [line.get_label() for line in lines], loc="upper left", ncol=4, fontsize=8)
    ax.set_title("wrist wrench (/ft/wrench, tool frame)", fontsize=9, loc="left")


def _draw_position(ax: Any, s: TrialSeries) -> None:
    # Each axis relative to where the trial started, so mm-scale motion is visible next to a
    # 0.4 m offset; the legend names the reference.
    reference = (s.pose if len(s.pose) else s.target)[0, 1:4]
    for i, axis in enumerate("xyz"):
        if len(s.pose):
            ax.plot(s.pose[:, 0], (s.pose[:, 1 + i] - reference[i]) * 1e3, color=_AXIS_COLOURS[i], lw=1.1,
                    label=f"{axis} (from {reference[i] * 1e3:.1f} mm)")
        if len(s.target):
            ax.step(s.target[:, 0], (s.target[:, 1 + i] - reference[i]) * 1e3, where="post", color=_AXIS_COLOURS[i],
                    lw=1.0, ls="--", alpha=0.7, label=f"{axis} target")
    ax.set_ylabel("Δ position [mm]")
    ax.legend(loc="lower left", ncol=6, fontsize=8)
    ax.set_title(
        "end-effector position (/arm/ee_pose, solid) vs safety target (/safety/target, dashed), base frame",
        fontsize=9,
        loc="left",
    )


def _draw_error(ax: Any, s: TrialSeries) -> None:
    error_mm = (s.pose[:, 1:4] - _hold(s.target, s.pose[:, 0])) * 1e3
    for i, axis in enumerate("xyz"):
        ax.plot(s.pose[:, 0], error_mm[:, i], color=_AXIS_COLOURS[i], lw=1.0, label=f"e{axis}")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_ylabel("pose - target [mm]")
    ax.legend(loc="upper left", ncol=3, fontsize=8)
    ax.set_title("tracking error (a jam shows as error that stays while force rises)", fontsize=9, loc="left")


def _draw_gripper(ax: Any, s: TrialSeries) -> None:
    if len(s.gripper_width):
        ax.plot(
            s.gripper_width[:, 0],
            s.gripper_width[:, 1] * 1e3,
            color="tab:purple",
            lw=1.1,
            label="width (/gripper/state)",
        )
    ax.set_ylabel("width [mm]", color="tab:purple")
    lines = ax.get_lines()
    if len(s.gripper_command):
        twin = ax.twinx()
        twin.step(
            s.gripper_command[:, 0],
            s.gripper_command[:, 1],
            where="post",
            color="tab:orange",
            lw=1.0,
            ls="--",
            label="command (/gripper/command)",
        )
        twin.set_ylim(-0.05, 1.05)
        twin.set_ylabel("opening fraction", color="tab:orange")
        lines = lines + twin.get_lines()
    ax.legend(lines, [line.get_label() for line in lines], loc="upper left", fontsize=8)
    ax.set_title("gripper", fontsize=9, loc="left")


def _draw_events(ax: Any, events: list[tuple[float, str]]) -> None:
    """A rug of safety events, one thin row per kind, labelled with the kind and its count."""
    kinds = sorted({kind for _, label in events for kind in label.split(", ")})
    for row, kind in enumerate(kinds):
        times = [t for t, label in events if kind in label.split(", ")]
        y = 0.35 - 0.7 * (row + 0.5) / len(kinds)
        ax.plot(times, [y] * len(times), "|", color="crimson", ms=4, alpha=0.6)
        ax.text(0.0, y, f" {kind} ({len(times)})", color="crimson", fontsize=7, va="center", ha="left",
                transform=ax.get_yaxis_transform(), clip_on=True)


def _draw_timeline(ax: Any, s: TrialSeries) -> None:
    import matplotlib.pyplot as plt  # noqa: PLC0415 (matplotlib, only when a plot is drawn)

    colours = plt.get_cmap("Set3").colors
    rows = (("sub-goal", s.subgoals, 2.0), ("phase", s.phases, 1.0))
    for _, changes, y in rows:
        for i, (start, stop, label) in enumerate(_spans(changes, s.duration_s)):
            ax.barh(y, stop - start, left=start, height=0.8, color=colours[i % len(colours)], edgecolor="white")
            ax.text((start + stop) / 2, y, label, ha="center", va="center", fontsize=8, clip_on=True)
    _draw_events(ax, s.events)
    ax.set_yticks([2.0, 1.0, 0.0], ["sub-goal", "phase", "safety events"])
    ax.set_ylim(-0.6, 2.6)
    ax.grid(False)
    ax.set_title(
        "sub-goals (/task/subgoal), contact phase (/task/judge), safety events (/safety/events)", fontsize=9, loc="left"
    )
