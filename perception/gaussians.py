"""One Gaussian per gesture class (III-A), regularised so a short calibration never gives a singular one."""

from __future__ import annotations

import math

import numpy as np

from perception.exceptions import CalibrationError
from perception.features import N_FEATURES
from perception.labels import GESTURES

SHRINKAGE = 0.2  # weight of the diagonal in the shrunk covariance


def fit_gaussians(
    examples: dict[str, np.ndarray], regularisation: float = 0.01
) -> tuple[np.ndarray, np.ndarray]:
    """Means (3, d) and regularised covariances (3, d, d) of each class's (k, d) examples."""
    if not (math.isfinite(regularisation) and regularisation > 0):
        raise CalibrationError(f"regularisation {regularisation!r} must be finite and > 0")
    means, covariances = [], []
    for gesture in GESTURES:
        samples = np.asarray(examples[gesture], dtype=np.float64)  # (k, d)
        mean = samples.mean(axis=0)
        if len(samples) > 1:
            sample_cov = np.cov(samples, rowvar=False).reshape(N_FEATURES, N_FEATURES)
        else:
            sample_cov = np.zeros((N_FEATURES, N_FEATURES))
        shrunk = (1 - SHRINKAGE) * sample_cov + SHRINKAGE * np.diag(np.diag(sample_cov))
        covariance = shrunk + regularisation * np.eye(N_FEATURES)
        means.append(mean)
        covariances.append(0.5 * (covariance + covariance.T))
    return np.array(means), np.array(covariances)
