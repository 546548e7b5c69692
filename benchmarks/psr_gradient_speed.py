"""Online gradient PSR speed: update steps per second with the paper's 20 tests, one core.

Goals: fit >= 100,000 steps/s; all length-2 tests of shuttle.95, 4x3.95 and cheese.95
(psr/gradient_sparse.py) >= 20,000 steps/s; the 20-test model end to end through
``shadowpsr psr evaluate seq.csv --predictions out.csv`` (CSV parsing, learning, error rates
and the predictions file; a 10^6-step sequence) >= 150,000 steps/s. The end-to-end figure
is the median of ``--repeat`` runs, by wall clock and by the command's CPU time. Measures
three ways of learning the same sequence:

- ``fit`` (the batch entry point; same result as calling ``update`` step by step),
- ``fit`` with behaviour probabilities (the importance-weighted general step),
- the per-step ``predict`` + ``update`` pair the interaction loop calls.

Each run learns one long sequence in consecutive segments (``fit`` on slices continues where
the last slice ended, so the result equals one call over the whole sequence; checked here)
and times every segment by this process's CPU time. Printed per way: the whole-run rate,
and the best, median and 10th-percentile segment. On a shared machine other tenants slow
whole seconds at a time; the best segment is the code's undisturbed speed (the figure
``timeit`` recommends), the median and 10th percentile show how much interference there was.

With ``--call-costs`` it also times, one by one, the numpy calls of the fast step
(psr/gradient_fast.py) on the buffers of a fitted learner: their sum bounds what any loop of
those calls can reach (the learner's steps/s is at most 10^9 / sum of ns).

    python benchmarks/psr_gradient_speed.py [--steps 200000] [--segment 10000] [--repeat 3] [--max-length 2]
        [--systems-steps 20000] [--end-to-end-steps 1000000] [--data-dir ../shared/data/pomdp] [--call-costs]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core, as the goal is stated
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this tree's psr, not an installed one
from psr.gradient import GradientPSR  # noqa: E402

GOAL = 100_000  # [steps/s]
SYSTEMS_GOAL = 20_000  # [steps/s] all length-2 tests of the large alphabets
END_TO_END_GOAL = 150_000  # [steps/s] psr evaluate, CSV in, predictions out
DATA = next((folder for folder in (Path(os.environ.get("SHADOWPSR_SHARED", "/nonexistent")) / "data" / "pomdp",
                                    Path(__file__).resolve().parents[2] / "shared" / "data" / "pomdp",
                                    Path("/work/shared/data/pomdp")) if folder.is_dir()),
            Path(__file__).resolve().parents[2] / "shared" / "data" / "pomdp")
ROOT = Path(__file__).resolve().parents[1]


def systems_speed(data_dir: Path, steps: int, repeat: int) -> list[str]:
    """Steps/s (CPU time, median of runs) of the length-2 learner on the large alphabets."""
    from psr.gradient_sparse import SparseGradientPSR
    from psr.pomdp import parse_pomdp
    from psr.sampling import sample_trajectory

    lines = []
    for name in ("shuttle.95", "4x3.95", "cheese.95"):
        pomdp = parse_pomdp((data_dir / f"{name}.POMDP").read_text(), name)
        data = sample_trajectory(pomdp, steps, seed=1)
        rates = []
        for _ in range(repeat):
            learner = SparseGradientPSR(pomdp.n_actions, pomdp.n_observations, max_length=2)
            start = time.process_time()
            learner.fit(data.actions, data.observations)
            rates.append(steps / max(time.process_time() - start, 1e-9))
        median = statistics.median(rates)
        lines.append(f"  {name:12} {len(learner.tests_):4} tests: median {median:9,.0f} steps/s of {repeat} runs "
                     f"(goal {SYSTEMS_GOAL:,}: {'met' if median >= SYSTEMS_GOAL else 'NOT met'}; "
                     f"load average {os.getloadavg()[0]:.1f})")
    return lines


PHASES = """
import os, sys, time
start = time.process_time()
import app.cli, app.commands_psr as commands
from app.psr_io import read_sequence
from psr.evaluation import evaluate_online
from psr.gradient import GradientPSR
imported = time.process_time()
actions, observations, alphabet = read_sequence(sys.argv[1])
read = time.process_time()
result = evaluate_online(GradientPSR(alphabet.n_actions, alphabet.n_observations, 2), actions, observations)
learned = time.process_time()
commands._write_predictions(sys.argv[2], alphabet, (actions, observations), result.predictions)
written = time.process_time()
print(f"imports {imported - start:.2f} s, reading {read - imported:.2f} s, learning and measuring {learned - read:.2f} s, "
      f"writing the predictions {written - learned:.2f} s (CPU)")
"""  # psr evaluate's phases, one by one (the same calls run_evaluate makes)


def end_to_end(steps: int, repeat: int) -> list[str]:
    """``psr evaluate`` on a sampled 20-test-model sequence: median steps/s by wall and CPU time,
    and where the time of one run goes."""
    rng = np.random.default_rng(7)
    actions = rng.integers(0, 2, steps)
    observations = np.where(rng.random(steps) < 0.9, actions, 1 - actions)
    walls, cpus = [], []
    with tempfile.TemporaryDirectory() as folder:
        sequence = Path(folder) / "seq.csv"
        with sequence.open("w") as stream:
            stream.write("action,observation\n")
            stream.write("\n".join(f"{a},{o}" for a, o in zip(actions.tolist(), observations.tolist())) + "\n")
        command = [sys.executable, "-m", "app.cli", "psr", "evaluate", str(sequence), "--predictions",
                   str(Path(folder) / "out.csv")]
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        for _ in range(repeat):
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            start = time.perf_counter()
            subprocess.run(command, check=True, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            walls.append(steps / (time.perf_counter() - start))
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus.append(steps / (after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime))
        phases = subprocess.run([sys.executable, "-c", PHASES, str(sequence), str(Path(folder) / "out.csv")], check=True,
                                cwd=ROOT, env=env, capture_output=True, text=True).stdout.strip()
    wall, cpu = statistics.median(walls), statistics.median(cpus)
    return [f"  psr evaluate, 20 tests, {steps:,} steps: median {wall:,.0f} steps/s wall, {cpu:,.0f} steps/s CPU "
            f"of {repeat} runs (goal {END_TO_END_GOAL:,}: wall {'met' if wall >= END_TO_END_GOAL else 'NOT met'}, "
            f"CPU {'met' if cpu >= END_TO_END_GOAL else 'NOT met'}; load average {os.getloadavg()[0]:.1f})",
            f"  one run by phase: {phases}"]


def call_costs(learner: GradientPSR, number: int = 100_000) -> list[str]:
    """CPU ns of each numpy call of one fast step (psr.gradient_fast), best of 5 repeats, on
    copies of a fitted learner's buffers (the learner is not changed)."""
    import timeit

    from psr.gradient_fast import _clip
    from psr.linear import PROBABILITY_MAX, PROBABILITY_MIN

    fast = learner._fast_tables()
    node = fast.last[1] if fast.last is not None else next(iter(fast.nodes.values()))
    store = learner._s.store.copy()
    flat = store.reshape(-1)
    both, products, errors, spread = node.both.copy(), node.products.copy(), node.errors.copy(), node.spread_buffer.copy()
    n = errors.size
    current, features, errors_column = both[:n], both[n:], errors[:, None]
    scratch, current_flat = np.empty_like(current), current.reshape(-1)
    k = learner._s.k
    spread_columns = spread[:, :k]
    block = store[node.entry.first : node.entry.first + k + 1]  # [m_ao | 1 ; M_ao | 1] of the node's pair
    values, previous, new, copy = np.empty(k + 1), store[-2].copy(), np.empty(k), np.empty(k)  # [p | 0]: a ring row
    head, tail = values[0:1].reshape(()), values[1:]
    low, high = np.full(k, PROBABILITY_MIN), np.full(k, PROBABILITY_MAX)
    rate = fast.rates_for(learner.n_steps_, 1)[0]
    block.dot(previous, values)
    calls = {
        "gather [m | 1 ; p | chi] (take)": lambda: store.take(node.gather, 0, both, "clip"),
        "products (multiply)": lambda: np.multiply(current, features, products),
        "errors (dot with r_t)": lambda: products.dot(rate, errors),
        "spread the errors (setitem)": lambda: spread_columns.__setitem__(Ellipsis, errors_column),
        "scaled features (multiply)": lambda: np.multiply(features, spread, scratch),
        "update (add)": lambda: np.add(current, scratch, scratch),
        "write back (scatter)": lambda: flat.__setitem__(node.flat_rows, current_flat),
        "state product (dot)": lambda: block.dot(previous, values),
        "denominator check": lambda: values[0] < PROBABILITY_MIN,
        "state (divide)": lambda: np.divide(tail, head, new),
        "state (clip)": lambda: _clip(new, low, high, new),
        "ring copy (setitem)": lambda: copy.__setitem__(Ellipsis, new),
    }
    lines, total = [], 0.0
    for name, call in calls.items():
        cost = min(timeit.Timer(call, timer=time.process_time).repeat(number=number, repeat=5)) / number * 1e9
        total += cost
        lines.append(f"  {name:34} {cost:6.0f} ns")
    lines.append(f"  {'sum (no loop, no Python)':34} {total:6.0f} ns: at most {1e9 / total:,.0f} steps/s "
                 f"(load average {os.getloadavg()[0]:.1f})")
    return lines


def segment_rates(learn, n_steps: int, segment: int) -> tuple[float, list[float]]:
    """Call ``learn(start, stop)`` over consecutive segments: (whole-run steps/s, per-segment steps/s)."""
    rates, total = [], 0.0
    for start in range(0, n_steps, segment):
        stop = min(n_steps, start + segment)
        cpu = time.process_time()
        learn(start, stop)
        elapsed = max(time.process_time() - cpu, 1e-9)
        total += elapsed
        rates.append((stop - start) / elapsed)
    return n_steps / total, rates


def measure(actions: np.ndarray, observations: np.ndarray, args: argparse.Namespace,
            reference: GradientPSR) -> dict[str, tuple[float, list[float]]]:
    """One run of each way of learning: name -> (whole-run steps/s, per-segment steps/s);
    the segmented fit must end where ``reference`` (one fit of the whole sequence) did."""
    n = actions.size
    fitted = GradientPSR(max_length=args.max_length)
    results = {"fit (uniform policy)": segment_rates(lambda i, j: fitted.fit(actions[i:j], observations[i:j]), n, args.segment)}
    if not np.array_equal(reference.extension_parameters_, fitted.extension_parameters_):
        sys.exit("psr_gradient_speed: fitting in segments differs from one fit (the learner is not online)")
    weighted = GradientPSR(max_length=args.max_length)
    probabilities = np.full(n, 0.5 + 1e-9)  # weight just below 1: the general, importance-weighted step
    n_weighted = min(n, args.steps_slow)
    results["fit (behaviour probabilities)"] = segment_rates(
        lambda i, j: weighted.fit(actions[i:j], observations[i:j], probabilities[i:j]), n_weighted, args.segment
    )
    stepped = GradientPSR(max_length=args.max_length)
    pairs = list(zip(actions.tolist(), observations.tolist()))

    def per_step(i: int, j: int) -> None:
        predict, update = stepped.predict, stepped.update
        for a, o in pairs[i:j]:
            predict(a)
            update(a, o)

    results["predict + update per step"] = segment_rates(per_step, min(n, args.steps_slow), args.segment)
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200_000, help="steps learned by fit per run")
    parser.add_argument("--steps-slow", type=int, default=50_000, help="steps for the weighted fit and the per-step pair")
    parser.add_argument("--segment", type=int, default=10_000, help="steps timed together")
    parser.add_argument("--max-length", type=int, default=2, help="core tests: all tests up to this length (2: the paper's 20)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeat", type=int, default=3, help="runs of each way of learning")
    parser.add_argument("--systems-steps", type=int, default=20_000, help="steps per large-alphabet run (0: skip)")
    parser.add_argument("--end-to-end-steps", type=int, default=1_000_000, help="steps of the psr evaluate run (0: skip)")
    parser.add_argument("--data-dir", type=Path, default=DATA, help="folder of the .POMDP files")
    parser.add_argument("--call-costs", action="store_true", help="time each numpy call of the fast step")
    args = parser.parse_args()
    for name in ("steps", "steps_slow", "segment", "repeat"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be at least 1")
    rng = np.random.default_rng(args.seed)
    actions = rng.integers(0, 2, args.steps)
    observations = np.where(rng.random(args.steps) < 0.9, actions, 1 - actions)  # Pr(o = a | a) = 0.9
    learner = GradientPSR(max_length=args.max_length).fit(actions, observations)
    runs = []
    for run in range(args.repeat):
        print(f"run {run + 1}/{args.repeat} ...", file=sys.stderr, flush=True)
        runs.append(measure(actions, observations, args, learner))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"gradient PSR, {len(learner.tests_)} tests (max length {args.max_length}), one core, CPU time, "
          f"{args.repeat} run(s) in {args.segment:,}-step segments, load average {load:.2f}")
    print(f"  {'':32} {'whole run':>10} {'best seg':>10} {'median seg':>11} {'10th pct':>10}")
    for name in runs[0]:
        whole = max(run[name][0] for run in runs)
        segments = sorted(rate for run in runs for rate in run[name][1])
        tenth = segments[len(segments) // 10]
        print(f"  {name:32} {whole:10,.0f} {segments[-1]:10,.0f} {statistics.median(segments):11,.0f} {tenth:10,.0f}")
    fit_whole = max(run["fit (uniform policy)"][0] for run in runs)
    print(f"  goal {GOAL:,} steps/s for fit: {'met' if fit_whole >= GOAL else 'NOT met'} by the best whole run")
    print(f"  final Pr(o = a | a) = {learner.predict(0)[0]:.3f}, {learner.predict(1)[1]:.3f} (truth 0.9)")
    if args.call_costs:
        print("the numpy calls of one fast step (psr/gradient_fast.py), CPU time each:")
        print("\n".join(call_costs(learner)))
    if args.systems_steps:
        print("all tests up to length 2 on the large alphabets (psr.gradient_sparse), CPU time:")
        print("\n".join(systems_speed(args.data_dir, args.systems_steps, args.repeat)))
    if args.end_to_end_steps:
        print("end to end:")
        print("\n".join(end_to_end(args.end_to_end_steps, args.repeat)))
    print(f"load average at the end {os.getloadavg()[0]:.2f} (figures on a loaded machine are provisional)")


if __name__ == "__main__":
    main()
