"""Gesture recognition accuracy on simulated people held out from tuning (issue 3, "must show").

Tuning used PersonAppearance.random with seeds 1..6 and the default nuisances. The people here
use other seeds, and each is pushed away from the tuning ranges: hand size, skin tone, marker
hue (hues off the tuning list), lighting and noise. Each is calibrated from their own short
clip (every gesture 3 x 2 s), then labels a 60 s test clip with a random timeline.

Prints, per person and pooled: the per-frame confusion matrix over frames whose whole n = 7
window shows one gesture, the accuracy, the same without frames where the camera hid the hand,
and the delay from a gesture change to its recognition (frames, median and 95th percentile).

With ``--through-video`` (or ``--codec avi|mp4|mkv|jpeg[:Q]``) each person's calibration and
test clips are also written through the writer ``shadowpsr render`` uses (AtomicVideoWriter)
and read back with the file source ``shadowpsr calibrate/perceive`` use, and both figures are
printed: in memory and through the file.

    python benchmarks/perception_accuracy.py [--frames 1800] [--group A|B|all] [--through-video | --codec C]
"""

from __future__ import annotations

import argparse
import dataclasses

import cv2
import numpy as np

from perception.evaluation import PREDICTED, evaluate_person
from perception.labels import GESTURES
from perception.person import PersonAppearance, SKIN_TONES_BGR, hsv_to_bgr
from perception.roundtrip import ClipTransform, parse_codec
from perception.scene import Nuisances

# (seed, hand size px, skin tone index or blend, marker hue, saturation, lighting amplitude, noise sigma)
HELD_OUT = (
    (5001, 24.0, 0.0, 44.0, 0.95, 0.25, 6.0),  # small hand, lightest skin, yellow-green band, strong light change
    (5002, 62.0, 6.0, 98.0, 0.85, 0.12, 5.0),  # large hand, darkest skin, azure band
    (5003, 36.0, 2.5, 132.0, 0.9, 0.22, 3.0),  # violet band
    (5004, 46.0, 4.5, 68.0, 0.8, 0.20, 7.0),  # green band, noisy sensor
    (5005, 30.0, 1.5, 156.0, 0.9, 0.15, 4.0),  # magenta band
    (5006, 54.0, 5.5, 84.0, 0.9, 0.25, 5.0),  # cyan band, strong light change
)
# A second group, first run after the fixes prompted by group A's first run (see the report).
HELD_OUT_B = (
    (6001, 26.0, 1.0, 40.0, 0.9, 0.22, 5.0),
    (6002, 58.0, 5.0, 110.0, 0.85, 0.18, 6.0),
    (6003, 33.0, 3.5, 148.0, 0.95, 0.25, 4.0),
    (6004, 42.0, 0.5, 92.0, 0.8, 0.15, 7.0),
    (6005, 50.0, 6.0, 60.0, 0.9, 0.20, 3.0),
    (6006, 28.0, 2.0, 120.0, 0.85, 0.25, 5.0),
)
# Group R: people exactly as ``shadowpsr render --seed S`` makes them (PersonAppearance.random,
# default nuisances). Seeds 11 and 21 are the ones whose .avi / JPEG-95 recordings once fell to 74-75 %.
RENDER_SEEDS = (11, 21, 31, 41, 51, 61)
GROUPS = {"A": HELD_OUT, "B": HELD_OUT_B, "R": tuple((seed,) for seed in RENDER_SEEDS)}


def held_out_person(seed: int, size: float, tone: float, hue: float, saturation: float) -> PersonAppearance:
    base = PersonAppearance.random(np.random.default_rng(seed))
    low = int(np.floor(tone))
    high = min(low + 1, len(SKIN_TONES_BGR) - 1)
    blend = tone - low
    skin = tuple(int(round((1 - blend) * a + blend * b)) for a, b in zip(SKIN_TONES_BGR[low], SKIN_TONES_BGR[high]))
    return dataclasses.replace(base, hand_size_px=size, skin_bgr=skin, marker_bgr=hsv_to_bgr(hue, saturation, 0.85))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=1800, help="test frames per person (default 1800 = 60 s)")
    parser.add_argument("--group", choices=["A", "B", "R", "all"], default="all",
                        help="which held-out people (default all = A and B; R = render's own people)")
    parser.add_argument("--through-video", action="store_true", help="also through an .avi file (same as --codec avi)")
    parser.add_argument("--codec", default=None,
                        help="also through a file: avi, mp4, mkv (AtomicVideoWriter + file source) or jpeg[:QUALITY]")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    codec = args.codec or ("avi" if args.through_video else None)
    people = HELD_OUT + HELD_OUT_B if args.group == "all" else GROUPS[args.group]
    runs: list[tuple[str, ClipTransform | None]] = [("in memory", None)]
    if codec is not None:
        runs.append((f"through {codec}", parse_codec(codec)))
    summaries = [(name, evaluate_people(people, args.frames, name, through)) for name, through in runs]
    for name, lines in summaries:
        print()
        print(f"=== {name} ===")
        for line in lines:
            print(line)


def evaluate_people(people: tuple, frames: int, name: str, through: ClipTransform | None) -> list[str]:
    """Evaluate each person (printing a line each as it goes); returns the pooled summary lines."""
    pooled = np.zeros((3, 4), int)
    pooled_visible = np.zeros((3, 4), int)
    all_delays: list[int] = []
    all_missed = 0
    for row in people:
        seed = row[0]
        if len(row) == 1:  # as ``shadowpsr render --seed`` makes them
            person, nuisances = PersonAppearance.random(np.random.default_rng(seed)), Nuisances()
            size, hue = person.hand_size_px, float("nan")
            light, noise = nuisances.lighting_amplitude, nuisances.noise_sigma
        else:
            _, size, tone, hue, saturation, light, noise = row
            person = held_out_person(seed, size, tone, hue, saturation)
            nuisances = Nuisances(noise_sigma=noise, lighting_amplitude=light, lighting_period_s=7.0 + seed % 5)
        result = evaluate_person(person, seed, test_frames=frames, nuisances=nuisances, through=through)
        matrix, visible = result.confusion(), result.confusion(exclude_hidden=True)
        delays, missed = result.delays()
        pooled += matrix
        pooled_visible += visible
        all_delays += delays
        all_missed += missed
        print(f"[{name}] person {seed}: hand {size:.0f} px, skin {person.skin_bgr}, marker hue {hue:.0f}, "
              f"light +-{light:.2f}, noise {noise:.0f} | accuracy {result.accuracy():.3f} "
              f"(hand in view {result.accuracy(True):.3f}) | delay median {np.median(delays):.0f} "
              f"p95 {np.percentile(delays, 95):.0f} frames, missed {missed} | examples {result.calibration.examples}",
              flush=True)
    lines = ["pooled per-frame confusion (rows truth, columns predicted), frames >= 6 after a change:"]
    lines += _matrix_lines(pooled)
    lines.append(f"accuracy {np.trace(pooled[:, :3]) / pooled.sum():.4f} over {pooled.sum()} frames")
    lines.append(f"accuracy without frames where the camera hid the hand: "
                 f"{np.trace(pooled_visible[:, :3]) / pooled_visible.sum():.4f} over {pooled_visible.sum()} frames")
    lines.append(f"delay from a gesture change to its recognition: median {np.median(all_delays):.1f} frames, "
                 f"p95 {np.percentile(all_delays, 95):.1f} frames ({len(all_delays)} changes, {all_missed} never recognised)")
    return lines


def _matrix_lines(matrix: np.ndarray) -> list[str]:
    lines = [f"{'':>8}" + "".join(f"{name:>9}" for name in PREDICTED)]
    for row, gesture in enumerate(GESTURES):
        lines.append(f"{gesture:>8}" + "".join(f"{count:>9d}" for count in matrix[row]))
    return lines


if __name__ == "__main__":
    main()
