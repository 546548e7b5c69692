"""Can the simulated intent participants be satisfied at all? Fixed robots against them (IV-B).

A robot that always imitates (A = 0), never imitates (A = 1) or tosses a coin plays each
phase against the study's participants (benchmarks/loop_intent_study.py, same seeds), on the
simulated WAM at the embodied rate, behaviour level. Printed per robot and phase: the
fraction of each coded pair and the participant's satisfaction (steps on which the robot, as
she saw it, gave the wanted response), with and without her allowing the robot its reaction
time (``IntentParticipant(adapt_to_partner=...)``). A participant no robot can satisfy
cannot test a controller: an always-imitating robot should satisfy the imitate intent.

Run: PYTHONPATH=. python benchmarks/intent_participant_check.py [--participants 5] [--seed 1]
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np

from loop_intent_study import make_participant
from psr.controller import Decision
from psr.gradient import GradientPSR
from sessions.embedded import EMBODIED_STEP_RATE_HZ, build_behaviour_loop
from sessions.loop import LoopConfig


class FixedRobot:
    """Imitates with a fixed probability; learns nothing that matters (the loop asks a learner)."""

    def __init__(self, p_imitate: float, seed: int) -> None:
        self.p_imitate, self._rng, self.learner, self.stage = p_imitate, np.random.default_rng(seed), GradientPSR(), "exploitation"
        self._action = 0

    def act(self) -> Decision:
        self._action = int(self._rng.random() >= self.p_imitate)
        return Decision(self._action, "exploitation", "exploitation", 0.0, ((self._action, 0),))

    def observe(self, observation: int) -> None:
        self.learner.update(self._action, observation)

    def core_test_predictions(self) -> dict[str, float]:
        return {}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=5)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--minutes", type=float, default=2.5)
    args = parser.parse_args()
    rate = EMBODIED_STEP_RATE_HZ
    print(f"SIMULATED participants 1-{args.participants} (seed {args.seed}), simulated WAM at {rate:g} Hz, "
          f"{args.minutes:g} min per phase\n")
    print("| robot | phase | participant allows the robot's reaction time | [0 0] | [0 1] | [1 0] | [1 1] | satisfied |")
    print("|---|---|---|---|---|---|---|---|")
    for name, p_imitate in (("always imitates", 1.0), ("never imitates", 0.0), ("coin", 0.5)):
        for phase in ("imitate", "non-imitate"):
            for adapt in (True, False):
                counts: Counter[tuple[int, int]] = Counter()
                satisfied = []
                for index in range(1, args.participants + 1):
                    person = make_participant(index, args.seed, rate)
                    person.adapt_to_partner = adapt
                    person.set_intent(phase)
                    seed = 1000 * args.seed + index
                    config = LoopConfig(step_rate_hz=rate, seed=seed, phase=phase, keep_images=False)
                    loop = build_behaviour_loop(seed=seed, intent=phase, person=person, robot="wam4", config=config,
                                                controller_factory=lambda p=p_imitate, s=seed: FixedRobot(p, s))
                    steps = loop.run_steps(int(args.minutes * 60 * rate))
                    counts.update((s.action, s.observation) for s in steps)
                    satisfied.append(person.satisfaction())
                total = sum(counts.values())
                cells = " | ".join(f"{counts[(a, o)] / total:.2f}" for a in (0, 1) for o in (0, 1))
                print(f"| {name} | {phase} | {'yes' if adapt else 'no'} | {cells} | {np.mean(satisfied):.2f} |", flush=True)


if __name__ == "__main__":
    main()
