"""Wrist camera resolution probe (issue #10): how well a small CNN localises the slot from the wrist view.

For each seed and task, the cell is reset with that seed (the chassis pose is drawn from it), the
part is put in the closed gripper and the arm is placed by IK at the expert's pre-align waypoint
(the part's bottom edge ``ExpertConfig.transport_clearance`` above the slot entrance, part at its
installed orientation), moved off the slot axis by a known random offset: uniform ±OFFSET_MM in x
and y of the slot's task frame, ±HEIGHT_JITTER_MM along its axis and ±YAW_JITTER_RAD about it. The
wrist view of that one state is rendered at 96x96 and at 128x128 (two CameraRigs on the same
model), and labelled with the slot entrance's position relative to the TCP in the task frame (x
along the slot, y across it), mm, from the sim's ground truth.

A small CNN (``make_probe``: the same weights at both sizes) is trained from scratch at each
resolution on the same frames with the same torch seed, and tested on frames of held-out seeds (the
last TEST_FRACTION of each task's seeds). The table gives the test error per axis, RMS and p95 of
|error|, mm, and the train error beside it (a probe that fits its training frames no better than
the test ones is limited by itself, not by the pixels).

Frames are cached as .npz under --cache (default /tmp/wrist_probe), keyed by the arguments that
change them. Threads: torch runs on --threads (default 1).

Usage:
    MUJOCO_GL=egl python -m bench.wrist_probe --frames 600 --seed 0
    MUJOCO_GL=egl python -m bench.wrist_probe --help
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from facet0_sim.headless import use_headless_gl

RESOLUTIONS = (96, 128)  # px, square wrist views compared
TASKS = ("ram", "cpu", "gpu")
OFFSET_MM = 4.0  # TCP off the slot axis, uniform ± in task-frame x and y
HEIGHT_JITTER_MM = 1.0  # along the slot axis, uniform ±
YAW_JITTER_RAD = 0.03  # about the slot axis, uniform ±
TEST_FRACTION = 0.2  # of each task's seeds, the last ones, held out for the test
IK_TOLERANCE_M = 1e-5  # a pose the IK misses by more is skipped


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def generate_frames(frames: int, seed: int) -> dict[str, np.ndarray]:
    """Render ``frames`` wrist views (split evenly over TASKS) at every size in RESOLUTIONS.

    Returns:
        images_<size>: (N, size, size, 3) uint8; labels: (N, 2) mm, slot entrance relative to the
        TCP in the task frame; offsets: (N, 4) the drawn [dx mm, dy mm, dz mm, yaw rad]; task: (N,)
        index into TASKS; cell_seed: (N,) the Cell.reset seed; test: (N,) bool, held-out seeds.
    """
    from facet0_sim.cameras import CameraRig  # noqa: PLC0415 (mujoco picks its GL backend at import: after main() makes EGL the default)
    from facet0_sim.cell import Cell, CellConfig  # noqa: PLC0415
    from facet0_sim.expert import ExpertConfig  # noqa: PLC0415
    from facet0_sim.fixtures import make_fixture  # noqa: PLC0415
    from facet0_sim.robot import GRIPPER_MAX_WIDTH, HOME_POSTURE, WRIST_CAMERA, ArmKinematics  # noqa: PLC0415

    kinematics = ArmKinematics.from_mjcf()
    clearance = ExpertConfig().transport_clearance
    per_task = frames // len(TASKS)
    n_test = max(1, round(per_task * TEST_FRACTION))
    out: dict[str, list] = {key: [] for key in ("labels", "offsets", "task", "cell_seed", "test")}
    out.update({f"images_{size}": [] for size in RESOLUTIONS})
    skipped = 0
    for task_index, task in enumerate(TASKS):
        fixture = make_fixture(task)
        cell = Cell(CellConfig(), fixture)
        rigs = {size: CameraRig(cell.model, (WRIST_CAMERA,), size, size) for size in RESOLUTIONS}
        p_grasp, r_grasp = fixture.grasp_pose_on_part
        opening = fixture.layout.part.tab[1] / GRIPPER_MAX_WIDTH  # fingers on the tab
        rng = np.random.default_rng([seed, task_index])
        try:
            for i in range(per_task):
                cell_seed = seed * 100_000 + i
                cell.reset(cell_seed)
                data = cell.data
                dx, dy = rng.uniform(-OFFSET_MM, OFFSET_MM, 2)
                dz = rng.uniform(-HEIGHT_JITTER_MM, HEIGHT_JITTER_MM)
                yaw = rng.uniform(-YAW_JITTER_RAD, YAW_JITTER_RAD)
                p_slot, r_slot = fixture.slot_frame(data)
                r_part = fixture.part_goal_pose(data)[1] @ _rot_z(yaw)
                p_part = p_slot + r_slot @ (1e-3 * np.array([dx, dy, dz]) - np.array([0.0, 0.0, clearance]))
                p_tcp, r_tcp = p_part + r_part @ p_grasp, r_part @ r_grasp
                q, converged = kinematics.solve_ik(p_tcp, r_tcp, HOME_POSTURE)
                cell.set_arm_configuration(q, opening=opening)
                fixture.set_part_pose(cell.model, data, p_part, r_part)  # also forwards the model
                p_true, _ = cell.tcp_pose()
                if not converged or np.linalg.norm(p_true - p_tcp) > IK_TOLERANCE_M:
                    skipped += 1
                    continue
                out["labels"].append(1e3 * (r_slot.T @ (p_slot - p_true))[:2])
                out["offsets"].append((dx, dy, dz, yaw))
                out["task"].append(task_index)
                out["cell_seed"].append(cell_seed)
                out["test"].append(i >= per_task - n_test)
                for size, rig in rigs.items():
                    out[f"images_{size}"].append(rig.render(data).images[WRIST_CAMERA].copy())
        finally:
            for rig in rigs.values():
                rig.close()
            cell.close()
    if skipped:
        print(f"  skipped {skipped} poses the IK did not reach", flush=True)
    return {key: np.asarray(value) for key, value in out.items()}


def load_or_generate(frames: int, seed: int, cache: Path) -> dict[str, np.ndarray]:
    """Frames from the cache file for (frames, seed, the probe's pose constants), else rendered and saved."""
    key = f"frames{frames}_seed{seed}_off{OFFSET_MM}_dz{HEIGHT_JITTER_MM}_yaw{YAW_JITTER_RAD}_test{TEST_FRACTION}"
    path = cache / f"wrist_{key}.npz"
    if path.exists():
        print(f"frames: cached {path}", flush=True)
        with np.load(path) as stored:
            return dict(stored)
    start = time.perf_counter()
    data = generate_frames(frames, seed)
    cache.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **data)
    print(f"frames: rendered {len(data['labels'])} in {time.perf_counter() - start:.1f} s -> {path}", flush=True)
    return data


def make_probe(channels: int = 16, grid: int = 8):
    """The probe CNN: conv stack (stride 4) -> 1x1 conv -> average pool to grid x grid -> MLP -> (2,) offset.

    The pool to a fixed grid gives the probe the same weights at both resolutions (90,834 with the
    defaults); average pooling keeps an edge's sub-pixel position (a pooled cell's value moves
    linearly with it), where max pooling or a global pool would drop it.
    """
    from torch import nn  # noqa: PLC0415 (torch only for the probe; frame generation does not need it)

    def block(c_in: int, c_out: int, kernel: int, stride: int) -> list[nn.Module]:
        return [nn.Conv2d(c_in, c_out, kernel, stride, kernel // 2), nn.BatchNorm2d(c_out), nn.ReLU()]

    return nn.Sequential(
        *block(3, 16, 5, 2), *block(16, 32, 3, 1), *block(32, 32, 3, 2), *block(32, 32, 3, 1),
        nn.Conv2d(32, channels, 1), nn.AdaptiveAvgPool2d(grid), nn.Flatten(),
        nn.Linear(channels * grid * grid, 64), nn.ReLU(), nn.Linear(64, 2))


def train_and_test(images: np.ndarray, labels: np.ndarray, test: np.ndarray, epochs: int, seed: int,
                   batch: int = 32) -> dict[str, object]:
    """Train a fresh probe on the frames where ``test`` is False; errors (mm) on the others.

    Args:
        images: (N, H, W, 3) uint8; labels: (N, 2) mm; test: (N,) bool.
    """
    import torch  # noqa: PLC0415

    torch.manual_seed(seed)
    x = torch.from_numpy(images).permute(0, 3, 1, 2).float().div_(255.0)
    x = (x - x[~torch.from_numpy(test)].mean(0, keepdim=True)) / 0.25  # less the mean training image
    y = torch.from_numpy(labels).float() / OFFSET_MM  # ~[-1, 1]
    train_idx, test_idx = np.flatnonzero(~test), np.flatnonzero(test)
    model = make_probe()
    optimiser = torch.optim.AdamW(model.parameters(), lr=3e-3, weight_decay=1e-4)
    steps = epochs * math.ceil(len(train_idx) / batch)
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimiser, max_lr=3e-3, total_steps=steps, pct_start=0.15)
    generator = torch.Generator().manual_seed(seed)
    start = time.perf_counter()
    model.train()
    for _ in range(epochs):
        order = torch.from_numpy(train_idx)[torch.randperm(len(train_idx), generator=generator)]
        for i in range(0, len(order), batch):
            idx = order[i:i + batch]
            loss = torch.nn.functional.mse_loss(model(x[idx]), y[idx])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            schedule.step()
    train_seconds = time.perf_counter() - start
    model.eval()
    with torch.no_grad():
        predicted = torch.cat([model(x[i:i + 64]) for i in range(0, len(x), 64)]).numpy() * OFFSET_MM
    error = predicted - labels  # (N, 2) mm

    def stats(rows: np.ndarray) -> dict[str, np.ndarray]:
        e = error[rows]
        return {"rms": np.sqrt(np.mean(e**2, axis=0)), "p95": np.percentile(np.abs(e), 95, axis=0)}

    return {"test": stats(test_idx), "train": stats(train_idx), "error": error,
            "train_seconds": train_seconds, "parameters": sum(p.numel() for p in model.parameters())}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.wrist_probe", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=600, help="frames in all, split evenly over the tasks")
    parser.add_argument("--seed", type=int, default=0, help="seed of the poses, offsets and training")
    parser.add_argument("--epochs", type=int, default=60, help="training epochs per resolution")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--cache", type=Path, default=Path("/tmp/wrist_probe"), help="folder of the .npz frames")
    args = parser.parse_args(argv)
    if args.frames < 10 * len(TASKS):
        parser.error(f"--frames = {args.frames} must be at least {10 * len(TASKS)}")
    use_headless_gl()
    import torch  # noqa: PLC0415

    torch.set_num_threads(args.threads)
    data = load_or_generate(args.frames, args.seed, args.cache)
    test = data["test"]
    labels = data["labels"]
    print(f"frames: {int((~test).sum())} train, {int(test.sum())} test (held-out seeds), tasks {', '.join(TASKS)}; "
          f"label spread (RMS) x {np.sqrt(np.mean(labels[test, 0]**2)):.2f} mm, "
          f"y {np.sqrt(np.mean(labels[test, 1]**2)):.2f} mm", flush=True)
    rows = []
    for size in RESOLUTIONS:
        result = train_and_test(data[f"images_{size}"], labels, test, args.epochs, args.seed)
        rows.append((size, result))
        print(f"  {size}x{size}: trained in {result['train_seconds']:.0f} s", flush=True)
    print(f"\nprobe: {rows[0][1]['parameters']} parameters, {args.epochs} epochs, {args.threads} thread(s)")
    print("resolution  test RMS x  test RMS y  test p95 x  test p95 y  train RMS x  train RMS y   train s")
    for size, result in rows:
        t, tr = result["test"], result["train"]
        print(f"{size:>4d}x{size:<4d}  {t['rms'][0]:8.3f}    {t['rms'][1]:8.3f}    {t['p95'][0]:8.3f}    "
              f"{t['p95'][1]:8.3f}    {tr['rms'][0]:8.3f}     {tr['rms'][1]:8.3f}   {result['train_seconds']:7.0f}")
    print("(mm; x along the slot, y across it; p95 of |error|)")
    for size, result in rows:
        per_task = []
        for task_index, task in enumerate(TASKS):
            rows_t = test & (data["task"] == task_index)
            rms = np.sqrt(np.mean(result["error"][rows_t] ** 2, axis=0))
            per_task.append(f"{task} {rms[0]:.2f}/{rms[1]:.2f}")
        print(f"{size}: test RMS x/y per task (mm): " + ", ".join(per_task))
    return 0


if __name__ == "__main__":
    sys.exit(main())
