"""Closed-loop pilot study with simulated intent participants (paper IV-B, IV-C), headless.

N simulated participants (default 20) each play two phases of 5 minutes (imitate, then
non-imitate; a fresh Algorithm 1 controller per phase, as "each phase starts with the same
initial conditions"), with the improved controller (psr.controller defaults) and, with
``--controller paper``, the paper-exact one (``Algorithm1Controller(paper_exact=True)``).
Participant parameters vary (seeded); participant 7 has a tendency to mimic, like the paper's
subject 7. Participant seeds: ``--seed 0`` is reported; tune on other seeds (e.g. 1, 2).
Printed:

- hypothesis 1: the robot's imitation rate (A_t = 0: X_t = Y_{t-1}) per phase, over the whole
  phase and its exploitation stage; it holds for a participant when the whole-phase rate is
  higher in the imitate phase; a paired Wilcoxon test across participants;
- the survey (Table I analogue; SIMULATED answers, sample variance);
- hypothesis 2: Table II of the robot's final learner per participant and phase
  (psr.table2: marked entries, the bounded "most likely overall" rule, the phase verdict).

Run: PYTHONPATH=. python benchmarks/loop_intent_study.py [--participants 20] [--minutes 5]
     [--pixels | --arm wam4] [--controller improved|paper] [--seed 0]
(--pixels: the embedded loop, synthetic camera + perception + simulated WAM; slow.)
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ProcessPoolExecutor
from contextlib import nullcontext

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small matrices: BLAS threads only contend (as `shadowpsr` does)
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.stats import wilcoxon  # noqa: E402

from psr.table2 import extension_table, most_likely_overall, phase_verdict
from psr.sequences import format_test
from sessions.embedded import (
    EMBODIED_STEP_RATE_HZ, HUMAN_STEP_RATE_HZ, build_behaviour_loop, build_embedded_loop, default_controller_factory,
)
from sessions.loop import LoopConfig
from sessions.participants import IntentParticipant

PHASES = ("imitate", "non-imitate")
MIMIC_SUBJECT = 7
# The paper's Table II, most likely sequence per prefix [0 0], [0 1], [1 0], [1 1] (subjects 1-7).
PAPER_TABLE2 = {
    1: (("[0 0]", "[0 0]", "[0 0]", "[1 1]"), ("[0 0]", "[1 1]", "[0 0]", "[1 1]")),
    2: (("[0 0][0 0]", "[0 0]", "[1 0]", "[1 1]"), ("[0 0]", "[1 1]", "[0 0]", "[1 1]")),
    3: (("[0 0]", "[0 0]", "[0 0][0 0]", "[1 1]"), ("[0 0]", "[0 0]", "[0 0][0 0]", "[1 1]")),
    4: (("[0 0]", "[0 0]", "[0 0][0 0]", "[1 1]"), ("[1 1]", "[1 1]", "[1 0]", "[1 1]")),
    5: (("[0 0]", "[0 0]", "[0 0]", "[1 1]"), ("[1 1]", "[0 1][0 0]", "[1 1]", "[1 1]")),
    6: (("[0 0]", "[0 0]", "[0 0]", "[0 0]"), ("[1 0][1 1]", "[1 0]", "[1 1]", "[1 1]")),
    7: (("[1 1]", "[0 0]", "[0 0]", "[1 1]"), ("[0 0]", "[0 0]", "[0 0]", "[1 1]")),
}


def make_participant(index: int, seed: int, step_rate_hz: float = 8.0) -> IntentParticipant:
    rng = np.random.default_rng([seed, index, 31])
    return IntentParticipant(
        intent="imitate",
        tendency_to_mimic=0.1 if index == MIMIC_SUBJECT else 0.0,
        seed=1000 * seed + index,
        step_rate_hz=step_rate_hz,
        min_hold_s=float(rng.uniform(0.5, 1.0)),
        patience_s=float(rng.uniform(0.3, 0.8)),
        lead_mean_s=float(rng.uniform(2.0, 5.0)),
        copy_when_ignored=float(rng.uniform(0.5, 0.9)),
    )


def run_participant(index: int, seed: int, minutes: float, pixels: bool, arm: str | None, step_rate_hz: float,
                    controller: str) -> list[dict[str, object]]:
    participant = make_participant(index, seed, step_rate_hz)
    loop_seed = 1000 * seed + index
    factory = default_controller_factory(loop_seed, step_rate_hz=step_rate_hz, paper_exact=controller == "paper")
    if pixels:
        config = LoopConfig(step_rate_hz=step_rate_hz, seed=loop_seed, phase="imitate")
        loop = build_embedded_loop(seed=loop_seed, intent="imitate", person=participant, config=config,
                                   robot=arm or "wam4", controller_factory=factory)
    else:
        config = LoopConfig(step_rate_hz=step_rate_hz, seed=loop_seed, phase="imitate", keep_images=False)
        loop = build_behaviour_loop(seed=loop_seed, intent="imitate", person=participant, robot=arm, config=config,
                                    controller_factory=factory)
    n_steps = int(minutes * 60 * loop.config.step_rate_hz)
    rows = []
    for phase in PHASES:
        if phase != loop.phase:
            loop.set_phase(phase)
        steps = loop.run_steps(n_steps)
        actions = np.array([s.action for s in steps])
        observations = np.array([s.observation for s in steps])
        exploit = np.array([s.stage == "exploitation" for s in steps])
        final = loop.controller.learner  # the robot's own final learner (IV-C)
        table = extension_table(final, list(zip(actions.tolist(), observations.tolist())))
        best = most_likely_overall(table)
        answers = participant.survey()
        rows.append(
            {
                "participant": index,
                "phase": phase,
                "imitation": float(np.mean(actions == 0)),
                "imitation_exploit": float(np.mean(actions[exploit] == 0)) if exploit.any() else float("nan"),
                "match": float(np.mean(observations == 0)),
                "q1": answers.q1,
                "q2": answers.q2,
                "table": [(format_test(r.prefix), format_test(r.best_test) if r.valid else r.status) for r in table],
                "best": None if best is None else format_test(best.prefix),
                "verdict": phase_verdict(phase, table),
                "kept": len(final.core_tests_),
                "discoveries": int(getattr(loop.controller, "n_discoveries_", 0)),
                "first_discovery": next((s.step for s in steps if s.stage == "discovery"), None),
            }
        )
    return rows


def _run(job: tuple[int, int, float, bool, str | None, float, str]) -> list[dict[str, object]]:
    return run_participant(*job)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=20)
    parser.add_argument("--minutes", type=float, default=5.0, help="minutes per phase (paper: 5)")
    parser.add_argument("--seed", type=int, default=0, help="participant seeds (0: reported; tune on others)")
    parser.add_argument("--step-rate", type=float, default=None,
                        help="loop step rate [Hz] (default: 8 with the quick arm; EMBODIED_STEP_RATE_HZ with --arm or --pixels)")
    parser.add_argument("--pixels", action="store_true", help="embedded loop with real pixels and the simulated WAM (slow)")
    parser.add_argument("--arm", default=None, help="behaviour level but with this simulated arm (e.g. wam4) instead of a quick one")
    parser.add_argument("--jobs", type=int, default=1, help="participants run in parallel processes (results identical)")
    parser.add_argument("--first", type=int, default=1, help="first participant index (a slice of a study)")
    parser.add_argument("--controller", default="improved", choices=("improved", "paper"),
                        help="Algorithm 1 with our interpretations (default) or as written (paper_exact)")
    args = parser.parse_args()
    if args.step_rate is None:
        args.step_rate = EMBODIED_STEP_RATE_HZ if (args.arm or args.pixels) else HUMAN_STEP_RATE_HZ
    started = time.perf_counter()
    rows = []
    indices = range(args.first, args.first + args.participants)
    jobs = [(i, args.seed, args.minutes, args.pixels, args.arm, args.step_rate, args.controller) for i in indices]
    with ProcessPoolExecutor(max_workers=args.jobs) if args.jobs > 1 else nullcontext() as pool:
        results = pool.map(_run, jobs) if pool is not None else map(_run, jobs)
        for i, done in zip(indices, results):
            rows += done
            a, b = done
            print(f"  participant {i} done ({time.perf_counter() - started:.0f} s): imitation {a['imitation']:.2f} vs "
                  f"{b['imitation']:.2f}, Table II {a['verdict']} / {b['verdict']}", flush=True)
    elapsed = time.perf_counter() - started
    if args.pixels:
        mode = "pixels (synthetic camera + GesturePipeline + simulated WAM)"
    else:
        mode = f"behaviour level (ConfusionSensor; arm: {args.arm or 'BehaviourRig, 4 frames late'})"
    print(f"\nSIMULATED participants (seed {args.seed}): {args.participants} x 2 phases x {args.minutes:g} min at "
          f"{args.step_rate:g} Hz, {mode}, {args.controller} controller; {elapsed:.1f} s\n")
    by = {(r["participant"], r["phase"]): r for r in rows}
    ids = sorted({r["participant"] for r in rows})
    print("| participant | imitation: imitate (exploit.) | non-imitate (exploit.) | H1 | Table II imitate | "
          "Table II non-imitate | both ideal | discoveries | Q1/Q2 imitate, non-imitate |")
    print("|---|---|---|---|---|---|---|---|---|")
    h1 = both = 0
    for i in ids:
        a, b = by[(i, "imitate")], by[(i, "non-imitate")]
        holds = a["imitation"] > b["imitation"]
        ideal = a["verdict"] == b["verdict"] == "ideal"
        h1, both = h1 + holds, both + ideal
        print(f"| {i}{' (mimic)' if i == MIMIC_SUBJECT else ''} | {a['imitation']:.2f} ({a['imitation_exploit']:.2f}) | "
              f"{b['imitation']:.2f} ({b['imitation_exploit']:.2f}) | {'yes' if holds else 'no'} | {a['verdict']} | "
              f"{b['verdict']} | {'yes' if ideal else 'no'} | {a['discoveries']}, {b['discoveries']} | "
              f"{a['q1']}/{a['q2']}, {b['q1']}/{b['q2']} |")
    imitate = np.array([by[(i, "imitate")]["imitation"] for i in ids])
    non = np.array([by[(i, "non-imitate")]["imitation"] for i in ids])
    p_value = wilcoxon(imitate, non).pvalue if len(ids) >= 5 else float("nan")
    print(f"\nHypothesis 1 (whole-phase imitation rate higher in the imitate phase): {h1} of {len(ids)} "
          f"(mean {imitate.mean():.2f} vs {non.mean():.2f}; Wilcoxon p = {p_value:.3g}; goal >= 18 of 20)")
    for phase in PHASES:
        ideal = sum(by[(i, phase)]["verdict"] == "ideal" for i in ids)
        print(f"Hypothesis 2, {phase} phase: Table II ideal for {ideal} of {len(ids)}")
    print(f"Hypothesis 2, both phases ideal: {both} of {len(ids)} (goal >= 15 of 20; the paper: 4 of 7)")
    print("\nSurvey (Table I analogue, SIMULATED; sample variance; paper: phase 1 Q1 4.57, Q2 4.86; phase 2 Q1 4.43, Q2 3.86)")
    for phase in PHASES:
        for q in ("q1", "q2"):
            values = np.array([by[(i, phase)][q] for i in ids], dtype=float)
            spread = f"  var {values.var(ddof=1):.2f}  sd {values.std(ddof=1):.2f}" if values.size > 1 else "  (n = 1)"
            print(f"  {phase:12s} {q.upper()}: mean {values.mean():.2f}{spread}")
    print("\nTable II per participant (best test per prefix [0 0], [0 1], [1 0], [1 1]; the bold prefix in brackets)")
    for i in ids:
        for phase in PHASES:
            row = by[(i, phase)]
            cells = ", ".join(f"{p}->{t}" for p, t in row["table"])
            print(f"  {i:2d} {phase:11s} most likely after {row['best']}: {cells}  [{row['verdict']}; {row['kept']} core tests]")


if __name__ == "__main__":
    main()
