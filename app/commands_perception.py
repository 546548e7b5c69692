"""``shadowpsr`` subcommands of the perception capability: calibrate, perceive, render."""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

SEGMENTS_HELP = (
    "CSV with header start_frame,end_frame,gesture; one row per segment, frames "
    "start_frame <= i < end_frame show gesture (Nod, Talk or None); segments may not overlap"
)
LABELS_COLUMNS = ["frame", "label", "p_nod", "p_talk", "p_none", "state", "guess", "reason"]
TRUTH_COLUMNS = ["frame", "gesture", "hand_visible", "wrist_x", "wrist_y", "hand_x", "hand_y",
                 "f1_x", "f1_y", "f2_x", "f2_y"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add this capability's subcommands to the ``shadowpsr`` parser."""
    calibrate = subparsers.add_parser(
        "calibrate",
        help="fit a participant's gesture calibration from a labelled clip",
        description="Fit the marker and skin colours and one Gaussian per gesture (paper III-A) from a clip "
        "in which the participant performs each gesture; writes a versioned JSON calibration. "
        "SOURCE 'synthetic[:SEED]' renders the clip with the synthetic camera, driven by --labels.",
    )
    calibrate.add_argument("source", metavar="SOURCE", help="video file, image folder, device index, URL or synthetic[:SEED]")
    calibrate.add_argument("--labels", required=True, type=Path, help=SEGMENTS_HELP)
    calibrate.add_argument("-o", "--output", required=True, type=Path, help="calibration JSON to write")
    calibrate.add_argument("--marker-pixel", metavar="FRAME,X,Y",
                           help="take the marker colour from pixel (X, Y) of frame FRAME instead of finding it")
    calibrate.add_argument("--regularisation", type=float, default=0.01,
                           help="ridge added to each class covariance (log10 units squared; default 0.01)")
    calibrate.add_argument("--strict", action="store_true",
                           help="exit with status 2 (and write nothing) when the calibration report has a warning")
    calibrate.set_defaults(func=_quiet(run_calibrate))

    perceive = subparsers.add_parser(
        "perceive",
        help="label every frame of a source as Nod, Talk or None",
        description="Run the gesture pipeline on every frame. labels.csv columns: "
        + ",".join(LABELS_COLUMNS) + " (label is empty when no hand is seen or the frame is unsure; state is ok, "
        "no marker, no hand or unsure; guess is the classifier's best class, also on an unsure frame; reason says why "
        "a frame is unsure or has no hand). Leave unsure frames out of any vote over frames, as no-hand frames.",
    )
    perceive.add_argument("source", metavar="SOURCE", help="video file, image folder, device index, URL or synthetic[:SEED]")
    perceive.add_argument("--calibration", required=True, type=Path, help="calibration JSON from 'shadowpsr calibrate'")
    perceive.add_argument("-o", "--output", required=True, type=Path, help="labels CSV to write")
    perceive.add_argument("--overlay", type=Path, help="also write the frames with the hand model drawn (.mp4 or .avi)")
    perceive.add_argument("--max-frames", type=int, default=None,
                          help="stop after this many frames (default: the whole source; 300 for live and synthetic)")
    perceive.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for a frame (default 5)")
    perceive.set_defaults(func=_quiet(run_perceive))

    render = subparsers.add_parser(
        "render",
        help="render the synthetic camera to a video file, with ground truth",
        description="Render a simulated participant (the random person of --person-seed, default --seed) performing the gestures of "
        "--timeline. Timeline: " + SEGMENTS_HELP + "; frames after the last segment are not rendered. "
        "truth.csv columns: " + ",".join(TRUTH_COLUMNS) + " (points in pixels).",
    )
    render.add_argument("--seed", type=int, required=True, help="seed of the scene and nuisances (and of the person)")
    render.add_argument("--person-seed", type=int, default=None,
                        help="seed of the random person (default: --seed); the same person in another clip")
    render.add_argument("--timeline", type=Path, required=True, help=SEGMENTS_HELP)
    render.add_argument("-o", "--output", type=Path, required=True,
                        help="video to write: .avi (MJPG, quality 95: better for clips to calibrate or measure "
                        "from) or .mp4 (mp4v: smaller, but it smears the moving hand)")
    render.add_argument("--truth", type=Path, required=True, help="ground-truth CSV to write")
    render.add_argument("--width", type=int, default=640)
    render.add_argument("--height", type=int, default=480)
    render.add_argument("--fps", type=float, default=30.0)
    render.add_argument("--clean", action="store_true", help="no noise, lighting change, blur, clutter or occlusion")
    render.set_defaults(func=_quiet(run_render))


def _quiet(run: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """``run`` with native libraries' messages (FFmpeg's, OpenCV's) kept off stderr: errors are our one line."""
    def quiet(args: argparse.Namespace) -> int:
        import cv2

        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
        sys.stderr.flush()
        saved = os.dup(2)
        try:
            with open(os.devnull, "w") as sink:
                os.dup2(sink.fileno(), 2)
            return run(args)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
    quiet.__doc__ = run.__doc__
    return quiet


def _check_seed(value: int | None, option: str) -> None:
    from perception.exceptions import PerceptionError

    if value is not None and not 0 <= value < 2**63:
        raise PerceptionError(f"{option} {value}: a seed must be an integer in 0..2^63-1")


def _synthetic_seed(spec: str) -> int | None:
    """The seed of a 'synthetic[:SEED]' source, or None for other sources."""
    from perception.exceptions import SourceError

    if spec != "synthetic" and not spec.startswith("synthetic:"):
        return None
    text = spec.partition(":")[2] or "0"
    try:
        seed = int(text)
    except ValueError:
        raise SourceError(f"{spec}: seed {text!r} is not an integer") from None
    if not 0 <= seed < 2**63:
        raise SourceError(f"{spec}: seed {seed} must be in 0..2^63-1")
    return seed


def _frames(spec: str, limit: int, timeline: object = None, timeout_s: float = 5.0) -> Iterator[np.ndarray]:
    """Up to ``limit`` frames of the source, opened afresh (a synthetic one follows ``timeline``)."""
    from perception.sources import open_source
    from perception.synthetic import SyntheticCamera

    seed = _synthetic_seed(spec)
    source = SyntheticCamera(seed=seed, timeline=timeline, n_frames=limit) if seed is not None else open_source(spec)  # type: ignore[arg-type]
    with source:
        for _ in range(limit):
            packet = source.read(timeout_s)
            if packet is None:
                return
            yield packet.image


def run_calibrate(args: argparse.Namespace) -> int:
    """Fit, report the calibration's quality on its own clip (with what to redo), then write it."""
    from perception.calibration import fit_calibration
    from perception.colours import marker_from_pixel
    from perception.exceptions import CalibrationError
    from perception.illuminant import frame_gains
    from perception.masks import balanced
    from perception.timeline import Timeline
    from perception.video import check_output_path

    output = check_output_path(args.output, "calibration", (".json",))
    if not (math.isfinite(args.regularisation) and args.regularisation > 0):
        raise CalibrationError(f"--regularisation {args.regularisation}: must be a finite number > 0")
    timeline = Timeline.read_csv(args.labels)
    labels = timeline.labels()
    marker = None
    if args.marker_pixel:
        try:
            frame_index, x, y = (int(v) for v in args.marker_pixel.split(","))
        except ValueError:
            raise CalibrationError(f"--marker-pixel {args.marker_pixel!r}: expected FRAME,X,Y integers") from None
        if not 0 <= frame_index < len(labels):
            raise CalibrationError(f"--marker-pixel: frame {frame_index} is outside the labelled frames 0..{len(labels) - 1}")
        image = next((im for i, im in enumerate(_frames(args.source, frame_index + 1, timeline)) if i == frame_index), None)
        if image is None:
            raise CalibrationError(f"--marker-pixel: {args.source} has no frame {frame_index}")
        marker = marker_from_pixel(balanced(image, frame_gains(image)), x, y)  # colours are of normalised frames
    calibration = fit_calibration(
        lambda: _frames(args.source, len(labels), timeline), labels, marker=marker, regularisation=args.regularisation
    )
    quality = calibration.quality
    report = quality.lines() if quality is not None else []
    if args.strict and quality is not None and quality.warnings:
        raise CalibrationError(f"--strict: not written: {quality.warnings[0]}")
    calibration.save(output)
    counts = ", ".join(f"{k} {v}" for k, v in calibration.examples.items())
    print(f"wrote {output} (examples: {counts}; marker hue {calibration.segmentation.marker.hue:.1f})")
    for line in report:
        print(line)
    if quality is not None and quality.warnings:
        print(f"calibration has {len(quality.warnings)} warning(s): redo what they say before running a session")
    return 0


def run_perceive(args: argparse.Namespace) -> int:
    from perception.calibration import Calibration
    from perception.exceptions import PerceptionError
    from perception.overlay import draw_overlay
    from perception.pipeline import GesturePipeline
    from perception.sources import VideoCaptureSource, open_source
    from perception.video import AtomicCsvWriter, AtomicOutputs, AtomicVideoWriter, check_output_path

    output = check_output_path(args.output, "labels", (".csv",))
    if args.overlay is not None:
        check_output_path(args.overlay, "overlay video", (".mp4", ".avi", ".mkv"))
    if args.max_frames is not None and args.max_frames < 1:
        raise PerceptionError(f"--max-frames {args.max_frames}: must be >= 1")
    if not (math.isfinite(args.timeout) and 0 < args.timeout <= 3600):
        raise PerceptionError(f"--timeout {args.timeout}: must be a number of seconds in (0, 3600]")
    pipeline = GesturePipeline(Calibration.load(args.calibration))
    source = open_source(args.source)
    endless = _synthetic_seed(args.source) is not None or (isinstance(source, VideoCaptureSource) and source.live)
    limit = args.max_frames if args.max_frames is not None else (300 if endless else None)
    count = 0
    with source, AtomicOutputs() as outputs:
        table = outputs.add(AtomicCsvWriter(output, LABELS_COLUMNS))
        video = None
        while limit is None or count < limit:
            packet = source.read(args.timeout)
            if packet is None:
                break
            result = pipeline.process(packet.image)
            p = result.probabilities
            table.writerow([packet.index, result.label or "", f"{p[0]:.4f}", f"{p[1]:.4f}", f"{p[2]:.4f}", result.state,  # type: ignore[attr-defined]
                            result.guess or "", result.reason])
            if args.overlay is not None:
                if video is None:
                    height, width = packet.image.shape[:2]
                    video = outputs.add(AtomicVideoWriter(args.overlay, 30.0, (width, height)))
                video.write(draw_overlay(packet.image, result, packet.truth))  # type: ignore[attr-defined]
            count += 1
        if count == 0:
            raise PerceptionError(f"{args.source}: delivered no frames")
    print(f"wrote {output} ({count} frames)" + (f" and {args.overlay}" if args.overlay else ""))
    return 0


def run_render(args: argparse.Namespace) -> int:
    from perception.exceptions import PerceptionError
    from perception.person import PersonAppearance
    from perception.scene import Nuisances
    from perception.synthetic import SyntheticCamera
    from perception.timeline import Timeline
    from perception.video import AtomicCsvWriter, AtomicOutputs, AtomicVideoWriter, check_output_path

    output = check_output_path(args.output, "video", (".mp4", ".avi", ".mkv"))
    truth_path = check_output_path(args.truth, "truth", (".csv",))
    if output.resolve() == truth_path.resolve():
        raise PerceptionError(f"{output}: video and truth must be different files")
    _check_seed(args.seed, "--seed")
    _check_seed(args.person_seed, "--person-seed")
    timeline = Timeline.read_csv(args.timeline)
    try:
        person_seed = args.seed if args.person_seed is None else args.person_seed
        person = PersonAppearance.random(np.random.default_rng(person_seed))
        camera = SyntheticCamera(person, seed=args.seed, width=args.width, height=args.height, fps=args.fps, timeline=timeline,
                                 nuisances=Nuisances.none() if args.clean else None, n_frames=timeline.n_frames)
    except ValueError as error:
        raise PerceptionError(str(error)) from None
    with AtomicOutputs() as outputs:
        video = outputs.add(AtomicVideoWriter(output, args.fps, (args.width, args.height)))
        truth = outputs.add(AtomicCsvWriter(truth_path, TRUTH_COLUMNS))
        for packet in camera:
            video.write(packet.image)  # type: ignore[attr-defined]
            pose = camera.last_pose
            assert pose is not None
            points = [f"{v:.2f}" for point in (pose.wrist, pose.hand_centre, pose.fingertip1, pose.fingertip2) for v in point]
            truth.writerow([packet.index, packet.truth, int(pose.visible), *points])  # type: ignore[attr-defined]
    print(f"wrote {output} and {truth_path} ({timeline.n_frames} frames)")
    return 0
