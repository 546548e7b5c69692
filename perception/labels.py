"""The behaviour alphabet of the paper (Sigma = {Nod, Talk, None}, III-A) as plain strings."""

from __future__ import annotations

NOD = "Nod"
TALK = "Talk"
NONE = "None"

GESTURES: tuple[str, str, str] = (NOD, TALK, NONE)
"""Class order of every probability vector in this package: (Nod, Talk, None)."""

WINDOW_FRAMES = 7
"""The paper's dispersion history length n (III-A)."""


def check_gesture(label: str, where: str = "gesture") -> str:
    """Return ``label`` if it is one of GESTURES, else raise ValueError naming ``where``."""
    if label not in GESTURES:
        raise ValueError(f"{where}: {label!r} is not one of {', '.join(GESTURES)}")
    return label
