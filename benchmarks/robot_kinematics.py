"""Figures for the robot: FK against the DH table, Jacobians against finite differences, speeds.

Run: python benchmarks/robot_kinematics.py
Prints the largest FK difference between our WAM URDFs (through Pinocchio) and the published
DH table at 100 random configurations, the largest Jacobian / finite-difference difference
per arm, and the time per shadow image, per GesturePlayer.step and per recognition window
(timings are indicative on a shared machine).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from robot.dh import WAM4_ROWS, WAM4_TOOL_LENGTH, WAM7_ROWS, WAM7_TOOL_LENGTH, dh_frames  # noqa: E402
from robot.gestures import GesturePlayer  # noqa: E402
from robot.model import RobotModel  # noqa: E402
from robot.recognition import recognise_behaviour  # noqa: E402
from robot.shadow import render_shadow  # noqa: E402


def fk_against_dh(name: str, rows, tool: float, count: int = 100, seed: int = 0) -> float:
    model = RobotModel.load(name)
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(count):
        q = rng.uniform(model.lower, model.upper)
        worst = max(worst, float(np.abs(model.end_point(q) - dh_frames(rows, q, tool)[-1][:3, 3]).max()))
    return worst


def jacobian_against_fd(name: str, count: int = 20, step: float = 1e-6, seed: int = 0) -> float:
    model = RobotModel.load(name)
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(count):
        q = rng.uniform(np.maximum(model.lower, -3), np.minimum(model.upper, 3))
        columns = []
        for j in range(model.nq):
            dq = np.zeros(model.nq)
            dq[j] = step
            plus, minus = model.end_pose(q + dq), model.end_pose(q - dq)
            columns.append(np.concatenate([(plus[:3, 3] - minus[:3, 3]), pin.log3(plus[:3, :3] @ minus[:3, :3].T)]) / (2 * step))
        worst = max(worst, float(np.abs(model.jacobian(q) - np.array(columns).T).max()))
    return worst


def per_call_ms(function, repeats: int) -> float:
    start = time.perf_counter()
    for _ in range(repeats):
        function()
    return (time.perf_counter() - start) / repeats * 1000


def main() -> int:
    print(f"FK vs DH, 100 random configurations: wam4 max |diff| = {fk_against_dh('wam4', WAM4_ROWS, WAM4_TOOL_LENGTH):.2e} m, "
          f"wam7 = {fk_against_dh('wam7', WAM7_ROWS, WAM7_TOOL_LENGTH):.2e} m")
    for name in ("wam4", "wam7", "panda", "ur5"):
        print(f"Jacobian vs central finite differences (h = 1e-6), 20 configurations: {name} max |diff| = {jacobian_against_fd(name):.2e}")
    for name in ("wam4", "panda"):
        model = RobotModel.load(name)
        player = GesturePlayer(model)
        player.set_behaviour("Nod")
        window = np.array([player.step(1 / 30) for _ in range(60)])
        print(f"{name}: render_shadow 320x240 {per_call_ms(lambda model=model, player=player: render_shadow(model, player.q), 200):.2f} ms, "
              f"GesturePlayer.step(1/30) {per_call_ms(lambda player=player: player.step(1 / 30), 500):.3f} ms, "
              f"recognise_behaviour (60 samples) {per_call_ms(lambda window=window, model=model: recognise_behaviour(window, 1 / 30, model), 50):.2f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
