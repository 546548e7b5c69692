"""Algorithm 1 of paper IV-A: the exploration-schedule PSR controller, as a pure component.

Each *move* selects a test and then executes its actions one per step:

- EXPLORATION (probability alpha): a test drawn with probability proportional to its
  exploration utility, the number of distinct tests of the candidate set it contains as a
  contiguous sub-sequence (itself included; footnote 1: executing a test executes all its
  sub-sequences, so they all learn off-policy).
- EXPLOITATION (otherwise): the test most likely to succeed from the current state, Pr(q | h)
  ("the reduced representation is used to select tests"). The controller does not know the
  person's goal: it only follows the pattern it predicts best.

alpha starts at 1.0 and is multiplied by ``exploration_decay`` after every move. The stage is
"exploration" until discovery runs (that step's stage is "discovery"), then "exploitation",
still mixing moves with the same schedule (Algorithm 1's second loop).

The paper leaves open when the error change is "large", what happens to a core set that
leaves exploitation no choice, whether exploration ever stops, how "likely to succeed" is
judged and how long a move lasts. Our interpretations, on by default (each switchable;
``paper_exact=True`` restores the rules as written, docs/paper-departures.md):

1. **Discovery on evidence** (``min_samples``, ``evidence_wait``): besides the paper's settled
   windowed error (two consecutive windows of ``error_window`` steps differ by less than
   ``discovery_tolerance``), every candidate test's action sequence must have been executed
   ``min_samples`` times (10: a frequency's standard error <= 0.16; a 5-minute phase at 1 Hz
   gives its rarest action sequences 10-27 executions), or the error must have stayed settled
   for ``evidence_wait`` windows in a row (once a pattern holds, the missing samples will not come).
2. **A choice for exploitation** (``cover_outcomes``): exploitation chooses among the core tests
   plus, for every one-step outcome [a o] that begins no core test, the test [a o] itself.
3. **Re-discovery** (``rediscover``): after discovery, when a window's error exceeds the
   lowest window error since discovery by more than ``rise_sigmas`` binomial standard errors,
   the learner is rebuilt over all candidate tests from the phase's recorded steps and
   discovery runs again.
4. **Exploration while wrong** (``exploration_floor``): alpha never falls below
   ``exploration_floor`` times the last window's excess of realised over expected 0/1 error
   (expected: 1 - max_o Pr(o | h, a)), so exploration stops only once the model's confidence
   is earned.
5. **Realised success** (``exploitation_score="realised"``, ``prior_samples``): a test is
   judged by how often it succeeded when its action sequence was executed in the phase (every
   execution counts, footnote 1), shrunk towards the model's Pr(q | h) with the weight of
   ``prior_samples`` executions; "model" is the paper's Pr(q | h).
6. **Moves that dwell** (``move_steps``, ``settle_steps``): a move repeats its test until it has
   lasted ``move_steps`` steps (alpha decays once per execution), and an execution counts for
   rule 5 only once the same test has run ``settle_steps`` steps in a row. With an arm that
   shows a gesture seconds after the command and a person who allows it that time, a one-step
   test measures her answer to the previous pattern, not to this one.
7. **Exploitation with confidence** (``exploitation_draw``): tests are compared on a draw from
   each one's success posterior Beta(s + m p, n - s + m (1 - p)) (p = Pr(q | h), m =
   ``prior_samples``): a test with few executions wins only as often as it may be the best, and
   a test clearly better on many executions wins nearly always.

Options, off by default (measured worse in the simulated study, docs/paper-departures.md):
``pre_discovery_exploration`` (alpha kept at least this high until the first discovery),
``per_step_scores`` (compare tests by score^(1 / |q|) instead of the score itself, which always
prefers the shortest tests) and ``importance_weights`` (every step's action is reported to the
learner with its behaviour probability: the chance the move-selection distribution gave to
this action given the actions already executed in the current execution of the test).

The paper's rules are ``min_samples=0``, ``evidence_wait=0``, ``cover_outcomes=False``,
``rediscover=False``, ``exploration_floor=0``, ``exploitation_score="model"``,
``exploitation_draw=False``, ``move_steps=1``, ``settle_steps=0`` (and the three options off).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from psr.exceptions import PSRError
from psr.learner import OnlineLearner
from psr.sequences import Test, enumerate_tests, format_test, is_subsequence

STAGES = ("exploration", "discovery", "exploitation")


@dataclass(frozen=True)
class Decision:
    """One step's action and why it was taken."""

    action: int
    origin: str  # "exploration" | "exploitation": the kind of move this action belongs to
    stage: str  # "exploration" | "discovery" | "exploitation": Algorithm 1's stage
    exploration_probability: float  # alpha when the move was chosen
    test: Test  # the test being executed
    predicted_observation: tuple[float, ...] = ()  # Pr(o | h, a) for each o at this action, before it is taken; () unknown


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
        *,
        paper_exact: bool = False,
        min_samples: int = 10,
        cover_outcomes: bool = True,
        rediscover: bool = True,
        rise_sigmas: float = 3.0,
        exploration_floor: float = 1.0,
        pre_discovery_exploration: float = 0.0,
        per_step_scores: bool = False,
        importance_weights: bool = False,
        exploitation_score: str = "realised",
        prior_samples: float = 4.0,
        move_steps: int = 1,
        exploitation_draw: bool = True,
        settle_steps: int = 0,
        evidence_wait: int = 3,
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
        if min_samples < 0 or not rise_sigmas > 0 or not 0.0 <= exploration_floor <= 2.0 or not 0.0 <= pre_discovery_exploration <= 1.0:
            raise PSRError("controller: need min_samples >= 0, rise_sigmas > 0, exploration_floor in [0, 2], "
                           "pre_discovery_exploration in [0, 1]")
        if exploitation_score not in ("model", "realised") or not prior_samples > 0 or move_steps < 1 \
                or settle_steps < 0 or evidence_wait < 0:
            raise PSRError(f"controller: need exploitation_score 'model' or 'realised' (got {exploitation_score!r}), "
                           f"prior_samples > 0 (got {prior_samples}), move_steps >= 1 (got {move_steps}), "
                           f"settle_steps >= 0 (got {settle_steps}) and evidence_wait >= 0 (got {evidence_wait})")
        if paper_exact:
            min_samples, cover_outcomes, rediscover, importance_weights, per_step_scores = 0, False, False, False, False
            exploration_floor = pre_discovery_exploration = 0.0
            exploitation_score, move_steps, settle_steps, evidence_wait, exploitation_draw = "model", 1, 0, 0, False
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
        self.paper_exact = bool(paper_exact)
        self.min_samples = int(min_samples)
        self.cover_outcomes = bool(cover_outcomes)
        self.rediscover = bool(rediscover)
        self.rise_sigmas = float(rise_sigmas)
        self.exploration_floor = float(exploration_floor)
        self.pre_discovery_exploration = float(pre_discovery_exploration)
        self.per_step_scores = bool(per_step_scores)
        self.importance_weights = bool(importance_weights)
        self.exploitation_score = exploitation_score
        self.prior_samples = float(prior_samples)
        self.move_steps = int(move_steps)
        self.exploitation_draw = bool(exploitation_draw)
        self.settle_steps = int(settle_steps)
        self.evidence_wait = int(evidence_wait)  # settled windows after which discovery runs without min_samples
        self._settled_windows = 0
        self._fresh_learner = copy.deepcopy(learner) if self.rediscover else None  # rebuilt from at re-discovery
        self._rng = np.random.default_rng(seed)
        self._utility = exploration_utilities(self.tests)
        self._explore_p = self._utility / self._utility.sum()
        self._action_windows = [tuple(a for a, _ in q) for q in self.tests]
        self.samples_ = np.zeros(len(self.tests), dtype=np.int64)  # executions of each test's action sequence
        self.trials_ = np.zeros(len(self.tests), dtype=np.int64)  # settled executions of each test's action sequence
        self.successes_ = np.zeros(len(self.tests), dtype=np.int64)  # ... whose observations were the test's
        self._test_index = {q: i for i, q in enumerate(self.tests)}
        self._observation_windows = [tuple(o for _, o in q) for q in self.tests]
        self.exploration_probability_ = 1.0
        self.stage = "exploration"
        self.discovery_result_ = None
        self.n_discoveries_ = 0
        self.n_steps_ = 0
        self.window_errors_: list[float] = []
        self.window_excess_: list[float] = []  # realised minus expected 0/1 error per window
        self._window_expected = 0.0
        self._best_window_since_discovery = float("inf")
        self._window_sum = 0.0
        self._window_count = 0
        self._history: list[tuple[int, int, float]] = []  # (a, o, behaviour probability) of the phase
        self._plan: Test = ()  # the move's test, repeated (rule 6)
        self._plan_unit: Test = ()  # the move's test
        self._unit_steps = 0
        self._plan_position = 0
        self._plan_origin = "exploration"
        self._plan_alpha = 1.0
        self._selection: np.ndarray = self._explore_p
        self._pending: tuple[int, float, np.ndarray] | None = None
        self._discovery_now = False

    # ------------------------------------------------------------------------------ moves
    def exploitation_candidates(self) -> list[Test]:
        """The tests the exploitation move chooses among (rule 2 adds the uncovered outcomes)."""
        core = getattr(self.learner, "core_tests_", None)
        if self.exploitation_tests == "all" or not core:
            return list(self.tests)
        candidates = [tuple(q) for q in core]
        if self.cover_outcomes:
            covered = {q[0] for q in candidates}
            for a in range(self.learner.n_actions):
                for o in range(self.learner.n_observations):
                    if (a, o) not in covered:
                        candidates.append(((a, o),))
        return candidates

    def success_estimate(self, test: Test) -> float:
        """Rule 5: how likely ``test`` is to succeed, for exploitation.

        "model" (the paper): Pr(q | h). "realised": the test's success frequency over every
        execution of its action sequence in the phase, shrunk towards Pr(q | h) with the weight
        of ``prior_samples`` executions, (s + m Pr(q | h)) / (n + m): a test executed often is
        judged by what it did, one executed rarely mostly by the model, so an under-sampled test
        cannot win on a few lucky outcomes. With ``exploitation_draw`` (rule 7), a draw from the
        Beta posterior with those pseudo-counts instead of its mean.
        """
        model = self.learner.predict_test(test)  # Pr(q | h)
        index = self._test_index.get(tuple(test))
        if self.exploitation_score == "model" or index is None:
            return model
        if self.exploitation_draw:  # rule 7
            wins = self.successes_[index] + self.prior_samples * model
            losses = self.trials_[index] - self.successes_[index] + self.prior_samples * (1.0 - model)
            return float(self._rng.beta(max(wins, 1e-6), max(losses, 1e-6)))
        return float((self.successes_[index] + self.prior_samples * model) / (self.trials_[index] + self.prior_samples))

    def _exploit_test(self) -> Test:
        candidates = self.exploitation_candidates()
        scores = np.array([self.success_estimate(q) ** (1.0 / len(q) if self.per_step_scores else 1.0) for q in candidates])
        best = np.flatnonzero(scores >= scores.max() - 1e-12)
        return candidates[int(best[0]) if best.size == 1 else int(self._rng.choice(best))]

    def _alpha_floor(self) -> float:
        """Rule 4: exploration never falls below this while the model is wrong."""
        floor = self.minimum_exploration
        if self.stage == "exploration":
            return max(floor, self.pre_discovery_exploration)
        if self.window_excess_:
            floor = max(floor, min(1.0, self.exploration_floor * max(0.0, self.window_excess_[-1])))
        return floor

    def _new_move(self) -> None:
        alpha = self.exploration_probability_
        exploit = self._exploit_test()
        # the move-selection distribution over candidate tests (exploitation's test added if new)
        tests = self.tests if exploit in self.tests else self.tests + [exploit]
        selection = np.zeros(len(tests))
        selection[: len(self.tests)] = alpha * self._explore_p
        selection[tests.index(exploit)] += 1.0 - alpha
        if self._rng.random() <= alpha:
            plan, origin = self.tests[int(self._rng.choice(len(self.tests), p=self._explore_p))], "exploration"
        else:
            plan, origin = exploit, "exploitation"
        if plan != self._plan_unit:
            self._unit_steps = 0  # steps the current test has been executed in a row
        repeats = -(-self.move_steps // len(plan))  # rule 6: the test repeated until the move lasts move_steps
        self._plan, self._plan_unit, self._plan_position, self._plan_origin = plan * repeats, plan, 0, origin
        self._plan_alpha, self._selection, self._selection_tests = alpha, selection, tests
        # decay(alpha) once per execution of the test (a repeated test counts as that many moves)
        self.exploration_probability_ = max(self._alpha_floor(), alpha * self.exploration_decay**repeats)

    def _behaviour_probability(self) -> float:
        """Pr(this action | actions so far in the move) under the move-selection distribution."""
        j = self._plan_position % len(self._plan_unit)  # position within this execution of the test
        done = tuple(a for a, _ in self._plan_unit[:j])
        action = self._plan_unit[j][0]
        mass_prefix = mass_action = 0.0
        for q, weight in zip(self._selection_tests, self._selection):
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
        prediction = self.learner.predict(action)  # (n_observations,) Pr(o | h, a): scored in observe, recorded by the loop
        self._pending = (action, probability, prediction)
        return Decision(action, self._plan_origin, stage, self._plan_alpha, self._plan_unit,
                        tuple(float(p) for p in prediction))

    def observe(self, observation: int) -> None:
        """Learn from (a, o) of the last :meth:`act`, track the error, run discovery when due."""
        if self._pending is None:
            raise PSRError("controller: observe() called before act()")
        action, probability, prediction = self._pending
        if not 0 <= int(observation) < len(prediction):
            raise PSRError(f"controller: observation {observation} out of range 0..{len(prediction) - 1}")
        self._pending = None
        self.learner.update(action, int(observation), behaviour_probability=probability if self.importance_weights else None)
        self._history.append((action, int(observation), probability))
        self._count_samples()
        self._plan_position += 1
        self._unit_steps += 1
        self.n_steps_ += 1
        self._window_sum += 1.0 if prediction[int(observation)] <= 0.5 else 0.0
        self._window_expected += 1.0 - float(np.max(prediction))
        self._window_count += 1
        if self._window_count == self.error_window:
            self._close_window()

    def _count_samples(self) -> None:
        """Every test whose action sequence the last steps executed gets one more sample, and a
        success when the observations were the test's (footnote 1: off-policy, every sub-sequence)."""
        tail = self._history[-max(len(w) for w in self._action_windows):]
        recent = tuple(a for a, _, _ in tail)
        seen = tuple(o for _, o, _ in tail)
        settled = self._unit_steps >= self.settle_steps  # rule 6: the person has had time to answer this move
        for i, window in enumerate(self._action_windows):
            if len(recent) >= len(window) and recent[len(recent) - len(window):] == window:
                self.samples_[i] += 1
                if not settled:
                    continue
                self.trials_[i] += 1
                self.successes_[i] += seen[len(seen) - len(window):] == self._observation_windows[i]

    def _close_window(self) -> None:
        error = self._window_sum / self._window_count
        self.window_errors_.append(error)
        self.window_excess_.append(error - self._window_expected / self._window_count)
        self._window_sum, self._window_count, self._window_expected = 0.0, 0, 0.0
        if self.stage == "exploration":
            settled = self._error_settled()
            self._settled_windows = self._settled_windows + 1 if settled else 0
            waited = 0 < self.evidence_wait <= self._settled_windows
            if settled and (self._evidence_enough() or waited):
                self._run_discovery(rebuild=False)
            return
        self._best_window_since_discovery = min(self._best_window_since_discovery, error)
        if self.rediscover and self._error_rose(error):
            self._run_discovery(rebuild=True)

    def _evidence_enough(self) -> bool:
        """Rule 1: every candidate test has at least ``min_samples`` samples."""
        return bool(self.samples_.min() >= self.min_samples)

    def _error_settled(self) -> bool:
        if self.n_steps_ < self.min_steps_before_discovery or len(self.window_errors_) < 2:
            return False
        return abs(self.window_errors_[-1] - self.window_errors_[-2]) < self.discovery_tolerance

    def _error_rose(self, error: float) -> bool:
        """Rule 3: the window's error is above the best since discovery by rise_sigmas standard errors."""
        best = self._best_window_since_discovery
        spread: float = np.sqrt(max(best * (1.0 - best), 0.25 / self.error_window) / self.error_window)
        return error > best + self.rise_sigmas * spread

    def _run_discovery(self, rebuild: bool) -> None:
        if rebuild and self._fresh_learner is not None:
            fresh = copy.deepcopy(self._fresh_learner)
            for a, o, p in self._history:  # all of the phase's experience, over every candidate test again
                fresh.update(a, o, behaviour_probability=p if self.importance_weights else None)
            self.learner = fresh
        discover = getattr(self.learner, "discover", None)
        if discover is not None:
            try:
                self.discovery_result_ = discover(self.discovery_method)
            except PSRError:  # nothing above noise (e.g. a constant history): keep every test
                self.discovery_result_ = None
        self.stage = "exploitation"
        self._discovery_now = True
        self.n_discoveries_ += 1
        self._best_window_since_discovery = float("inf")

    def core_test_predictions(self) -> dict[str, float]:
        """Pr(q | h) of the learner's current core tests, keyed by the paper's notation."""
        core = getattr(self.learner, "core_tests_", None)
        state = getattr(self.learner, "state_", None)
        if core is not None and state is not None and len(state) == len(core):
            return {format_test(q): float(p) for q, p in zip(core, state)}
        return {format_test(q): float(self.learner.predict_test(q)) for q in core or self.tests}

    @property
    def history_(self) -> list[tuple[int, int]]:
        """The (a, o) pairs of the phase so far (what the learner learned from)."""
        return [(a, o) for a, o, _ in self._history]
