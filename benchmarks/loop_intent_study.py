"""Closed-loop pilot study with simulated intent participants (paper IV-B, IV-C), headless.

10 simulated participants each play two phases of 5 minutes at 8 Hz (imitate, then
non-imitate; a fresh Algorithm 1 controller per phase, as "each phase starts with the same
initial conditions"). Participant parameters vary (seeded); participant 7 has a tendency to
mimic, like the paper's subject 7. Printed:

- hypothesis 1: how often the robot imitated (A_t = 0: X_t = Y_{t-1}) in each phase, over the
  whole phase and over its exploitation stage, and a paired Wilcoxon test across participants;
- the survey (Table I analogue; SIMULATED answers);
- hypothesis 2: Table II per participant and phase (psr.table2.extension_table at the end of
  the phase), with the most likely sequence overall (prefix and test jointly,
  sum_j m_aoq(j)), against the paper's Table II.

Run: python benchmarks/loop_intent_study.py [--participants 10] [--minutes 5] [--pixels]
(--pixels uses the embedded loop with the synthetic camera, perception and simulated WAM;
much slower.)
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.stats import wilcoxon

from psr.table2 import extension_table
from psr.tests import format_test
from sessions.embedded import EMBODIED_STEP_RATE_HZ, HUMAN_STEP_RATE_HZ, build_behaviour_loop, build_embedded_loop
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


def most_likely_overall(learner: object, table: list) -> object:
    """The bold entry of Table II: the row whose prefix followed by its test is most likely,
    Pr(a o q) ~ sum_j m_aoq(j) at h = empty (IV-C: the history must also be likely to occur)."""
    psr = learner.linear_psr_  # type: ignore[attr-defined]
    joint = psr.M_ao.sum(axis=2)  # (n_a, n_o, k) sum_j m_aoq_i(j)
    core = list(psr.core_tests)
    return max(table, key=lambda row: joint[row.prefix[0][0], row.prefix[0][1], core.index(row.best_test)])


def kind_of(test: str) -> str:
    """'imitate' for sequences of [0 0], 'non-imitate' for [1 1], else 'mixed'."""
    pairs = test.replace("][", "]|[").split("|")
    if all(p == "[0 0]" for p in pairs):
        return "imitate"
    if all(p == "[1 1]" for p in pairs):
        return "non-imitate"
    return "mixed"


def run_participant(index: int, seed: int, minutes: float, pixels: bool, arm: str | None, step_rate_hz: float) -> list[dict[str, object]]:
    participant = make_participant(index, seed, step_rate_hz)
    loop_seed = 1000 * seed + index
    if pixels:
        config = LoopConfig(step_rate_hz=step_rate_hz, seed=loop_seed, phase="imitate")
        loop = build_embedded_loop(seed=loop_seed, intent="imitate", person=participant, config=config, robot=arm or "wam4")
    else:
        config = LoopConfig(step_rate_hz=step_rate_hz, seed=loop_seed, phase="imitate", keep_images=False)
        loop = build_behaviour_loop(seed=loop_seed, intent="imitate", person=participant, robot=arm, config=config)
    n_steps = int(minutes * 60 * loop.config.step_rate_hz)
    rows = []
    for phase in PHASES:
        if phase != loop.phase:
            loop.set_phase(phase)
        steps = loop.run_steps(n_steps)
        actions = np.array([s.action for s in steps])
        observations = np.array([s.observation for s in steps])
        exploit = np.array([s.stage == "exploitation" for s in steps])
        table = extension_table(loop.controller.learner)
        best = most_likely_overall(loop.controller.learner, table)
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
                "table": [(format_test(row.prefix), format_test(row.best_test), row.pseudo_probability) for row in table],
                "best": (format_test(best.prefix), format_test(best.best_test)),
                "kept": len(loop.controller.learner.core_tests_),
            }
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=10)
    parser.add_argument("--minutes", type=float, default=5.0, help="minutes per phase (paper: 5)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--step-rate", type=float, default=None,
                        help="loop step rate [Hz] (default: 8, the paper's human-human rate, with the quick arm; "
                             "sessions.embedded.EMBODIED_STEP_RATE_HZ with --arm or --pixels)")
    parser.add_argument("--pixels", action="store_true", help="embedded loop with real pixels and the simulated WAM (slow)")
    parser.add_argument("--arm", default=None, help="behaviour level but with this simulated arm (e.g. wam4) instead of a quick one")
    args = parser.parse_args()
    if args.step_rate is None:
        args.step_rate = EMBODIED_STEP_RATE_HZ if (args.arm or args.pixels) else HUMAN_STEP_RATE_HZ
    started = time.perf_counter()
    rows = [row for i in range(1, args.participants + 1) for row in run_participant(i, args.seed, args.minutes, args.pixels, args.arm, args.step_rate)]
    elapsed = time.perf_counter() - started
    if args.pixels:
        mode = "pixels (synthetic camera + GesturePipeline + simulated WAM)"
    else:
        mode = f"behaviour level (ConfusionSensor; arm: {args.arm or 'BehaviourRig, 4 frames late'})"
    print(f"SIMULATED participants: {args.participants} x 2 phases x {args.minutes:g} min at {args.step_rate:g} Hz, {mode}; {elapsed:.1f} s\n")
    print("Hypothesis 1: robot imitation rate (A_t = 0) per phase")
    print("| participant | imitate: all | imitate: exploitation | non-imitate: all | non-imitate: exploitation | Q1/Q2 imitate | Q1/Q2 non-imitate |")
    print("|---|---|---|---|---|---|---|")
    by = {(r["participant"], r["phase"]): r for r in rows}
    ids = sorted({r["participant"] for r in rows})
    for i in ids:
        a, b = by[(i, "imitate")], by[(i, "non-imitate")]
        print(f"| {i}{' (mimic)' if i == MIMIC_SUBJECT else ''} | {a['imitation']:.2f} | {a['imitation_exploit']:.2f} | {b['imitation']:.2f} | "
              f"{b['imitation_exploit']:.2f} | {a['q1']}/{a['q2']} | {b['q1']}/{b['q2']} |")
    def rate(i: int, phase: str) -> float:  # the exploitation stage, or the whole phase if it never began
        row = by[(i, phase)]
        return row["imitation"] if np.isnan(row["imitation_exploit"]) else row["imitation_exploit"]

    imitate = np.array([rate(i, "imitate") for i in ids])
    non = np.array([rate(i, "non-imitate") for i in ids])
    higher = int(np.sum(imitate > non))
    p_value = wilcoxon(imitate, non).pvalue if len(ids) >= 5 else float("nan")
    print(f"\nexploitation-stage imitation rate: imitate phase mean {np.nanmean(imitate):.2f}, non-imitate {np.nanmean(non):.2f}; "
          f"higher in the imitate phase for {higher} of {len(ids)} participants; Wilcoxon p = {p_value:.3g}")
    print("\nSurvey (Table I analogue; paper: phase 1 Q1 4.57, Q2 4.86; phase 2 Q1 4.43, Q2 3.86)")
    for phase in PHASES:
        for q in ("q1", "q2"):
            values = np.array([by[(i, phase)][q] for i in ids], dtype=float)
            spread = f"  var {values.var(ddof=1):.2f}  sd {values.std(ddof=1):.2f}" if values.size > 1 else ""
            print(f"  {phase:12s} {q.upper()}: mean {values.mean():.2f}{spread}")
    print("\nHypothesis 2: Table II (most likely extension of each prefix at h = empty; * = most likely overall)")
    print("| participant | prefix | imitate phase | non-imitate phase | paper phase 1 | paper phase 2 |")
    print("|---|---|---|---|---|---|")
    for i in ids:
        a, b = by[(i, "imitate")], by[(i, "non-imitate")]
        paper = PAPER_TABLE2.get(i)
        for k, ((prefix, test_a, _), (_, test_b, _)) in enumerate(zip(a["table"], b["table"])):
            mark_a = "*" if a["best"] == (prefix, test_a) else ""
            mark_b = "*" if b["best"] == (prefix, test_b) else ""
            p1, p2 = (paper[0][k], paper[1][k]) if paper else ("", "")
            print(f"| {i} | {prefix} | {test_a}{mark_a} | {test_b}{mark_b} | {p1} | {p2} |")
    def transitional(test: str) -> bool:
        return "[0 1]" in test or "[1 0]" in test

    ours = [test for i in ids for phase in PHASES for _, test, _ in by[(i, phase)]["table"]]
    paper = [test for phases in PAPER_TABLE2.values() for column in phases for test in column]
    print(
        f"\nTable II entries without a transitional pair ([0 1] or [1 0]): {sum(not transitional(t) for t in ours)} of "
        f"{len(ours)} (paper: {sum(not transitional(t) for t in paper)} of {len(paper)})"
    )
    ideal = sum(kind_of("".join(by[(i, "imitate")]["best"])) == "imitate" for i in ids)
    ideal_b = sum(kind_of("".join(by[(i, "non-imitate")]["best"])) == "non-imitate" for i in ids)
    print(f"most likely overall sequence (prefix + test): [0 0]-runs in the imitate phase for {ideal} of {len(ids)}; "
          f"[1 1]-runs in the non-imitate phase for {ideal_b} of {len(ids)} (paper: ideal in both phases for subjects 1, 2, 4, 5 of 7)")


if __name__ == "__main__":
    main()
