"""How well the embedded default's own participants are read: the first thing a new user sees.

A perception change must not lose a participant the console would show (participant 0 is the
console's first); benchmarks/perception_embedded_people.py prints this for a range of seeds.
"""

from __future__ import annotations

import time

import numpy as np

from sessions.embedded import build_embedded_loop

GESTURES = ("None", "Nod", "Talk")


def read_embedded_participant(seed: int, hold: int = 60, skip: int = 10) -> tuple[float, float]:
    """(frame accuracy, median pipeline CPU per frame [ms]) of the embedded default's participant ``seed``.

    The loop is built exactly as the console builds it (build_embedded_loop: calibrated from its
    clip in one room, read by the live camera in another); each gesture is held ``hold`` frames
    and the first ``skip`` after each change (the n = 7 dispersion window filling) are not scored.
    """
    loop = build_embedded_loop(seed=seed, intent="imitate", robot="wam4")
    sensor = loop.pixel_sensor
    assert sensor is not None
    correct = scored = 0
    cpu_s: list[float] = []
    for index in range(hold * len(GESTURES)):
        gesture = GESTURES[(index // hold) % len(GESTURES)]
        packet = sensor.read(gesture)  # the synthetic person shows ``gesture``
        started = time.thread_time()
        result = sensor.classify(packet.image)
        cpu_s.append(time.thread_time() - started)
        if index % hold >= skip:
            scored += 1
            correct += int(result.label == gesture)
    return correct / max(1, scored), 1000.0 * float(np.median(cpu_s))
