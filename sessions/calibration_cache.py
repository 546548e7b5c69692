"""A simulated participant's calibration, fitted once and kept in the data folder.

A simulated participant is calibrated on a synthetic clip of herself (sessions.embedded.
calibrate_synthetic_person): rendering the clip and fitting the calibration costs several
seconds and gives the same calibration every time for the same inputs. The fitted calibration
is kept as a calibration file under ``<data dir>/cache/calibrations/``, named by a hash of
everything it depends on: the person's appearance, the seed, the frame rate, the frame size
and the clip's length, the source of every perception module (renderer, segmentation,
features, fitting) and of the clip's recipe, and the numpy and OpenCV versions. Any change of
any of them is another name, so a stale file is never read; an unreadable file is fitted
again and replaced. Calibration files round-trip exactly (JSON floats), so a session
classifies with the same calibration, bit for bit, whether it was fitted now or read back
(tests/test_calibration_cache.py). Nothing of a real participant is kept here.
"""

from __future__ import annotations

import hashlib
import inspect
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

import perception
from perception.calibration import Calibration
from perception.exceptions import CalibrationError
from perception.person import PersonAppearance
from sessions.files import make_private_dir

CACHE_VERSION = 1
"""Bumped when what a cached calibration means changes in a way the hash below cannot see."""


def perception_source_digest() -> str:
    """sha256 of the source of every module of the perception package (in name order)."""
    digest = hashlib.sha256()
    for path in sorted(Path(perception.__file__).parent.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def calibration_key(person: PersonAppearance, seed: int, frame_rate_hz: float, size: tuple[int, int], seconds: float,
                    recipe: Callable[..., object]) -> str:
    """The cache name of the calibration ``recipe`` fits for these inputs (hex sha256)."""
    parts = [f"v{CACHE_VERSION}", repr(person), repr(int(seed)), repr(float(frame_rate_hz)),
             repr(tuple(int(n) for n in size)), repr(float(seconds)), inspect.getsource(recipe),
             perception_source_digest(), f"numpy {np.__version__}", f"opencv {cv2.__version__}"]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


def cached_calibration(cache_dir: Path, key: str, fit: Callable[[], Calibration]) -> Calibration:
    """The calibration kept under ``key`` in ``cache_dir``, or ``fit()`` kept there for next time."""
    path = Path(cache_dir) / "calibrations" / f"{key}.json"
    if path.is_file():
        try:
            return Calibration.load(path)
        except CalibrationError:
            pass  # unreadable (e.g. cut short by a full disk): fitted again and replaced
    calibration = fit()
    try:
        make_private_dir(path.parent)
        calibration.save(path)
    except (OSError, CalibrationError):
        pass  # a cache that cannot be written costs the next run the fit again, nothing else
    return calibration
