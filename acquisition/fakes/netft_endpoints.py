"""The fake Net F/T's configuration endpoints: the HTTP settings pages and TCP READCALINFO.

A Net F/T is configured and read out over two channels beside its RDT stream
(``docs/protocols.md``, "ATI Net F/T"): HTTP ``GET /netftapi2.xml`` reports its settings and
calibration, ``GET /comm.cgi?comrdtrate=…&comrdtbsiz=…`` writes the stream's rate and buffer
size, and a TCP connection to the calibration port answers a READCALINFO request with the
counts per unit. This module serves those requests with the same bytes the device sends
(codecs in ``acquisition.drivers.rdt``); what they report comes from the fake
(``acquisition.fakes.netft.FakeNetFT``, through ``NetFTAnswers``), which owns the servers'
threads and sockets. They are kept apart from the RDT stream: another transport, and answered
on request where the stream is paced.
"""

from __future__ import annotations

import http.server
import socket
import socketserver
import urllib.parse
from typing import Protocol

from acquisition.drivers.rdt import CalInfoRequest, CalInfoResponse, NetFTConfig, RdtDecodeError


class NetFTAnswers(Protocol):
    """What the endpoints ask the fake device (called from the servers' threads)."""

    def config(self) -> NetFTConfig:
        """What ``/netftapi2.xml`` reports now."""

    def calinfo(self) -> CalInfoResponse:
        """The READCALINFO answer."""

    def write_settings(self, query: dict[str, list[str]]) -> str | None:
        """Apply a ``/comm.cgi`` query; an error text for a value out of range."""


def http_server(address: tuple[str, int], device: NetFTAnswers) -> http.server.HTTPServer:
    """The HTTP server of ``/netftapi2.xml`` and ``/comm.cgi``, bound to ``address`` (port 0:
    a free one); raises ``OSError`` if it cannot bind. The caller runs ``serve_forever``."""
    return _HTTPServer(address, _make_http_handler(device))


def calibration_server(address: tuple[str, int], device: NetFTAnswers) -> socketserver.TCPServer:
    """The TCP server of READCALINFO, bound to ``address`` (port 0: a free one); raises
    ``OSError`` if it cannot bind. The caller runs ``serve_forever``."""
    return _TCPServer(address, _make_tcp_handler(device))


class _HTTPServer(http.server.HTTPServer):
    allow_reuse_address = True
    daemon_threads = True


class _TCPServer(socketserver.TCPServer):
    allow_reuse_address = True


def _make_http_handler(device: NetFTAnswers) -> type[http.server.BaseHTTPRequestHandler]:
    class Handler(http.server.BaseHTTPRequestHandler):
        server_version = "NetFT"

        def do_GET(self) -> None:
            url = urllib.parse.urlsplit(self.path)
            if url.path == "/netftapi2.xml":
                self._reply(200, device.config().pack(), "text/xml")
            elif url.path == "/comm.cgi":
                problem = device.write_settings(urllib.parse.parse_qs(url.query))
                if problem is None:
                    self._reply(200, b"<html><body>OK</body></html>", "text/html")
                else:
                    self._reply(400, problem.encode(), "text/plain")
            else:
                self._reply(404, b"not found", "text/plain")

        def _reply(self, code: int, body: bytes, kind: str) -> None:
            self.send_response(code)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Connection", "close")
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, format: str, *args: object) -> None:
            pass  # a device does not print its requests

    return Handler


def _make_tcp_handler(device: NetFTAnswers) -> type[socketserver.BaseRequestHandler]:
    class Handler(socketserver.BaseRequestHandler):
        def handle(self) -> None:
            conn: socket.socket = self.request
            conn.settimeout(1.0)
            data = b""
            try:
                while len(data) < CalInfoRequest.SIZE:
                    chunk = conn.recv(CalInfoRequest.SIZE - len(data))
                    if not chunk:
                        return
                    data += chunk
                if CalInfoRequest.unpack(data).command == 1:
                    conn.sendall(device.calinfo().pack())
            except (OSError, RdtDecodeError):
                return

    return Handler
