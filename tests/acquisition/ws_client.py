"""A minimal Foxglove WebSocket client over the standard library (tests only).

RFC 6455 client framing (masked frames out, unmasked in, no extensions) and the Foxglove
WebSocket protocol (``foxglove.sdk.v1``, formerly ``foxglove.websocket.v1``): JSON text ops
(``serverInfo``, ``advertise``, ``subscribe``) and binary ``messageData`` (opcode 1:
subscription id u32, receive time u64, payload).
"""

from __future__ import annotations

import base64
import contextlib
import json
import os
import socket
import struct
from dataclasses import dataclass
from typing import Any

#: The protocol names this client offers (the SDK 0.30 server speaks "foxglove.sdk.v1", older
#: servers "foxglove.websocket.v1"; the ops used here are the same in both).
SUBPROTOCOL = "foxglove.sdk.v1, foxglove.websocket.v1"
MESSAGE_DATA = 0x01


@dataclass(frozen=True)
class MessageData:
    """One ``messageData`` frame."""

    subscription_id: int
    log_time_ns: int
    payload: bytes


class FoxgloveClient:
    """Connects, reads text ops and binary messages, subscribes."""

    def __init__(self, host: str, port: int, timeout_s: float = 10.0) -> None:
        self.sock = socket.create_connection((host, port), timeout=timeout_s)
        key = base64.b64encode(os.urandom(16)).decode()
        request = (
            f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
            f"Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: {SUBPROTOCOL}\r\n\r\n"
        )
        self.sock.sendall(request.encode())
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("server closed during the handshake")
            head += chunk
        status, _, self._buf = head.partition(b"\r\n\r\n")
        if b" 101 " not in status.split(b"\r\n")[0]:
            raise ConnectionError(f"handshake refused: {status[:200]!r}")
        self.channels: dict[int, dict[str, Any]] = {}

    def close(self) -> None:
        """Send a close frame and close the socket."""
        with contextlib.suppress(OSError):
            self._send(0x8, b"")
        self.sock.close()

    def __enter__(self) -> FoxgloveClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _exact(self, n: int) -> bytes:
        while len(self._buf) < n:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError("server closed the connection")
            self._buf += chunk
        out, self._buf = self._buf[:n], self._buf[n:]
        return out

    def _send(self, opcode: int, data: bytes) -> None:
        mask = os.urandom(4)
        n = len(data)
        if n < 126:
            header = struct.pack("!BB", 0x80 | opcode, 0x80 | n)
        elif n < 1 << 16:
            header = struct.pack("!BBH", 0x80 | opcode, 0x80 | 126, n)
        else:
            header = struct.pack("!BBQ", 0x80 | opcode, 0x80 | 127, n)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(data))
        self.sock.sendall(header + mask + masked)

    def send_json(self, op: dict[str, Any]) -> None:
        """Send a JSON text op."""
        self._send(0x1, json.dumps(op).encode())

    def recv(self) -> str | MessageData:
        """The next text op (as str) or binary message (pings answered, fragments joined)."""
        data = b""
        first_opcode = 0
        while True:
            b0, b1 = self._exact(2)
            opcode, fin = b0 & 0x0F, b0 & 0x80
            n = b1 & 0x7F
            if n == 126:
                (n,) = struct.unpack("!H", self._exact(2))
            elif n == 127:
                (n,) = struct.unpack("!Q", self._exact(8))
            mask = self._exact(4) if b1 & 0x80 else b""
            body = self._exact(n)
            if mask:
                body = bytes(b ^ mask[i % 4] for i, b in enumerate(body))
            if opcode == 0x9:
                self._send(0xA, body)
                continue
            if opcode == 0x8:
                raise ConnectionError("server sent close")
            if opcode in (0x1, 0x2):
                first_opcode = opcode
            data += body
            if fin:
                break
        if first_opcode == 0x1:
            text = data.decode()
            op = json.loads(text)
            if op.get("op") == "advertise":
                for ch in op["channels"]:
                    self.channels[int(ch["id"])] = ch
            elif op.get("op") == "unadvertise":
                for cid in op["channelIds"]:
                    self.channels.pop(int(cid), None)
            return text
        if data[0] != MESSAGE_DATA:
            return MessageData(-1, 0, b"")
        sub_id, log_time = struct.unpack_from("<IQ", data, 1)
        return MessageData(sub_id, log_time, data[13:])
