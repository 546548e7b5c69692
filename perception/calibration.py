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
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from perception.exceptions import CalibrationError
from perception.features import FEATURE_NAMES, N_FEATURES
from perception.gaussians import SHRINKAGE, fit_gaussians  # noqa: F401  (re-exported)
from perception.hand import HandModel, MarkerColour, SegmentationParams, SkinColour
from perception.labels import GESTURES, WINDOW_FRAMES
from perception.room import RoomReference

FORMAT = "shadowpsr-calibration"
VERSION = 4
READABLE_VERSIONS = (1, 2, 3, 4)  # 1: no hand model, colours of unbalanced frames; 2: no skin bands; 3: no room
MAX_FILE_BYTES = 4_000_000  # a calibration is a few kB; anything far larger is not one
MAX_NESTING = 8  # deepest list/object nesting a calibration file has (covariances: 3)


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
    outlier_distance: float = math.inf  # squared Mahalanobis distance to the nearest class beyond which a frame is unsure
    quality: Any = None  # perception.quality.CalibrationQuality of the clip it was fitted on, where known
    alternative: SegmentationParams | None = None  # the other colour view, asked where ``segmentation``'s loses the hand
    room: RoomReference | None = None  # the clip's room, which the camera view's colours are brought back to (perception.room)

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
        log_joint: npt.NDArray[np.float64] = self._log_norm - 0.5 * mahalanobis
        return log_joint

    def mahalanobis(self, features: np.ndarray) -> np.ndarray:
        """(3,) squared Mahalanobis distance of a (d,) feature vector to each class."""
        delta = features[None, :] - self.means  # (3, d)
        distances: npt.NDArray[np.float64] = np.einsum("ci,cij,cj->c", delta, self._precision, delta)
        return distances

    def is_outlier(self, features: np.ndarray) -> bool:
        """True when the features lie farther from every class than calibration frames ever did."""
        return bool(float(self.mahalanobis(features).min()) > self.outlier_distance)

    def probabilities(self, features: np.ndarray) -> np.ndarray:
        """(3,) posterior over ("Nod", "Talk", "None"); finite and summing to 1 for any finite input."""
        log_joint = self.log_joint(features)
        if not np.all(np.isfinite(log_joint)):
            return np.full(3, 1.0 / 3.0)
        shifted = np.exp(log_joint - log_joint.max())
        posterior: npt.NDArray[np.float64] = shifted / shifted.sum()
        return posterior

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict[str, Any]:
        alternative = _segmentation_dict(self.alternative) if self.alternative is not None else None
        return {
            "format": FORMAT,
            "version": VERSION,
            "classes": list(GESTURES),
            "feature_names": list(FEATURE_NAMES),
            "window_frames": int(self.window_frames),
            **_segmentation_dict(self.segmentation),
            "alternative": alternative,
            "outlier_distance": self.outlier_distance if math.isfinite(self.outlier_distance) else None,
            "quality": self.quality.to_dict() if self.quality is not None else None,
            "room": self.room.to_dict() if self.room is not None else None,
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
            if path.is_dir():
                raise CalibrationError(f"{path}: is a folder, not a calibration file")
            size = path.stat().st_size
            if size > MAX_FILE_BYTES:
                raise CalibrationError(f"{path}: {size} bytes is far too large for a calibration file")
            text = path.read_text(encoding="utf-8")
        except OSError as error:
            raise CalibrationError(f"{path}: cannot read: {error.strerror or error}") from None
        except UnicodeDecodeError:
            raise CalibrationError(f"{path}: not a JSON calibration file (not UTF-8 text)") from None
        depth = _nesting_depth(text)
        if depth > MAX_NESTING:
            raise CalibrationError(f"{path}: not a calibration file (JSON nested {depth} deep; at most {MAX_NESTING})")
        try:
            data = json.loads(text)
        except (json.JSONDecodeError, RecursionError, ValueError) as error:
            raise CalibrationError(f"{path}: not a JSON calibration file ({str(error)[:120]})") from None
        return cls.from_dict(data, source=str(path))

    @classmethod
    def from_dict(cls, data: Any, source: str = "calibration") -> Calibration:
        """Validate and build from the JSON structure of ``to_dict``."""
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise CalibrationError(f"{source}: field 'format': not a {FORMAT} file")
        version = data.get("version")
        if version not in READABLE_VERSIONS or isinstance(version, bool):
            raise CalibrationError(f"{source}: field 'version': {version!r} is not supported (expected {VERSION})")
        if data.get("classes") != list(GESTURES):
            raise CalibrationError(f"{source}: field 'classes': expected {list(GESTURES)}")
        if data.get("feature_names") != list(FEATURE_NAMES):
            raise CalibrationError(f"{source}: field 'feature_names': made for other features, recalibrate")
        d = N_FEATURES
        means = _array(data, "means", (3, d), source)
        covariances = _array(data, "covariances", (3, d, d), source)
        priors = _array(data, "priors", (3,), source)
        segmentation = _segmentation_from(data, source, version)
        alternative = None
        if data.get("alternative") is not None:
            alternative = _segmentation_from(_mapping(data, "alternative", source), f"{source}: field 'alternative'", version)
        window = data.get("window_frames")
        if not isinstance(window, int) or not 2 <= window <= 120:
            raise CalibrationError(f"{source}: field 'window_frames': {window!r} is not an integer in 2..120")
        regularisation = data.get("regularisation", 0.0)
        if not isinstance(regularisation, (int, float)) or not math.isfinite(regularisation):
            raise CalibrationError(f"{source}: field 'regularisation': not a finite number")
        examples = data.get("examples", {})
        if not isinstance(examples, dict):
            raise CalibrationError(f"{source}: field 'examples': not an object")
        if not all(isinstance(k, str) and isinstance(v, int) and not isinstance(v, bool) for k, v in examples.items()):
            raise CalibrationError(f"{source}: field 'examples': must map gesture names to integer counts")
        outlier = data.get("outlier_distance")
        if outlier is None:
            outlier = math.inf
        elif not isinstance(outlier, (int, float)) or isinstance(outlier, bool) or not (math.isfinite(outlier) and outlier > 0):
            raise CalibrationError(f"{source}: field 'outlier_distance': not a positive number")
        _check_model(means, covariances, priors, source)
        quality = None
        if data.get("quality") is not None:
            from perception.quality import CalibrationQuality

            quality = CalibrationQuality.from_dict(data["quality"], source)
        room = RoomReference.from_dict(data["room"], source) if version >= 4 and data.get("room") is not None else None
        return cls(segmentation, means, covariances, priors, window, float(regularisation), dict(examples),
                   float(outlier), quality, alternative, room)


def _segmentation_dict(params: SegmentationParams) -> dict[str, Any]:
    marker, skin, hand = params.marker, params.skin, params.hand
    return {
        "downscale": int(params.downscale),
        "marker": {
            "hue": marker.hue,
            "hue_tolerance": marker.hue_tolerance,
            "saturation_min": marker.saturation_min,
            "value_min": marker.value_min,
        },
        "skin": {"low": list(skin.low), "high": list(skin.high), "table": list(skin.table) if skin.table else None,
                 "reference": list(skin.reference) if skin.reference is not None else None,
                 "bands": [list(band) for band in skin.bands]},
        "white_balance": bool(params.white_balance),
        "colours": params.colours,
        "hand": {
            "direction": list(hand.direction) if hand.direction is not None else None,
            "area_px": hand.area_px,
            "reach_px": hand.reach_px,
        },
    }


def _segmentation_from(data: dict[str, Any], source: str, version: int) -> SegmentationParams:
    """The SegmentationParams of ``_segmentation_dict``'s fields in ``data``; CalibrationError names the bad one.

    A file without "colours" was written when balancing meant only the camera's drift ("camera").
    """
    try:
        marker = MarkerColour(**_mapping(data, "marker", source))
        skin_data = _mapping(data, "skin", source)
        skin = SkinColour(
            low=tuple(_array(skin_data, "low", (3,), source, "skin.low")),
            high=tuple(_array(skin_data, "high", (3,), source, "skin.high")),
            table=_table(skin_data.get("table"), source),
            reference=(tuple(_array(skin_data, "reference", (3,), source, "skin.reference"))
                       if skin_data.get("reference") is not None else None),
            bands=_bands(skin_data.get("bands", []), source) if version >= 3 else (),
        )
        downscale = data.get("downscale", 4)
        if not isinstance(downscale, int) or isinstance(downscale, bool):
            raise ValueError(f"downscale {downscale!r} is not an integer")
        colours = data.get("colours", "camera")
        if not isinstance(colours, str):
            raise ValueError(f"colours {colours!r} is not a string")
        return SegmentationParams(marker=marker, skin=skin, downscale=downscale,
                                  hand=_hand_model(data, source) if version >= 2 else HandModel(),
                                  white_balance=bool(data.get("white_balance", False)) if version >= 2 else False,
                                  colours=colours)
    except (TypeError, ValueError) as error:
        raise CalibrationError(f"{source}: field 'marker'/'skin'/'downscale'/'colours': {error}") from None


def _nesting_depth(text: str) -> int:
    """Deepest bracket nesting of a JSON text (outside strings), counted without parsing it."""
    depth = deepest = 0
    in_string = escaped = False
    for character in text:
        if in_string:
            if escaped:
                escaped = False
            elif character == "\\":
                escaped = True
            elif character == '"':
                in_string = False
        elif character == '"':
            in_string = True
        elif character in "[{":
            depth += 1
            if depth > deepest:
                deepest = depth
                if deepest > MAX_NESTING:
                    return deepest
        elif character in "]}":
            depth -= 1
    return deepest


def _hand_model(data: dict[str, Any], source: str) -> HandModel:
    hand = data.get("hand")
    if hand is None:
        return HandModel()
    if not isinstance(hand, dict):
        raise ValueError("hand: not an object")
    direction = hand.get("direction")
    if direction is not None:
        if not (isinstance(direction, list) and len(direction) == 2 and all(isinstance(v, (int, float)) for v in direction)):
            raise ValueError("hand.direction: not two numbers")
        direction = (float(direction[0]), float(direction[1]))
    values = {}
    for name in ("area_px", "reach_px"):
        value = hand.get(name)
        if value is not None and (not isinstance(value, (int, float)) or isinstance(value, bool)):
            raise ValueError(f"hand.{name}: not a number")
        values[name] = None if value is None else float(value)
    return HandModel(direction, **values)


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


def _bands(value: Any, source: str) -> tuple[tuple[int, int, int, int], ...]:
    if not isinstance(value, list) or not all(isinstance(band, list) for band in value):
        raise CalibrationError(f"{source}: field 'skin.bands': not a list of [Cr bin, Cb bin, low, high] lists")
    return tuple(tuple(band) for band in value)  # SkinColour checks each band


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


def fit_calibration(*args: Any, **kwargs: Any) -> Calibration:
    """Fit a participant's calibration from their clip; see :func:`perception.fitting.fit_calibration`."""
    from perception.fitting import fit_calibration as fit

    return fit(*args, **kwargs)
