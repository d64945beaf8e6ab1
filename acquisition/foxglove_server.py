"""Every live stream of a recording served to Foxglove over its WebSocket protocol.

``acq record --foxglove PORT`` (and ``acq live``) attach a :class:`FoxgloveBridge` to the
recorder: it subscribes to what the recorder *writes* (``Recorder.subscribe("written")``) and
logs each message on a Foxglove channel of the same topic, schema and bytes as in the session
file: JSON messages with their ``jsonschema`` (generated from ``schemas.messages``), the camera
as protobuf ``foxglove.CompressedImage``, the diagnostics, and the live estimate when there is
one. The server is the ``foxglove-sdk`` package's, bound to 127.0.0.1 unless told otherwise.

Serving never slows recording: the subscription is bounded and drops its oldest batches when
the viewer (or this thread) falls behind, and the SDK keeps a bounded backlog per client; the
session file is written whatever happens here. Channels appear as their first message does.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

import foxglove
from foxglove.websocket import WebSocketServer
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap_protobuf.schema import build_file_descriptor_set

from acquisition.drivers.base import Sample
from acquisition.errors import AcquisitionError
from acquisition.subscription import Item, Subscription, Written
from schemas.jsonschema import message_schema_bytes
from schemas.messages import COMPRESSED_IMAGE_SCHEMA, message_json

if TYPE_CHECKING:
    from acquisition.recorder import Recorder

#: The Foxglove app's default port (README).
DEFAULT_PORT = 8765
#: Batches waiting for the viewer before the oldest are dropped (about a second of streams).
VIEWER_BATCHES = 2048
#: Messages the SDK buffers per client before dropping the oldest.
CLIENT_BACKLOG = 4096


class FoxgloveBridge:
    """A Foxglove WebSocket server fed by one recording; ``attach`` it to ``record_session``.

    ``port`` 0 picks a free port (``bound_port`` tells which once serving).
    """

    def __init__(
        self, port: int = DEFAULT_PORT, host: str = "127.0.0.1", max_batches: int = VIEWER_BATCHES
    ) -> None:
        self.host = host
        self.port = port
        self.max_batches = max_batches
        self.sent = 0
        self._context = foxglove.Context()
        self._channels: dict[str, foxglove.Channel] = {}
        self._server: WebSocketServer | None = None
        self._sub: Subscription[Item] | None = None
        self._thread: threading.Thread | None = None
        self.serving = threading.Event()
        """Set once the server listens."""

    @property
    def bound_port(self) -> int:
        """The port the server listens on (raises before it does)."""
        if self._server is None:
            raise AcquisitionError("Foxglove server: not started")
        return int(self._server.port)

    @property
    def dropped_batches(self) -> int:
        """Batches the viewer's queue dropped (the session file has them all)."""
        return self._sub.dropped_batches if self._sub is not None else 0

    @contextmanager
    def attach(self, recorder: Recorder) -> Iterator[FoxgloveBridge]:
        """Serve ``recorder``'s streams while it records (subscribe before it starts)."""
        self._sub = recorder.subscribe("written", self.max_batches)
        with self.serve():
            self._thread = threading.Thread(target=self._loop, name="foxglove-bridge", daemon=True)
            self._thread.start()
            try:
                yield self
            finally:
                self._sub.close()
                self._thread.join()

    @contextmanager
    def serve(self) -> Iterator[FoxgloveBridge]:
        """Run the WebSocket server while inside."""
        try:
            self._server = foxglove.start_server(
                name="forcekit",
                host=self.host,
                port=self.port,
                context=self._context,
                message_backlog_size=CLIENT_BACKLOG,
            )
        except Exception as exc:  # the SDK raises its own error types
            raise AcquisitionError(
                f"Foxglove server on {self.host}:{self.port}: cannot listen: {exc}"
            ) from exc
        self.serving.set()
        try:
            yield self
        finally:
            self._server.stop()
            for channel in self._channels.values():
                channel.close()

    def _channel(self, topic: str, schema_name: str) -> foxglove.Channel:
        channel = self._channels.get(topic)
        if channel is None:
            if schema_name == COMPRESSED_IMAGE_SCHEMA:
                data = build_file_descriptor_set(CompressedImage).SerializeToString()
                schema = foxglove.Schema(name=schema_name, encoding="protobuf", data=data)
                encoding = "protobuf"
            else:
                data = message_schema_bytes(schema_name)
                schema = foxglove.Schema(name=schema_name, encoding="jsonschema", data=data)
                encoding = "json"
            channel = foxglove.Channel(
                topic, schema=schema, message_encoding=encoding, context=self._context
            )
            self._channels[topic] = channel
        return channel

    def log(self, item: Item) -> None:
        """Send one written item to the viewers (this thread only)."""
        if isinstance(item, Sample):
            channel = self._channel(item.topic, item.message.schema_name)
            channel.log(message_json(item.message), log_time=item.host_time_ns)
        elif isinstance(item, Written):
            if item.image is not None:
                msg = CompressedImage(
                    frame_id="camera_left", data=item.image, format=item.image_format
                )
                msg.timestamp.FromNanoseconds(item.log_time_ns)
                channel = self._channel(item.topic, COMPRESSED_IMAGE_SCHEMA)
                channel.log(msg.SerializeToString(), log_time=item.log_time_ns)
            elif item.message is not None:
                channel = self._channel(item.topic, item.message.schema_name)
                channel.log(message_json(item.message), log_time=item.log_time_ns)
            else:
                return
        else:
            return
        self.sent += 1

    def _loop(self) -> None:
        sub = self._sub
        if sub is None:
            return
        while True:
            batches = sub.take(0.1)
            if not batches and sub.closed:
                return
            for batch in batches:
                for item in batch:
                    self.log(item)
