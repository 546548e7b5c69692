"""Fitting a participant's calibration from their own clip (III-A), colours and hand side included.

For each colour view (perception.masks.COLOUR_VIEWS: the camera's own colours, and grey-world
normalised ones), in order: the frames' gains in that view; the marker colour (the clip's dominant
saturated hue, or the one given, checked against the clip and replaced, with a warning, when
it matches the band in too few frames); the skin colour (a likelihood-ratio table of the
skin next to the band against the rest of the frames); which side of the band the hand is
on (the forearm runs on to a frame edge and keeps still relative to the band, the hand ends
inside the frame and pitches when it nods; on weak evidence the side that reads the labelled
clip clearly better); the hand's usual size and reach. The camera's view
is read first and the normalised one where it loses the hand (perception.views), unless the
camera's colours alone read the calibration clip clearly worse (perception.quality's score:
the worst class's cross-validated accuracy, scaled down where the hand is found in few frames),
or fall below the 90 % bar that the normalised ones meet. Then one Gaussian per
gesture over the n = 7 dispersion features, and the calibration's quality report on its own
clip (perception.quality).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import replace

import numpy as np

from perception.calibration import Calibration
from perception.colours import estimate_skin, find_marker_colour, marker_found_share, seed_skin
from perception.exceptions import CalibrationError
from perception.gaussians import fit_gaussians
from perception.anchor import palm_colour
from perception.hand import STATE_OK, HandModel, MarkerColour, SegmentationParams, SkinColour, band_candidates, locate_hand
from perception.labels import GESTURES, WINDOW_FRAMES
from perception.masks import COLOUR_VIEWS, clip_gains
from perception.quality import MIN_CLASS_ACCURACY, collect_examples, describe_direction, label_segments, quality_of
from perception.room import RoomReference

SAMPLE_FRAMES = 40  # frames spread over the clip that colours are learned from
SIDE_FRAMES = 120  # frames spread over the clip that the hand side is learned from
MOTION_MARGIN = math.log(2.0)  # one side must move at least twice as much (in _motion's ratio) to decide
SIDE_TRUSTED = 0.6  # the evidence's side is kept without a second look when it finds the hand in this share of the sample
SIDE_MARGIN = 0.3  # the other side replaces it only when it finds the hand in this much more of the sample
SIDE_SCORE_MARGIN = 0.25  # on weak side evidence, the other side replaces it when it reads the clip this much better (CV noise: about 0.1)
WEAK_SIDE_RULES = ("motion", "edge share")  # side evidence that a labelled clip may overrule
EDGE_DECISIVE = (0.8, 0.2)  # one side at a frame edge in at least 80 % of its frames, the other in at most 20 %
MARKER_HUE_AGREEMENT = 12.0  # [OpenCV hue] a given marker colour this close to the clip's band is the band
VIEW_MARGIN = 0.25  # the camera's colours are read first unless their quality score on the clip is this much lower (CV noise: about 0.1)
OUTLIER_FLOOR = 60.0  # squared Mahalanobis distance: never call a frame an outlier below this (d = 8)


def learn_hand_direction(frames: Sequence[np.ndarray], labels: Sequence[str | None], params: SegmentationParams,
                         gains: Sequence[np.ndarray | None]) -> tuple[float, float] | None:
    """The unit vector w -> h of the hand in the image (``hand_side_directions``'s first)."""
    return hand_side_directions(frames, labels, params, gains)[0]


def hand_side_directions(frames: Sequence[np.ndarray], labels: Sequence[str | None], params: SegmentationParams,
                         gains: Sequence[np.ndarray | None]) -> tuple[tuple[float, float] | None, tuple[float, float] | None]:
    """(w -> h of the hand, w -> the other side) as unit vectors in the image (``hand_side_evidence``'s first two)."""
    hand, other, _ = hand_side_evidence(frames, labels, params, gains)
    return hand, other


def hand_side_evidence(frames: Sequence[np.ndarray], labels: Sequence[str | None], params: SegmentationParams,
                       gains: Sequence[np.ndarray | None],
                       ) -> tuple[tuple[float, float] | None, tuple[float, float] | None, str]:
    """(w -> h of the hand, w -> the other side, the rule that decided) as unit vectors in the image,
    from the skin blobs on both sides of the band (None: no blob on that side).

    Evidence, strongest first: only one side shows skin (a sleeve up to the band); one side
    nearly always runs on to a frame edge and the other nearly never does (the arm enters the
    frame, the hand ends in it: this holds even when the whole arm swings with a nod, or a
    sleeve's colour passes for skin); the hand moves against the band (its direction swings in
    Nod frames and its area changes in Talk frames far more than in None frames, while a
    forearm or a strip of skin beside a watch keeps still); the forearm runs on to a frame edge
    more often. The rule is "one side", "edge", "motion" or "edge share" (the last two are weak:
    a small strip of skin between a sleeve and the band changes its area as much as a hand does).
    """
    rows = []  # (frame, angle, touches edge, area, label)
    for number, (image, gain, label) in enumerate(zip(frames, gains, labels)):
        for candidate in band_candidates(image, params, gain):
            rows.append((number, math.atan2(candidate.direction[1], candidate.direction[0]), candidate.touches_edge,
                         candidate.area_px, label))
    if not rows:
        return None, None, "one side"
    frame_of = np.array([r[0] for r in rows])
    angles = np.array([r[1] for r in rows])
    edges = np.array([r[2] for r in rows], bool)
    areas = np.array([r[3] for r in rows])
    gestures = np.array([str(r[4]) for r in rows])
    axis = 0.5 * math.atan2(float(np.sin(2 * angles).mean()), float(np.cos(2 * angles).mean()))  # the arm's line
    side = np.cos(angles - axis) >= 0
    presence, edge_share, motion = {}, {}, {}
    for value in (True, False):
        chosen = side == value
        presence[value] = len(set(frame_of[chosen].tolist())) / max(1, len(frames))
        edge_share[value] = float(edges[chosen].mean()) if chosen.any() else 1.0
        motion[value] = _motion(angles[chosen], areas[chosen], gestures[chosen])
    if min(presence.values()) < 0.25 * max(presence.values()):  # only one side shows skin
        hand_side, rule = presence[True] >= presence[False], "one side"
    elif max(edge_share.values()) >= EDGE_DECISIVE[0] and min(edge_share.values()) <= EDGE_DECISIVE[1]:
        hand_side, rule = edge_share[True] < edge_share[False], "edge"
    elif abs(motion[True] - motion[False]) > MOTION_MARGIN:
        hand_side, rule = motion[True] > motion[False], "motion"
    else:  # the forearm runs on to the frame edge
        hand_side = edge_share[True] < edge_share[False] if edge_share[True] != edge_share[False] else presence[True] >= presence[False]
        rule = "edge share"
    return _mean_direction(angles[side == hand_side]), _mean_direction(angles[side != hand_side]), rule


def _mean_direction(angles: np.ndarray) -> tuple[float, float] | None:
    if len(angles) == 0:
        return None
    x, y = float(np.cos(angles).mean()), float(np.sin(angles).mean())
    norm = math.hypot(x, y)
    return (x / norm, y / norm) if norm > 1e-6 else None


def _motion(angles: np.ndarray, areas: np.ndarray, gestures: np.ndarray) -> float:
    """How much a side moves with the gestures: variance in Nod / Talk frames over that in None frames."""
    def spread(values: np.ndarray, circular: bool) -> float:
        if len(values) < 3:
            return math.nan
        if circular:
            mean = math.atan2(float(np.sin(values).mean()), float(np.cos(values).mean()))
            return float(np.mean(((values - mean + math.pi) % (2 * math.pi) - math.pi) ** 2))
        return float(np.var(np.log(np.maximum(values, 1.0))))

    still_angle = spread(angles[gestures == "None"], True)
    still_area = spread(areas[gestures == "None"], False)
    nod = spread(angles[gestures == "Nod"], True)
    talk = spread(areas[gestures == "Talk"], False)
    floor_angle, floor_area = 0.01 ** 2, 0.03 ** 2  # noise of a still blob's direction [rad^2] and log area
    score = 0.0
    if math.isfinite(nod) and math.isfinite(still_angle):
        score += nod / (still_angle + floor_angle)
    if math.isfinite(talk) and math.isfinite(still_area):
        score += talk / (still_area + floor_area)
    return math.log(max(score, 1e-9))


def _choose_marker(sample: list[np.ndarray], gains: Sequence[np.ndarray | None], marker: MarkerColour | None,
                   warnings: list[str]) -> MarkerColour:
    try:
        found = find_marker_colour(sample, gains)
    except CalibrationError:
        if marker is None:
            raise
        return marker
    if marker is None:
        return found
    given_share = marker_found_share(sample, marker, gains)
    found_share = marker_found_share(sample, found, gains)
    other_hue = abs((marker.hue - found.hue + 90.0) % 180.0 - 90.0) > MARKER_HUE_AGREEMENT
    if given_share < 0.5 and found_share > given_share + 0.2:
        what = f"matched the band in only {given_share:.0%} of the frames"
    elif other_hue and found_share >= 0.5:  # e.g. a colour that matches the skin, not the band
        what = f"is not the band's (the clip's strongly saturated band is hue {found.hue:.0f})"
    else:
        return marker
    warnings.append(f"the marker colour given (hue {marker.hue:.0f}) {what}; the band's colour found in the clip "
                    f"(hue {found.hue:.0f}, in {found_share:.0%} of the frames) was used instead: pick the band's colour "
                    "again if that is wrong")
    return found


def fit_calibration(
    frames: Sequence[np.ndarray] | Callable[[], Iterable[np.ndarray]],
    labels: Sequence[str | None],
    *,
    marker: MarkerColour | None = None,
    skin: SkinColour | None = None,
    window_frames: int = WINDOW_FRAMES,
    regularisation: float = 0.01,
    downscale: int = 4,
    min_examples: int = 10,
    white_balance: bool = True,
) -> Calibration:
    """Fit a participant's calibration from a clip of them performing each gesture (III-A).

    ``frames`` are BGR images (a sequence, or a callable returning a fresh iterable so a long
    clip need not be held in memory); ``labels[i]`` is the gesture of frame i, or None for
    frames to ignore. ``marker`` / ``skin`` default to estimates from the clip (a ``marker``
    that matches the band in too few frames is replaced by the clip's own, with a warning in
    ``calibration.quality``). A frame is an example of a class when its whole window of
    ``window_frames`` frames carries that label.
    """
    if not callable(frames):
        clip = frames
        frames = lambda: clip  # noqa: E731
    labels = list(labels)
    for index, label in enumerate(labels):
        if label is not None and label not in GESTURES:
            raise CalibrationError(f"labels[{index}]: {label!r} is not Nod, Talk, None or None (unlabelled)")
    step = max(1, len(labels) // SAMPLE_FRAMES)
    sample = [image for index, image in enumerate(frames()) if index % step == 0 and index < len(labels)][:SAMPLE_FRAMES]
    if not sample:
        raise CalibrationError("calibration clip has no frames")
    side_step = max(1, len(labels) // SIDE_FRAMES)
    side_frames = [image for index, image in enumerate(frames()) if index % side_step == 0 and index < len(labels)]
    views = COLOUR_VIEWS if white_balance else ("camera",)
    room = RoomReference.from_frames(sample) if white_balance else None  # the clip's colours, for the session (perception.views)

    judged: dict[int, tuple[SegmentationParams, float]] = {}  # id -> (params kept alive, score): a pass over the clip each

    def judge(params: SegmentationParams) -> float:  # how well a segmentation reads the person's own labelled clip
        if id(params) not in judged:
            judged[id(params)] = (params, quality_of(collect_examples(frames(), labels, params, window_frames),
                                                     regularisation).score())
        return judged[id(params)][1]

    fitted: dict[str, tuple[SegmentationParams, float, list[str]]] = {}
    errors: dict[str, CalibrationError] = {}
    for view in views:  # each colour view learns its own marker and skin colours from the clip
        view_warnings: list[str] = []
        try:
            params, found = _fit_view(view, sample, side_frames, labels[::side_step], marker, skin, downscale,
                                      white_balance, view_warnings, judge)
        except CalibrationError as error:
            errors[view] = error
            continue
        fitted[view] = (params, found, view_warnings)
    if not fitted:
        raise errors[views[0]]
    order = list(fitted)  # the camera's own colours first (perception.views) ...
    if len(order) > 1:
        scores = [judge(fitted[view][0]) for view in order]
        if scores[0] < scores[1] - VIEW_MARGIN or scores[0] < MIN_CLASS_ACCURACY <= scores[1]:
            order.reverse()  # ... unless they read the clip clearly worse than the normalised ones, or fail
            # the calibration's own bar (every class read at 90 %) where the normalised ones pass it
    params, _, warnings = fitted[order[0]]
    alternative = fitted[order[1]][0] if len(order) > 1 else None
    collected = collect_examples(frames(), labels, params, window_frames, alternative)
    segments = label_segments(labels)
    notes = (f"hand points {describe_direction(params.hand.direction)} from the band",)
    for gesture in GESTURES:
        if len(collected.features[gesture]) < min_examples:
            quality = quality_of(collected, regularisation, notes, segments)
            raise CalibrationError(
                f"calibration: only {len(collected.features[gesture])} usable frames of {gesture} (need {min_examples}); "
                f"marker found in {quality.marker_found_share:.0%} of frames, hand in {quality.hand_found_share:.0%}: "
                "perform each gesture longer, hand and band in view of the camera" + (f"; {warnings[0]}" if warnings else "")
            )
    examples = {g: np.array(v) for g, v in collected.features.items()}
    means, covariances = fit_gaussians(examples, regularisation)
    calibration = Calibration(
        segmentation=params,
        means=means,
        covariances=covariances,
        window_frames=window_frames,
        regularisation=regularisation,
        examples={gesture: len(collected.features[gesture]) for gesture in GESTURES},
        alternative=alternative,
        room=room,
    )
    distances = np.concatenate([calibration_distances(calibration, examples[g]) for g in GESTURES])
    calibration.outlier_distance = max(OUTLIER_FLOOR, 3.0 * float(np.percentile(distances, 99)))
    quality = quality_of(collected, regularisation, notes, segments)
    calibration.quality = replace(quality, warnings=tuple(warnings) + quality.warnings)
    return calibration


def _fit_view(view: str, sample: list[np.ndarray], side_frames: list[np.ndarray], side_labels: Sequence[str | None],
              marker: MarkerColour | None, skin: SkinColour | None, downscale: int, white_balance: bool,
              warnings: list[str], judge: Callable[[SegmentationParams], float] | None = None,
              ) -> tuple[SegmentationParams, float]:
    """The segmentation of colour ``view`` (perception.masks.COLOUR_VIEWS) learned from the clip's frames,
    and the share of ``sample`` in which it finds the hand.

    When the side evidence is weak (``WEAK_SIDE_RULES``) and the side it chose fails the
    calibration's own bar on the person's labelled clip (``judge``: the cross-validated reading;
    some class below 90 %), the other side is fitted too and kept when it reads the clip clearly
    better: a strip of bare wrist between a sleeve and the band, taken for the hand, cannot tell
    Talk from None, while the real hand, washed pale by bright light, still can.
    """
    gains = clip_gains(sample, view) if white_balance else [None] * len(sample)
    given_marker = marker
    marker = _choose_marker(sample, gains, marker, warnings)
    side_gains = clip_gains(side_frames, view) if white_balance else [None] * len(side_frames)
    seed = skin or seed_skin(sample, marker, gains)
    loose = SegmentationParams(marker=marker, skin=seed, downscale=downscale, white_balance=white_balance, colours=view)
    direction, other, rule = hand_side_evidence(side_frames, side_labels, loose, side_gains)
    params: SegmentationParams | None = None
    found, failure = -1.0, None
    try:
        params, found = _fit_side(view, sample, gains, marker, skin, seed, direction, downscale, white_balance)
    except CalibrationError as error:
        failure = error
    doubt = (rule in WEAK_SIDE_RULES and judge is not None and params is not None and found >= SIDE_TRUSTED
             and other is not None and judge(params) < MIN_CLASS_ACCURACY)
    if other is not None and (found < SIDE_TRUSTED or doubt):
        # the side the blobs' evidence chose reads the clip poorly: the other side, read as the hand, may read
        # it clearly better (e.g. a sleeve the loose seed took for skin swung with a nodding arm)
        try:
            other_params, other_found = _fit_side(view, sample, gains, marker, skin, seed, other, downscale, white_balance)
        except CalibrationError:
            pass
        else:
            if found < SIDE_TRUSTED and other_found > found + SIDE_MARGIN:
                params, found = other_params, other_found
            elif doubt and other_found >= SIDE_TRUSTED:
                assert judge is not None and params is not None
                if judge(other_params) > judge(params) + SIDE_SCORE_MARGIN:
                    params, found = other_params, other_found
    if params is None:
        assert failure is not None
        if given_marker is None:
            raise failure
        raise CalibrationError(f"{failure} (marker colour given: hue {given_marker.hue:.0f}): pick the wrist band's colour "
                               "again, or leave it out to have the band's colour found in the clip") from None
    return params, found


def _fit_side(view: str, sample: list[np.ndarray], gains: Sequence[np.ndarray | None], marker: MarkerColour,
              skin: SkinColour | None, seed: SkinColour, direction: tuple[float, float] | None, downscale: int,
              white_balance: bool) -> tuple[SegmentationParams, float]:
    """The segmentation with the hand on ``direction``'s side, and the share of ``sample`` where it finds the hand.

    Skin bands (perception.colours) learned from the clip are kept only when the hand is found
    in at least as many sample frames with them as without: a band that joins the hand to
    something else (a dark sleeve at the hand's shadowed edge) costs the hand, not gains it.
    """
    skin = skin or estimate_skin(sample, marker, gains, direction, seed)
    params = SegmentationParams(marker=marker, skin=skin, downscale=downscale, white_balance=white_balance,
                                hand=HandModel(direction=direction), colours=view)
    readings = _read_sample(params, sample, gains)
    if skin.bands:
        plain = replace(params, skin=replace(skin, bands=()))
        plain_readings = _read_sample(plain, sample, gains)
        if len(plain_readings[0]) > len(readings[0]):
            params, readings = plain, plain_readings
    areas, reaches, colours = readings
    if len(areas) >= 3:
        params = replace(params, hand=HandModel(direction, float(np.median(areas)), float(np.percentile(reaches, 95))))
    if len(colours) >= 3:  # the reference the skin anchor brings the hand back to (perception.anchor)
        blue, green, red = (float(v) for v in np.clip(np.median(np.array(colours), axis=0), 1.0, 255.0))
        params = replace(params, skin=replace(params.skin, reference=(blue, green, red)))
    return params, len(areas) / len(sample)


def _read_sample(params: SegmentationParams, sample: list[np.ndarray], gains: Sequence[np.ndarray | None],
                 ) -> tuple[list[float], list[float], list[np.ndarray]]:
    """(hand areas [px^2], reaches [px], palm colours) of the sample frames where ``params`` reads the hand."""
    areas: list[float] = []
    reaches: list[float] = []
    colours: list[np.ndarray] = []
    for image, gain in zip(sample, gains):
        observation = locate_hand(image, params, gain)
        if observation.state == STATE_OK and observation.contour is not None and observation.wrist is not None:
            areas.append(observation.hand_size_px ** 2)
            offsets = observation.contour - np.array(observation.wrist)
            reaches.append(float(np.sqrt((offsets ** 2).sum(axis=1)).max()))
            colour = palm_colour(image, observation.contour, gain) if gain is not None and params.colours == "normalised" else None
            if colour is not None:
                colours.append(colour)  # the palm's colour in the normalised frame
    return areas, reaches, colours


def calibration_distances(calibration: Calibration, examples: np.ndarray) -> np.ndarray:
    """(k,) squared Mahalanobis distance of each example to its nearest class."""
    return np.array([float(calibration.mahalanobis(features).min()) for features in examples])
