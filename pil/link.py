"""The host side of the PIL link: COBS frames with a CRC-16 over a byte stream.

Frame = COBS(payload + CRC-16/CCITT-FALSE little endian) + 0x00: the framing of the serial
protocol (``busr.protocol.serial``, generated into the firmware as ``busr_frame_*``), with longer
frames.
"""

from __future__ import annotations

import os
import select
import socket
import subprocess
import time
from typing import Protocol

from busr.protocol.serial import FramingError, decode_frame, encode_frame

__all__ = ["ERRORS", "Link", "LinkError", "PipeStream", "SocketStream", "encode_frame"]


class LinkError(RuntimeError):
    """The target did not answer, answered garbage, or reported an error."""


class Stream(Protocol):
    def send(self, data: bytes) -> None: ...
    def recv(self, timeout: float) -> bytes:
        """Some bytes; b"" at end of stream; raises TimeoutError after ``timeout`` seconds."""
        ...

    def close(self) -> None: ...


def _read_fd(fd: int, timeout: float) -> bytes:
    ready, _, _ = select.select([fd], [], [], timeout)
    if not ready:
        raise TimeoutError
    return os.read(fd, 65536)


class SocketStream:
    """A TCP client to QEMU's UART chardev, connected with retries while QEMU starts."""

    def __init__(self, port: int, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.sock = socket.create_connection(("127.0.0.1", port), timeout=timeout)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise LinkError(f"could not connect to the emulated UART on port {port}") from None
                time.sleep(0.05)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def recv(self, timeout: float) -> bytes:
        return _read_fd(self.sock.fileno(), timeout)

    def close(self) -> None:
        self.sock.close()


class PipeStream:
    """stdin/stdout of a child process (the Jetson build under qemu-arm)."""

    def __init__(self, proc: subprocess.Popen) -> None:
        assert proc.stdin is not None and proc.stdout is not None
        self.proc = proc
        self.fd_in = proc.stdin.fileno()
        self.fd_out = proc.stdout.fileno()

    def send(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            view = view[os.write(self.fd_in, view) :]

    def recv(self, timeout: float) -> bytes:
        return _read_fd(self.fd_out, timeout)

    def close(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()


class Link:
    """Request/response over framed payloads."""

    def __init__(self, stream: Stream, timeout: float = 30.0) -> None:
        self.stream = stream
        self.timeout = timeout
        self.buf = bytearray()
        self.hello = b""  # the target's hello reply, after handshake()

    def handshake(self, within: float) -> bytes:
        """Hello until the target answers (bytes sent before its UART is up are lost), then
        an echo with a fresh nonce so that no stale reply is left in the stream.  Returns the
        hello reply."""
        deadline = time.monotonic() + within
        hello = None
        while hello is None:
            self.stream.send(encode_frame(b"H", lead=True))
            try:
                frame = self._read_frame(0.25)
            except TimeoutError:
                if time.monotonic() > deadline:
                    raise LinkError("the target never answered hello") from None
                continue
            if frame[:1] == b"h":
                hello = frame
        nonce = os.urandom(8).replace(b"\x00", b"\x01")
        self.stream.send(encode_frame(b"E" + nonce))
        while True:
            try:
                frame = self._read_frame(self.timeout)
            except TimeoutError:
                raise LinkError("the target did not answer the echo") from None
            if frame == b"e" + nonce:
                self.hello = hello
                return hello

    def request(self, payload: bytes) -> bytes:
        """Send one request and return the target's reply to it."""
        self.stream.send(encode_frame(payload))
        return self.reply(payload[:1])

    def reply(self, kind: bytes) -> bytes:
        """The next frame, which must answer a request of type ``kind``."""
        try:
            frame = self._read_frame(self.timeout)
        except TimeoutError:
            raise LinkError(f"no reply to request {kind!r} within {self.timeout} s") from None
        if frame[:1] == b"x":
            code = frame[1] if len(frame) > 1 else 0
            raise LinkError(f"the target rejected request {kind!r}: {ERRORS.get(code, code)}")
        if frame[:1] != kind.lower():
            raise LinkError(f"unexpected reply {frame[:1]!r} to {kind!r}")
        return frame

    def _read_frame(self, timeout: float) -> bytes:
        while True:
            end = self.buf.find(0)
            if end >= 0:
                raw = bytes(self.buf[:end])
                del self.buf[: end + 1]
                if not raw:
                    continue
                try:
                    return decode_frame(raw)
                except FramingError:
                    continue  # garbage before the target's UART was up
            chunk = self.stream.recv(timeout)
            if not chunk:
                raise LinkError("the target closed the link")
            self.buf += chunk


ERRORS = {1: "bad frame", 2: "unknown request", 3: "length mismatch", 4: "bad robot", 5: "no controller"}
