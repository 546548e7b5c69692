"""Simulated participants: human-human pairs (paper III-C: the Fig. 2 model and pairs with
memory) and intent-driven players (IV-B).

Everything here is simulated and says so (``simulated = True``; survey answers carry the
flag), so no output can be mistaken for data from people.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sessions.coding import INITIAL_BEHAVIOUR, check_behaviour, code_sequence
from sessions.exceptions import SessionError
from sessions.pair_memory import (
    MemoryPairFilter, MemoryPairParameters, PairKernel, build_kernel, linear_dimension_of, sample_memory_pair,
)
from sessions.pair_model import PairFilter, PairParameters, bayes_error_rate, sample_coded
from sessions.pair_noise import NoisyPairFilter, sample_noisy
from sessions.protocol import SurveyAnswers
from sessions.records import BEHAVIOURS

INTENTS: tuple[str, ...] = ("imitate", "non-imitate")
REACTION_WINDOW_S = 5.0
"""[s] an intent participant waits at most this long to see the robot react to her change."""
REACTION_PRIOR_S = 2.0
"""[s] the time she allows the robot before she has seen it react: the longest robot response
delay users still found acceptable (Shiwa et al. 2008, "How quickly should communication robots
respond?": 1 s preferred, 2 s acceptable)."""


@dataclass(frozen=True)
class BehaviourStream:
    """Two players' behaviour per step (X: player 1 / robot, Y: player 2 / person) and its coding."""

    xs: tuple[str, ...]
    ys: tuple[str, ...]
    actions: np.ndarray  # (T,) A_t of III-B
    observations: np.ndarray  # (T,) O_t of III-B
    states: np.ndarray | None = None  # (T,) Fig. 2 state at step t where the generator knows it
    source: str = ""

    def __len__(self) -> int:
        return len(self.xs)


def _other(rng: np.random.Generator, avoid: str) -> str:
    others = [b for b in BEHAVIOURS if b != avoid]
    return others[int(rng.integers(len(others)))]


def render_behaviours(actions: np.ndarray, observations: np.ndarray, rng: np.random.Generator) -> tuple[list[str], list[str]]:
    """Behaviour streams X, Y whose III-B coding is exactly (actions, observations).

    A player who need not change keeps its behaviour (runs of constant behaviour, as people
    do); a player who must differ from a behaviour picks one of the two others at random.
    """
    xs: list[str] = []
    ys: list[str] = []
    x_prev, y_prev = INITIAL_BEHAVIOUR, INITIAL_BEHAVIOUR
    for a, o in zip(actions.tolist(), observations.tolist()):
        if a == 0:
            x = y_prev
        else:
            x = x_prev if x_prev != y_prev else _other(rng, y_prev)
        if o == 0:
            y = x
        else:
            y = y_prev if y_prev != x else _other(rng, x)
        xs.append(x)
        ys.append(y)
        x_prev, y_prev = x, y
    return xs, ys


class HumanHumanPair:
    """A simulated pair of people playing shadow puppets (III-C, the two-state pattern of Fig. 2).

    ``parameters`` None draws them from ``seed`` (they vary from pair to pair). ``generate``
    gives behaviour streams; ``bayes_predictor`` the Bayes-optimal filter of this pair's model
    (the floor no learner can beat on average).
    """

    simulated = True

    def __init__(self, seed: int, parameters: PairParameters | None = None, misread: float = 0.0) -> None:
        if not 0.0 <= misread < 2.0 / 3.0:
            raise SessionError(f"misread must be in [0, 2/3), got {misread!r}")
        self.seed = int(seed)
        self.parameters = parameters if parameters is not None else PairParameters.draw(np.random.default_rng([self.seed, 1]))
        self.misread = float(misread)  # per player and step: the recogniser reports another behaviour

    def generate(self, n_steps: int = 1000) -> BehaviourStream:
        """One interaction of ``n_steps`` steps (about 2 minutes at 8 Hz for 1000); with
        ``misread`` > 0 the streams are the recorded (misread) behaviours (sessions.pair_noise)."""
        rng = np.random.default_rng([self.seed, 2])
        if self.misread > 0:
            xs, ys = sample_noisy(self.parameters, self.misread, n_steps, rng)
            coded_a, coded_o = code_sequence(xs, ys)
            source = f"simulated pair seed {self.seed}, misread {self.misread:g}"
            return BehaviourStream(tuple(xs), tuple(ys), coded_a, coded_o, None, source=source)
        actions, observations, states = sample_coded(self.parameters, n_steps, rng)
        xs, ys = render_behaviours(actions, observations, rng)
        coded_a, coded_o = code_sequence(xs, ys)
        assert np.array_equal(coded_a, actions) and np.array_equal(coded_o, observations)
        return BehaviourStream(tuple(xs), tuple(ys), actions, observations, states, source=f"simulated pair seed {self.seed}")

    def bayes_predictor(self) -> PairFilter | NoisyPairFilter:
        """A fresh Bayes filter of this pair's generating model (misreads included)."""
        if self.misread > 0:
            return NoisyPairFilter(self.parameters, self.misread)
        return PairFilter(self.parameters)

    def expected_bayes_error(self) -> float:
        """The long-run Bayes error of the model under its own policy (NaN with misreads:
        measure it on a long stream with ``bayes_predictor`` instead)."""
        return bayes_error_rate(self.parameters) if self.misread == 0 else float("nan")


class MemoryHumanPair:
    """A simulated pair of people with memory (sessions.pair_memory): minimum holds, turn-taking,
    reaction delays of 1-3 steps, gesture preferences and recogniser errors, drawn per pair
    from ``seed``. ``bayes_predictor`` is the exact filter of the coded stream (the floor)."""

    simulated = True

    def __init__(self, seed: int, parameters: MemoryPairParameters | None = None) -> None:
        self.seed = int(seed)
        self.parameters = parameters if parameters is not None else MemoryPairParameters.draw(np.random.default_rng([self.seed, 11]))
        self._kernel: PairKernel | None = None

    @property
    def kernel(self) -> PairKernel:
        """The pair's step table over its reachable hidden states (built once)."""
        if self._kernel is None:
            self._kernel = build_kernel(self.parameters)
        return self._kernel

    def generate(self, n_steps: int = 1000) -> BehaviourStream:
        """One interaction of ``n_steps`` steps: the recorded behaviours and their III-B coding."""
        xs, ys = sample_memory_pair(self.kernel, n_steps, np.random.default_rng([self.seed, 12]))
        actions, observations = code_sequence(xs, ys)
        return BehaviourStream(tuple(xs), tuple(ys), actions, observations, None, source=f"simulated memory pair seed {self.seed}")

    def bayes_predictor(self) -> MemoryPairFilter:
        """A fresh exact filter of this pair's coded stream."""
        return MemoryPairFilter(self.kernel)

    def linear_dimension(self) -> int:
        """The linear dimension of the pair's coded process (numerical rank, sessions.pair_memory)."""
        return linear_dimension_of(self.kernel)


def load_behaviour_csv(path: str | Path) -> BehaviourStream:
    """A recorded behaviour stream: CSV with header ``x,y`` and one step per row.

    x is player 1's (the agent's) behaviour, y player 2's; each one of Nod, Talk, None.
    Errors name the file and line.
    """
    path = Path(path)
    if not path.is_file():
        raise SessionError(f"{path}: no such file")
    xs: list[str] = []
    ys: list[str] = []
    line_number = 1
    try:
        with path.open(newline="", encoding="utf-8") as handle:
            reader = csv.reader(handle)
            header = next(reader, None)
            if header is None:
                raise SessionError(f"{path}:1: empty file, expected header 'x,y'")
            if [cell.strip() for cell in header] != ["x", "y"]:
                shown = ",".join(header)[:60]
                raise SessionError(f"{path}:1: header is {shown!r}, expected 'x,y'")
            for line_number, row in enumerate(reader, start=2):
                if not row or all(not cell.strip() for cell in row):
                    continue
                if len(row) != 2:
                    raise SessionError(f"{path}:{line_number}: expected 2 fields x,y, got {len(row)}")
                x, y = row[0].strip(), row[1].strip()
                for name in (x, y):
                    if name not in BEHAVIOURS:
                        raise SessionError(f"{path}:{line_number}: unknown behaviour {name[:40]!r}; known: {', '.join(BEHAVIOURS)}")
                xs.append(x)
                ys.append(y)
    except csv.Error as error:  # a field over the csv module's limit, a NUL byte
        raise SessionError(f"{path}:{line_number + 1}: not a CSV of behaviours ({error})") from None
    except UnicodeDecodeError:
        raise SessionError(f"{path}:{line_number + 1}: not UTF-8 text (a CSV with header x,y is expected)") from None
    except OSError as error:
        raise SessionError(f"{path}: cannot be read ({error.strerror})") from None
    if not xs:
        raise SessionError(f"{path}: no steps after the header")
    actions, observations = code_sequence(xs, ys)
    return BehaviourStream(tuple(xs), tuple(ys), actions, observations, None, source=str(path))


class IntentParticipant:
    """A simulated person with an intent who leads and reacts to the robot (paper IV-B).

    intent "imitate": wants the robot to do what she does; "non-imitate": wants it to differ.
    Each step she compares the robot's behaviour as she saw it (the *measured* robot
    behaviour) with her own. Times are in seconds, turned into steps with ``step_rate_hz``.
    She holds a gesture at least ``min_hold_s``; when the robot has not given the wanted
    response for ``patience_s`` she changes so as to break the robot's pattern: with intent
    "non-imitate" (the robot keeps copying her) to a gesture other than her own; with intent
    "imitate" (the robot keeps doing something else) she copies the robot with probability
    ``copy_when_ignored`` (seeking matching behaviour, to lead from there) and otherwise tries
    another gesture. When satisfied she still leads now and then in the imitate intent (a new
    gesture after a geometric wait of mean ``lead_mean_s``), to see whether the robot follows.
    ``tendency_to_mimic`` is the per-step probability of copying the robot whatever her
    intent (the paper's subject 7 habituated to mimicking).

    She allows the robot the time it takes to react (``adapt_to_partner``): after each change
    of hers she notes how many steps pass until she sees the robot take up her new gesture
    (within ``REACTION_WINDOW_S``); after her next change she does not count the robot as
    ignoring her until the longest of her last five such reaction times has passed (before she
    has seen one, ``REACTION_PRIOR_S``). A slow robot thus earns a longer allowance step by
    step: an answer just after the allowance raises it. People
    judge a response against the time the partner needs to give it (users expect a robot's
    answer within about 1-2 s and wait that long, Shiwa et al. 2008); a person whose patience
    is shorter than any answer of the partner could not be satisfied even by a perfect
    partner (measured with a simulated arm: docs/sessions-loop.md). With
    ``adapt_to_partner=False`` she judges at once, as before.
    """

    simulated = True

    def __init__(
        self,
        intent: str = "imitate",
        tendency_to_mimic: float = 0.0,
        seed: int = 0,
        step_rate_hz: float = 8.0,
        min_hold_s: float = 0.75,
        patience_s: float = 0.5,
        lead_mean_s: float = 3.0,
        copy_when_ignored: float = 0.7,
        adapt_to_partner: bool = True,
    ) -> None:
        if intent not in INTENTS:
            raise SessionError(f"intent must be one of {', '.join(INTENTS)}, got {intent!r}")
        if not 0.0 <= tendency_to_mimic <= 1.0:
            raise SessionError(f"tendency_to_mimic must be in [0, 1], got {tendency_to_mimic!r}")
        if not 0.0 <= copy_when_ignored <= 1.0:
            raise SessionError(f"copy_when_ignored must be in [0, 1], got {copy_when_ignored!r}")
        if not step_rate_hz > 0 or min(min_hold_s, patience_s, lead_mean_s) <= 0:
            raise SessionError("step_rate_hz, min_hold_s, patience_s and lead_mean_s must be positive")
        min_hold_steps = max(1, round(min_hold_s * step_rate_hz))
        patience_steps = max(1, round(patience_s * step_rate_hz))
        lead_mean_steps = max(1.0, lead_mean_s * step_rate_hz)
        self.intent = intent
        self.tendency_to_mimic = float(tendency_to_mimic)
        self.seed = int(seed)
        self.step_rate_hz = float(step_rate_hz)
        self.min_hold_steps = int(min_hold_steps)
        self.patience_steps = int(patience_steps)
        self.lead_mean_steps = float(lead_mean_steps)
        self.copy_when_ignored = float(copy_when_ignored)
        self.adapt_to_partner = bool(adapt_to_partner)
        self.reaction_steps_: list[int] = []  # steps the robot took to react to her changes, as she saw
        self._rng = np.random.default_rng([self.seed, 3])
        self._surveys = 0
        self.behaviour: str = _other(self._rng, INITIAL_BEHAVIOUR)  # she starts with a gesture
        self._reset_counters()

    def _reset_counters(self) -> None:
        self._held_steps = 0
        self._unmet_steps = 0
        self.steps_seen_ = 0
        self.steps_met_ = 0
        self.changes_ = 0
        self.changes_answered_ = 0
        self._waiting_answer: int | None = None  # steps since her last change, until the robot moves
        self._since_change = 10**9  # steps since her last change
        self._awaiting: str | None = None  # the gesture she changed to, until the robot takes it up
        self._robot_last: str | None = None  # the robot's behaviour as she last saw it

    def set_intent(self, intent: str) -> None:
        """A new phase with a new goal; the survey counts restart."""
        if intent not in INTENTS:
            raise SessionError(f"intent must be one of {', '.join(INTENTS)}, got {intent!r}")
        self.intent = intent
        self._reset_counters()

    def set_phase(self, name: str) -> None:
        """Phases named after an intent set it; other phases (e.g. "pilot") keep the current one."""
        if name in INTENTS:
            self.set_intent(name)

    def intent_met(self, robot_behaviour: str) -> bool:
        """Whether what she sees the robot do is the response she wants."""
        same = robot_behaviour == self.behaviour
        return same if self.intent == "imitate" else not same

    def step(self, measured_robot_behaviour: str | None) -> str:
        """End of a step: watch the robot, maybe change; returns her behaviour for the next step."""
        robot = measured_robot_behaviour
        self._held_steps += 1
        if robot is not None:
            check_behaviour(robot, "measured robot behaviour")
            met = self.intent_met(robot)
            self.steps_seen_ += 1
            self.steps_met_ += int(met)
            self._since_change += 1
            self._note_reaction(robot)
            self._robot_last = robot
            judged = not self.adapt_to_partner or self._since_change > self.grace_steps()
            self._unmet_steps = 0 if met else self._unmet_steps + int(judged)
            if self._waiting_answer is not None:
                self._waiting_answer += 1
                if met:
                    self.changes_answered_ += 1
                    self._waiting_answer = None
                elif self._waiting_answer > self.step_rate_hz:  # 1 s without the wanted answer
                    self._waiting_answer = None
        if self._held_steps < self.min_hold_steps:
            return self.behaviour
        if robot is not None and robot != self.behaviour and self._rng.random() < self.tendency_to_mimic:
            self._change_to(robot)
        elif robot is not None and self._unmet_steps >= self.patience_steps:
            if self.intent == "imitate" and self._rng.random() < self.copy_when_ignored:
                self._change_to(robot)
            else:
                self._change_to(_new_gesture(self._rng, self.behaviour, None))
        elif self.intent == "imitate" and self._satisfied(robot) and self._rng.random() < 1.0 / self.lead_mean_steps:
            self._change_to(_new_gesture(self._rng, self.behaviour, robot))  # satisfied, she leads now and then
        return self.behaviour

    def _satisfied(self, robot: str | None) -> bool:
        """Whether the robot, as she sees it, gives the wanted response (with ``adapt_to_partner``;
        without it she leads whatever the robot does, as before)."""
        return not self.adapt_to_partner or (robot is not None and self.intent_met(robot))

    def _note_reaction(self, robot: str) -> None:
        """When the robot takes up the gesture she is showing (within REACTION_WINDOW_S of her
        change to it), record how long it took."""
        if self._awaiting is None:
            return
        if robot == self.behaviour:
            self.reaction_steps_.append(self._since_change)
            self._awaiting = None
        elif self._since_change > REACTION_WINDOW_S * self.step_rate_hz:
            self._awaiting = None

    def grace_steps(self) -> int:
        """Steps after her change that she allows the robot before judging it: the longest of its
        last five reactions as she saw them, REACTION_PRIOR_S before she has seen any."""
        recent = self.reaction_steps_[-5:]
        return int(max(recent)) if recent else int(round(REACTION_PRIOR_S * self.step_rate_hz))

    def _change_to(self, behaviour: str) -> None:
        self.behaviour = behaviour
        self._held_steps = 0
        self._unmet_steps = 0
        self.changes_ += 1
        self._waiting_answer = 0
        self._since_change = 0
        self._awaiting = behaviour if behaviour != self._robot_last else None  # copying the robot needs no answer

    def satisfaction(self) -> float:
        """Fraction of watched steps on which the robot gave the wanted response."""
        return self.steps_met_ / self.steps_seen_ if self.steps_seen_ else 0.0

    def survey(self) -> SurveyAnswers:
        """Answer the IV-B survey from how well the intent was met (Q2) and how often the robot
        answered her changes (Q1), each with a little seeded noise, rounded into 1..6."""
        responsiveness = self.changes_answered_ / self.changes_ if self.changes_ else self.satisfaction()
        # own generator: answering the survey must not change how she plays afterwards
        noise = np.random.default_rng([self.seed, 4, self._surveys]).normal(0.0, 0.4, size=2)
        self._surveys += 1
        q1 = int(np.clip(round(1 + 5 * responsiveness + noise[0]), 1, 6))
        q2 = int(np.clip(round(1 + 5 * self.satisfaction() + noise[1]), 1, 6))
        goal = "follow me" if self.intent == "imitate" else "do something different from me"
        q3 = (
            f"[simulated participant, seed {self.seed}] I wanted the robot to {goal}; I changed gesture "
            f"when it did not ({self.changes_} changes), and it gave the response I wanted "
            f"{100 * self.satisfaction():.0f}% of the time."
        )
        if self.tendency_to_mimic > 0.05:
            q3 += " I often found myself copying the robot."
        return SurveyAnswers(q1=q1, q2=q2, q3=q3, simulated=True)


def _new_gesture(rng: np.random.Generator, current: str, robot: str | None) -> str:
    """A gesture different from her current one and from the robot's (a fresh lead)."""
    candidates = [b for b in BEHAVIOURS if b != current and b != robot]
    if not candidates:
        candidates = [b for b in BEHAVIOURS if b != current]
    return candidates[int(rng.integers(len(candidates)))]
