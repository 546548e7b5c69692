"""``shadowpsr psr`` subcommands: rank, sample and evaluate (PSR learning on standard systems).

``shadowpsr psr rank FILE.POMDP [--max-length K] [--json]``
    The linear dimension (rank of the exact system-dynamics matrix from the file's start
    distribution) and the core tests found (breadth first, shortest first). ``--json`` prints
    ``{"file", "linear_dimension", "belief_rank", "max_length", "core_tests": ["[a o]..."]}``.

``shadowpsr psr sample FILE.POMDP --steps N --seed S [--policy uniform] -o seq.csv``
    One trajectory from the start distribution: CSV header ``action,observation`` with the
    file's symbol names (indices where it has none).

``shadowpsr psr evaluate seq.csv [--learner gradient|spectral|refined|naive|exact] [--model FILE.POMDP]
[--max-length K] [--rank R] [--discover-at FRACTION] [--predictions out.csv] [--test other.csv] [--json]``
    Online evaluation (predict, then learn, step by step). ``--model`` gives the symbols and
    the exact model (the sequence must start at its start distribution): the MSE of
    Pr(o | h, a) against it, mean over steps and observations; ``exact`` needs it. Without
    ``--model`` the alphabet is the sorted symbols of seq.csv. ``--max-length K``: tests up to
    length K (gradient: the initial core tests, default 2; with more than 8 action-observation
    pairs, K >= 2 and no discovery, the co-executed form of psr.gradient_sparse; spectral, refined:
    tests and suffix histories, chosen from the training data when not given; ``--rank`` the
    same for the dimension). ``refined`` fits in batch (the train figures are in-sample).
    ``--discover-at F`` (gradient): QR discovery after the fraction F of the training steps
    (the paper: 0.5). ``--test other.csv``: measure, without learning, on the
    second file after training on the first. ``--predictions`` writes
    ``step,action,observation,p_<symbol>...`` for the measured sequence. ``--json`` prints
    ``{"learner", "train": M, "test": M | null, "core_tests": [...], "rank": int | null,
    "selection": what model selection tried and chose (spectral, refined) | null}`` with
    M = ``{"file", "steps", "error_rate", "log_loss", "naive_error_rate", "mse" (null without
    --model)}``. Progress goes to stderr every 100,000 steps.

Bad input (missing or malformed file, unknown symbols, nonsense options) is one line on
stderr and exit status 2; nothing is written.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np

from app.errors import CommandError
from app.psr_io import check_writable, read_pomdp, read_sequence, write_predictions, write_sequence_chunks
from psr.learner import OnlineLearner
from psr.pomdp import POMDP

LEARNERS = ("gradient", "spectral", "refined", "naive", "exact")
SPARSE_PAIRS = 8  # above this many action-observation pairs the gradient learner is psr.gradient_sparse


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add this capability's subcommands to the ``shadowpsr`` parser."""
    psr = subparsers.add_parser("psr", help="predictive state representations on standard POMDPs and your data")
    commands = psr.add_subparsers(dest="psr_command", metavar="SUBCOMMAND")
    commands.required = True

    rank = commands.add_parser(
        "rank", help="linear dimension and core tests of a .POMDP file",
        epilog='--json prints {"file", "linear_dimension", "belief_rank", "max_length", "core_tests": ["[a o]..."]}')
    rank.add_argument("file", help="a Cassandra .POMDP file")
    rank.add_argument("--max-length", type=int, help="search core tests up to this length only")
    rank.add_argument("--json", action="store_true", help="print JSON (see the module documentation)")
    rank.set_defaults(func=run_rank)

    sample = commands.add_parser("sample", help="sample a trajectory of a .POMDP file to CSV")
    sample.add_argument("file", help="a Cassandra .POMDP file")
    sample.add_argument("--steps", type=int, required=True, help="number of action-observation pairs")
    sample.add_argument("--seed", type=int, required=True, help="random seed")
    sample.add_argument("--policy", default="uniform", help="behaviour policy (uniform)")
    sample.add_argument("-o", "--output", required=True, help="CSV to write (action,observation)")
    sample.set_defaults(func=run_sample)

    evaluate = commands.add_parser(
        "evaluate", help="online evaluation of a learner on a CSV sequence",
        epilog='--json prints {"learner", "train": M, "test": M or null, "core_tests": [...], "rank": int or null} '
               'with M = {"file", "steps", "error_rate", "log_loss", "naive_error_rate", "mse" (null without '
               '--model)}; mse is the mean over steps and observations of (p_hat - p_exact)^2.')
    evaluate.add_argument("sequence", help="CSV with header action,observation")
    evaluate.add_argument("--learner", default="gradient",
                          help="gradient (the paper's), spectral, refined (spectral, then EM from it), naive or exact")
    evaluate.add_argument("--model", help="the generating .POMDP file: symbols and the exact model")
    evaluate.add_argument("--max-length", type=int,
                          help="longest test (gradient: default 2; spectral, refined: tests and histories, "
                               "default chosen from the training data)")
    evaluate.add_argument("--rank", type=int, help="spectral, refined: the PSR dimension (default chosen from the training data)")
    evaluate.add_argument("--discover-at", type=float, help="gradient: run discovery at this fraction (0..1)")
    evaluate.add_argument("--predictions", help="CSV of per-step predictions to write")
    evaluate.add_argument("--test", help="a second CSV to measure on without learning")
    evaluate.add_argument("--json", action="store_true", help="print JSON (see the module documentation)")
    evaluate.set_defaults(func=run_evaluate)


# ---- rank ---------------------------------------------------------------------------------------
def run_rank(args: argparse.Namespace) -> int:
    from psr.exact import linear_dimension
    from psr.sequences import Alphabet, format_test

    if args.max_length is not None and args.max_length < 1:
        raise CommandError(f"--max-length must be at least 1, got {args.max_length}")
    pomdp = read_pomdp(args.file)
    found = linear_dimension(pomdp, max_length=args.max_length)
    alphabet = Alphabet(pomdp.actions, pomdp.observations)
    tests = [format_test(q, alphabet) for q in found.core_tests]
    if args.json:
        print(json.dumps({"file": args.file, "linear_dimension": found.rank, "belief_rank": found.belief_rank,
                          "max_length": args.max_length, "core_tests": tests}))
    else:
        limit = "" if args.max_length is None else f" (tests up to length {args.max_length})"
        print(f"{args.file}: linear dimension {found.rank}{limit}; "
              f"{pomdp.n_states} states, {pomdp.n_actions} actions, {pomdp.n_observations} observations")
        print("core tests: " + " ".join(tests))
    return 0


# ---- sample -------------------------------------------------------------------------------------
MAX_SAMPLE_STEPS = 10**9
_SAMPLE_CHUNK = 1_000_000


def _check_seed(seed: int) -> None:
    if not 0 <= seed < 2**63:
        raise CommandError(f"--seed must be a non-negative integer below 2^63, got {seed}")


def run_sample(args: argparse.Namespace) -> int:
    import shutil

    from psr.sampling import POLICIES, sample_chunks

    if not 1 <= args.steps <= MAX_SAMPLE_STEPS:
        raise CommandError(f"--steps must be 1..{MAX_SAMPLE_STEPS:,}, got {args.steps}")
    _check_seed(args.seed)
    if args.policy not in POLICIES:
        raise CommandError(f"--policy {args.policy!r} is not one of: {', '.join(POLICIES)}")
    output = check_writable(args.output, inputs=[args.file])
    pomdp = read_pomdp(args.file)
    row_bytes = max(len(x) for x in pomdp.actions) + max(len(x) for x in pomdp.observations) + 2
    needed = args.steps * row_bytes
    free = shutil.disk_usage(output.parent).free
    if needed > free:
        raise CommandError(f"{output}: {args.steps:,} steps need up to {needed / 2**20:,.0f} MiB; "
                           f"{output.parent} has {free / 2**20:,.0f} MiB free")
    pieces = sample_chunks(pomdp, args.steps, seed=args.seed, policy=args.policy, chunk=_SAMPLE_CHUNK)
    write_sequence_chunks(output, pomdp.actions, pomdp.observations,
                          ((piece.actions, piece.observations) for piece in pieces))
    print(f"{args.output}: {args.steps} steps of {args.file} (policy {args.policy}, seed {args.seed})")
    return 0


# ---- evaluate -----------------------------------------------------------------------------------
def _check_evaluate_options(args: argparse.Namespace) -> None:
    if args.learner not in LEARNERS:
        raise CommandError(f"--learner {args.learner!r} is not one of: {', '.join(LEARNERS)}")
    if args.max_length is not None and not 1 <= args.max_length <= 4:
        raise CommandError(f"--max-length must be 1..4, got {args.max_length}")
    if args.discover_at is not None:
        if not 0.0 < args.discover_at < 1.0:
            raise CommandError(f"--discover-at must be a fraction strictly between 0 and 1, got {args.discover_at}")
        if args.learner != "gradient":
            raise CommandError("--discover-at applies to the gradient learner only")
    if args.learner == "exact" and not args.model:
        raise CommandError("--learner exact needs --model FILE.POMDP")
    if args.rank is not None:
        if args.rank < 1:
            raise CommandError(f"--rank must be at least 1, got {args.rank}")
        if args.learner not in ("spectral", "refined"):
            raise CommandError("--rank applies to the spectral and refined learners only")
    if args.predictions:
        check_writable(args.predictions, inputs=[args.sequence, args.test, args.model])


def _make_learner(args: argparse.Namespace, n_actions: int, n_observations: int,
                  pomdp: POMDP | None) -> OnlineLearner:
    name, max_length = args.learner, args.max_length
    if name == "gradient":
        from psr.gradient import GradientPSR

        if n_actions * n_observations > SPARSE_PAIRS and args.discover_at is None and (max_length or 2) >= 2:
            from psr.gradient_sparse import SparseGradientPSR  # (imports scipy: only when used)

            return SparseGradientPSR(n_actions, n_observations, max_length=max_length or 2)
        return GradientPSR(n_actions, n_observations, max_length=max_length or 2)
    if name in ("spectral", "refined"):
        from psr.refined import RefinedPSR
        from psr.spectral import SpectralPSR

        options = {"rank": args.rank, "test_length": max_length, "history_length": max_length}
        if name == "spectral":
            return SpectralPSR(n_actions, n_observations, **options)
        return RefinedPSR(n_actions, n_observations, **options)
    if name == "naive":
        from psr.naive import NaivePredictor

        return NaivePredictor(n_actions, n_observations)
    from psr.exact import ExactPSR

    if pomdp is None:
        raise CommandError("--learner exact needs --model FILE.POMDP")
    return ExactPSR(pomdp)


def _progress(label: str, total: int):
    if total < 100_000:
        return None
    return lambda done, _: print(f"{label}: {done}/{total} steps", file=sys.stderr, flush=True)


def _measure(learner: Any, path: str, actions: np.ndarray, observations: np.ndarray, pomdp: Any | None,
             learn: bool, discover_at: float | None = None) -> tuple[dict[str, Any], np.ndarray]:
    from psr.evaluation import evaluate_online, summarise
    from psr.exact import belief_predictions
    from psr.exceptions import PSRError

    truth = None
    if pomdp is not None:
        try:
            truth = belief_predictions(pomdp, actions, observations)
        except PSRError as error:  # an impossible observation under the model
            raise CommandError(f"{path}: does not fit --model: {error}") from None
    label = f"{'train' if learn else 'test'} {path}"
    if learn and getattr(learner, "fitted_in_batch", False):
        # a batch learner (refined): fit on the whole file, then measure in-sample without learning
        learner.fit(actions, observations)
        learner.reset_history()
        result = evaluate_online(learner, actions, observations, truth, learn=False, progress=_progress(label, len(actions)))
        return {"file": path, "in_sample": True, **result.as_dict()}, result.predictions
    if discover_at is None:
        result = evaluate_online(learner, actions, observations, truth, learn=learn,
                                 progress=_progress(label, len(actions)))
        return {"file": path, **result.as_dict()}, result.predictions
    split = max(1, int(round(discover_at * len(actions))))
    first = evaluate_online(learner, actions[:split], observations[:split],
                            None if truth is None else truth[:split], progress=_progress(label, split))
    learner.discover("qr", noise_factor="select")
    second = evaluate_online(learner, actions[split:], observations[split:],
                             None if truth is None else truth[split:], progress=_progress(label, len(actions) - split))
    predictions = np.vstack([first.predictions, second.predictions])
    return {"file": path, **summarise(predictions, observations, truth).as_dict()}, predictions


def run_evaluate(args: argparse.Namespace) -> int:
    from psr.sequences import Alphabet, format_test

    _check_evaluate_options(args)
    pomdp = read_pomdp(args.model) if args.model else None
    alphabet = Alphabet(pomdp.actions, pomdp.observations) if pomdp is not None else None
    actions, observations, alphabet = read_sequence(args.sequence, alphabet)
    test_data = read_sequence(args.test, alphabet) if args.test else None
    learner = _make_learner(args, alphabet.n_actions, alphabet.n_observations, pomdp)
    train, predictions = _measure(learner, args.sequence, actions, observations, pomdp, True, args.discover_at)
    test = None
    measured = (actions, observations)
    if test_data is not None:
        learner.reset_history()
        test, predictions = _measure(learner, args.test, test_data[0], test_data[1], pomdp, False)
        measured = (test_data[0], test_data[1])
    core = getattr(learner, "core_tests_", None)
    core_tests = [format_test(q, alphabet) for q in core] if core is not None else []
    rank = getattr(learner, "rank_", None) if args.learner in ("spectral", "refined") else len(core_tests) or None
    selection = learner.selection_report() if hasattr(learner, "selection_report") else None
    result = getattr(learner, "discovery_", None)
    if selection is None and result is not None:
        selection = {"method": f"discovery ({result.method}); noise factor of the counts' threshold chosen by "
                               "held-out likelihood", "threshold": result.threshold, "rank": result.rank,
                     "noise_factor": getattr(learner, "discovery_selection_", None)}
    if args.predictions:
        _write_predictions(args.predictions, alphabet, measured, predictions)
    if args.json:
        print(json.dumps({"learner": args.learner, "train": train, "test": test, "core_tests": core_tests,
                          "rank": rank, "selection": selection}, default=_json_default))
        return 0
    for title, summary in (("train (online)" if not train.get("in_sample") else "train (in-sample)", train),
                           ("test (no learning)", test)):
        if summary is None:
            continue
        line = (f"{title}: {summary['file']}: {summary['steps']} steps; one-step error {summary['error_rate']:.4f}; "
                f"log-loss {summary['log_loss']:.4f}; naive error {summary['naive_error_rate']:.4f}")
        if summary["mse"] is not None:
            line += f"; MSE vs exact {summary['mse']:.3g}"
        print(line)
    chosen = selection.get("chosen") if isinstance(selection, dict) else None
    print(f"learner {args.learner}; core tests ({len(core_tests)}): {' '.join(core_tests) or '-'}"
          + (f"; rank {rank}" if args.learner in ("spectral", "refined") else "")
          + (f"; chosen from the training data: {json.dumps(chosen, default=_json_default)}" if chosen else ""))
    return 0


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON: {type(value).__name__}")


def _write_predictions(path: str, alphabet: Any, measured: tuple[np.ndarray, np.ndarray], predictions: np.ndarray) -> None:
    """step,action,observation,p_<symbol>... (probabilities rounded to 6 decimals)."""
    header = ["step", "action", "observation"] + [f"p_{symbol}" for symbol in alphabet.observations]
    actions, observations = measured
    write_predictions(path, header, actions, alphabet.actions, observations, alphabet.observations, predictions)
