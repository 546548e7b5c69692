"""``shadowpsr`` subcommands of the interaction loop: `reproduce`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path



def default_reproduce_dir() -> Path:
    """``$SHADOWPSR_DATA/reproduce`` (the data folder of sessions.files.data_dir)."""
    from sessions.files import data_dir

    return data_dir() / "reproduce"


def _lengths(text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(part) for part in text.split(",") if part.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"--lengths: expected integers like 2,3,4, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError("--lengths: give at least one length")
    return values


def _run_reproduce(args: argparse.Namespace) -> int:
    from sessions.reproduce import ReproduceConfig, run_reproduce
    from sessions.reproduce_report import write_report

    from sessions.files import check_output_folder

    out_dir = check_output_folder(Path(args.out) if args.out else default_reproduce_dir())  # before the work
    config = ReproduceConfig(
        seed=args.seed, n_pairs=args.pairs, n_steps=args.steps, max_lengths=args.lengths, csv_paths=tuple(args.csv or ()),
        misread=args.misread,
    )
    result = run_reproduce(config, progress=lambda line: print(line, file=sys.stderr, flush=True))
    report = write_report(result, out_dir)
    print(report)
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add this capability's subcommands to the ``shadowpsr`` parser."""
    parser = subparsers.add_parser(
        "reproduce",
        help="paper section III on simulated human-human pairs: Markdown report + Fig. 3 PNGs",
        description="Learn the paper's PSR online on simulated human-human pairs (III-C), with discovery "
        "half-way, against the naive predictor and the Bayes-optimal floor; writes report.md and figures.",
    )
    parser.add_argument("--out", help="output folder (default: $SHADOWPSR_DATA/reproduce)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulated pairs (default 0)")
    parser.add_argument("--pairs", type=int, default=6, help="number of pairs (default 6, as in the paper)")
    parser.add_argument("--steps", type=int, default=1000, help="steps per pair (default 1000, ~2 min at 8 Hz)")
    parser.add_argument("--lengths", type=_lengths, default=(2, 3, 4), help="maximum test lengths (default 2,3,4)")
    parser.add_argument(
        "--misread", type=float, default=0.0,
        help="probability that the recogniser misreads a simulated player's behaviour per step (default 0: Fig. 2 as is)",
    )
    parser.add_argument(
        "--csv", nargs="+", metavar="FILE", help="recorded behaviour streams (header x,y; Nod/Talk/None per step) instead of simulated pairs"
    )
    parser.set_defaults(func=_run_reproduce)
