"""Writing video and CSV files atomically: a temp file in the same folder, renamed when complete."""

from __future__ import annotations

import csv
import os
import tempfile
from pathlib import Path
from types import TracebackType

import cv2
import numpy as np

from perception.exceptions import PerceptionError

FOURCC_BY_SUFFIX = {".mp4": "mp4v", ".avi": "MJPG", ".mkv": "MJPG"}


def check_output_path(path: str | Path, what: str, suffixes: tuple[str, ...] | None = None) -> Path:
    """Raise PerceptionError unless ``path`` can be written: its folder exists, suffix allowed."""
    path = Path(path)
    if suffixes is not None and path.suffix.lower() not in suffixes:
        raise PerceptionError(f"{path}: {what} must end in {', '.join(suffixes)}")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise PerceptionError(f"{path}: {what} folder {folder} does not exist")
    if path.is_dir():
        raise PerceptionError(f"{path}: {what} is a folder")
    if not os.access(folder, os.W_OK):
        raise PerceptionError(f"{path}: {what} folder {folder} is not writable")
    return path


class _AtomicFile:
    """Base: a temp path beside the target; ``commit`` renames it, ``discard`` removes it."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        descriptor, name = tempfile.mkstemp(prefix=f".{self.path.stem}.", suffix=f".tmp{self.path.suffix}",
                                            dir=self.path.parent if str(self.path.parent) else ".")
        os.close(descriptor)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(name, 0o666 & ~umask)  # mkstemp makes it private; the output is an ordinary file
        self.temp_path = Path(name)

    def commit(self) -> None:
        self._finish()
        os.replace(self.temp_path, self.path)

    def discard(self) -> None:
        try:
            self._finish()
        finally:
            if self.temp_path.exists():
                self.temp_path.unlink()

    def _finish(self) -> None:
        """Flush and close the underlying writer."""


class AtomicVideoWriter(_AtomicFile):
    """cv2.VideoWriter into a temp file; the codec follows the suffix (.mp4 mp4v, .avi/.mkv MJPG).

    MJPG (quality 95) keeps each frame nearly as rendered; mp4v is smaller but its compression
    smears the moving hand, which costs recognition accuracy when calibrating from such a clip.
    """

    def __init__(self, path: str | Path, fps: float, size: tuple[int, int]) -> None:
        path = Path(path)
        fourcc = FOURCC_BY_SUFFIX.get(path.suffix.lower())
        if fourcc is None:
            raise PerceptionError(f"{path}: video must end in {', '.join(FOURCC_BY_SUFFIX)}")
        super().__init__(path)
        self.size = size
        self._writer: cv2.VideoWriter | None = cv2.VideoWriter(
            str(self.temp_path), cv2.VideoWriter.fourcc(*fourcc), float(fps), size
        )
        if not self._writer.isOpened():
            self.discard()
            raise PerceptionError(f"{path}: cannot write video (codec {fourcc})")
        if fourcc == "MJPG":
            self._writer.set(cv2.VIDEOWRITER_PROP_QUALITY, 95)

    def write(self, image: np.ndarray) -> None:
        if self._writer is None:
            raise PerceptionError(f"{self.path}: writer is closed")
        if (image.shape[1], image.shape[0]) != self.size:
            image = cv2.resize(image, self.size)
        self._writer.write(image)

    def _finish(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None


class AtomicCsvWriter(_AtomicFile):
    """csv.writer into a temp file with a header row."""

    def __init__(self, path: str | Path, header: list[str]) -> None:
        super().__init__(path)
        # Open for the writer's lifetime; _finish closes it.
        self._handle = open(self.temp_path, "w", encoding="utf-8", newline="")  # noqa: SIM115
        self._writer = csv.writer(self._handle)
        self._writer.writerow(header)

    def writerow(self, row: list[object]) -> None:
        self._writer.writerow(row)

    def _finish(self) -> None:
        if not self._handle.closed:
            self._handle.close()


class AtomicOutputs:
    """Several atomic files committed together on success, all discarded on any error."""

    def __init__(self) -> None:
        self.files: list[_AtomicFile] = []

    def add(self, file: _AtomicFile) -> _AtomicFile:
        self.files.append(file)
        return file

    def __enter__(self) -> AtomicOutputs:
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None) -> None:
        if kind is None:
            for file in self.files:
                file.commit()
        else:
            for file in self.files:
                file.discard()
