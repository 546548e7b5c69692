"""How the console serves: address, access token, the first sources, and the publishing rates."""

from __future__ import annotations

from dataclasses import dataclass

from sessions.realtime import PRIORITY_CHOICES


@dataclass(frozen=True)
class ConsoleConfig:
    """How the console serves (validated: rates positive, port in range)."""

    host: str = "127.0.0.1"
    port: int = 8080
    token: str | None = None  # required of every browser when set
    camera: str = "synthetic"
    robot: str = "wam4"
    camera_fps: float = 15.0  # [Hz] camera pushes to browsers
    table_hz: float = 4.0  # [Hz] PSR tables, status, behaviour strip
    robot_hz: float = 15.0  # [Hz] 3D arm pose
    shadow_hz: float = 2.0  # [Hz] shadow wall image (rendering it costs ~10 ms)
    loop_priority: str = "realtime"  # "realtime": the loop thread asks for SCHED_RR (sessions.realtime); "normal"

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be 0-65535, got {self.port}")
        if self.loop_priority not in PRIORITY_CHOICES:
            raise ValueError(f"loop_priority must be 'realtime' or 'normal', got {self.loop_priority!r}")
        for name, value in (("camera_fps", self.camera_fps), ("table_hz", self.table_hz),
                            ("robot_hz", self.robot_hz), ("shadow_hz", self.shadow_hz)):
            if not value > 0:
                raise ValueError(f"{name} must be positive, got {value}")
