"""Clips as a camera file gives them back: through a video file or JPEG images (for evaluation).

Researchers calibrate and perceive from recordings; the codec changes the pixels (chroma
subsampling, block edges, ringing). These helpers pass a rendered clip through the same
writer ``shadowpsr render`` uses (``AtomicVideoWriter``) and the same reader ``shadowpsr
calibrate/perceive`` use (``open_source``), so accuracy can be measured on what they see.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import cast

import cv2
import numpy as np

from perception.exceptions import PerceptionError

Replay = Callable[[], Iterator[np.ndarray]]  # a fresh pass over the clip's frames on each call
ClipTransform = Callable[[Iterable[np.ndarray]], Replay]


def in_memory(frames: Iterable[np.ndarray]) -> Replay:
    """The frames as rendered (no file): the reference."""
    clip = list(frames)
    return lambda: iter(clip)


def video_round_trip(suffix: str = ".avi", fps: float = 30.0) -> ClipTransform:
    """Write a clip with ``AtomicVideoWriter`` (``suffix`` picks the codec) and replay it from the file."""
    from perception.video import AtomicVideoWriter

    def transform(frames: Iterable[np.ndarray]) -> Replay:
        folder = tempfile.TemporaryDirectory(prefix="shadowpsr-clip-")
        path = Path(folder.name) / f"clip{suffix}"
        writer: AtomicVideoWriter | None = None
        for image in frames:
            if writer is None:
                writer = AtomicVideoWriter(path, fps, (image.shape[1], image.shape[0]))
            writer.write(image)
        if writer is None:
            raise PerceptionError("video_round_trip: the clip has no frames")
        writer.commit()

        def replay() -> Iterator[np.ndarray]:
            from perception.sources import open_source

            source = open_source(str(path))
            try:
                while (packet := source.read()) is not None:
                    yield packet.image
            finally:
                source.close()

        replay.folder = folder  # type: ignore[attr-defined]  # the file lives as long as the replay
        return replay

    return transform


def _file_replay(path: Path, folder: tempfile.TemporaryDirectory[str]) -> Replay:
    def replay() -> Iterator[np.ndarray]:
        from perception.sources import open_source

        source = open_source(str(path))
        try:
            while (packet := source.read()) is not None:
                yield packet.image
        finally:
            source.close()

    replay.folder = folder  # type: ignore[attr-defined]  # the file lives as long as the replay
    return replay


def mjpeg_round_trip(quality: int = 75, fps: float = 30.0) -> ClipTransform:
    """Write a clip as Motion-JPEG (.avi, cv2.VideoWriter at ``quality``) and replay it from the file."""
    if not 1 <= quality <= 100:
        raise PerceptionError(f"mjpeg_round_trip: quality {quality} outside 1..100")

    def transform(frames: Iterable[np.ndarray]) -> Replay:
        folder = tempfile.TemporaryDirectory(prefix="shadowpsr-clip-")
        path = Path(folder.name) / "clip.avi"
        writer = None
        for image in frames:
            if writer is None:
                writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), fps, (image.shape[1], image.shape[0]))
                if not writer.isOpened():
                    raise PerceptionError("mjpeg_round_trip: cannot write Motion-JPEG here")
                writer.set(cv2.VIDEOWRITER_PROP_QUALITY, quality)
            writer.write(image)
        if writer is None:
            raise PerceptionError("mjpeg_round_trip: the clip has no frames")
        writer.release()
        return _file_replay(path, folder)

    return transform


def h264_round_trip(crf: int = 23, fps: float = 30.0, preset: str = "veryfast") -> ClipTransform:
    """Write a clip as H.264 (libx264 through PyAV, yuv420p, constant quality ``crf``) in .mp4 and replay it.

    The file is read back with the same source ``shadowpsr calibrate/perceive`` use (cv2).
    """
    if not 0 <= crf <= 51:
        raise PerceptionError(f"h264_round_trip: crf {crf} outside 0..51")

    def transform(frames: Iterable[np.ndarray]) -> Replay:
        try:
            import av
        except ImportError:
            raise PerceptionError("h264_round_trip: needs the 'av' package (PyAV) for H.264 encoding") from None
        folder = tempfile.TemporaryDirectory(prefix="shadowpsr-clip-")
        path = Path(folder.name) / "clip.mp4"
        container = av.open(str(path), "w")
        stream = None
        try:
            for image in frames:
                if stream is None:
                    stream = container.add_stream("libx264", rate=int(round(fps)))
                    stream.width, stream.height = image.shape[1] // 2 * 2, image.shape[0] // 2 * 2
                    stream.pix_fmt = "yuv420p"
                    stream.options = {"crf": str(crf), "preset": preset}
                frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image[: stream.height, : stream.width]), format="bgr24")
                for packet in stream.encode(frame):
                    container.mux(packet)
            if stream is None:
                raise PerceptionError("h264_round_trip: the clip has no frames")
            for packet in stream.encode():
                container.mux(packet)
        finally:
            container.close()
        return _file_replay(path, folder)

    return transform


def jpeg_round_trip(quality: int = 95) -> ClipTransform:
    """Encode each frame as JPEG at ``quality`` (as an image-folder recording would) and decode it."""
    if not 1 <= quality <= 100:
        raise PerceptionError(f"jpeg_round_trip: quality {quality} outside 1..100")

    def transform(frames: Iterable[np.ndarray]) -> Replay:
        encoded = []
        for image in frames:
            ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
            if not ok:
                raise PerceptionError("jpeg_round_trip: cannot encode a frame")
            encoded.append(data)
        # Frames encoded just above decode to images (imdecode's None is for data it cannot read).
        return lambda: (cast(np.ndarray, cv2.imdecode(data, cv2.IMREAD_COLOR)) for data in encoded)

    return transform


def parse_codec(spec: str) -> ClipTransform:
    """``"avi"``, ``"mp4"``, ``"mkv"`` (the render writer), ``"h264[:CRF]"``, ``"mjpeg[:Q]"`` or ``"jpeg[:Q]"``."""
    spec = spec.strip().lower()
    if spec in ("avi", "mp4", "mkv"):
        return video_round_trip("." + spec)
    for name, make, default in (("h264", h264_round_trip, "23"), ("mjpeg", mjpeg_round_trip, "75")):
        if spec == name or spec.startswith(name + ":"):
            text = spec.partition(":")[2] or default
            if not text.isdigit():
                raise PerceptionError(f"codec {spec!r}: {name} quality {text!r} is not an integer")
            return make(int(text))
    if spec == "jpeg" or spec.startswith("jpeg:"):
        text = spec.partition(":")[2] or "95"
        if not text.isdigit():
            raise PerceptionError(f"codec {spec!r}: JPEG quality {text!r} is not an integer")
        return jpeg_round_trip(int(text))
    raise PerceptionError(f"codec {spec!r}: expected avi, mp4, mkv, h264[:CRF], mjpeg[:QUALITY] or jpeg[:QUALITY]")
