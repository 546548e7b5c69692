"""The overlay images of docs/perception.md: what the recogniser sees in hard cases.

docs/perception-bare-forearm.png: a bare forearm and an arm from below (two people, side by side);
docs/perception-face.png: a skin-coloured face right beside the hand, and a wooden table under it.
Each person is calibrated from their own clip (report seeds: never tuned on), then one test
frame per person, taken mid-gesture, is drawn with perception.overlay.draw_overlay.

    python benchmarks/perception_overlays.py [--out docs]
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from perception.calibration import fit_calibration
from perception.evaluation import calibration_timeline
from perception.factors import World, base_world
from perception.overlay import draw_overlay
from perception.pipeline import GesturePipeline
from perception.synthetic import SyntheticCamera
from perception.timeline import Segment, Timeline


def overlay(world: World, seed: int, gesture: str, frame: int = 40) -> np.ndarray:
    """The overlay of frame ``frame`` of a clip of ``gesture``, after calibrating ``world``'s person."""
    timeline = calibration_timeline(3, 60)
    camera = SyntheticCamera(world.person, seed=seed, timeline=timeline, nuisances=world.nuisances, n_frames=timeline.n_frames)
    calibration = fit_calibration([packet.image for packet in camera], timeline.labels())
    test = Timeline([Segment(0, frame + 1, gesture)])
    camera = SyntheticCamera(world.person, seed=seed + 1, timeline=test, nuisances=world.nuisances, n_frames=frame + 1,
                             scene_seed=seed)
    pipeline = GesturePipeline(calibration)
    for packet in camera:
        result = pipeline.process(packet.image)
    return draw_overlay(packet.image, result, packet.truth)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("docs"))
    args = parser.parse_args()
    bare = base_world(5101)
    bare = replace(bare, person=replace(bare.person, sleeve="bare", arm_direction_rad=0.25))
    below = base_world(5102)
    below = replace(below, person=replace(below.person, sleeve="bare", arm_direction_rad=-math.pi / 2 + 0.2))
    face = base_world(5103)
    face = replace(face, nuisances=replace(face.nuisances, skin_objects=("face", "table")),
                   person=replace(face.person, sleeve="partly_bare", sleeve_start=1.5))
    first = np.hstack([overlay(bare, 5101, "Talk"), overlay(below, 5102, "Nod")])
    second = overlay(face, 5103, "Talk")
    for name, image in (("perception-bare-forearm.png", first), ("perception-face.png", second)):
        small = cv2.resize(image, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
        from PIL import Image  # a palette PNG: sensor noise makes a true-colour one ten times larger

        Image.fromarray(small[:, :, ::-1]).quantize(colors=256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE).save(args.out / name, optimize=True)
        print(f"wrote {args.out / name} ({small.shape[1]}x{small.shape[0]})")


if __name__ == "__main__":
    main()
