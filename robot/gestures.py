"""GesturePlayer: plays Nod, Talk and None continuously and blends between them smoothly.

q(t) = rest + sum_g e_g(t) Delta q_g(phi(t)), with one phase phi advancing at 2 pi f (f the
cycle rate) and one envelope e_g in [0, 1] per moving gesture (None is the rest pose). A
behaviour that persists keeps its envelope at 1, so the gesture repeats; a new behaviour
turns its envelope towards 1 and the others towards 0. Envelopes move with bounded rate
and bounded acceleration (a discrete braking curve, so they land on the target without
overshoot), so position and velocity are continuous (C1) across any switch.

Safety by construction: with |e'| <= V_e, |e''| <= A_e and peaks P_n = max |d^n Delta q / d
phi^n|, every joint obeys |q'| <= sum_g (V_e P0 + w P1) and |q''| <= sum_g (A_e P0 + 2 V_e w
P1 + w^2 P2), w = 2 pi f. The player refuses (LimitError) a cycle rate whose bound exceeds
the safety limits, so every trajectory it can command respects them (tests check it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robot.exceptions import LimitError, RobotConfigError
from robot.gesture_library import BEHAVIOURS, MOVING_BEHAVIOURS, NONE, Gesture, gestures_for
from robot.model import RobotModel
from robot.safety import DEFAULT_LIMITS, SafetyLimits, SafetyMonitor

DEFAULT_CYCLE_RATE_HZ = 0.2  # [Hz] one gesture cycle every 5 s (slow enough for the limits)
# Envelope limits chosen with the strokes of robot/gesture_library.py so that a switch of
# behaviour completes in about 1.35 s (0 -> 1 in 1 / V_e + V_e / A_e, a time-optimal
# trapezoid) while the bound of the module docstring stays inside 0.35 rad/s, 0.35 rad/s^2
# at 0.2 Hz (docs/robot.md, "Speed of a switch").
BLEND_RATE = 1.1  # [1/s] envelope speed limit V_e
BLEND_ACCELERATION = 2.5  # [1/s^2] envelope acceleration limit A_e
SUBSTEP_S = 0.005  # [s] internal integration step of the envelopes


@dataclass(frozen=True)
class MotionBounds:
    """Worst-case joint motion (nq,) of a player: position range [rad], |velocity| [rad/s], |acceleration| [rad/s^2]."""

    lowest: np.ndarray
    highest: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


def motion_bounds(
    rest: np.ndarray, gestures: dict[str, Gesture], cycle_rate_hz: float,
    blend_rate: float = BLEND_RATE, blend_acceleration: float = BLEND_ACCELERATION,
) -> MotionBounds:
    """The bound of the module docstring, summed over the moving gestures (both at full envelope)."""
    omega = 2 * np.pi * cycle_rate_hz
    peaks = [gestures[name].peaks() for name in MOVING_BEHAVIOURS]  # each (3, nq)
    p0 = sum(p[0] for p in peaks)
    velocity = sum(blend_rate * p[0] + omega * p[1] for p in peaks)
    acceleration = sum(blend_acceleration * p[0] + 2 * blend_rate * omega * p[1] + omega**2 * p[2] for p in peaks)
    return MotionBounds(rest - p0, rest + p0, velocity, acceleration)


def max_safe_cycle_rate(model: RobotModel, gestures: dict[str, Gesture], limits: SafetyLimits = DEFAULT_LIMITS) -> float:
    """Largest cycle rate [Hz] whose motion bound stays inside ``limits`` (bisection)."""
    low, high = 0.0, 5.0
    for _ in range(50):
        middle = (low + high) / 2
        bounds = motion_bounds(model.rest, gestures, middle)
        fits = np.all(bounds.velocity <= limits.velocity) and np.all(bounds.acceleration <= limits.acceleration)
        low, high = (middle, high) if fits else (low, middle)
    return low


class GesturePlayer:
    """Joint targets for the current behaviour, one ``step(dt)`` at a time."""

    def __init__(
        self, model: RobotModel, cycle_rate_hz: float | None = None, limits: SafetyLimits = DEFAULT_LIMITS,
        gestures: dict[str, Gesture] | None = None,
    ) -> None:
        self.model = model
        self.gestures = gestures if gestures is not None else gestures_for(model)
        self.monitor = SafetyMonitor(model, limits)
        self.limits = limits
        safe_rate = max_safe_cycle_rate(model, self.gestures, limits)
        if safe_rate <= 1e-3:
            raise LimitError(f"{model.name}: the gestures move the joints too far for the safety limits at any cycle rate")
        if cycle_rate_hz is None:
            cycle_rate_hz = min(DEFAULT_CYCLE_RATE_HZ, np.floor(safe_rate * 1000) / 1000)
        self.set_cycle_rate(cycle_rate_hz)
        self._phase = 0.0  # [rad]
        self._envelope = {name: 0.0 for name in MOVING_BEHAVIOURS}
        self._envelope_velocity = {name: 0.0 for name in MOVING_BEHAVIOURS}
        self._behaviour = NONE
        self._requested = NONE
        self._stopping = False
        self._q = model.rest.copy()
        self.time_s = 0.0

    # ---- configuration -------------------------------------------------------------------
    def set_cycle_rate(self, cycle_rate_hz: float) -> None:
        """Change the gesture cycle rate [Hz]; LimitError if the motion bound would exceed the limits.

        Only while the arm holds its rest pose: a new rate mid-gesture would jump the velocity.
        """
        if hasattr(self, "_envelope") and not self.at_rest:
            raise RobotConfigError("the cycle rate can change only while the arm is at rest (behaviour None, settled)")
        if not np.isfinite(cycle_rate_hz) or cycle_rate_hz <= 0:
            raise RobotConfigError(f"cycle rate must be a positive number of Hz, got {cycle_rate_hz}")
        bounds = motion_bounds(self.model.rest, self.gestures, cycle_rate_hz)
        for q_bound in (bounds.lowest, bounds.highest):
            self.monitor.check_position(q_bound)
        try:
            self.monitor.check_motion(bounds.velocity, bounds.acceleration)
        except LimitError as error:
            safe = max_safe_cycle_rate(self.model, self.gestures, self.limits)
            raise LimitError(f"cycle rate {cycle_rate_hz} Hz is too fast ({error}); at most {safe:.3f} Hz is safe") from None
        self._cycle_rate_hz = float(cycle_rate_hz)

    @property
    def cycle_rate_hz(self) -> float:
        """Gesture cycles per second [Hz]."""
        return self._cycle_rate_hz

    # ---- behaviour -----------------------------------------------------------------------
    @property
    def behaviour(self) -> str:
        """The behaviour being played ("None" while stopping or stopped)."""
        return self._behaviour

    @property
    def stopped(self) -> bool:
        """True after emergency_stop() until resume()."""
        return self._stopping

    @property
    def at_rest(self) -> bool:
        """True when every envelope is zero and still: the arm holds its rest pose."""
        return all(self._envelope[n] == 0.0 and self._envelope_velocity[n] == 0.0 for n in MOVING_BEHAVIOURS)

    @property
    def envelopes(self) -> dict[str, float]:
        """Current weight in [0, 1] of each moving gesture."""
        return dict(self._envelope)

    @property
    def q(self) -> np.ndarray:
        """The last commanded joint vector (nq,) [rad] (a copy)."""
        return self._q.copy()

    def set_behaviour(self, name: str) -> None:
        """Play ``name`` ("Nod", "Talk" or "None") from now on; blends from whatever is playing.

        After emergency_stop() the request is remembered and plays once resume() is called.
        """
        if name not in BEHAVIOURS:
            raise RobotConfigError(f"unknown behaviour {name!r}: expected one of {', '.join(BEHAVIOURS)}")
        self._requested = name
        if not self._stopping:
            self._behaviour = name

    def emergency_stop(self) -> None:
        """Bring the arm smoothly to rest at its rest pose (the envelopes fade within the limits)."""
        self._stopping = True
        self._behaviour = NONE

    def resume(self) -> None:
        """Leave the stopped state and play the last requested behaviour."""
        self._stopping = False
        self._behaviour = self._requested

    # ---- motion --------------------------------------------------------------------------
    def step(self, dt: float) -> np.ndarray:
        """Advance ``dt`` seconds and return the joint command q (nq,) [rad] (checked against the limits)."""
        if not np.isfinite(dt) or dt < 0:
            raise RobotConfigError(f"dt must be a non-negative number of seconds, got {dt}")
        remaining = float(dt)
        while remaining > 0 and not self._settled():
            h = min(SUBSTEP_S, remaining)
            self._advance_envelopes(h)
            remaining -= h
        self._phase = (self._phase + 2 * np.pi * self._cycle_rate_hz * dt) % (2 * np.pi)
        self.time_s += dt
        q = self.position_at(self._phase)
        self.monitor.check_position(q)
        self._q = q
        return q.copy()

    def position_at(self, phase: float) -> np.ndarray:
        """Joint vector (nq,) for the current envelopes at ``phase`` [rad]."""
        q = self.model.rest.copy()
        for name in MOVING_BEHAVIOURS:
            if self._envelope[name] != 0.0:
                q += self._envelope[name] * self.gestures[name].offset(phase)
        return q

    def _settled(self) -> bool:
        return all(
            self._envelope[n] == (1.0 if n == self._behaviour else 0.0) and self._envelope_velocity[n] == 0.0
            for n in MOVING_BEHAVIOURS
        )

    def _advance_envelopes(self, h: float) -> None:
        """One substep of the envelopes: speed <= V_e, acceleration <= A_e, landing on the target.

        The braking speed is the discrete one: from speed n A h, decelerating by A h per
        substep covers A h^2 n (n + 1) / 2, so at distance e the speed may be A h n with
        n = (sqrt(1 + 8 e / (A h^2)) - 1) / 2. Within one substep of the target it lands.
        """
        step_change = BLEND_ACCELERATION * h
        for name in MOVING_BEHAVIOURS:
            target = 1.0 if name == self._behaviour else 0.0
            value, velocity = self._envelope[name], self._envelope_velocity[name]
            error = target - value
            if abs(error) <= step_change * h and abs(velocity) <= step_change:
                self._envelope[name], self._envelope_velocity[name] = target, 0.0
                continue
            steps = (np.sqrt(1.0 + 8.0 * abs(error) / (step_change * h)) - 1.0) / 2.0
            desired = np.sign(error) * min(BLEND_RATE, step_change * np.floor(steps))
            velocity += float(np.clip(desired - velocity, -step_change, step_change))
            self._envelope[name], self._envelope_velocity[name] = value + velocity * h, velocity
