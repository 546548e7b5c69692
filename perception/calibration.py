"""Per-person calibration (III-A): the marker and skin colours, and one Gaussian per gesture.

"During the training phase, the user performs each of the gestures several times ... We then
fit a Gaussian distribution to each gesture class and use this mixture of Gaussians to
classify gestures." A short calibration gives few, correlated examples, so each covariance is
shrunk towards its diagonal and a ridge is added (``regularisation``): never singular.
Saved as a small versioned JSON file (``Calibration.save`` / ``Calibration.load``).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from perception.colours import estimate_skin, find_marker_colour
from perception.exceptions import CalibrationError
from perception.features import FEATURE_NAMES, N_FEATURES, DispersionWindow
from perception.hand import MarkerColour, SegmentationParams, SkinColour, locate_hand
from perception.labels import GESTURES, WINDOW_FRAMES

FORMAT = "shadowpsr-calibration"
VERSION = 1
SHRINKAGE = 0.2  # weight of the diagonal in the shrunk covariance


@dataclass
class Calibration:
    """A fitted per-person calibration. Arrays: means (3, d), covariances (3, d, d), priors (3,)."""

    segmentation: SegmentationParams
    means: np.ndarray  # (3, d) in GESTURES order
    covariances: np.ndarray  # (3, d, d)
    priors: np.ndarray = field(default_factory=lambda: np.full(3, 1.0 / 3.0))  # (3,)
    window_frames: int = WINDOW_FRAMES
    regularisation: float = 0.01
    examples: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.means = np.asarray(self.means, dtype=np.float64)
        self.covariances = np.asarray(self.covariances, dtype=np.float64)
        self.priors = np.asarray(self.priors, dtype=np.float64)
        _check_model(self.means, self.covariances, self.priors, "Calibration")
        if not 2 <= int(self.window_frames) <= 120:
            raise CalibrationError(f"Calibration: window_frames {self.window_frames} outside 2..120")
        self._precision = np.linalg.inv(self.covariances)  # (3, d, d)
        signs, log_dets = np.linalg.slogdet(self.covariances)
        self._log_norm = -0.5 * (log_dets + N_FEATURES * math.log(2 * math.pi)) + np.log(self.priors)  # (3,)

    def log_joint(self, features: np.ndarray) -> np.ndarray:
        """(3,) log(prior * Gaussian density) of a (d,) feature vector under each class."""
        delta = features[None, :] - self.means  # (3, d)
        mahalanobis = np.einsum("ci,cij,cj->c", delta, self._precision, delta)
        return self._log_norm - 0.5 * mahalanobis

    def probabilities(self, features: np.ndarray) -> np.ndarray:
        """(3,) posterior over ("Nod", "Talk", "None"); finite and summing to 1 for any finite input."""
        log_joint = self.log_joint(features)
        if not np.all(np.isfinite(log_joint)):
            return np.full(3, 1.0 / 3.0)
        shifted = np.exp(log_joint - log_joint.max())
        return shifted / shifted.sum()

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict[str, Any]:
        marker, skin = self.segmentation.marker, self.segmentation.skin
        return {
            "format": FORMAT,
            "version": VERSION,
            "classes": list(GESTURES),
            "feature_names": list(FEATURE_NAMES),
            "window_frames": int(self.window_frames),
            "downscale": int(self.segmentation.downscale),
            "marker": {
                "hue": marker.hue,
                "hue_tolerance": marker.hue_tolerance,
                "saturation_min": marker.saturation_min,
                "value_min": marker.value_min,
            },
            "skin": {"low": list(skin.low), "high": list(skin.high), "table": list(skin.table) if skin.table else None},
            "regularisation": self.regularisation,
            "examples": dict(self.examples),
            "priors": self.priors.tolist(),
            "means": self.means.tolist(),
            "covariances": self.covariances.tolist(),
        }

    def save(self, path: str | Path) -> None:
        """Write the JSON file atomically (temp file in the same folder, then rename)."""
        path = Path(path)
        text = json.dumps(self.to_dict(), indent=1)
        atomic_write_text(path, text)

    @classmethod
    def load(cls, path: str | Path) -> Calibration:
        """Read a calibration file; CalibrationError names the file and the bad field."""
        path = Path(path)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except OSError as error:
            raise CalibrationError(f"{path}: cannot read: {error.strerror or error}") from None
        except (UnicodeDecodeError, json.JSONDecodeError) as error:
            raise CalibrationError(f"{path}: not a JSON calibration file ({error})") from None
        return cls.from_dict(data, source=str(path))

    @classmethod
    def from_dict(cls, data: Any, source: str = "calibration") -> Calibration:
        """Validate and build from the JSON structure of ``to_dict``."""
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise CalibrationError(f"{source}: field 'format': not a {FORMAT} file")
        if data.get("version") != VERSION:
            raise CalibrationError(f"{source}: field 'version': {data.get('version')!r} is not supported (expected {VERSION})")
        if data.get("classes") != list(GESTURES):
            raise CalibrationError(f"{source}: field 'classes': expected {list(GESTURES)}")
        if data.get("feature_names") != list(FEATURE_NAMES):
            raise CalibrationError(f"{source}: field 'feature_names': made for other features, recalibrate")
        d = N_FEATURES
        means = _array(data, "means", (3, d), source)
        covariances = _array(data, "covariances", (3, d, d), source)
        priors = _array(data, "priors", (3,), source)
        try:
            marker = MarkerColour(**_mapping(data, "marker", source))
            skin_data = _mapping(data, "skin", source)
            skin = SkinColour(
                low=tuple(_array(skin_data, "low", (3,), source, "skin.low")),  # type: ignore[arg-type]
                high=tuple(_array(skin_data, "high", (3,), source, "skin.high")),  # type: ignore[arg-type]
                table=_table(skin_data.get("table"), source),
            )
            segmentation = SegmentationParams(marker=marker, skin=skin, downscale=int(data.get("downscale", 4)))
        except (TypeError, ValueError) as error:
            raise CalibrationError(f"{source}: field 'marker'/'skin'/'downscale': {error}") from None
        window = data.get("window_frames")
        if not isinstance(window, int) or not 2 <= window <= 120:
            raise CalibrationError(f"{source}: field 'window_frames': {window!r} is not an integer in 2..120")
        regularisation = data.get("regularisation", 0.0)
        if not isinstance(regularisation, (int, float)) or not math.isfinite(regularisation):
            raise CalibrationError(f"{source}: field 'regularisation': not a finite number")
        examples = data.get("examples", {})
        if not isinstance(examples, dict):
            raise CalibrationError(f"{source}: field 'examples': not an object")
        try:
            _check_model(means, covariances, priors, source)
        except CalibrationError:
            raise
        return cls(segmentation, means, covariances, priors, window, float(regularisation), dict(examples))


def _check_model(means: np.ndarray, covariances: np.ndarray, priors: np.ndarray, source: str) -> None:
    d = N_FEATURES
    for name, array, shape in (("means", means, (3, d)), ("covariances", covariances, (3, d, d)), ("priors", priors, (3,))):
        if array.shape != shape:
            raise CalibrationError(f"{source}: field '{name}': expected shape {shape}, got {array.shape}")
        if not np.all(np.isfinite(array)):
            raise CalibrationError(f"{source}: field '{name}': contains non-finite numbers")
    if np.any(priors <= 0) or abs(priors.sum() - 1.0) > 1e-6:
        raise CalibrationError(f"{source}: field 'priors': must be positive and sum to 1")
    for index, covariance in enumerate(covariances):
        if not np.allclose(covariance, covariance.T, atol=1e-9):
            raise CalibrationError(f"{source}: field 'covariances': {GESTURES[index]} is not symmetric")
        try:
            np.linalg.cholesky(covariance)
        except np.linalg.LinAlgError:
            raise CalibrationError(f"{source}: field 'covariances': {GESTURES[index]} is not positive definite") from None


def _table(value: Any, source: str) -> tuple[str, ...] | None:
    if value is None:
        return None
    if not isinstance(value, list) or not all(isinstance(row, str) for row in value):
        raise CalibrationError(f"{source}: field 'skin.table': not a list of strings")
    try:
        return SkinColour(table=tuple(value)).table
    except ValueError as error:
        raise CalibrationError(f"{source}: field 'skin.table': {error}") from None


def _mapping(data: dict[str, Any], name: str, source: str) -> dict[str, Any]:
    value = data.get(name)
    if not isinstance(value, dict):
        raise CalibrationError(f"{source}: field '{name}': missing or not an object")
    return value


def _array(data: dict[str, Any], name: str, shape: tuple[int, ...], source: str, label: str | None = None) -> np.ndarray:
    label = label or name
    if name not in data:
        raise CalibrationError(f"{source}: field '{label}': missing")
    try:
        array = np.array(data[name], dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"{source}: field '{label}': not an array of numbers") from None
    if array.shape != shape:
        raise CalibrationError(f"{source}: field '{label}': expected shape {shape}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise CalibrationError(f"{source}: field '{label}': contains non-finite numbers")
    return array


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temp file in the same folder and ``os.replace``."""
    descriptor, temp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(temp_name, 0o666 & ~umask)
    try:
        with os.fdopen(descriptor, "w", encoding="utf-8") as handle:
            handle.write(text)
        os.replace(temp_name, path)
    except BaseException:
        if os.path.exists(temp_name):
            os.unlink(temp_name)
        raise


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


def fit_calibration(
    frames: Sequence[np.ndarray] | Callable[[], Iterable[np.ndarray]],
    labels: Sequence[str | None],
    *,
    marker: MarkerColour | None = None,
    skin: SkinColour | None = None,
    window_frames: int = WINDOW_FRAMES,
    regularisation: float = 0.01,
    downscale: int = 4,
    min_examples: int = 10,
) -> Calibration:
    """Fit a participant's calibration from a clip of them performing each gesture (III-A).

    ``frames`` are BGR images (a sequence, or a callable returning a fresh iterable so a long
    clip need not be held in memory); ``labels[i]`` is the gesture of frame i, or None for
    frames to ignore. ``marker`` / ``skin`` default to automatic estimates from the clip. A
    frame is an example of a class when its whole window of ``window_frames`` frames carries
    that label (the n = 7 dispersion is then of one gesture only).
    """
    if not callable(frames):
        clip = frames
        frames = lambda: clip  # noqa: E731
    labels = list(labels)
    for index, label in enumerate(labels):
        if label is not None and label not in GESTURES:
            raise CalibrationError(f"labels[{index}]: {label!r} is not Nod, Talk, None or None (unlabelled)")
    sample = [image for index, image in enumerate(frames()) if index % 10 == 0 and index < len(labels)][:40]
    if not sample:
        raise CalibrationError("calibration clip has no frames")
    marker = marker or find_marker_colour(sample)
    skin = skin or estimate_skin(sample, marker)
    params = SegmentationParams(marker=marker, skin=skin, downscale=downscale)
    window = DispersionWindow(window_frames)
    collected: dict[str, list[np.ndarray]] = {gesture: [] for gesture in GESTURES}
    for index, image in enumerate(frames()):
        if index >= len(labels):
            break
        window.push(locate_hand(image, params))
        label = labels[index]
        if label is None or len(window) < window_frames or index + 1 < window_frames:
            continue
        if any(labels[i] != label for i in range(index - window_frames + 1, index)):
            continue
        features = window.features()
        if features is not None:
            collected[label].append(features)
    for gesture in GESTURES:
        if len(collected[gesture]) < min_examples:
            raise CalibrationError(
                f"calibration: only {len(collected[gesture])} usable frames of {gesture} (need {min_examples}); "
                "perform each gesture longer, in view of the camera"
            )
    means, covariances = fit_gaussians({g: np.array(v) for g, v in collected.items()}, regularisation)
    return Calibration(
        segmentation=params,
        means=means,
        covariances=covariances,
        window_frames=window_frames,
        regularisation=regularisation,
        examples={gesture: len(collected[gesture]) for gesture in GESTURES},
    )
