"""``facet0 train``: train the coarse policy or the refinement expert from a built dataset.

Examples::

    facet0 train coarse --dataset data/dataset --config params/train/align_coarse.yaml -o runs/train/align_coarse
    torchrun --nproc-per-node 2 -m facet0_policy.train.cli coarse --dataset ... --config ... -o ...

Running the same command again resumes from the run folder's last checkpoint.
"""
from __future__ import annotations

import argparse
import logging
import signal
import sys
from pathlib import Path
from typing import Sequence

PROG = "facet0 train"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("kind", choices=("coarse", "refinement"), help="which model: the coarse policy (flow "
                        "matching over the action–wrench chunk) or the 20 Hz refinement expert")
    parser.add_argument("--dataset", type=Path, required=True, metavar="DATASET",
                        help="a dataset built by `facet0 dataset build`")
    parser.add_argument("--config", type=Path, required=True, metavar="YAML",
                        help="the training configuration, e.g. params/train/align_coarse.yaml")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="DIR",
                        help="the run folder (checkpoint/, resume/, train_log.csv, curves.png); rerun to resume")
    parser.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default: cpu)")
    parser.add_argument("--steps", type=int, help="override the config's total updates")
    parser.add_argument("--threads", type=int, help="override the config's torch threads (0: all cores)")
    parser.add_argument("--init", type=Path, metavar="CHECKPOINT",
                        help="start from this checkpoint's weights and statistics (fine-tuning)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("train", help="train a learned policy from a dataset", description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(parser)
    parser.set_defaults(func=run)


def _terminate(signum: int, frame: object) -> None:
    raise KeyboardInterrupt  # SIGTERM saves the checkpoint as Ctrl-C does


def run(args: argparse.Namespace) -> int:
    from facet0_policy.interface import is_device  # noqa: PLC0415 (keeps `facet0 --help` fast)
    from facet0_policy.train.config import TrainConfig  # noqa: PLC0415 (as above)

    logging.basicConfig(level=logging.INFO, format=f"{PROG}: %(message)s")
    try:
        if not is_device(args.device):
            raise ValueError(f"--device {args.device!r}: allowed cpu, cuda or cuda:N")
        config = TrainConfig.load(args.config, steps=args.steps, threads=args.threads)
        if config.kind != args.kind:
            raise ValueError(f"{args.config}: kind {config.kind!r}, but the command trains {args.kind!r}")
        from facet0_policy.train.trainer import Trainer  # noqa: PLC0415 (torch: only when training)

        trainer = Trainer(config, args.dataset, args.output, args.device, args.init, progress=not args.no_progress)
    except (ValueError, OSError, KeyError) as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 1
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        if trainer.step:
            print(f"resuming {args.output} at step {trainer.step} of {config.steps}", file=sys.stderr)
        checkpoint = trainer.run()
    except KeyboardInterrupt:
        print(f"interrupted at step {trainer.step}: checkpoint saved in {args.output}; rerun to resume",
              file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
        trainer.dist.close()
    print(f"{config.kind} checkpoint at step {trainer.step}: {checkpoint}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m facet0_policy.train.cli`` (what ``torchrun`` runs)."""
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
