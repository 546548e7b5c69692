"""The Nod, Talk and None gestures as periodic joint-space offsets from each arm's rest pose.

Design (docs/robot-gestures.png): the arm stands beside the wall with its puppet head in
profile (joint 1 at +pi/2 puts the arm plane parallel to the wall), so the shoulder pitch
(joint 2) and the elbow (joint 4) move the head within the plane the shadow shows.

- Nod: the head dips 3 cm and comes back, leaning 0.9 cm forward and pitching its beak
  down on the way: a bow, read in the shadow as a nod.
- Talk: the head juts 1.9 cm forward along its beak and back, the beak tilting up as it goes:
  the snout-lifting "yap" of a talking hand puppet (a rigid 4-DOF end piece cannot open
  a jaw, so the mouth's opening is carried by the head's pitch and jut).
- None: the rest pose, held still.

Each gesture is one sine per cycle around the rest pose, Delta q(phi) = u sin(phi) for a
joint direction u, so it starts at rest and its shape is the same at any cycle rate. For
the WAM the joint directions come from the rest-pose Jacobian of the 4-DOF arm; every
other arm (7-DOF WAM, Panda, UR5) follows the same end-point motion (position and
orientation, in the world) by damped-least-squares inverse kinematics, sampled over one
cycle and stored as a short Fourier series so that derivatives are exact.
"""

from __future__ import annotations

import functools
import weakref
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from robot.exceptions import RobotConfigError
from robot.ik import IKError, solve_ik
from robot.model import RobotModel

NOD, TALK, NONE = "Nod", "Talk", "None"
BEHAVIOURS: tuple[str, ...] = (NOD, TALK, NONE)
MOVING_BEHAVIOURS: tuple[str, ...] = (NOD, TALK)

# Peak-to-peak end-point strokes of the 4-DOF WAM's head about its rest pose, in the wall
# plane [m]: (along the wall towards the beak = world +y, up = world +z). The first half
# cycle goes along the stroke (down for Nod, forward for Talk), the second half back past rest.
# The strokes are 3/8 of the first design (8 cm dip, 5 cm jut): with both gestures' peaks
# summed in the safety bound, this is what lets a switch take ~1.35 s instead of 4-5 s
# under the same joint limits (docs/robot.md, "Speed of a switch").
NOD_STROKE = (0.009, -0.03)
TALK_STROKE = (0.01875, 0.0)
SAMPLES_PER_CYCLE = 64
HARMONICS = 6


@dataclass(frozen=True)
class Gesture:
    """Delta q(phi) = sum_k a_k cos(k phi) + b_k sin(k phi), phi the cycle phase [rad]."""

    name: str
    cosine: np.ndarray  # (K + 1, nq) [rad]
    sine: np.ndarray  # (K + 1, nq) [rad]

    def derivative(self, phase: float | np.ndarray, order: int = 0) -> np.ndarray:
        """d^order Delta q / d phi^order at ``phase``: (nq,) for a scalar, (m, nq) for an array."""
        phases = np.atleast_1d(np.asarray(phase, dtype=float))
        k = np.arange(self.cosine.shape[0])
        angle = np.outer(phases, k)  # (m, K + 1)
        # d^n/dphi^n of cos(k phi) = k^n cos(k phi + n pi / 2); same shift for sin.
        shift = order * np.pi / 2
        scale = k.astype(float) ** order
        values: npt.NDArray[np.float64] = (np.cos(angle + shift) * scale) @ self.cosine + (np.sin(angle + shift) * scale) @ self.sine
        return values[0] if np.ndim(phase) == 0 else values

    def offset(self, phase: float | np.ndarray) -> np.ndarray:
        """Joint offset Delta q [rad] from the rest pose at ``phase``."""
        return self.derivative(phase, 0)

    def peaks(self) -> np.ndarray:
        """Peak |d^n Delta q / d phi^n| for n = 0, 1, 2 over a cycle (720 phases): (3, nq), read-only."""
        return self._peaks

    @functools.cached_property
    def _peaks(self) -> np.ndarray:
        phases = np.linspace(0.0, 2 * np.pi, 720, endpoint=False)
        peaks = np.array([np.abs(self.derivative(phases, n)).max(axis=0) for n in range(3)])
        peaks.flags.writeable = False
        return peaks


def still_gesture(nq: int) -> Gesture:
    """None: no offset at all."""
    zeros = np.zeros((HARMONICS + 1, nq))
    return Gesture(NONE, zeros, zeros.copy())


def sine_gesture(name: str, direction: np.ndarray) -> Gesture:
    """One cycle of Delta q = direction sin(phi): out along ``direction``, back past rest, home."""
    nq = len(direction)
    cosine = np.zeros((HARMONICS + 1, nq))
    sine = np.zeros((HARMONICS + 1, nq))
    sine[1] = np.asarray(direction, dtype=float)
    return Gesture(name, cosine, sine)


def wam4_directions(model: RobotModel) -> dict[str, np.ndarray]:
    """Joint directions (nq,) of the 4-DOF WAM whose end-point strokes are NOD_STROKE / TALK_STROKE.

    Solved with the shoulder-pitch and elbow columns of the rest-pose Jacobian in the wall
    plane (the sine's amplitude is half the stroke); joints 1 and 3 stay still.
    """
    jacobian = model.jacobian(model.rest)
    planar = jacobian[np.ix_([1, 2], [1, 3])]  # world (y, z) rows, joints 2 and 4
    directions = {}
    for name, stroke in ((NOD, NOD_STROKE), (TALK, TALK_STROKE)):
        joint_change = np.zeros(model.nq)
        joint_change[[1, 3]] = np.linalg.solve(planar, np.asarray(stroke) / 2)
        directions[name] = joint_change
    return directions


def end_point_motion(reference: RobotModel, gesture: Gesture, phases: np.ndarray) -> list[np.ndarray]:
    """World transforms (4, 4) taking the reference arm's rest end pose to its pose at each phase.

    Returned as left-multiplied offsets: pose(phi) = offset(phi) applied about the end point.
    """
    rest_pose = reference.end_pose(reference.rest)
    motions = []
    for phase in phases:
        pose = reference.end_pose(reference.rest + gesture.offset(phase))
        motion = np.eye(4)
        motion[:3, :3] = pose[:3, :3] @ rest_pose[:3, :3].T  # world rotation offset
        motion[:3, 3] = pose[:3, 3] - rest_pose[:3, 3]  # world translation offset [m]
        motions.append(motion)
    return motions


def fit_fourier(name: str, samples: np.ndarray) -> Gesture:
    """Fourier series (HARMONICS) of joint offsets sampled evenly over one cycle (m, nq)."""
    count = samples.shape[0]
    spectrum = np.fft.rfft(samples, axis=0) / count  # (m // 2 + 1, nq)
    cosine = np.zeros((HARMONICS + 1, samples.shape[1]))
    sine = np.zeros_like(cosine)
    cosine[0] = spectrum[0].real
    cosine[1:] = 2 * spectrum[1 : HARMONICS + 1].real
    sine[1:] = -2 * spectrum[1 : HARMONICS + 1].imag
    return Gesture(name, cosine, sine)


def transferred_gesture(target: RobotModel, reference: RobotModel, gesture: Gesture) -> Gesture:
    """The reference arm's end-point motion for ``gesture``, played by ``target`` through IK."""
    phases = np.linspace(0.0, 2 * np.pi, SAMPLES_PER_CYCLE, endpoint=False)
    rest_pose = target.end_pose(target.rest)
    q = target.rest.copy()
    offsets = []
    for motion in end_point_motion(reference, gesture, phases):
        goal = np.eye(4)
        goal[:3, :3] = motion[:3, :3] @ rest_pose[:3, :3]
        goal[:3, 3] = rest_pose[:3, 3] + motion[:3, 3]
        q = solve_ik(target, goal, q, position_only=target.nq < 6)
        offsets.append(q - target.rest)
    return fit_fourier(gesture.name, np.array(offsets))


_REFERENCE: list[RobotModel] = []
_CACHE: weakref.WeakKeyDictionary[RobotModel, dict[str, Gesture]] = weakref.WeakKeyDictionary()


def wam4_reference() -> RobotModel:
    """The 4-DOF WAM whose end-point motions define the gestures for every arm (loaded once)."""
    if not _REFERENCE:
        _REFERENCE.append(RobotModel.load("wam4"))
    return _REFERENCE[0]


def gestures_for(model: RobotModel) -> dict[str, Gesture]:
    """Nod, Talk and None for ``model`` (designed for the 4-DOF WAM, transferred by IK otherwise).

    Computed once per model object (the IK transfer takes a fraction of a second).
    """
    cached = _CACHE.get(model)
    if cached is None:
        cached = _design_gestures(model)
        _CACHE[model] = cached
    return dict(cached)


def _design_gestures(model: RobotModel) -> dict[str, Gesture]:
    if model.name == "wam4" and model.builtin:
        directions = wam4_directions(model)
        return {NOD: sine_gesture(NOD, directions[NOD]), TALK: sine_gesture(TALK, directions[TALK]), NONE: still_gesture(4)}
    reference = wam4_reference()
    base = gestures_for(reference)
    try:
        moving = {name: transferred_gesture(model, reference, base[name]) for name in MOVING_BEHAVIOURS}
    except IKError as error:
        raise RobotConfigError(f"{model.name}: cannot transfer the gestures by inverse kinematics ({error})") from None
    moving[NONE] = still_gesture(model.nq)
    return moving
