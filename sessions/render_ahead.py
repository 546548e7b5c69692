"""The synthetic camera rendered ahead in a second process, while the loop classifies the frame before.

Rendering a frame of the simulated participant (perception.synthetic) costs about as much as
classifying it; on a machine with two cores the two can overlap. The synthetic camera is
deterministic for its seed and the sequence of ``set_gesture`` calls, so a child process can
render the next frames before the loop asks for them, with the gesture last asked for. When
the loop asks for another gesture from frame i on, the child goes back to its copy of the
camera's state before frame i (:meth:`perception.synthetic.SyntheticCamera.checkpoint`) and
renders again from there: every frame the loop reads is bit-identical to the frame the camera
itself renders for the same calls (tests/test_render_ahead.py). The cost of a wrong guess is
at most ``slots`` frames rendered in vain on the other core; a simulated participant changes
gesture only between steps.

Frames travel through shared memory (an anonymous memory file of ``slots`` frames); orders
and frame notices through a socket pair. The child is a fresh interpreter (``python -m
sessions.render_ahead``, never a fork of a process with threads, and no re-import of the
caller's main script) running this package's code; it starts at the first read (so a loop
that is built and never run starts nothing), and ends on :meth:`RenderAheadCamera.close`,
when the camera is garbage collected, or when this process ends (its socket closes).
"""

from __future__ import annotations

import mmap
import os
import socket
import subprocess
import sys
import tempfile
import weakref
from collections import deque
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

from perception.exceptions import SourceError
from perception.frames import FramePacket, FrameSource
from perception.labels import check_gesture
from perception.synthetic import HandPose, SyntheticCamera

DEFAULT_SLOTS = 4
"""Frames rendered ahead at most: enough to keep the other core busy, few to throw away on a change."""
POLL_S = 0.5  # [s] how often a waiting read checks that the child is still alive


class RenderAheadCamera(FrameSource):
    """A :class:`~perception.synthetic.SyntheticCamera` whose frames are rendered in a child process.

    Reads give the frames ``camera`` would give for the same ``set_gesture`` calls (same pixels,
    indices, times, labels and ``last_pose``). ``camera`` is copied into the child as it is now;
    do not use it afterwards.
    """

    def __init__(self, camera: SyntheticCamera, slots: int = DEFAULT_SLOTS) -> None:
        if not isinstance(camera, SyntheticCamera):
            raise SourceError(f"RenderAheadCamera renders a SyntheticCamera, got {type(camera).__name__}")
        if slots < 1:
            raise SourceError(f"RenderAheadCamera: slots must be at least 1, got {slots}")
        self._camera: SyntheticCamera | None = camera
        self.slots = int(slots)
        self.name = camera.name
        self.person = camera.person
        self.seed = camera.seed
        self.width, self.height, self.fps = camera.width, camera.height, camera.fps
        self.last_pose: HandPose | None = camera.last_pose
        self._next = camera.frame_index  # index of the next frame the caller reads
        self._live: str | None = camera._live  # the gesture the child renders with from frame _next on
        self._epoch = 0  # bumped by every order that makes frames in flight stale
        self._end: int | None = None  # the frame index at which the source ended
        self._closed = False
        self._child: subprocess.Popen[bytes] | None = None
        self._conn: Connection | None = None
        self._memory: mmap.mmap | None = None
        self._frames: np.ndarray | None = None  # (slots, height, width, 3) uint8 view of the shared memory
        self._finalizer: weakref.finalize | None = None

    # ----------------------------------------------------------------- the child
    def _start(self) -> None:
        assert self._camera is not None
        shape = (self.slots, self.height, self.width, 3)
        size = int(np.prod(shape))
        memory_fd = _memory_file(size)
        ours, theirs = socket.socketpair()
        package_root = str(Path(__file__).resolve().parent.parent)  # the child runs this very code
        environment = dict(os.environ, PYTHONPATH=os.pathsep.join([package_root, os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
        try:
            self._child = subprocess.Popen(
                [sys.executable, "-m", "sessions.render_ahead", str(theirs.fileno()), str(memory_fd), ",".join(map(str, shape))],
                pass_fds=(theirs.fileno(), memory_fd), env=environment, stdin=subprocess.DEVNULL)
            self._memory = mmap.mmap(memory_fd, size)
        finally:
            theirs.close()
            os.close(memory_fd)
        self._frames = np.ndarray(shape, np.uint8, buffer=self._memory)
        self._conn = Connection(ours.detach())
        self._conn.send(self._camera)
        self._camera = None
        self._finalizer = weakref.finalize(self, _shut_down, self._child, self._conn, self._memory)

    def _send(self, *message: object) -> None:
        if self._conn is None:
            return
        try:
            self._conn.send(message)
        except OSError as error:  # the child is gone (broken pipe)
            raise SourceError(f"{self.name}: the rendering process ended ({error})") from None

    def _receive(self) -> tuple[Any, ...]:
        assert self._conn is not None and self._child is not None
        while not self._conn.poll(POLL_S):
            if self._child.poll() is not None:
                raise SourceError(f"{self.name}: the rendering process ended (exit code {self._child.returncode})")
        try:
            message: tuple[Any, ...] = self._conn.recv()
        except (EOFError, OSError):  # closed or reset by a child that died
            raise SourceError(f"{self.name}: the rendering process ended") from None
        return message

    # ----------------------------------------------------------------- the camera's interface
    @property
    def frame_index(self) -> int:
        """Index of the next frame to be read."""
        return self._next

    def set_gesture(self, label: str) -> None:
        """Perform ``label`` from the next frame on (frames rendered ahead with another are rendered again)."""
        try:
            label = check_gesture(label, "SyntheticCamera.set_gesture")
        except ValueError as error:
            raise SourceError(str(error)) from None
        if label == self._live:
            return
        self._live = label
        if self._camera is not None:  # not started: the camera itself takes it
            self._camera.set_gesture(label)
            return
        self._epoch += 1
        self._send("live", self._epoch, self._next, label)

    def read(self, timeout_s: float = 2.0) -> FramePacket | None:
        """The next frame; None after the camera's ``n_frames``. Waits as long as the child renders
        (a synthetic camera never times out); SourceError if the child died."""
        if self._closed:
            raise SourceError(f"{self.name}: source is closed")
        if self._end is not None and self._next >= self._end:
            return None
        if self._child is None:
            self._start()
        assert self._frames is not None
        while True:
            message = self._receive()
            kind, epoch = message[0], message[1]
            if kind == "frame" and epoch != self._epoch:
                self._send("free", message[3])  # rendered with a gesture no longer asked for
                continue
            if epoch != self._epoch:
                continue
            if kind == "error":
                raise SourceError(str(message[3]))
            if kind == "end":
                self._end = int(message[2])
                return None
            _, _, index, slot, timestamp_s, truth, pose = message
            if index != self._next:
                raise SourceError(f"{self.name}: the rendering process sent frame {index}, expected {self._next}")
            image = self._frames[slot].copy()
            self._send("done", slot, index)
            self._next += 1
            self.last_pose = pose
            return FramePacket(image=image, index=index, timestamp_s=timestamp_s, truth=truth)

    def close(self) -> None:
        """Stop the child and free the shared memory; reads fail from now on."""
        self._closed = True
        self._frames = None  # the view goes before the mapping closes
        if self._finalizer is not None:
            self._finalizer()

    def reopen(self) -> None:
        """Start again from frame 0 (the same frames as the camera's own ``reopen``)."""
        if self._closed:
            raise SourceError(f"{self.name}: source is closed")
        if self._camera is not None:
            self._camera.reopen()
        else:
            self._epoch += 1
            self._send("reopen", self._epoch)
        self._next, self._live, self._end, self.last_pose = 0, None, None, None


def _memory_file(size: int) -> int:
    """A file descriptor of ``size`` bytes of memory both processes map (anonymous where the system allows)."""
    if hasattr(os, "memfd_create"):
        fd = os.memfd_create("shadowpsr-render-ahead")
    else:  # pragma: no cover - systems without memfd: an unlinked temporary file
        handle, path = tempfile.mkstemp(prefix="shadowpsr-render-ahead-")
        os.unlink(path)
        fd = handle
    os.ftruncate(fd, size)
    return fd


def _shut_down(child: subprocess.Popen[bytes], conn: Connection, memory: mmap.mmap) -> None:
    try:
        conn.send(("stop",))
    except (OSError, ValueError):
        pass
    try:
        child.wait(timeout=5.0)
    except subprocess.TimeoutExpired:
        child.kill()
        child.wait(timeout=5.0)
    conn.close()
    try:
        memory.close()
    except BufferError:  # a frame view still exported; the mapping goes with the process
        pass


def _serve(conn: Connection, camera: SyntheticCamera, frames: np.ndarray) -> None:
    """The child: render into free slots of ``frames`` ahead of the reader, keeping a checkpoint
    before each frame in flight; obey the reader's orders (a slot is free again, another gesture
    from frame i, start again, stop)."""
    free = deque(range(frames.shape[0]))
    checkpoints: dict[int, SyntheticCamera] = {}  # frame index -> the camera's state before it
    epoch, idle = 0, False  # idle: the source ended or failed; wait for orders
    try:
        while True:
            while conn.poll(None if idle or not free else 0):
                order = conn.recv()
                kind = order[0]
                if kind == "stop":
                    return
                if kind == "free":
                    free.append(order[1])
                elif kind == "done":
                    free.append(order[1])
                    for index in [i for i in checkpoints if i <= order[2]]:
                        del checkpoints[index]
                elif kind == "live":
                    epoch, index, label = order[1], order[2], order[3]
                    if camera.frame_index != index:
                        camera = checkpoints[index]
                    for later in [i for i in checkpoints if i >= index]:
                        del checkpoints[later]
                    camera.set_gesture(label)
                    idle = False
                elif kind == "reopen":
                    epoch = order[1]
                    camera.reopen()
                    checkpoints.clear()
                    idle = False
            index = camera.frame_index
            checkpoints[index] = camera.checkpoint()
            try:
                packet = camera.read()
            except Exception as error:  # reported to the reader, who raises it as a SourceError
                conn.send(("error", epoch, index, f"{camera.name}: {type(error).__name__}: {error}"))
                idle = True
                continue
            if packet is None:
                conn.send(("end", epoch, index))
                idle = True
                continue
            slot = free.popleft()
            frames[slot] = packet.image
            conn.send(("frame", epoch, index, slot, packet.timestamp_s, packet.truth, camera.last_pose))
    except (EOFError, OSError, KeyboardInterrupt):  # the reader went away
        return


def _child_main(argv: list[str]) -> None:
    """``python -m sessions.render_ahead SOCKET_FD MEMORY_FD SHAPE``: the child's entry point."""
    import cv2

    cv2.setNumThreads(1)  # one core's worth: OpenCV's own threads would only wait on the reader's core
    socket_fd, memory_fd = int(argv[0]), int(argv[1])
    shape = tuple(int(n) for n in argv[2].split(","))
    conn = Connection(socket_fd)
    memory = mmap.mmap(memory_fd, int(np.prod(shape)))
    os.close(memory_fd)
    try:
        camera = conn.recv()
    except EOFError:
        return
    _serve(conn, camera, np.ndarray(shape, np.uint8, buffer=memory))


if __name__ == "__main__":
    _child_main(sys.argv[1:])
