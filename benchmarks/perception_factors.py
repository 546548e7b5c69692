"""Gesture recognition under each factor of the synthetic world, and in a random group (issue 11).

Each factor (perception.factors.FACTORS) is set at its hard end for --people people; each
person is calibrated from their own calibration clip (every gesture 3 x 2 s, in the same
room, through the same codec) and then labels a --frames test clip with a random timeline.
Frame accuracy scores every frame except the 7 from each gesture change on; unsure and
no-hand frames count as wrong. Unsure share is over the same frames. Delay: frames from a
gesture change to the first frame with the new label (median and 95th percentile over all
changes of the factor's people; changes never recognised are counted apart). "Visible" is the
same accuracy over only the frames whose last 7 frames showed at least part of the hand (a hand
wholly out of the frame or behind something cannot be read; a hand cut by the edge is kept), with
"share" the scored frames that is. "In view" is the
same accuracy over only the frames whose last 7 frames showed the whole hand, unoccluded (a
hand out of the frame, behind something or cut by its edge cannot be read by anyone), and
"share" how many of the scored frames those are; "accuracy" counts every scored frame.
The random group has every factor drawn at random for each person (perception.factors.random_world).

People and rooms are seeded by split: --split tune (seeds 1000+) is what the recogniser was
tuned on; --split report (seeds 5000+) is what the figures are reported on. Never tune on report.

    python benchmarks/perception_factors.py --split report [--people 5] [--group 10] [--frames 900]
        [--calibration-repeats 3] [--factor NAME ...] [--workers 2]
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ProcessPoolExecutor
from typing import NamedTuple

import numpy as np

SPLIT_SEEDS = {"tune": 1000, "report": 5000}
GROUP_OFFSET = 500


class Row(NamedTuple):
    """One person's figures (see the module docstring for each)."""

    name: str  # the factor, or "random group"
    seed: int
    accuracy: float
    unsure: float
    delays: list[int]  # [frames] from each gesture change to its first right label
    missed: int  # changes never recognised
    what: str  # the person and room, and why calibration failed if it did
    in_view: float
    in_view_share: float
    visible: float
    visible_share: float


def _run(job: tuple[str, int, int, int]) -> Row:
    import cv2

    cv2.setNumThreads(1)
    from perception.evaluation import evaluate_world
    from perception.exceptions import CalibrationError
    from perception.factors import factor_world, random_world

    name, seed, frames, repeats = job
    world = random_world(seed) if name == "random group" else factor_world(name, seed)
    person = world.person
    what = (f"{person.sleeve}, {person.hand_style}, {person.accessory}, light {world.nuisances.light}, "
            f"objects {'+'.join(world.nuisances.skin_objects) or '-'}, codec {world.codec}")
    try:
        result = evaluate_world(world, seed, test_frames=frames, calibration_repeats=repeats)
    except CalibrationError as error:  # counted as a person read wrong throughout
        return Row(name, seed, 0.0, 0.0, [], 1, f"{what}; calibration failed: {error}", 0.0, 1.0, 0.0, 1.0)
    delays, missed = result.delays()
    scored = max(1, int(result.scored_mask().sum()))
    in_view_share = float(result.in_view_mask().sum()) / scored
    visible_share = float(result.visible_mask().sum()) / scored
    return Row(name, seed, result.frame_accuracy(), result.unsure_share(), delays, missed, what,
               result.in_view_accuracy(), in_view_share, result.visible_accuracy(), visible_share)


def main() -> None:
    from perception.factors import FACTORS

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--split", choices=sorted(SPLIT_SEEDS), required=True)
    parser.add_argument("--people", type=int, default=5, help="people per factor (default 5; 0: the random group only)")
    parser.add_argument("--group", type=int, default=10, help="people in the random group (default 10; 0: none)")
    parser.add_argument("--frames", type=int, default=900, help="test frames per person (default 900 = 30 s)")
    parser.add_argument("--calibration-repeats", type=int, default=3,
                        help="the calibration clip shows each gesture this many times for 2 s (default 3)")
    parser.add_argument("--factor", action="append", help="only this factor (repeatable)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--verbose", action="store_true", help="print every person")
    args = parser.parse_args()
    if args.people < 0 or args.frames < 100 or args.group < 0 or args.workers < 1 or args.calibration_repeats < 1:
        parser.error("need --people >= 0, --frames >= 100, --group >= 0, --workers >= 1, --calibration-repeats >= 1")
    names = (args.factor or list(FACTORS)) if args.people else []
    unknown = [n for n in names if n not in FACTORS]
    if unknown:
        parser.error(f"unknown factor(s) {unknown}; known: {', '.join(FACTORS)}")
    base = SPLIT_SEEDS[args.split]
    repeats = args.calibration_repeats
    jobs = [(name, base + i, args.frames, repeats) for name in names for i in range(args.people)]
    jobs += [("random group", base + GROUP_OFFSET + i, args.frames, repeats) for i in range(args.group)]
    started = time.perf_counter()
    results = []
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for result in pool.map(_run, jobs):  # each person as it is done, so a long run shows progress
            results.append(result)
            print(f"  {result.name} seed {result.seed}: accuracy {result.accuracy:.3f} unsure {result.unsure:.3f} "
                  f"visible {result.visible:.3f} ({result.visible_share:.0%} of frames) "
                  f"in view {result.in_view:.3f} ({result.in_view_share:.0%} of frames)", flush=True)
    print(f"split {args.split} (seeds {base}+), {args.people} people per factor, calibration {repeats} x 2 s per gesture, "
          f"{args.frames} test frames each, "
          f"{time.perf_counter() - started:.0f} s, load average {os.getloadavg()[0]:.2f}")
    print(f"{'factor':<26}{'accuracy':>9}{'worst':>7}{'unsure':>8}{'delay med':>10}{'p95':>5}{'missed':>7}"
          f"{'visible':>9}{'worst':>7}{'share':>7}{'in view':>9}{'worst':>7}{'share':>7}")
    worst_factor = 1.0
    for name in names + (["random group"] if args.group else []):
        rows = [r for r in results if r.name == name]
        accuracies = [r.accuracy for r in rows]
        delays = [d for r in rows for d in r.delays]
        missed = sum(r.missed for r in rows)
        median = float(np.median(delays)) if delays else float("nan")
        p95 = float(np.percentile(delays, 95)) if delays else float("nan")
        print(f"{name:<26}{np.mean(accuracies):>9.3f}{min(accuracies):>7.3f}{np.mean([r.unsure for r in rows]):>8.3f}"
              f"{median:>10.1f}{p95:>5.0f}{missed:>7d}"
              f"{np.mean([r.visible for r in rows]):>9.3f}{min(r.visible for r in rows):>7.3f}{np.mean([r.visible_share for r in rows]):>7.0%}"
              f"{np.mean([r.in_view for r in rows]):>9.3f}"
              f"{min(r.in_view for r in rows):>7.3f}{np.mean([r.in_view_share for r in rows]):>7.0%}")
        if name != "random group":
            worst_factor = min(worst_factor, float(np.mean(accuracies)))
        if args.verbose or name == "random group":
            for r in rows:
                print(f"    seed {r.seed}: accuracy {r.accuracy:.3f} unsure {r.unsure:.3f} visible {r.visible:.3f} in view {r.in_view:.3f} ({r.what})")
    all_delays = [d for r in results for d in r.delays] or [0]
    print(f"all: delay median {np.median(all_delays):.1f} frames, p95 {np.percentile(all_delays, 95):.0f} frames; "
          f"worst factor mean {worst_factor:.3f}")


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    main()
