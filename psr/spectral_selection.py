"""Model selection for the spectral PSR from its own training data (never from test data).

The last part of the training sequence is held back (``validation_fraction`` of it, at most
``max_validation`` steps); every candidate configuration (test length, history length,
observation window) is estimated on the part before it, and every rank 1..K of that estimate
(the leading blocks, :meth:`psr.spectral_moments.SpectralModel.truncate`) is scored by the mean
log-likelihood of the held-back steps, filtered online from b_* (the first ``warmup`` steps
are not scored while the state settles).

Test lengths are searched upwards, 1, 2, 3, ..., as long as the tests fit the memory limits
(``SEARCH_TESTS``): the search stops once ``PATIENCE`` lengths in a row have not beaten the
best so far, or when the best already predicts the held-back steps perfectly. A system
whose state shows only in a long stretch of the past (a cycle of 7 states showing two
observations needs 6 steps of it) is thus found, while a noisy one stops at the length
beyond which estimates only get noisier. Beyond length ``ALWAYS_TRIED`` a candidate must also
beat the best so far by more than ``SIGNIFICANCE`` standard errors of the per-step gain on
the held-back steps (paired: the same steps under both models), so that a longer model is
not taken for a gain that is sampling noise. Probabilities are clipped and renormalised as the
learner's predictions are, and floored at ``LOG_FLOOR`` so one impossible-looking step
cannot decide alone. The best (configuration, rank) wins; a more complex one must beat a
simpler one by more than ``TIE_TOLERANCE`` nats per step. The learner then refits the winner
on the whole training sequence. :class:`Selection` keeps every score, so a user can see what
was chosen and why.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from psr.spectral_moments import Config, SpectralModel, estimate

LOG_FLOOR = 1e-4
TIE_TOLERANCE = 1e-4  # [nats per step]
MAX_TESTS = 5_000  # the Gram matrix of the tests stays below 200 MB
MAX_CELLS = 30_000_000  # tests x history features (P_TH entries)
SEARCH_TESTS = 2_100  # the longest test length searched has at most this many tests (2 pairs: length 10)
PATIENCE = 2  # test lengths in a row without a better score before the search stops
ALWAYS_TRIED = 3  # test lengths 1..3 are compared by score alone (where they fit)
SIGNIFICANCE = 2.0  # standard errors a longer candidate's mean gain must exceed


@dataclass
class Selection:
    """What model selection tried and chose."""

    method: str
    fit_steps: int
    validation_steps: int
    chosen: dict[str, Any]
    candidates: list[dict[str, Any]] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {"method": self.method, "fit_steps": self.fit_steps, "validation_steps": self.validation_steps,
                "chosen": self.chosen, "candidates": self.candidates}


def feasible(config: Config, n_actions: int, n_observations: int) -> bool:
    """Whether the configuration's matrices fit the memory limits above."""
    base = n_actions * n_observations
    tests = config.n_tests(base)
    return tests <= MAX_TESTS and tests * config.n_history_features(base, n_observations) <= MAX_CELLS


def candidate_configs(n_actions: int, n_observations: int, test_length: int | None, history_length: int | None,
                      observation_history_length: int | None) -> list[Config]:
    """Every configuration to try, simplest first: given lengths are kept, the others range over
    tests 1, 2, 3 and longer while at most ``SEARCH_TESTS`` tests, histories L_t or L_t + 1 (or 1..4
    given L_t), observation windows 0 or 4 (only with several actions -- with one, the window
    is the pair history -- and where |O|^4 <= 10^4)."""
    base = n_actions * n_observations
    if test_length is not None:
        tests = [test_length]
    else:
        tests = [1]
        while tests[-1] < ALWAYS_TRIED or Config(tests[-1] + 1, 1, 0).n_tests(base) <= SEARCH_TESTS:
            tests.append(tests[-1] + 1)  # lengths 1-3 always (where feasible), longer ones while small
    if observation_history_length is not None:
        windows = [observation_history_length]
    else:
        windows = [0, 4] if n_actions > 1 else [0]
    configs: list[Config] = []
    for lt in tests:
        histories = [history_length] if history_length is not None else sorted({lt, lt + 1} if test_length is None
                                                                                 else {1, 2, 3, 4})
        for lh in histories:
            for lo in windows:
                if lo and (lo <= lh or n_observations**lo > 10_000) and observation_history_length is None:
                    continue
                config = Config(lt, lh, lo)
                if feasible(config, n_actions, n_observations) and config not in configs:
                    configs.append(config)
    return configs


def rank_scores(models: list[SpectralModel], pairs: np.ndarray, n_observations: int, warmup: int) -> list[np.ndarray]:
    """Mean held-out log-likelihood of every rank 1..K_c of every model on ``pairs``: all models
    and ranks filtered side by side (zero-padded leading blocks, one matrix product a step).
    # [(K_c,)] per model"""
    ranks = [m.rank for m in models]
    K, C = max(ranks), len(models)
    n_actions = models[0].B.shape[0]
    O = n_observations
    B = np.zeros((C, n_actions, O, K, K))
    b_inf, b_star = np.zeros((C, K)), np.zeros((C, K))
    for c, m in enumerate(models):
        B[c, :, :, : m.rank, : m.rank] = m.B
        b_inf[c, : m.rank], b_star[c, : m.rank] = m.b_inf, m.b_star
    mask = np.tri(K, K)  # row r - 1: the first r coordinates
    weights = mask[None] * b_inf[:, None, :]  # (C, R, K)
    reset = mask[None] * b_star[:, None, :]
    wide = [np.ascontiguousarray(np.swapaxes(B[:, a].reshape(C, O * K, K), 1, 2)) for a in range(n_actions)]  # (C, K, O K)
    state = reset.copy()
    total = np.zeros((C, K))
    counted = 0
    uniform = 1.0 / O
    for t, pair in enumerate(pairs.tolist()):
        a, o = divmod(pair, O)
        images = np.matmul(state, wide[a]).reshape(C, K, O, K)  # B_ao x for every o, rank and model
        raw = np.einsum("crok,crk->cro", images, weights)
        if t >= warmup:
            clipped = np.maximum(raw, 0.0)
            sums = clipped.sum(axis=2)
            p = np.where(sums > 0, clipped[:, :, o] / np.maximum(sums, 1e-300), uniform)
            total += np.log(np.maximum(p, LOG_FLOOR))
            counted += 1
        normaliser = raw[:, :, o]
        ok = normaliser > 1e-12
        state = np.where(ok[:, :, None], images[:, :, o] * mask / np.where(ok, normaliser, 1.0)[:, :, None], reset)
    scores = total / max(counted, 1)
    return [scores[c, :r] for c, r in enumerate(ranks)]


def select(pairs: np.ndarray, weights: np.ndarray, n_actions: int, n_observations: int, configs: list[Config],
           rank: int | None, max_rank: int, min_count: int, validation_fraction: float, max_validation: int,
           warmup: int) -> tuple[Config, int, Selection] | None:
    """The best (configuration, rank) by held-out likelihood; None if the sequence is too short
    to hold any part back. Test lengths are tried in increasing order (module docstring);
    ranks far above the sampling-noise rank (more than twice it plus 6) are not scored."""
    n = len(pairs)
    held = min(int(validation_fraction * n), max_validation)
    if held < 4 * warmup or held < 100:
        warmup = max(0, held // 10)
    if held < 50 or not configs:
        return None
    head, tail = pairs[: n - held], pairs[n - held :]
    base = n_actions * n_observations
    best: tuple[float, Config, int] | None = None
    best_model: SpectralModel | None = None
    best_steps: np.ndarray | None = None  # the best's per-step log-likelihoods, made when first needed
    report: list[dict[str, Any]] = []
    for length in sorted({c.test_length for c in configs}):
        if best is not None and (length - best[1].test_length > PATIENCE or best[0] > -TIE_TOLERANCE):
            break  # no better for PATIENCE lengths, or already perfect on the held-back steps
        tried, models = [], []
        for config in (c for c in configs if c.test_length == length):
            if len(head) <= config.lag + config.test_length + 10:
                continue
            if len(configs) > 1 and config.n_tests(base) > max(50, len(head) // 4):
                continue  # fewer than four steps per test on average: not worth trying
            cap = max_rank if rank is None else rank
            model = estimate(head, weights[: n - held], n_actions, n_observations, config, cap, min_count)
            if rank is None:
                model = model.truncate(2 * noise_rank(model.singular_values, len(head), config, n_actions,
                                                      n_observations) + 6)
            tried.append(config)
            models.append(model)
        if not models:
            continue
        for config, model, scores in zip(tried, models, rank_scores(models, tail, n_observations, warmup)):
            candidates = range(model.rank) if rank is None else [model.rank - 1]
            r = max(candidates, key=lambda i: (scores[i] - TIE_TOLERANCE * i))
            report.append({**config.as_dict(), "best_rank": r + 1, "log_likelihood": float(scores[r]),
                           "log_likelihood_by_rank": [round(float(s), 6) for s in scores]})
            better = best is None or scores[r] > best[0] + TIE_TOLERANCE
            candidate_steps: np.ndarray | None = None
            if better and best is not None and length > ALWAYS_TRIED:
                assert best_model is not None  # set with best
                if best_steps is None:
                    best_steps = step_log_likelihoods(best_model, tail, n_observations, warmup)
                candidate_steps = step_log_likelihoods(model.truncate(r + 1), tail, n_observations, warmup)
                gain = candidate_steps - best_steps
                error = float(gain.std(ddof=1) / np.sqrt(max(gain.size, 2))) if gain.size > 1 else 0.0
                report[-1]["gain_over_best"] = float(gain.mean())
                report[-1]["gain_standard_error"] = error
                better = float(gain.mean()) > SIGNIFICANCE * error
            if better:
                best = (float(scores[r]), config, r + 1)
                best_model, best_steps = model.truncate(r + 1), candidate_steps  # its steps, if already made
    if best is None:
        return None
    score, config, chosen_rank = best
    chosen = {**config.as_dict(), "rank": chosen_rank, "log_likelihood": score}
    method = ("held-out log-likelihood on the last part of the training data; test lengths searched upwards "
              f"until {PATIENCE} in a row did not improve")
    return config, chosen_rank, Selection(method, n - held, held, chosen, report)


def step_log_likelihoods(model: SpectralModel, pairs: np.ndarray, n_observations: int, warmup: int) -> np.ndarray:
    """The floored log-probability of every step of ``pairs`` after ``warmup``, filtered from
    b_* as :func:`rank_scores` does (same clipping, floor and resets).  # (len(pairs) - warmup,)"""
    B, b_inf = model.B, model.b_inf
    state = model.b_star.copy()
    values = np.zeros(max(len(pairs) - warmup, 0))
    for t, pair in enumerate(pairs.tolist()):
        a, o = divmod(pair, n_observations)
        images = B[a] @ state  # (O, k): B_ao x for every o
        raw = images @ b_inf  # (O,)
        if t >= warmup:
            clipped = np.maximum(raw, 0.0)
            total = clipped.sum()
            p = clipped[o] / total if total > 0 else 1.0 / n_observations
            values[t - warmup] = np.log(max(p, LOG_FLOOR))
        state = images[o] / raw[o] if raw[o] > 1e-12 else model.b_star.copy()
    return values


def noise_rank(singular: np.ndarray, n: int, config: Config, n_actions: int, n_observations: int) -> int:
    """Singular values of the scaled P_TH above the noise level of its entries: each entry's
    noise has standard deviation about sqrt(w / n) (w the largest importance weight), whose
    spectral norm is about sqrt(w / n) (sqrt(rows) + sqrt(cols)); twice that is the threshold.
    Directions below it are indistinguishable from sampling noise."""
    base = n_actions * n_observations
    rows, cols = config.n_tests(base), config.n_history_features(base, n_observations)
    noise = 2.0 * np.sqrt(float(n_actions) ** config.test_length / n) * (np.sqrt(rows) + np.sqrt(cols))
    return max(1, int((singular > noise).sum()))
