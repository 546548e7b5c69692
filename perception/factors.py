"""Named factors of the synthetic world at their hard end, for sweeps and tests.

A factor changes a base person and room (``base_world``) in one respect, at the hard end of
that factor's documented range (perception.person.RANGES, perception.scene.Nuisances), and
may name a codec the clips go through. ``random_world`` draws every factor at random.
Base: a random person (shape, style, skin tone, marker, arm direction, gesture style all
drawn) in a dark sleeve with no watch, held square to the camera, in a room with the default
moderate noise, light drift and clutter, nothing passing in front and the hand staying in view.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from perception.person import PersonAppearance, skin_tone, sleeve_colour
from perception.scene import SKIN_OBJECTS, Nuisances


@dataclass(frozen=True)
class World:
    """One simulated person in one room, seen through one codec ("none", "mjpeg:Q" or "h264:CRF")."""

    person: PersonAppearance
    nuisances: Nuisances
    codec: str = "none"


def base_world(seed: int) -> World:
    """The base person and room of ``seed`` (see the module docstring)."""
    rng = np.random.default_rng([seed, 77])
    person = PersonAppearance.random(rng)
    person = replace(person, sleeve="dark", sleeve_bgr=sleeve_colour("dark", person.skin_bgr, person.marker_bgr, rng),
                     accessory="none", tilt_rad=float(rng.uniform(-0.15, 0.15)))
    nuisances = replace(Nuisances(), occlusions_per_min=0.0, leaves_per_min=0.0)
    return World(person, nuisances)


def _sleeve(kind: str, **extra: Any) -> Callable[[World, np.random.Generator], World]:
    def apply(world: World, rng: np.random.Generator) -> World:
        person = world.person
        colour = sleeve_colour(kind, person.skin_bgr, person.marker_bgr, rng)
        return replace(world, person=replace(person, sleeve=kind, sleeve_bgr=colour, **extra))
    return apply


def _person(**changes: Any) -> Callable[[World, np.random.Generator], World]:
    return lambda world, rng: replace(world, person=replace(world.person, **changes))


def _room(**changes: Any) -> Callable[[World, np.random.Generator], World]:
    return lambda world, rng: replace(world, nuisances=replace(world.nuisances, **changes))


def _accessory(kind: str) -> Callable[[World, np.random.Generator], World]:
    from perception.person import accessory_colour

    def apply(world: World, rng: np.random.Generator) -> World:
        return replace(world, person=replace(world.person, accessory=kind, accessory_gap=0.0,
                                             accessory_bgr=accessory_colour(kind, rng)))
    return apply


def _codec(name: str) -> Callable[[World, np.random.Generator], World]:
    return lambda world, rng: replace(world, codec=name)


FACTORS: dict[str, Callable[[World, np.random.Generator], World]] = {
    "sleeve bare": _sleeve("bare"),
    "sleeve partly bare": _sleeve("partly_bare", sleeve_start=1.2),
    "sleeve skin-toned": _sleeve("skin_toned"),
    "sleeve patterned": _sleeve("patterned"),
    "sleeve marker-coloured": _sleeve("marker_coloured"),
    "watch at the band": _accessory("watch"),
    "bracelet at the band": _accessory("bracelet"),
    "arm from below": _person(arm_direction_rad=-math.pi / 2),
    "arm from above": _person(arm_direction_rad=math.pi / 2),
    "arm from the right": _person(arm_direction_rad=math.pi),
    "tilted towards camera": _person(tilt_rad=0.6),
    "tilted away from camera": _person(tilt_rad=-0.6),
    "skin lightest": _person(skin_bgr=skin_tone(0.0)),
    "skin darkest": _person(skin_bgr=skin_tone(6.0)),
    "light warm": _room(light="warm", light_strength=1.0),
    "light cool": _room(light="cool", light_strength=1.0),
    "light dim": _room(light="dim", light_strength=1.0),
    "light bright": _room(light="bright", light_strength=1.0),
    "light uneven": _room(light="uneven", light_strength=1.0),
    "exposure drift": _room(lighting_amplitude=0.35, lighting_period_s=6.0),
    "white-balance drift": _room(tint_amplitude=0.12),
    "sensor noise": _room(noise_sigma=12.0),
    "motion blur": _room(exposure_fraction=1.0),
    "H.264 file": _codec("h264:30"),
    "MJPEG file": _codec("mjpeg:50"),
    "face behind": _room(skin_objects=("face",)),
    "wooden table": _room(skin_objects=("table",)),
    "second hand passing": _room(skin_objects=("second_hand",), second_hand_per_min=6.0),
    "hand leaves frame": _room(leaves_per_min=3.0),
    "hand partly out": _room(partial_leaves_per_min=4.0),
    "occluder passing": _room(occlusions_per_min=4.0),
}
"""Each factor at its hard end, applied to a base world."""


def factor_world(name: str, seed: int) -> World:
    """The base world of ``seed`` with factor ``name`` at its hard end."""
    if name not in FACTORS:
        raise KeyError(f"unknown factor {name!r}; known: {', '.join(FACTORS)}")
    return FACTORS[name](base_world(seed), np.random.default_rng([seed, 78]))


def random_world(seed: int) -> World:
    """A person, room and codec with every factor drawn over its range."""
    rng = np.random.default_rng([seed, 79])
    person = PersonAppearance.random(rng)
    nuisances = Nuisances.random(rng)
    objects = tuple(o for o in SKIN_OBJECTS if rng.random() < 0.35)
    nuisances = replace(nuisances, skin_objects=objects)
    codec = str(rng.choice(["none", f"mjpeg:{int(rng.integers(40, 96))}", f"h264:{int(rng.integers(18, 31))}"]))
    return World(person, nuisances, codec)
