"""Family benchmark: PSR learners on random aliased POMDPs, against an EM-trained HMM peer.

Systems come from psr.random_systems (aliased states; half deterministic, half noisy), with
sizes drawn per system: states 3-12, actions 1-3, observations 2-4. Each system's seed fixes
the system, the training trajectory and the test trajectory (10^4 steps from the start
distribution, uniform random policy). Learners are trained on the first 10^4, 10^5, 10^6
steps and measured without learning on the test trajectory: the MSE of Pr(o | h, a) against
the exact belief filter (mean over steps and observations).

Learners:
- spectral: psr.SpectralPSR, rank and lengths chosen by held-out likelihood of its training tail;
- refined: psr.refined.RefinedPSR, the spectral model refined by EM (states chosen likewise);
- gradient: psr.GradientPSR (the paper's III-C learner), all tests up to length 2;
- naive: the last observation repeats;
- hmm (the peer): psr.iohmm.InputOutputHMM, an input-output HMM (actions are inputs, as
  in the POMDP) with as many states as the true system, Baum-Welch from ``--hmm-starts``
  random starts (Dirichlet rows), at most 300 iterations, the most likely kept. It is our
  own EM: hmmlearn's CategoricalHMM would have to emit the actions, and with the true
  number of states it cannot make transitions depend on them.

Two ways to choose systems: by seed (``--systems N``: sizes and kind drawn from each seed)
or ``--grid``: one system per cell of states x actions x observations x kind (default
3, 7, 12 states; 1, 2, 3 actions; 2, 3, 4 observations; deterministic and noisy: 54
systems), cell i of the grid drawn from seed base + i. ``--out results.jsonl`` appends one
line per finished system (a long run can be stopped and resumed: systems already in the
file are not run again), and ``--table results.jsonl`` prints the tables of whatever
finished.

Seeds: the systems numbered 0-99 (``--split tune``) are the ones the learners' settings
were developed on; the reported figures use systems 1000 onwards (``--split report``,
the default). Printed: per size, one row per system (MSE of each learner, chosen rank and
lengths, true linear dimension), then the median and worst ratio of each learner's MSE to
the peer's (MSEs below 1e-8 count as 1e-8 there: on deterministic systems two exact
learners would otherwise differ by factors of 10^20), over all systems and per number of
states. Timings go to stderr.

    python benchmarks/psr_random_family.py                          # 12 report systems, all sizes (hours)
    python benchmarks/psr_random_family.py --sizes 10000 100000 --systems 6 --jobs 2
    python benchmarks/psr_random_family.py --grid --steps 10000 100000 --jobs 2 --out grid.jsonl
    python benchmarks/psr_random_family.py --table grid.jsonl
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from psr.evaluation import evaluate_online  # noqa: E402
from psr.exact import belief_predictions, linear_dimension  # noqa: E402
from psr.gradient import GradientPSR  # noqa: E402
from psr.gradient_sparse import SparseGradientPSR  # noqa: E402
from psr.iohmm import InputOutputHMM  # noqa: E402
from psr.naive import NaivePredictor  # noqa: E402
from psr.random_systems import random_pomdp  # noqa: E402
from psr.refined import RefinedPSR  # noqa: E402
from psr.sampling import sample_trajectory  # noqa: E402
from psr.spectral import SpectralPSR  # noqa: E402

TUNING_SEEDS = range(0, 100)  # systems the settings were developed on
REPORT_SEEDS = range(1000, 2000)  # systems the figures are reported on
LEARNERS = ("spectral", "refined", "gradient", "naive", "hmm")
TEST_STEPS = 10_000
RATIO_FLOOR = 1e-8  # MSEs below this count as this in the ratios (both exact for any use)


SPARSE_PAIRS = 8  # above this many action-observation pairs the gradient learner is the sparse one (as psr evaluate)


def system(seed: int, cell: tuple[int, int, int, str] | None = None):
    """The system of a seed: sizes and kind from the seed (or the grid ``cell``), then the POMDP."""
    rng = np.random.default_rng(seed)
    n_states, n_actions, n_observations = int(rng.integers(3, 13)), int(rng.integers(1, 4)), int(rng.integers(2, 5))
    kind = "deterministic" if seed % 2 == 0 else "noisy"
    if cell is not None:
        n_states, n_actions, n_observations, kind = cell
    return random_pomdp(rng, n_states, n_actions, n_observations, kind, name=f"system-{seed}"), kind


def grid_cells(states: list[int], actions: list[int], observations: list[int],
               kinds: list[str]) -> list[tuple[int, int, int, str]]:
    """Every (states, actions, observations, kind) of the grid, in a fixed order."""
    return list(itertools.product(states, actions, observations, kinds))


def measure(learner, test, truth) -> float:
    learner.reset_history()
    return float(evaluate_online(learner, test.actions, test.observations, truth, learn=False).mse)


def run_system(seed: int, sizes: list[int], learners: list[str], hmm_starts: int,
               cell: tuple[int, int, int, str] | None = None) -> dict:
    """Every learner on every size of one system: {"rows": {size: {...}}, ...}."""
    begun = time.perf_counter()
    pomdp, kind = system(seed, cell)
    train = sample_trajectory(pomdp, max(sizes), seed=seed + 10**6)
    test = sample_trajectory(pomdp, TEST_STEPS, seed=seed + 2 * 10**6)
    truth = belief_predictions(pomdp, test.actions, test.observations)
    n_a, n_o, n_s = pomdp.n_actions, pomdp.n_observations, pomdp.n_states
    info = {"seed": seed, "kind": kind, "states": n_s, "actions": n_a, "observations": n_o,
            "linear_dimension": linear_dimension(pomdp).rank, "rows": {}}
    for size in sizes:
        a, o = train.actions[:size], train.observations[:size]
        row: dict = {}
        for name in learners:
            start = time.perf_counter()
            if name == "spectral":
                model = SpectralPSR(n_a, n_o).fit(a, o)
                row["spectral_choice"] = {**model.config_.as_dict(), "rank": model.rank_}
            elif name == "refined":
                model = RefinedPSR(n_a, n_o).fit(a, o)
                chosen = model.report_["chosen"]
                row["refined_choice"] = chosen.get("n_states", "spectral") if isinstance(chosen, dict) else chosen
            elif name == "gradient":
                kind_of = SparseGradientPSR if n_a * n_o > SPARSE_PAIRS else GradientPSR
                model = kind_of(n_a, n_o, max_length=2).fit(a, o)
            elif name == "naive":
                model = NaivePredictor(n_a, n_o)
            else:
                model = InputOutputHMM(n_a, n_o, n_s, n_init=hmm_starts, seed=seed).fit(a, o)
            row[name] = measure(model, test, truth)
            print(f"system {seed} ({kind} {n_s}/{n_a}/{n_o}) {size}: {name} {row[name]:.2e} "
                  f"{time.perf_counter() - start:.1f} s", file=sys.stderr, flush=True)
        info["rows"][size] = row
    info["seconds"] = round(time.perf_counter() - begun, 1)
    return info


def report(results: list[dict], sizes: list[int], learners: list[str]) -> str:
    lines = []
    for size in sizes:
        present = [info for info in results if size in info["rows"]]
        if not present:
            continue
        lines.append(f"\n### {size:,} training steps ({len(present)} systems)\n")
        lines.append("| system | kind | S/A/O | lin. dim | spectral choice (Lt, Lh, Lo, rank) | refined states | "
                     + " | ".join(learners) + " |")
        lines.append("|" + "---|" * (6 + len(learners)))
        for info in present:
            row = info["rows"][size]
            choice = row.get("spectral_choice")
            chosen = (f"{choice['test_length']}, {choice['history_length']}, {choice['observation_history_length']}, "
                      f"{choice['rank']}") if choice else "-"
            lines.append(f"| {info['seed']} | {info['kind']} | {info['states']}/{info['actions']}/{info['observations']} "
                         f"| {info['linear_dimension']} | {chosen} | {row.get('refined_choice', '-')} | "
                         + " | ".join(f"{row[name]:.2e}" for name in learners) + " |")
        lines.append("")
        lines.append("| learner | median MSE | worst MSE | systems at or below 1e-3 |")
        lines.append("|---|---|---|---|")
        for name in learners:
            mses = [info["rows"][size][name] for info in present]
            lines.append(f"| {name} | {np.median(mses):.2e} | {max(mses):.2e} | "
                         f"{sum(m <= 1e-3 for m in mses)} of {len(mses)} |")
        if "hmm" in learners:
            lines.append("")
            lines.append("| learner | median MSE / HMM | worst MSE / HMM | worst MSE |")
            lines.append("|---|---|---|---|")
            for name in learners:
                ratios = [max(info["rows"][size][name], RATIO_FLOOR) / max(info["rows"][size]["hmm"], RATIO_FLOOR)
                          for info in present]
                worst = max(info["rows"][size][name] for info in present)
                lines.append(f"| {name} | {np.median(ratios):.2f} | {max(ratios):.2f} | {worst:.2e} |")
            lines.append("")
            lines.append("| states | systems | " + " | ".join(f"{name}: median / worst ratio" for name in learners
                                                           if name != "hmm") + " |")
            lines.append("|" + "---|" * (1 + len(learners)))
            for n_states in sorted({info["states"] for info in present}):
                group = [info for info in present if info["states"] == n_states]
                cells = []
                for name in learners:
                    if name == "hmm":
                        continue
                    ratios = [max(info["rows"][size][name], RATIO_FLOOR) / max(info["rows"][size]["hmm"], RATIO_FLOOR)
                              for info in group]
                    cells.append(f"{np.median(ratios):.2f} / {max(ratios):.2f}")
                lines.append(f"| {n_states} | {len(group)} | " + " | ".join(cells) + " |")

    return "\n".join(lines)


def _load(path: str) -> list[dict]:
    """Finished systems of a results file (sizes as ints again)."""
    results = []
    with open(path) as stream:
        for line in stream:
            if line.strip():
                info = json.loads(line)
                info["rows"] = {int(size): row for size, row in info["rows"].items()}
                results.append(info)
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--split", choices=("report", "tune"), default="report",
                        help="report: systems 1000+ (the figures); tune: systems 0-99 (development)")
    parser.add_argument("--systems", type=int, default=12, help="how many systems of the split")
    parser.add_argument("--offset", type=int, default=0, help="skip this many systems of the split first")
    parser.add_argument("--sizes", "--steps", dest="sizes", type=int, nargs="*", default=[10**4, 10**5, 10**6],
                        help="training lengths (steps)")
    parser.add_argument("--grid", action="store_true", help="one system per grid cell (see --states etc.)")
    parser.add_argument("--states", type=int, nargs="*", default=[3, 7, 12])
    parser.add_argument("--actions", type=int, nargs="*", default=[1, 2, 3])
    parser.add_argument("--observations", type=int, nargs="*", default=[2, 3, 4])
    parser.add_argument("--kinds", nargs="*", default=["deterministic", "noisy"], choices=("deterministic", "noisy"))
    parser.add_argument("--out", help="append one JSON line per finished system here; skip systems already in it")
    parser.add_argument("--table", help="print the tables of a results file and stop")
    parser.add_argument("--learners", nargs="*", default=list(LEARNERS), choices=LEARNERS)
    parser.add_argument("--hmm-starts", type=int, default=2, help="random EM starts of the HMM peer")
    parser.add_argument("--jobs", type=int, default=1, help="systems run in parallel (processes)")
    args = parser.parse_args(argv)
    if args.table:
        results = _load(args.table)
        sizes = sorted({size for info in results for size in info["rows"]})
        learners = [name for name in LEARNERS if all(name in info["rows"][size] for info in results
                                                        for size in info["rows"])]
        print(f"MSE of Pr(o | h, a) vs the exact filter on a separate {TEST_STEPS}-step test sequence; "
              f"{len(results)} systems of {args.table} (seeds {', '.join(str(i['seed']) for i in results)})")
        print(report(results, sizes, learners))
        return 0
    pool_seeds = list(REPORT_SEEDS if args.split == "report" else TUNING_SEEDS)
    if args.grid:
        cells = grid_cells(args.states, args.actions, args.observations, args.kinds)
        if len(cells) > len(pool_seeds) - args.offset:
            parser.error(f"the grid has {len(cells)} cells; the {args.split} split has {len(pool_seeds)} seeds")
        jobs = list(zip(pool_seeds[args.offset : args.offset + len(cells)], cells))
    else:
        jobs = [(seed, None) for seed in pool_seeds[args.offset : args.offset + args.systems]]
    sizes = sorted(args.sizes)
    done: dict[int, dict] = {}
    if args.out and os.path.exists(args.out):
        done = {info["seed"]: info for info in _load(args.out) if set(info["rows"]) >= set(sizes)}
    todo = [(seed, cell) for seed, cell in jobs if seed not in done]
    if args.grid:  # a fixed shuffle, so that a run stopped early still covers the grid
        todo = [todo[i] for i in np.random.default_rng(0).permutation(len(todo))]
    print(f"{len(jobs)} systems, {len(jobs) - len(todo)} already in {args.out}; running {len(todo)} "
          f"with {args.jobs} process(es)", file=sys.stderr, flush=True)
    results = [done[seed] for seed, _ in jobs if seed in done]

    def finished(info: dict) -> None:
        results.append(info)
        print(f"finished system {info['seed']} ({len(results)}/{len(jobs)}) in {info['seconds']} s",
              file=sys.stderr, flush=True)
        if args.out:
            with open(args.out, "a") as stream:
                stream.write(json.dumps(info) + "\n")

    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as pool:
            futures = [pool.submit(run_system, seed, sizes, args.learners, args.hmm_starts, cell) for seed, cell in todo]
            for future in as_completed(futures):  # recorded as they finish, whatever the order
                finished(future.result())
    else:
        for seed, cell in todo:
            finished(run_system(seed, sizes, args.learners, args.hmm_starts, cell))
    order = {seed: i for i, (seed, _) in enumerate(jobs)}
    results.sort(key=lambda info: order[info["seed"]])
    load = os.getloadavg()[0]
    print(f"MSE of Pr(o | h, a) vs the exact filter on a separate {TEST_STEPS}-step test sequence; "
          f"{args.split} systems {jobs[0][0]}..{jobs[-1][0]}{' (grid)' if args.grid else ''}; "
          f"load average at the end {load:.2f}")
    print(report(results, sizes, args.learners))
    return 0


if __name__ == "__main__":
    sys.exit(main())
