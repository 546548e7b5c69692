"""Algorithm 1 of paper IV-A: the exploration-schedule PSR controller, as a pure component.

Each *move* selects a test and then executes its actions one per step:

- EXPLORATION (probability alpha): a test drawn with probability proportional to its
  exploration utility, the number of distinct tests of the candidate set it contains as a
  contiguous sub-sequence (itself included; footnote 1: executing a test executes all its
  sub-sequences, so they all learn off-policy).
- EXPLOITATION (otherwise): the test most likely to succeed from the current state, among
  the learner's core tests by default (``exploitation_tests="core"``: "the reduced
  representation is used to select tests"; before discovery that is every test) or among
  all candidate tests (``"all"``). Tests of
  different lengths are compared by their per-step success probability
  Pr(q | h)^(1 / |q|) (a plain Pr(q | h) would always favour the shortest tests, since a
  test never succeeds more often than its prefix). The controller does not know the
  person's goal: it only follows the pattern it predicts best.

alpha starts at 1.0 and is multiplied by ``exploration_decay`` after every move (never below
``minimum_exploration``). The stage is "exploration" until the one-step 0/1 prediction error,
averaged over consecutive windows of ``error_window`` steps, changes by less than
``discovery_tolerance`` between two windows (after at least ``min_steps_before_discovery``
steps); then the learner's discovery runs once (that step's stage is "discovery") and the
stage is "exploitation" from then on, still mixing moves with the same schedule.

Every step's action is reported to the learner with its behaviour probability: the chance the
move-selection distribution gave to this action given the actions already executed in the
current move (within a move the plan is fixed, so later actions are near-certain).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from psr.exceptions import PSRError
from psr.learner import OnlineLearner
from psr.tests import Test, enumerate_tests, format_test, is_subsequence

STAGES = ("exploration", "discovery", "exploitation")


@dataclass(frozen=True)
class Decision:
    """One step's action and why it was taken."""

    action: int
    origin: str  # "exploration" | "exploitation": the kind of move this action belongs to
    stage: str  # "exploration" | "discovery" | "exploitation": Algorithm 1's stage
    exploration_probability: float  # alpha when the move was chosen
    test: Test  # the test being executed


def exploration_utilities(tests: list[Test]) -> np.ndarray:
    """Number of distinct tests of ``tests`` each test contains as a sub-sequence.  # (n_tests,)"""
    return np.array([sum(1 for other in tests if is_subsequence(other, test)) for test in tests], dtype=float)


class Algorithm1Controller:
    """Selects tests by Algorithm 1 and feeds every (a, o) to the learner (IV-A)."""

    def __init__(
        self,
        learner: OnlineLearner,
        tests: list[Test] | None = None,
        exploration_decay: float = 0.995,
        minimum_exploration: float = 0.0,
        discovery_tolerance: float = 0.02,
        error_window: int = 200,
        min_steps_before_discovery: int = 200,
        discovery_method: str = "qr",
        exploitation_tests: str = "core",
        seed: int | None = None,
    ) -> None:
        if not 0.0 < exploration_decay <= 1.0:
            raise PSRError(f"controller: exploration_decay must be in (0, 1], got {exploration_decay}")
        if not 0.0 <= minimum_exploration <= 1.0:
            raise PSRError(f"controller: minimum_exploration must be in [0, 1], got {minimum_exploration}")
        if not discovery_tolerance >= 0.0:
            raise PSRError(f"controller: discovery_tolerance must be non-negative, got {discovery_tolerance}")
        if exploitation_tests not in ("core", "all"):
            raise PSRError(f"controller: exploitation_tests must be 'core' or 'all', got {exploitation_tests!r}")
        if error_window < 1 or min_steps_before_discovery < 0:
            raise PSRError("controller: error_window must be >= 1 and min_steps_before_discovery >= 0")
        self.learner = learner
        if tests is None:
            tests = list(getattr(learner, "tests_", None) or enumerate_tests(learner.n_actions, learner.n_observations, 2))
        if not tests or any(len(q) == 0 for q in tests):
            raise PSRError("controller: candidate tests must be non-empty")
        self.tests = [tuple(q) for q in tests]
        self.exploration_decay = float(exploration_decay)
        self.minimum_exploration = float(minimum_exploration)
        self.discovery_tolerance = float(discovery_tolerance)
        self.error_window = int(error_window)
        self.min_steps_before_discovery = int(min_steps_before_discovery)
        self.discovery_method = discovery_method
        self.exploitation_tests = exploitation_tests
        self.seed = seed
        self._rng = np.random.default_rng(seed)
        self._utility = exploration_utilities(self.tests)
        self._explore_p = self._utility / self._utility.sum()
        self.exploration_probability_ = 1.0
        self.stage = "exploration"
        self.discovery_result_ = None
        self.n_steps_ = 0
        self.window_errors_: list[float] = []
        self._window_sum = 0.0
        self._window_count = 0
        self._plan: Test = ()
        self._plan_position = 0
        self._plan_origin = "exploration"
        self._plan_alpha = 1.0
        self._selection: np.ndarray = self._explore_p
        self._pending: tuple[int, float, np.ndarray] | None = None
        self._discovery_now = False

    # ------------------------------------------------------------------------------ moves
    def _exploit_candidates(self) -> list[int]:
        """Indices into ``tests`` the exploitation move chooses among."""
        core = getattr(self.learner, "core_tests_", None)
        if self.exploitation_tests == "core" and core:
            position = {q: i for i, q in enumerate(self.tests)}
            chosen = [position[q] for q in core if q in position]
            if chosen:
                return chosen
        return list(range(len(self.tests)))

    def _exploit_index(self) -> int:
        candidates = self._exploit_candidates()
        scores = np.array([self.learner.predict_test(self.tests[i]) ** (1.0 / len(self.tests[i])) for i in candidates])
        best = np.flatnonzero(scores >= scores.max() - 1e-12)
        return candidates[int(best[0]) if best.size == 1 else int(self._rng.choice(best))]

    def _new_move(self) -> None:
        alpha = self.exploration_probability_
        exploit = self._exploit_index()
        selection = alpha * self._explore_p
        selection[exploit] += 1.0 - alpha
        if self._rng.random() <= alpha:
            index = int(self._rng.choice(len(self.tests), p=self._explore_p))
            origin = "exploration"
        else:
            index, origin = exploit, "exploitation"
        self._plan, self._plan_position, self._plan_origin = self.tests[index], 0, origin
        self._plan_alpha, self._selection = alpha, selection
        self.exploration_probability_ = max(self.minimum_exploration, alpha * self.exploration_decay)

    def _behaviour_probability(self) -> float:
        """Pr(this action | actions so far in the move) under the move-selection distribution."""
        j = self._plan_position
        done = tuple(a for a, _ in self._plan[:j])
        action = self._plan[j][0]
        mass_prefix = mass_action = 0.0
        for q, weight in zip(self.tests, self._selection):
            if len(q) > j and tuple(a for a, _ in q[:j]) == done:
                mass_prefix += weight
                if q[j][0] == action:
                    mass_action += weight
        return mass_action / mass_prefix if mass_prefix > 0 else 1.0

    # ------------------------------------------------------------------------------- API
    def act(self) -> Decision:
        """The action for this step (call :meth:`observe` with its outcome before acting again)."""
        if self._pending is not None:
            raise PSRError("controller: act() called twice without observe()")
        stage = self.stage
        if self._discovery_now:
            stage, self._discovery_now = "discovery", False
        if self._plan_position >= len(self._plan):
            self._new_move()
        action = self._plan[self._plan_position][0]
        probability = self._behaviour_probability()
        self._pending = (action, probability, self.learner.predict(action))
        return Decision(action, self._plan_origin, stage, self._plan_alpha, self._plan)

    def observe(self, observation: int) -> None:
        """Learn from (a, o) of the last :meth:`act`, track the error, run discovery when due."""
        if self._pending is None:
            raise PSRError("controller: observe() called before act()")
        action, probability, prediction = self._pending
        if not 0 <= int(observation) < len(prediction):
            raise PSRError(f"controller: observation {observation} out of range 0..{len(prediction) - 1}")
        self._pending = None
        self.learner.update(action, int(observation), behaviour_probability=probability)
        self._plan_position += 1
        self.n_steps_ += 1
        self._window_sum += 1.0 if prediction[int(observation)] <= 0.5 else 0.0
        self._window_count += 1
        if self._window_count == self.error_window:
            self.window_errors_.append(self._window_sum / self._window_count)
            self._window_sum, self._window_count = 0.0, 0
            if self.stage == "exploration" and self._error_settled():
                self._run_discovery()

    def _error_settled(self) -> bool:
        if self.n_steps_ < self.min_steps_before_discovery or len(self.window_errors_) < 2:
            return False
        return abs(self.window_errors_[-1] - self.window_errors_[-2]) < self.discovery_tolerance

    def _run_discovery(self) -> None:
        discover = getattr(self.learner, "discover", None)
        if discover is not None:
            self.discovery_result_ = discover(self.discovery_method)
        self.stage = "exploitation"
        self._discovery_now = True

    def core_test_predictions(self) -> dict[str, float]:
        """Pr(q | h) of the learner's current core tests, keyed by the paper's notation."""
        core = getattr(self.learner, "core_tests_", None)
        state = getattr(self.learner, "state_", None)
        if core is not None and state is not None and len(state) == len(core):
            return {format_test(q): float(p) for q, p in zip(core, state)}
        return {format_test(q): float(self.learner.predict_test(q)) for q in core or self.tests}
