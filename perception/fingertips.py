"""The fingertips f1, f2 of the shadow-puppet hand from its contour (III-A, Fig. 1a)."""

from __future__ import annotations

import numpy as np

Point = tuple[float, float]


def fingertips(contour: np.ndarray, wrist: np.ndarray, centre: np.ndarray) -> tuple[Point, Point]:
    """f1, f2: the tips of the two jaws of the shadow-puppet hand (III-A, Fig. 1a).

    Along the contour, the distance from the wrist has its highest peak at the tip of the
    longer jaw; walking down that peak on both sides ends at the wrist on one side and at the
    corner of the mouth on the other; the highest point beyond is the other jaw's tip. f1 is
    the tip on the side of the axis w -> h where the fingers are for a right hand pointing
    right (image y down), f2 the other; with no second peak (a fist), f2 = f1.
    """
    relative = contour - wrist  # (N, 2)
    distance = np.sqrt(np.einsum("ij,ij->i", relative, relative))  # (N,)
    count = len(distance)
    if count < 8:
        first = int(np.argmax(distance))
        point = (float(contour[first, 0]), float(contour[first, 1]))
        return point, point
    half = max(1, count // 80)
    kernel = np.full(2 * half + 1, 1.0 / (2 * half + 1))
    smooth = np.convolve(np.concatenate([distance[-half:], distance, distance[:half]]), kernel, "valid")  # (N,)
    first = int(np.argmax(smooth))
    steps = np.arange(count)
    forward = smooth[(first + steps) % count]
    backward = smooth[(first - steps) % count]
    tolerance = max(1.5, 0.04 * float(smooth[first]))  # [px] a rise smaller than this is staircase or noise
    end_forward = _descent_length(forward, tolerance)
    end_backward = _descent_length(backward, tolerance)
    tip1 = (float(contour[first, 0]), float(contour[first, 1]))
    if end_forward + end_backward >= count - 2:
        # no rise above the tolerance (a closed mouth): the thumb is the biggest bump below it,
        # so f2 does not flip between the thumb and f1 as codec or sensor noise nudges the bump
        second = _largest_bump(forward, backward, first, count, 0.15 * tolerance)
        if second is None:
            return tip1, tip1
    else:
        beyond = (first + np.arange(end_forward, count - end_backward)) % count
        second = int(beyond[np.argmax(smooth[beyond])])
    tip2 = (float(contour[second, 0]), float(contour[second, 1]))
    # name the jaws by side of the hand axis w -> h, not by length, so they never swap
    axis = centre - wrist
    across_first = axis[0] * relative[first, 1] - axis[1] * relative[first, 0]
    across_second = axis[0] * relative[second, 1] - axis[1] * relative[second, 0]
    return (tip1, tip2) if across_first <= across_second else (tip2, tip1)


def _largest_bump(forward: np.ndarray, backward: np.ndarray, first: int, count: int, minimum: float) -> int | None:
    """Contour index of the top of the largest rise (>= ``minimum`` [px]) along either descent from f1."""
    best, best_rise = None, minimum
    for whole, sign in ((forward, 1), (backward, -1)):
        profile = whole[: int(np.argmin(whole)) + 1]  # f1 down to the wrist on this side
        rise = profile - np.minimum.accumulate(profile)  # height above the lowest point so far [px]
        rise[: max(2, count // 40)] = 0.0  # the peak's own shoulder
        top = int(np.argmax(rise))
        if rise[top] > best_rise:
            # climb to the bump's top: the highest point before the profile falls below its foot again
            foot = profile[top] - rise[top]
            after = np.flatnonzero(profile[top:] < foot + 0.5 * rise[top])
            stop = top + (int(after[0]) if len(after) else len(profile) - top)
            peak = top + int(np.argmax(profile[top:stop]))
            best, best_rise = (first + sign * peak) % count, float(rise[top])
    return best


def _descent_length(profile: np.ndarray, tolerance: float) -> int:
    """Steps from profile[0] (a peak) to the lowest point before the profile rises by ``tolerance``."""
    lowest = np.minimum.accumulate(profile)
    rising = profile - lowest > tolerance
    if not rising.any():
        return len(profile) - 1
    end = int(np.argmax(rising))
    return int(np.argmin(profile[:end]))
