"""A fault-injecting line between a host and a driver on a pseudo-terminal.

The proxy opens the driver's pty as a host would, and offers the host a pty of its own behind a
symlink. Bytes are forwarded frame by frame (a frame ends with the 0x00 delimiter), in order,
through a rule per direction that may pass, corrupt or drop each frame, after an optional delay.
unplug() closes the host's side (the host's reads fail, as when a USB cable is pulled), replug()
opens a new pty behind the same symlink. Counters say exactly what was done to the line.
"""
from __future__ import annotations

import os
import select
import termios
import threading
import time
import tty
from collections import deque
from dataclasses import dataclass
from typing import Callable

from motor_driver_bridge import framing
from motor_driver_bridge.device_side import PtyPair, open_pty, write_all
from motor_driver_bridge.protocol import unpack

PASS, CORRUPT, DROP = "pass", "corrupt", "drop"


def message_of(frame: bytes):
    """The message a wire frame carries, None when it does not decode."""
    payload, _ = framing.check_segment(frame[:-1])
    if payload is None:
        return None
    try:
        return unpack(payload).message
    except ValueError:
        return None


def corrupted(frame: bytes) -> bytes:
    """One bit flipped in the middle of the frame, never making a delimiter: exactly one bad
    frame for the receiver to count."""
    data = bytearray(frame)
    position = (len(data) - 1) // 2
    for bit in range(8):
        if data[position] ^ (1 << bit):
            data[position] ^= 1 << bit
            break
    return bytes(data)


def every(n: int, action: str, offset: int = 0) -> Callable[[int, bytes], str]:
    """A rule: action on frames number offset, offset + n, offset + 2n, ..."""
    return lambda index, frame: action if index >= offset and (index - offset) % n == 0 else PASS


@dataclass
class Direction:
    rule: Callable[[int, bytes], str] = lambda index, frame: PASS
    delay_s: float = 0.0
    frames: int = 0
    corrupted: int = 0
    dropped: int = 0
    overflow: int = 0                    # bytes the host did not read in time (while reconnecting)

    def __post_init__(self):
        self._partial = bytearray()
        self._queue: deque[tuple[float, bytes]] = deque()

    def take(self, data: bytes, now: float) -> None:
        self._partial += data
        while (end := self._partial.find(b"\x00")) >= 0:
            frame = bytes(self._partial[:end + 1])
            del self._partial[:end + 1]
            self._forward(frame, now)

    def _forward(self, frame: bytes, now: float) -> None:
        if len(frame) == 1:              # idle line: passes as it is
            self._queue.append((now + self.delay_s, frame))
            return
        action = self.rule(self.frames, frame)
        self.frames += 1
        if action == DROP:
            self.dropped += 1
            return
        if action == CORRUPT:
            self.corrupted += 1
            frame = corrupted(frame)
        self._queue.append((now + self.delay_s, frame))

    def due(self, now: float) -> bytes:
        out = bytearray()
        while self._queue and self._queue[0][0] <= now:
            out += self._queue.popleft()[1]
        return bytes(out)

    def discard(self) -> None:
        self._partial.clear()
        self._queue.clear()


class PtyProxy:
    def __init__(self, device_path: str, link: str):
        self.link = link
        self.to_device = Direction()
        self.to_host = Direction()
        self.unplugged_at: float | None = None
        self._device = os.open(device_path, os.O_RDWR | os.O_NOCTTY)
        tty.setraw(self._device)
        termios.tcflush(self._device, termios.TCIFLUSH)   # what the driver sent before is not ours
        self._host: PtyPair | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.replug()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def replug(self) -> None:
        """A new pty for the host, behind the same symlink."""
        with self._lock:
            self._host = open_pty()
            os.set_blocking(self._host.master_fd, False)
            temporary = f"{self.link}.new"
            os.symlink(self._host.path, temporary)
            os.replace(temporary, self.link)
            self.unplugged_at = None

    def unplug(self) -> None:
        with self._lock:
            if self._host is not None:
                self._host.close()
                self._host = None
                self.to_device.discard()
                self.to_host.discard()
                self.unplugged_at = time.monotonic()

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.unplug()
        os.close(self._device)

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                host = self._host.master_fd if self._host is not None else None
            readable, _, _ = select.select([self._device] + ([host] if host is not None else []), [], [], 0.002)
            with self._lock:
                self._move(readable, time.monotonic())

    def _move(self, readable: list[int], now: float) -> None:
        host = self._host.master_fd if self._host is not None else None
        if self._device in readable:
            data = os.read(self._device, 4096)
            if host is not None:
                self.to_host.take(data, now)
        if host is not None and host in readable:
            self.to_device.take(os.read(host, 4096), now)
        if host is not None:
            self.to_host.overflow += write_some(host, self.to_host.due(now))
            write_all(self._device, self.to_device.due(now))


def write_some(fd: int, data: bytes) -> int:
    """Write what the pty takes; the bytes it did not take (returned) are lost, as on a line
    whose receiver is not listening."""
    view = memoryview(data)
    while view:
        try:
            view = view[os.write(fd, view):]
        except BlockingIOError:
            break
    return len(view)
