"""``facet0 dataset``: build a training dataset from bags, and show what one holds."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Callable

PROG = "facet0 dataset"
LEARNABILITY_HELP = """\
--learnability: per task and sub-goal, on held-out episodes, for label rows 0, 7 and 49 of the target chunk
(the executed target at t, t+7, t+49 ticks), a fixed MLP (2 hidden layers of 256, standardised inputs and
outputs, seed 0, fixed epochs, 4 folds by episode) from the privileged state at t (TCP pose and opening,
part pose, held flag, part in the gripper, slot frame, slot in the TCP frame, part in the slot frame, press
points, latch flags, sub-goal; from /sim/expert_view) to the row relative to the TCP. Columns:
  samples, eps   samples and episodes of the sub-goal
  stat%          stationary samples: row 0 within 0.1 mm of the TCP at t and its gripper command the same
                 as at t-1 (a label that says "stay")
  row            the chunk row k
  spread mm/°    RMS distance of the absolute row from its mean (position, mm; rotation angle from the
                 chordal mean, degrees): what predicting one constant scores
  rel mm/°       the same of the row relative to the TCP (p_k - p_t, R_t^T R_k)
  resid mm/°     RMS of the MLP's held-out position error (mm) and rotation error angle (degrees)
  res/spr        resid / spread (issue #24's target for learnable labels: <= 0.10)
  res/rel        resid / rel: against what the row moves relative to the TCP (a sub-goal whose slot pose
                 varies with the chassis has a large spread even where its labels barely leave the TCP)
Then per task the image-to-state lag, ms: the state's stamp (the latest /arm/ee_pose at or before the tick)
minus the stamp of the sample's oldest frame: p50 over samples, the range of the episodes' p50, the max.
"""


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``dataset`` command group (imports nothing heavy: the commands do, when run)."""
    parser = subparsers.add_parser("dataset", help="build and inspect training datasets from bags",
                                   description=__doc__)
    commands = parser.add_subparsers(dest="dataset_command", metavar="VERB", required=True)

    build = commands.add_parser("build", help="build or update a dataset from bags (one bag = one episode)")
    build.add_argument("bags", nargs="+", type=Path, metavar="BAG_DIR",
                       help="bag directories, or directories holding bags")
    build.add_argument("-o", "--output", type=Path, required=True, metavar="DATASET", help="the dataset directory")
    build.add_argument("--val-fraction", type=float, default=0.1, metavar="F",
                       help="share of episodes in the validation split, chosen by episode id (default 0.1)")
    build.add_argument("--include-failed", action="store_true",
                       help="keep failed trials (labelled success: false) instead of excluding them")
    build.add_argument("--labels", default="executed", metavar="SOURCE",
                       help="what a target row's action is: 'executed' (default: the target the safety operator "
                            "applied, as recorded) or a label source: 'plan', the scripted expert's plan for "
                            "each tick's recorded state (needs /sim/expert_view in the bags)")
    build.add_argument("--no-progress", action="store_true", help="no progress bar")
    build.set_defaults(func=_guarded("build", _build))

    info = commands.add_parser("info", help="episodes, samples, rejections, statistics and size of a dataset",
                               epilog=LEARNABILITY_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    info.add_argument("dataset", type=Path, metavar="DATASET")
    info.add_argument("--plot", type=Path, metavar="PNG", help="also draw one sample into this PNG")
    info.add_argument("--sample", type=int, help="the sample --plot draws (default: the middle one)")
    info.add_argument("--learnability", action="store_true",
                      help="instead: how well the privileged state predicts the labels, per sub-goal (below); "
                           "reads /sim/expert_view from the bags the dataset was built from")
    info.add_argument("--epochs", type=int, help="--learnability: epochs per fit (default: FitConfig.epochs)")
    info.add_argument("--threads", type=int, default=1, help="--learnability: torch threads (default 1)")
    info.add_argument("--json", action="store_true", help="print the report as JSON")
    info.add_argument("--no-progress", action="store_true", help="no progress bar")
    info.set_defaults(func=_guarded("info", _info))


def _guarded(verb: str, func: Callable[[Any], int]) -> Callable[[Any], int]:
    """A user error prints ``facet0 dataset VERB: error: ...`` (one line) and returns 1."""

    def command(args: Any) -> int:
        try:
            return int(func(args) or 0)
        except (ValueError, OSError, KeyError) as error:
            print(f"{PROG} {verb}: error: {error}", file=sys.stderr)
            return 1

    return command


def _build(args: argparse.Namespace) -> int:
    from tqdm import tqdm  # noqa: PLC0415 (only the build draws a progress bar)

    from facet0_policy.data.build import BuildOptions, build_dataset  # noqa: PLC0415 (keeps `facet0 --help` fast)

    def progress(bags: list) -> Any:
        return tqdm(bags, desc="episodes", unit="bag", file=sys.stderr, disable=args.no_progress)

    from facet0_policy.data.config import SampleConfig  # noqa: PLC0415

    options = BuildOptions(SampleConfig.from_params(labels=args.labels), val_fraction=args.val_fraction,
                           include_failed=args.include_failed)
    report = build_dataset(args.bags, args.output, options, progress=progress)
    print(report.summary())
    return 1 if report.skipped else 0


def _learnability(args: argparse.Namespace) -> int:
    import torch  # noqa: PLC0415 (only the report fits)
    from tqdm import tqdm  # noqa: PLC0415

    from facet0_policy.data.learnability import FitConfig, format_report, report_for_dataset  # noqa: PLC0415

    def bar(desc: str, unit: str) -> Callable[[list], Any]:
        return lambda items: tqdm(items, desc=desc, unit=unit, file=sys.stderr, disable=args.no_progress)

    torch.set_num_threads(args.threads)
    config = FitConfig() if args.epochs is None else FitConfig(epochs=args.epochs)
    report = report_for_dataset(args.dataset, config, progress=bar("fits", "fit"),
                                episode_progress=bar("episodes", "ep"))
    print(json.dumps(_no_nan(report), indent=1) if args.json else format_report(report))
    return 0


def _info(args: argparse.Namespace) -> int:
    from facet0_policy.data.info import dataset_info, format_info, plot_sample  # noqa: PLC0415 (keeps `facet0 --help` fast)

    if args.learnability:
        return _learnability(args)
    info = dataset_info(args.dataset)
    print(json.dumps(info, indent=1, default=_plain) if args.json else format_info(info))
    if args.plot:
        index = plot_sample(args.dataset, args.plot, args.sample)
        print(f"sample {index} drawn to {args.plot}")
    return 0


def _plain(value: Any) -> Any:
    """numpy values as JSON (the info's statistics tables)."""
    return value.tolist() if hasattr(value, "tolist") else str(value)


def _no_nan(value: Any) -> Any:
    """The report with NaN (a figure with no sample) as null, so that the JSON is strict."""
    if isinstance(value, dict):
        return {k: _no_nan(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_no_nan(v) for v in value]
    return None if isinstance(value, float) and value != value else value
