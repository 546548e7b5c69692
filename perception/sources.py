"""Frame sources: cv2.VideoCapture (device index, video file, stream URL), image folders, synthetic.

``open_source(spec)`` picks one from a string:
- ``"synthetic"`` or ``"synthetic:SEED"``: the synthetic camera (a random person of that seed);
- a non-negative integer (``"0"`` is valid): a camera device;
- a folder: its images in name order (.png .jpg .jpeg .bmp .tif .tiff);
- ``scheme://...``: a stream URL;
- ``ros2:/TOPIC``: a ``sensor_msgs/Image`` topic (perception/ros2_source.py, the ``[ros]`` extra);
- any other existing file: a video file.
cv2.VideoCapture opens and reads on a worker thread, so no call waits longer than its timeout.
"""

from __future__ import annotations

import enum
import os
import queue
import threading
import time
from pathlib import Path

import cv2

from perception.exceptions import SourceError
from perception.frames import FramePacket, FrameSource

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
class _End(enum.Enum):
    """The end of a recording, queued after its last frame."""

    END = 0


_END = _End.END


class VideoCaptureSource(FrameSource):
    """A cv2.VideoCapture target read on a worker thread.

    Files keep every frame (the worker waits for the reader); live devices and streams keep
    only the newest frames (old ones are dropped so the caller sees the present).
    """

    def __init__(self, target: int | str, *, live: bool, open_timeout_s: float = 5.0, buffer: int = 4) -> None:
        self.target = target
        self.live = live
        self.name = f"camera {target}" if isinstance(target, int) else str(target)
        self.open_timeout_s = open_timeout_s
        self._buffer = buffer
        self._thread: threading.Thread | None = None
        self._open()

    def _open(self) -> None:
        self._frames: queue.Queue[FramePacket | str | _End] = queue.Queue(maxsize=self._buffer)
        self._stop = threading.Event()
        self._opened = threading.Event()
        self._error: str | None = None
        self._index = 0
        self._start_time = time.monotonic()
        self._thread = threading.Thread(target=self._run, name=f"frames:{self.name}", daemon=True)
        self._thread.start()
        if not self._opened.wait(self.open_timeout_s):
            self._stop.set()
            raise SourceError(f"{self.name}: did not open within {self.open_timeout_s:g} s")
        if self._error is not None:
            raise SourceError(f"{self.name}: {self._error}")

    def _run(self) -> None:
        capture = cv2.VideoCapture(self.target)
        try:
            if not capture.isOpened():
                self._error = "cannot be opened (no such device, unreadable file or unsupported format)"
                return
            self._opened.set()
            fps = capture.get(cv2.CAP_PROP_FPS) or 0.0
            expected = int(capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0) if not self.live else 0
            index = 0
            while not self._stop.is_set():
                ok, image = capture.read()
                if not ok or image is None:
                    if self.live:
                        self._put("stopped delivering frames")
                    elif expected > 0 and index < expected - max(2, expected // 100):
                        self._put(f"truncated or damaged: the file says {expected} frames, only {index} could be read")
                    else:
                        self._put(_END)
                    return
                stamp = time.monotonic() - self._start_time if (self.live or fps <= 0) else index / fps
                self._put(FramePacket(image=image, index=index, timestamp_s=stamp))
                index += 1
        finally:
            capture.release()
            self._opened.set()

    def _put(self, item: FramePacket | str | _End) -> None:
        while not self._stop.is_set():
            try:
                self._frames.put(item, timeout=0.1)
                return
            except queue.Full:
                if self.live and not isinstance(item, str) and item is not _END:
                    try:
                        self._frames.get_nowait()  # drop the oldest frame
                    except queue.Empty:
                        pass

    def read(self, timeout_s: float = 2.0) -> FramePacket | None:
        if self._thread is None or self._stop.is_set():
            raise SourceError(f"{self.name}: source is closed")
        try:
            item = self._frames.get(timeout=timeout_s)
        except queue.Empty:
            raise SourceError(f"{self.name}: no frame within {timeout_s:g} s") from None
        if item is _END:
            self._frames.put(_END)  # stay at the end
            return None
        if isinstance(item, str):
            raise SourceError(f"{self.name}: {item}")
        return item

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)

    def reopen(self) -> None:
        self.close()
        self._open()


class ImageFolderSource(FrameSource):
    """The images of a folder in name order; an unreadable image raises SourceError naming it."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.name = str(self.folder)
        self._open()

    def _open(self) -> None:
        try:
            entries = sorted(p for p in self.folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        except OSError as error:
            raise SourceError(f"{self.folder}: cannot list folder: {error.strerror or error}") from None
        if not entries:
            raise SourceError(f"{self.folder}: no images ({', '.join(IMAGE_SUFFIXES)}) in folder")
        self._files = entries
        self._position = 0
        self._closed = False

    def read(self, timeout_s: float = 2.0) -> FramePacket | None:
        if self._closed:
            raise SourceError(f"{self.name}: source is closed")
        if self._position >= len(self._files):
            return None
        path = self._files[self._position]
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            raise SourceError(f"{path}: not a readable image")
        packet = FramePacket(image=image, index=self._position, timestamp_s=self._position / 30.0)
        self._position += 1
        return packet

    def close(self) -> None:
        self._closed = True

    def reopen(self) -> None:
        self._open()


def open_source(spec: str, *, open_timeout_s: float = 5.0) -> FrameSource:
    """Open the frame source named by ``spec`` (see the module docstring); SourceError if it fails."""
    spec = str(spec).strip()
    if not spec:
        raise SourceError("empty source name")
    if spec == "synthetic" or spec.startswith("synthetic:"):
        from perception.synthetic import SyntheticCamera

        seed_text = spec.partition(":")[2] or "0"
        try:
            seed = int(seed_text)
        except ValueError:
            raise SourceError(f"{spec}: seed {seed_text!r} is not an integer") from None
        if not 0 <= seed < 2**63:
            raise SourceError(f"{spec}: seed {seed} must be in 0..2^63-1")
        return SyntheticCamera(seed=seed)
    if spec.startswith("ros2:"):
        from perception.ros2_source import Ros2ImageSource

        return Ros2ImageSource(spec[len("ros2:"):], open_timeout_s=open_timeout_s)
    if spec.isdigit():
        index = int(spec)
        device = Path(f"/dev/video{index}")
        if os.name == "posix" and Path("/dev").is_dir() and not device.exists():
            raise SourceError(f"camera {index}: no such device ({device} does not exist)")
        return VideoCaptureSource(index, live=True, open_timeout_s=open_timeout_s)
    if "://" in spec:
        return VideoCaptureSource(spec, live=True, open_timeout_s=open_timeout_s)
    path = Path(spec)
    if path.is_dir():
        return ImageFolderSource(path)
    if not path.exists():
        raise SourceError(f"{spec}: no such file, folder or device")
    if not os.access(path, os.R_OK):
        raise SourceError(f"{spec}: not readable")
    return VideoCaptureSource(str(path), live=False, open_timeout_s=open_timeout_s)


def frame_size(packet: FramePacket) -> tuple[int, int]:
    """(width, height) of a packet's image."""
    height, width = packet.image.shape[:2]
    return int(width), int(height)

