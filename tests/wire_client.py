"""A raw viser client for the console tests: what a browser on the network would receive."""

from __future__ import annotations

import time
from typing import Any

import msgspec
import viser
import zstandard
from viser import _messages
from websockets.sync.client import connect


class WireClient:
    """A raw viser client over a real websocket, speaking the wire protocol as the web client does
    (subprotocol, first camera message, zstd msgpack windows): it sees exactly what a browser on
    the network would receive. ``messages`` holds every decoded message dict received."""

    def __init__(self, port: int) -> None:
        self.ws = connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"],
                          max_size=None)
        self.messages: list[dict[str, Any]] = []
        self._zstd = zstandard.ZstdDecompressor()
        self.send(_messages.ViewerCameraMessage(
            wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, 0.0, 1.0), fov=1.0, near=0.01, far=100.0,
            image_height=480, image_width=640, look_at=(0.0, 0.0, 0.0), up_direction=(0.0, 0.0, 1.0)))

    def send(self, message: _messages.Message) -> None:
        self.ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))

    def receive_for(self, seconds: float) -> list[dict[str, Any]]:
        """Collect messages for ``seconds``; returns those received in that time."""
        new: list[dict[str, Any]] = []
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            try:
                raw = self.ws.recv(timeout=left)
            except TimeoutError:
                break
            size = int.from_bytes(raw[8:16], "little")
            inner = msgspec.msgpack.decode(self._zstd.decompress(raw[16:16 + size]))
            new.extend(inner["messages"])
        self.messages.extend(new)
        return new

    def wait_for(self, predicate, timeout: float = 10.0) -> dict[str, Any]:
        """The first message (already received or arriving within ``timeout``) that satisfies ``predicate``."""
        deadline = time.monotonic() + timeout
        for message in self.messages:
            if predicate(message):
                return message
        while time.monotonic() < deadline:
            for message in self.receive_for(0.2):
                if predicate(message):
                    return message
        raise AssertionError("no matching message arrived")

    def texts(self) -> str:
        """All text the server sent in markdown and labels (what a person would read)."""
        parts = []
        for m in self.messages:
            props = m.get("props") or {}
            for key in ("_markdown", "label", "_html", "title", "body"):
                if isinstance(props.get(key), str):
                    parts.append(props[key])
            for value in (m.get("updates") or {}).values():
                if isinstance(value, str):
                    parts.append(value)
        return "\n".join(parts)

    def uuid_of(self, label: str) -> str:
        """The uuid of the GUI input or button with this label."""
        for m in self.messages:
            if (m.get("props") or {}).get("label") == label and "uuid" in m:
                return m["uuid"]
        raise AssertionError(f"no GUI element labelled {label!r}")

    def set_value(self, label: str, value: Any) -> None:
        self.send(_messages.GuiUpdateMessage(self.uuid_of(label), {"value": value}))

    def click(self, label: str) -> None:
        self.set_value(label, True)

    def close(self) -> None:
        self.ws.close()
