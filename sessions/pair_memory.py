"""Simulated human-human pairs with memory, and the exact (Bayes) filter of their coded stream.

Fig. 2's two-state model has no memory: its best prediction is "O_t = A_t". Pairs of people
do more (docs/sessions-loop.md, "Pairs with memory", gives each assumption its source):

- **Runs and a minimum hold.** A matched pair keeps its gesture for at least ``min_hold``
  steps before either player leads a new one (the runs of III-C; a gesture stroke lasts
  about 0.3-1 s).
- **Turn-taking.** Who leads next depends on the last exchange: after an answered lead the
  follower takes the next turn, after an unanswered one (the leader gave up) the same leader
  tries again; the other player leads with the hazard scaled by ``turn_taking``.
- **Reaction delays.** A follower copies a new gesture ``reaction_delay`` steps (1-3 at 8 Hz,
  125-375 ms) after it appears, with probability ``follow`` at that first chance and hazard
  ``follow_late`` after it; a leader whose lead is not answered gives up (copies the
  follower back) with hazard ``give_up`` once ``patience`` steps have passed.
- **Gesture preferences.** A leader picks the new gesture by her own ``preference`` weights.
- **Recogniser errors.** Each recorded behaviour is misread with a per-gesture probability
  ``misread`` (as one of the two others); the III-B coding is applied to the recorded
  behaviours, as the paper's pairs were coded from a recogniser.

The hidden state is (x, y, recorded y of the last step, c, bit): the true behaviours, the
steps c since the last change of the pair (capped where no hazard changes any more), and one
bit: in a match, who is expected to lead next; in a mismatch, who leads. Both players act
on the previous step's state at the same time. The step kernel K[a, o][s, s'] =
Pr(coded pair (a, o), next state s' | s) is enumerated once over the reachable states;
Pr(o | h, a) = Pr(a, o | h) / Pr(a | h) is then the exact filter (the Bayes floor), and the
sampler draws from the same table, so the two cannot disagree.
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass, field

import numpy as np
import scipy.linalg
import scipy.sparse

from sessions.exceptions import SessionError
from sessions.records import BEHAVIOURS

N_B = len(BEHAVIOURS)
NONE_INDEX = BEHAVIOURS.index("None")
PLAYERS = (0, 1)  # 0: player 1 (the agent, X), 1: player 2 (the observed player, Y)


def _pair(values: tuple, name: str, low: float, high: float, integer: bool = False) -> tuple:
    if len(values) != 2:
        raise SessionError(f"memory pair: {name} needs one value per player, got {values!r}")
    for value in values:
        if integer and int(value) != value:
            raise SessionError(f"memory pair: {name} must be whole steps, got {value!r}")
        if not low <= float(value) <= high:
            raise SessionError(f"memory pair: {name} must be in [{low}, {high}], got {value!r}")
    return tuple(int(v) for v in values) if integer else tuple(float(v) for v in values)


@dataclass(frozen=True)
class MemoryPairParameters:
    """One pair's habits; every per-player field is (player 1, player 2). See the module docstring."""

    min_hold: tuple[int, int]  # [steps] a match is kept at least this long before this player leads
    lead: tuple[float, float]  # hazard per step of leading once the hold is over (expected leader)
    turn_taking: float  # the other player's lead hazard is scaled by this (1: no turn-taking)
    reaction_delay: tuple[int, int]  # [steps] first step at which this player can copy a new gesture
    follow: tuple[float, float]  # probability of copying at that first chance
    follow_late: tuple[float, float]  # hazard of copying after it
    patience: tuple[int, int]  # [steps] a leader waits this long before she may give up
    give_up: tuple[float, float]  # hazard of giving up (copying the follower back) after that
    preference: tuple[tuple[float, float, float], tuple[float, float, float]]  # gesture weights (Nod, Talk, None)
    misread: tuple[float, float, float] = (0.0, 0.0, 0.0)  # per recorded gesture (Nod, Talk, None)
    name: str = field(default="memory pair", compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "min_hold", _pair(self.min_hold, "min_hold", 1, 12, integer=True))
        object.__setattr__(self, "reaction_delay", _pair(self.reaction_delay, "reaction_delay", 1, 4, integer=True))
        object.__setattr__(self, "patience", _pair(self.patience, "patience", 1, 16, integer=True))
        for name in ("lead", "follow", "follow_late", "give_up"):
            object.__setattr__(self, name, _pair(getattr(self, name), name, 0.0, 1.0))
        if not 0.0 <= self.turn_taking <= 1.0:
            raise SessionError(f"memory pair: turn_taking must be in [0, 1], got {self.turn_taking!r}")
        preference = tuple(tuple(float(w) for w in weights) for weights in self.preference)
        if len(preference) != 2 or any(len(w) != N_B or min(w) <= 0 for w in preference):
            raise SessionError("memory pair: preference needs three positive weights per player")
        object.__setattr__(self, "preference", preference)
        misread = tuple(float(r) for r in self.misread)
        if len(misread) != N_B or not all(0.0 <= r < 0.5 for r in misread):
            raise SessionError(f"memory pair: misread needs three probabilities in [0, 0.5), got {self.misread!r}")
        object.__setattr__(self, "misread", misread)

    @classmethod
    def draw(cls, rng: np.random.Generator) -> MemoryPairParameters:
        """Habits that vary widely from pair to pair (ranges: docs/sessions-loop.md)."""
        def two(low: float, high: float) -> tuple[float, float]:
            return tuple(float(v) for v in rng.uniform(low, high, size=2))  # type: ignore[return-value]

        def whole(low: int, high: int) -> tuple[int, int]:
            return tuple(int(v) for v in rng.integers(low, high + 1, size=2))  # type: ignore[return-value]

        base = float(rng.uniform(0.0, 0.04))
        return cls(
            min_hold=whole(2, 8),
            lead=two(0.15, 0.8),
            turn_taking=float(rng.uniform(0.05, 1.0)),
            reaction_delay=tuple(int(d) for d in rng.choice([1, 2, 3], size=2, p=[0.2, 0.4, 0.4])),  # type: ignore[arg-type]
            follow=two(0.55, 0.95),
            follow_late=two(0.2, 0.7),
            patience=whole(3, 8),
            give_up=two(0.2, 0.7),
            preference=tuple(tuple(float(w) for w in rng.dirichlet([2.0, 2.0, 2.0]) + 0.02) for _ in PLAYERS),  # type: ignore[arg-type]
            misread=tuple(float(base * f) for f in rng.uniform(0.5, 1.5, size=N_B)),  # type: ignore[arg-type]
        )

    def as_dict(self) -> dict[str, object]:
        return {k: v for k, v in asdict(self).items() if k != "name"}

    @property
    def counter_cap(self) -> int:
        """C: steps since the last change are counted up to here; no hazard changes beyond."""
        return int(max(max(self.min_hold), max(self.reaction_delay), max(self.patience)))


# ------------------------------------------------------------------------ one true step
def _new_gesture(current: int, weights: tuple[float, ...]) -> list[tuple[int, float]]:
    """A leader's new gesture: one of the two others, by her preference weights."""
    others = [g for g in range(N_B) if g != current]
    total = sum(weights[g] for g in others)
    return [(g, weights[g] / total) for g in others]


def _true_step(p: MemoryPairParameters, x: int, y: int, c: int, bit: int) -> list[tuple[float, int, int, int, int]]:
    """(probability, x', y', c', bit') of one step from the true state (see the module docstring)."""
    cap = p.counter_cap
    older = min(c + 1, cap)
    held = c + 1  # steps the current configuration has lasted when this step is taken
    out: list[tuple[float, int, int, int, int]] = []
    if x == y:  # matched; bit = expected next leader
        hazards = []
        for player in PLAYERS:
            h = p.lead[player] * (1.0 if bit == player else p.turn_taking) if held >= p.min_hold[player] else 0.0
            hazards.append(h)
        h1, h2 = hazards
        out.append(((1 - h1) * (1 - h2), x, y, older, bit))
        for g, w in _new_gesture(x, p.preference[0]):
            out.append((h1 * (1 - h2) * w, g, y, 0, 0))  # player 1 leads
        for g, w in _new_gesture(y, p.preference[1]):
            out.append((h2 * (1 - h1) * w, x, g, 0, 1))  # player 2 leads
        for (g1, w1), (g2, w2) in itertools.product(_new_gesture(x, p.preference[0]), _new_gesture(y, p.preference[1])):
            # both lead at once: a new match if they land on the same gesture, else a mismatch;
            # either way either player may be the one to lead (or be followed) next
            both = h1 * h2 * w1 * w2 * 0.5
            out += [(both, g1, g2, 0, 0), (both, g1, g2, 0, 1)]
        return out
    leader, follower = bit, 1 - bit  # mismatched; bit = who leads
    if held < p.reaction_delay[follower]:
        follow = 0.0
    elif held == p.reaction_delay[follower]:
        follow = p.follow[follower]
    else:
        follow = p.follow_late[follower]
    give_up = (1 - follow) * (p.give_up[leader] if held >= p.patience[leader] else 0.0)
    leader_now = x if leader == 0 else y
    follower_now = y if leader == 0 else x
    out.append((1 - follow - give_up, x, y, older, bit))
    # answered: the follower copies the leader and takes the next turn; unanswered: the leader
    # copies the follower back and is expected to try again
    out.append((follow, leader_now, leader_now, 0, follower))
    out.append((give_up, follower_now, follower_now, 0, leader))
    return out


def _reads(true: int, misread: tuple[float, ...]) -> list[tuple[int, float]]:
    r = misread[true]
    if r == 0.0:
        return [(true, 1.0)]
    return [(true, 1.0 - r)] + [(g, r / 2) for g in range(N_B) if g != true]


# ----------------------------------------------------------------------- the kernel
@dataclass
class PairKernel:
    """The step table of one pair over its reachable hidden states.

    ``operators[a * 2 + o]`` is the sparse (S, S) matrix K[a, o][s, s']; ``outcomes[s]`` lists
    (probability, recorded x, recorded y, s') for sampling; ``states[s]`` = (x, y, yr, c, bit).
    """

    parameters: MemoryPairParameters
    states: list[tuple[int, int, int, int, int]]
    start: np.ndarray  # (S,)
    operators: list[scipy.sparse.csr_matrix]  # 4 x (S, S), (a, o) in order 00, 01, 10, 11
    outcomes: list[list[tuple[float, int, int, int]]]

    @property
    def n_states(self) -> int:
        return len(self.states)


def build_kernel(parameters: MemoryPairParameters) -> PairKernel:
    """Enumerate the reachable hidden states and the coded step table from the start state
    (both players at rest, "None"; either may lead first)."""
    start_states = [(NONE_INDEX, NONE_INDEX, NONE_INDEX, 0, 0), (NONE_INDEX, NONE_INDEX, NONE_INDEX, 0, 1)]
    index: dict[tuple[int, int, int, int, int], int] = {}
    states: list[tuple[int, int, int, int, int]] = []
    outcomes: list[list[tuple[float, int, int, int]]] = []
    entries: list[tuple[int, int, int, float]] = []  # (pair code, s, s', probability)

    def visit(state: tuple[int, int, int, int, int]) -> int:
        if state not in index:
            index[state] = len(states)
            states.append(state)
            outcomes.append([])
        return index[state]

    for state in start_states:
        visit(state)
    cursor = 0
    while cursor < len(states):
        x, y, yr, c, bit = states[cursor]
        merged: dict[tuple[int, int, int], float] = {}
        for probability, x2, y2, c2, bit2 in _true_step(parameters, x, y, c, bit):
            if probability <= 0.0:
                continue
            for xr, px in _reads(x2, parameters.misread):
                for yr2, py in _reads(y2, parameters.misread):
                    target = visit((x2, y2, yr2, c2, bit2))
                    key = (xr, yr2, target)
                    merged[key] = merged.get(key, 0.0) + probability * px * py
        for (xr, yr2, target), probability in merged.items():
            outcomes[cursor].append((probability, xr, yr2, target))
            code = 2 * int(xr != yr) + int(yr2 != xr)
            entries.append((code, cursor, target, probability))
        cursor += 1
    n = len(states)
    operators = []
    table = np.array([e[1:] for e in entries], dtype=float) if entries else np.zeros((0, 3))
    codes = np.array([e[0] for e in entries], dtype=np.int64)
    for code in range(4):
        rows = table[codes == code]
        operators.append(scipy.sparse.csr_matrix((rows[:, 2], (rows[:, 0].astype(int), rows[:, 1].astype(int))), shape=(n, n)))
    start = np.zeros(n)
    start[[index[s] for s in start_states]] = 0.5
    return PairKernel(parameters, states, start, operators, outcomes)


class MemoryPairFilter:
    """The exact Bayes filter of a memory pair's coded stream (OnlineLearner methods):
    Pr(o | h, a) = b^T K_ao 1 / sum_o' b^T K_ao' 1, then b <- b^T K_ao / Pr(a, o | h)."""

    n_actions = 2
    n_observations = 2

    def __init__(self, kernel: PairKernel) -> None:
        self.kernel = kernel
        self._transposed = [op.T.tocsr() for op in kernel.operators]
        self._emission = np.stack([np.asarray(op.sum(axis=1)).ravel() for op in kernel.operators], axis=1)  # (S, 4)
        self.belief_ = kernel.start.copy()

    def predict(self, action: int) -> np.ndarray:
        """Pr(o | h, a).  # (2,)"""
        joint = self.belief_ @ self._emission[:, 2 * action : 2 * action + 2]
        total = float(joint.sum())
        return joint / total if total > 0 else np.full(2, 0.5)

    def update(self, action: int, observation: int, behaviour_probability: float | None = None) -> None:
        belief = self._transposed[2 * action + observation] @ self.belief_
        total = float(belief.sum())
        if total <= 0:
            raise SessionError(f"{self.kernel.parameters.name}: the pair [{action} {observation}] is impossible here")
        self.belief_ = belief / total

    def reset_history(self) -> None:
        self.belief_ = self.kernel.start.copy()


def sample_memory_pair(kernel: PairKernel, n_steps: int, rng: np.random.Generator) -> tuple[list[str], list[str]]:
    """Recorded behaviour streams (x~, y~) of ``n_steps`` steps, drawn from the kernel's table."""
    if n_steps < 1:
        raise SessionError(f"n_steps must be at least 1, got {n_steps}")
    state = int(rng.choice(kernel.n_states, p=kernel.start))
    xs: list[str] = []
    ys: list[str] = []
    cumulative = [np.cumsum([o[0] for o in row]) for row in kernel.outcomes]
    for u in rng.random(n_steps):
        row = kernel.outcomes[state]
        k = min(int(np.searchsorted(cumulative[state], u * cumulative[state][-1], side="right")), len(row) - 1)
        _, xr, yr, state = row[k]
        xs.append(BEHAVIOURS[xr])
        ys.append(BEHAVIOURS[yr])
    return xs, ys


def linear_dimension_of(kernel: PairKernel, tolerance: float = 1e-9) -> int:
    """Linear dimension of the coded pair process: the rank of its system-dynamics matrix over
    sequences of pairs (II-B), i.e. of (span of reachable beliefs b -> b^T K_ao) times (span of
    outcome vectors u -> K_ao u from 1), both built by extending one pair at a time."""
    rows = _closed_span(kernel.start, kernel.operators, tolerance, left=True)  # (r, S)
    columns = _closed_span(np.ones(kernel.n_states), kernel.operators, tolerance, left=False)  # (c, S)
    singular = np.linalg.svd(rows @ columns.T, compute_uv=False)
    return int(np.count_nonzero(singular > tolerance * max(float(singular[0]), 1e-300)))


def _closed_span(seed: np.ndarray, operators: list[scipy.sparse.csr_matrix], tolerance: float, left: bool) -> np.ndarray:
    """Orthonormal rows spanning the smallest space containing ``seed`` and closed under every
    operator (v -> v^T K if ``left`` else v -> K v): breadth first, only the newest vectors are
    extended, and a candidate is kept when its residual after projection exceeds the tolerance."""
    transposed = [op.T.tocsr() for op in operators] if left else list(operators)
    basis = (seed / np.linalg.norm(seed))[None, :]
    frontier = basis
    while frontier.shape[0]:
        images = np.vstack([(op @ frontier.T).T for op in transposed])
        scale = np.linalg.norm(images, axis=1)
        images = images[scale > 0] / scale[scale > 0, None]  # scale-free: a rare path is still a direction
        images -= (images @ basis.T) @ basis
        images -= (images @ basis.T) @ basis  # twice is enough (Gram-Schmidt)
        norms = np.linalg.norm(images, axis=1)
        if not np.any(norms > tolerance):
            break
        q, r, _ = scipy.linalg.qr(images.T, mode="economic", pivoting=True)
        keep = np.abs(np.diag(r)) > tolerance
        frontier = q[:, keep].T
        frontier -= (frontier @ basis.T) @ basis
        frontier /= np.linalg.norm(frontier, axis=1, keepdims=True)
        basis = np.vstack([basis, frontier])
    return basis
