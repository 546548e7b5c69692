"""Frame accuracy of the embedded default's own participants, as the console and `session run` see them.

Each participant seed builds the embedded loop exactly as the console does
(sessions.embedded.build_embedded_loop: a random appearance calibrated from its clip in one
room, then read by the live camera in another room) and holds each gesture in turn for
``--hold`` frames; the first ``--skip`` frames after each change are not scored (the n = 7
dispersion window fills). Prints accuracy and the pipeline's CPU per frame for each seed, then
the mean and the seeds below 0.90. A change to perception must not lose a participant the
console would show a new user (seed 0 is the console's first participant).

    python benchmarks/perception_embedded_people.py [--seeds 0-12] [--hold 60] [--skip 10]
"""

from __future__ import annotations

import argparse
import numpy as np

from perception.exceptions import PerceptionError
from sessions.perception_check import read_embedded_participant

def seed_range(text: str) -> list[int]:
    """'0-12', '0,3,7' or '0-12,20,22' -> the seeds (argparse's one-line error otherwise)."""
    seeds: list[int] = []
    try:
        for part in (p.strip() for p in text.split(",") if p.strip()):
            first, _, last = part.partition("-")
            seeds += list(range(int(first), int(last or first) + 1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give seeds as '0-12', '0,3,7' or '0-12,20,22'") from None
    if not seeds or min(seeds) < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: give one or more seeds, none negative")
    return seeds


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=seed_range, default="0-12", help="participant seeds: '0-12', '0,3,7' or '0-12,20,22'")
    parser.add_argument("--hold", type=int, default=60, help="frames each gesture is held")
    parser.add_argument("--skip", type=int, default=10, help="frames after each change that are not scored")
    args = parser.parse_args()
    accuracies = []
    for seed in args.seeds:
        try:
            accuracy, cpu_ms = read_embedded_participant(seed, args.hold, args.skip)
        except PerceptionError as error:  # the console would refuse this participant's calibration
            accuracies.append((seed, 0.0))
            print(f"participant {seed:3d}: not read ({type(error).__name__}: {error}); counted as 0", flush=True)
            continue
        accuracies.append((seed, accuracy))
        print(f"participant {seed:3d}: frame accuracy {accuracy:.2f}   pipeline CPU {cpu_ms:.1f} ms/frame", flush=True)
    values = np.array([a for _, a in accuracies])
    low = [seed for seed, a in accuracies if a < 0.90]
    print(f"mean {values.mean():.3f} over {len(values)} participants; below 0.90: {low or 'none'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
