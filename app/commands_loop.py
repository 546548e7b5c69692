"""``shadowpsr`` subcommands of the interaction loop: `reproduce`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from app.errors import CommandError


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

    lengths = args.lengths if args.lengths is not None else (2,)
    if args.paper_exact and args.learner not in (None, "gradient"):
        raise CommandError(f"--paper-exact runs the paper's gradient PSR; it cannot be combined with --learner {args.learner}")
    out_dir = check_output_folder(Path(args.out) if args.out else default_reproduce_dir())  # before the work
    config = ReproduceConfig(
        seed=args.seed, n_pairs=args.pairs, n_steps=args.steps, max_lengths=lengths, csv_paths=tuple(args.csv or ()),
        misread=args.misread, model=args.model, learner=args.learner or "suffix", paper_exact=args.paper_exact,
    )
    result = run_reproduce(config, progress=lambda line: print(line, file=sys.stderr, flush=True))
    report = write_report(result, out_dir)
    print(report)
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add this capability's subcommands to the ``shadowpsr`` parser."""
    parser = subparsers.add_parser(
        "reproduce",
        help="paper section III on simulated human-human pairs: Markdown report + error figures",
        description="Learn a PSR online on simulated human-human pairs (III-C) against the naive predictor, order-1 and "
        "order-2 Markov predictors and the Bayes floor; writes report.md and figures. Default: pairs with memory and a PSR "
        "that chooses its tests from the data; --paper-exact runs the paper's gradient PSR as written "
        "(docs/paper-departures.md).",
    )
    parser.add_argument("--out", help="output folder (default: $SHADOWPSR_DATA/reproduce)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulated pairs (default 0; pair i gets 1000 * seed + i)")
    parser.add_argument("--pairs", type=int, default=6, help="number of pairs (default 6, as in the paper)")
    parser.add_argument("--steps", type=int, default=None,
                        help="steps per pair (default 2000 for pairs with memory, ~4 min at 8 Hz; 1000, the paper's, otherwise)")
    parser.add_argument("--model", default="memory", choices=("memory", "fig2"),
                        help="simulated pairs: with memory (default) or the paper's two-state Fig. 2 model")
    parser.add_argument("--learner", default=None, choices=("suffix", "gradient", "shuffled"),
                        help="the PSR: suffix-history PSR (default), the paper's gradient PSR, or the default PSR fed "
                        "shuffled actions (a broken learner, to see the report fail)")
    parser.add_argument("--paper-exact", action="store_true",
                        help="the paper as written: gradient PSR, all length-2 tests, discovery half-way, Pr(o) unnormalised")
    parser.add_argument("--lengths", type=_lengths, default=None,
                        help="maximum initial test lengths of the gradient PSR, one table each (default 2; e.g. 2,3,4)")
    parser.add_argument(
        "--misread", type=float, default=0.0,
        help="Fig. 2 pairs: probability that the recogniser misreads a player's behaviour per step (default 0)",
    )
    parser.add_argument(
        "--csv", nargs="+", metavar="FILE", help="recorded behaviour streams (header x,y; Nod/Talk/None per step) instead of simulated pairs"
    )
    parser.set_defaults(func=_run_reproduce)
