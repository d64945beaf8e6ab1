"""A network camera on loopback: a simulated clip's frames as an MJPEG stream over HTTP.

``GET /video.mjpg`` answers ``multipart/x-mixed-replace`` with one JPEG part per frame, as IP
cameras do, so OpenCV's FFmpeg backend opens ``http://127.0.0.1:PORT/video.mjpg`` like any
network camera and the ``opencv`` driver records it. Frames go out at the clip's frame times
(30 Hz, the clip's jitter) from ``start_monotonic_s``, looping; each part carries its frame
number (since the feed's start, counting laps) and the camera clock's stamp (s, looping
on from the clip's last stamp) in ``X-Frame-Index`` and ``X-Timestamp`` headers,
which an HTTP client can read. FFmpeg's ``mpjpeg`` demuxer ignores part headers and stamps
frames at its default 25 fps (``CAP_PROP_POS_MSEC`` in 40 ms steps), so through OpenCV the
frame times are a frame count, not the camera clock (as with most IP cameras).

One producer thread renders and encodes each frame once and every connected client gets the
latest one; a client that reads slower than 30 Hz skips frames, as with a real camera.
"""

from __future__ import annotations

import http.server
import io
import socketserver
import threading
import time
from typing import Self

import cv2
import numpy as np

from acquisition.errors import AcquisitionError
from acquisition.fakes.base import DeviceFake
from acquisition.fakes.camera import SimCameraFeed

#: Path of the stream.
STREAM_PATH = "/video.mjpg"
#: Multipart boundary between frames.
BOUNDARY = "forcekitframe"


class MjpegCameraFake(DeviceFake):
    """Serves ``feed`` as MJPEG over HTTP on ``host:port`` (0: a free port) until stopped."""

    def __init__(
        self,
        feed: SimCameraFeed,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        size: tuple[int, int] | None = None,
        jpeg_quality: int = 90,
    ) -> None:
        self.feed = feed
        self.host = host
        self.port = port
        self.size = size
        self.jpeg_quality = jpeg_quality
        self.frames_produced = 0
        self._latest: tuple[int, float, bytes] | None = None
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._server: socketserver.ThreadingTCPServer | None = None
        self._threads: list[threading.Thread] = []

    @property
    def url(self) -> str:
        """What ``cv2.VideoCapture`` opens."""
        return f"http://{self.host}:{self.port}{STREAM_PATH}"

    def start(self) -> Self:
        """Bind, start producing frames and serving clients; returns ``self``."""
        if self._server is not None:
            return self
        if len(self.feed.frame_times_s()) == 0:
            raise AcquisitionError(f"{self.feed.clip.clip.name}: the clip has no camera frames")
        fake = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                if self.path.split("?")[0] != STREAM_PATH:
                    self.send_error(404, f"the stream is at {STREAM_PATH}")
                    return
                self.send_response(200)
                self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
                self.send_header("Cache-Control", "no-cache")
                self.send_header("Connection", "close")
                self.end_headers()
                fake._stream_to(self.wfile)

            def log_message(self, format: str, *args: object) -> None:
                pass  # a camera does not log each request

        class Server(socketserver.ThreadingTCPServer):
            allow_reuse_address = True
            daemon_threads = True

        server = Server((self.host, self.port), Handler)
        self._server = server
        self.port = int(server.server_address[1])
        self._threads = [
            threading.Thread(target=self._produce, name=f"mjpeg-produce:{self.port}", daemon=True),
            threading.Thread(
                target=server.serve_forever, name=f"mjpeg-serve:{self.port}", daemon=True
            ),
        ]
        for t in self._threads:
            t.start()
        return self

    def stop(self) -> None:
        """Stop producing and serving; idempotent."""
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None
        for t in self._threads:
            t.join()
        self._threads = []

    def _produce(self) -> None:
        feed = self.feed
        times = feed.frame_times_s()
        stamps = feed.device_times_s()
        span = float(stamps[-1] - stamps[0]) + 1.0 / 30.0
        elapsed = max(time.monotonic() - feed.start_monotonic_s, 0.0)
        lap = int(elapsed // feed.loop_period_s)
        i = int(np.searchsorted(times, elapsed - lap * feed.loop_period_s))
        while not self._stop.is_set():
            if i >= len(times):
                i, lap = 0, lap + 1
            t_s = float(times[i]) + lap * feed.loop_period_s
            wait = feed.start_monotonic_s + t_s - time.monotonic()
            if wait > 0 and self._stop.wait(wait):
                return
            if not feed.silent_at(t_s):
                image = feed.render(i)
                if self.size is not None and (image.shape[1], image.shape[0]) != self.size:
                    image = np.asarray(cv2.resize(image, self.size), dtype=np.uint8)
                ok, data = cv2.imencode(
                    ".jpg", image, [int(cv2.IMWRITE_JPEG_QUALITY), self.jpeg_quality]
                )
                if ok:
                    stamp = float(stamps[i]) + lap * span
                    index = lap * len(times) + i  # the camera's frame number since its start
                    with self._cond:
                        self._latest = (index, stamp, data.tobytes())
                        self.frames_produced += 1
                        self._cond.notify_all()
            i += 1

    def _stream_to(self, out: io.BufferedIOBase) -> None:
        sent = -1
        while not self._stop.is_set():
            with self._cond:
                while not self._stop.is_set() and (self._latest is None or self._latest[0] == sent):
                    self._cond.wait(0.5)
                if self._stop.is_set() or self._latest is None:
                    return
                index, stamp, jpeg = self._latest
            sent = index
            head = (
                f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(jpeg)}\r\n"
                f"X-Frame-Index: {index}\r\nX-Timestamp: {stamp:.6f}\r\n\r\n"
            ).encode()
            try:
                out.write(head + jpeg + b"\r\n")
            except OSError:
                return  # the client went away
