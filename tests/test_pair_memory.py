"""Simulated pairs with memory: their habits show in the coded stream, and their exact filter."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from psr.markov import MarkovPredictor
from sessions.coding import code_sequence
from sessions.exceptions import SessionError
from sessions.pair_memory import MemoryPairParameters, build_kernel, linear_dimension_of
from sessions.participants import MemoryHumanPair
from sessions.reproduce import _errors_of

CLEAR = MemoryPairParameters(  # a pair with sharp habits and a perfect recogniser
    min_hold=(4, 4), lead=(0.6, 0.6), turn_taking=0.2, reaction_delay=(2, 3), follow=(0.9, 0.9), follow_late=(0.5, 0.5),
    patience=(5, 5), give_up=(0.5, 0.5), preference=((1.0, 1.0, 1.0), (3.0, 1.0, 1.0)),
)


def _pairs(parameters: MemoryPairParameters, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    pair = MemoryHumanPair(seed, parameters)
    stream = pair.generate(n)
    return stream.actions, stream.observations


def test_kernel_is_a_probability_table_and_the_stream_codes_back() -> None:
    pair = MemoryHumanPair(seed=5)
    kernel = pair.kernel
    totals = sum(np.asarray(op.sum(axis=1)).ravel() for op in kernel.operators)
    np.testing.assert_allclose(totals, 1.0, atol=1e-12)  # every state goes somewhere with some coded pair
    stream = pair.generate(500)
    actions, observations = code_sequence(stream.xs, stream.ys)
    assert np.array_equal(actions, stream.actions) and np.array_equal(observations, stream.observations)
    assert MemoryHumanPair(seed=5).generate(500).xs == stream.xs  # seeded
    assert len({MemoryHumanPair(seed=s).parameters for s in range(6)}) == 6  # habits vary per pair


def test_habits_show_in_the_coded_stream() -> None:
    """Minimum hold: no lead before 4 matched steps; reaction delay: player 2 copies a lead of
    player 1 ([1 1] after [0 0]) first at its third step, with probability about ``follow``."""
    actions, observations = _pairs(CLEAR, 20_000)
    pairs = list(zip(actions.tolist(), observations.tolist()))
    run = 0
    shortest_match = 99
    for t in range(pairs.index((1, 1)), len(pairs)):  # from the first lead on
        if pairs[t] == (0, 0):
            run += 1
        else:
            if pairs[t - 1] == (0, 0) and run:
                shortest_match = min(shortest_match, run)
            run = 0
    assert shortest_match >= CLEAR.min_hold[0] - 1  # the step that formed the match is not a [0 0]
    answered_at: list[int] = []
    for t in range(1, len(pairs) - 6):
        if pairs[t - 1] == (0, 0) and pairs[t] == (1, 1):  # player 1 leads at t
            for k in range(1, 6):
                if pairs[t + k] == (1, 0):  # player 2 copies
                    answered_at.append(k)
                    break
                if pairs[t + k] != (1, 1):
                    break
    counts = np.bincount(answered_at, minlength=6)
    assert counts[1] == 0 and counts[2] == 0  # never before the delay of 3 steps
    assert counts[3] / len(answered_at) > 0.8  # mostly at the first chance


def test_exact_filter_is_calibrated_and_needs_more_than_the_last_pair() -> None:
    pair = MemoryHumanPair(seed=0, parameters=CLEAR)
    stream = pair.generate(20_000)
    bayes = pair.bayes_predictor()
    predicted, happened = [], []
    for a, o in zip(stream.actions.tolist(), stream.observations.tolist()):
        predicted.append(bayes.predict(a)[1])
        happened.append(o)
        bayes.update(a, o)
    predicted, happened = np.array(predicted), np.array(happened)
    for low, high in ((0.0, 0.1), (0.1, 0.5), (0.5, 0.9), (0.9, 1.0)):  # calibration per bin
        chosen = (predicted >= low) & (predicted < high)
        if chosen.sum() > 200:
            assert abs(happened[chosen].mean() - predicted[chosen].mean()) < 0.03
    floor = np.mean((predicted > 0.5) != happened)
    order1 = _errors_of(MarkovPredictor(order=1), stream.actions, stream.observations)[0][10_000:].mean()
    assert order1 > floor + 0.03  # the last exchange is not enough


def test_recogniser_errors_raise_the_linear_dimension() -> None:
    clean = linear_dimension_of(build_kernel(CLEAR))
    noisy = linear_dimension_of(build_kernel(replace(CLEAR, misread=(0.02, 0.03, 0.01))))
    assert 2 < clean < noisy


def test_parameters_are_validated() -> None:
    with pytest.raises(SessionError, match="reaction_delay"):
        replace(CLEAR, reaction_delay=(0, 2))
    with pytest.raises(SessionError, match="follow"):
        replace(CLEAR, follow=(1.2, 0.5))
    with pytest.raises(SessionError, match="misread"):
        replace(CLEAR, misread=(0.6, 0.0, 0.0))
    with pytest.raises(SessionError, match="preference"):
        replace(CLEAR, preference=((1.0, 1.0), (1.0, 1.0, 1.0)))
