"""The dVRK PSM through sawSocketStreamer: a UDP listener that turns its datagrams into samples.

The streamer sends CRTK read commands as JSON datagrams over UDP (``docs/protocols.md``, "dVRK
PSM"). The driver binds a UDP socket on the address the streamer sends to, drains what the
kernel queued with each datagram's arrival stamp (``acquisition.drivers.udp``), and hands the
bytes to ``StreamerParser`` (``acquisition.drivers.dvrk_codec``: the wire format, the command
→ topic table, what is rejected and why). What the driver adds to the parse:

- ``open()`` waits for a first parseable datagram (proof that the streamer sends here) and
  listens a little longer to learn which commands come: whether ``measured_cs`` does (dVRK ≥
  2.4) decides how ``/PSM/body/measured_cf`` is obtained, which ``device_info`` says. On dVRK
  ≤ 2.3 there is no ``measured_cs`` and the topic stays absent.
- The body Jacobian (``/PSM/body/jacobian``, 6×6 row-major) is computed from each accepted
  ``measured_js`` with the tool's kinematic model (``acquisition.kinematics``,
  ``settings.tool``), stamped like it, since the streamer sends ``body/jacobian`` as ``null``.
- A command the streamer sends as ``null`` is reported once (``notices``), not as an error.
- Samples carry a per-topic sequence number; the counters add what the parser received,
  rejected and inferred as dropped from timestamp gaps.
"""

from __future__ import annotations

import select
import socket
import time
from collections.abc import Sequence

from acquisition import kinematics
from acquisition.clock import HostClock
from acquisition.drivers.base import Driver, Frame, Sample, register_driver
from acquisition.drivers.dvrk_codec import (
    COMMAND_TOPICS,
    NOT_SERIALISED,
    ParseResult,
    StreamerParser,
)
from acquisition.drivers.udp import StampedReceiver
from acquisition.errors import DeviceConnectionError
from schemas import topics
from schemas.conditions import Tool
from schemas.messages import Jacobian, JointState, checked_message
from schemas.rig import DvrkSettings
from schemas.session import DeviceInfo

#: Largest datagram read (the streamer's JSON of a 6×6 Jacobian is about 1 KiB).
MAX_DATAGRAM_BYTES = 65536
#: Datagrams read by one system call (``StampedReceiver.recv_batch``): a 20 ms batch holds
#: about 36; buffers of ``DATAGRAMS_PER_CALL × MAX_DATAGRAM_BYTES`` (4 MiB) are kept.
DATAGRAMS_PER_CALL = 64
#: Datagrams one read takes at most, so a flood cannot starve a stop request.
MAX_DATAGRAMS_PER_READ = 1024

#: Kernel receive buffer asked for, so a busy host does not drop a burst (bytes).
RECEIVE_BUFFER_BYTES = 4 * 1024 * 1024
#: Seconds the recorder lets datagrams gather in the socket between reads (``Driver``): at
#: 200 Hz × 8 commands, about 30 datagrams and 4 Jacobians a wake-up
#: instead of one. Datagrams keep their kernel arrival times (``acquisition.drivers.udp``).
BATCH_WAIT_S = 0.02

#: How long ``open()`` keeps listening after the first datagram to learn which commands the
#: streamer sends (s): several periods, so one lost datagram does not hide a command.
SURVEY_S = 0.1


@register_driver
class DvrkDriver(Driver[DvrkSettings]):
    """The PSM's sawSocketStreamer, listened to on ``bind_host:port`` (UDP).

    A UDP listener only knows the device is there by hearing it, so ``open()`` waits up to
    ``open_timeout_s`` for a first parseable datagram (not delivered: it only proves the
    streamer is there) and raises ``DeviceConnectionError`` naming the address if none comes.
    It then listens ``SURVEY_S`` longer to learn which commands the streamer sends (whether
    ``measured_cs`` comes, i.e. dVRK ≥ 2.4), for ``device_info``.

    With ``settings.tool`` set, every accepted ``measured_js`` also gives a computed body
    Jacobian on ``/PSM/body/jacobian``.
    """

    name = "dvrk"
    device = "psm"
    batch_wait_s = BATCH_WAIT_S

    def __init__(
        self, settings: DvrkSettings, clock: HostClock, *, open_timeout_s: float = 2.0
    ) -> None:
        super().__init__(settings, clock)
        self.open_timeout_s = open_timeout_s
        self.parser = StreamerParser(settings.rate_hz)
        self._sock: socket.socket | None = None
        self._receiver: StampedReceiver | None = None
        self._sequences: dict[str, int] = {}
        self.ignored = 0
        """Datagram items of commands this driver does not use."""
        self.kinematics = (
            kinematics.tool_kinematics(Tool(settings.tool)) if settings.tool is not None else None
        )
        self.heard_at_open: set[str] = set()
        """Known commands heard while opening: what this streamer is configured to send."""
        self._noticed: set[str] = set()

    def address(self) -> str:
        return f"udp://{self.settings.bind_host}:{self.settings.port}"

    def _open(self) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock = sock
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
            sock.bind((self.settings.bind_host, self.settings.port))
        except OSError as exc:
            raise DeviceConnectionError(
                f"{self.describe()}: cannot listen: {exc.strerror or exc}"
            ) from exc
        sock.setblocking(False)
        self._receiver = StampedReceiver(sock, self.clock)
        # Proof of life only: a datagram the streamer sent before open() returned is parsed by
        # a throwaway parser and not delivered, so every sample arrived while or after it opened.
        probe = StreamerParser(self.settings.rate_hz)
        deadline = time.monotonic() + self.open_timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise DeviceConnectionError(
                    f"{self.describe()}: no sawSocketStreamer datagram within "
                    f"{self.open_timeout_s:g} s (is the streamer sending to this address?)"
                )
            ready, _, _ = select.select([sock], [], [], min(left, 0.1))
            if not ready:
                continue
            try:
                datagram = sock.recv(MAX_DATAGRAM_BYTES)
            except OSError:
                continue
            if probe.parse(datagram).messages:
                self._survey(sock, probe)
                return

    def _survey(self, sock: socket.socket, probe: StreamerParser) -> None:
        """Listen ``SURVEY_S`` longer with the throwaway parser to learn the commands sent;
        what it rejects counts (bad input is bad input), what it parses is not delivered."""
        end = time.monotonic() + SURVEY_S
        while (left := end - time.monotonic()) > 0:
            ready, _, _ = select.select([sock], [], [], left)
            if ready:
                try:
                    result = probe.parse(sock.recv(MAX_DATAGRAM_BYTES))
                except OSError:
                    continue
                self.counters.add(rejected=result.rejected)
        self.heard_at_open = set(probe.heard)

    def streams(self) -> dict[str, str]:
        """How the derived topics are obtained, for the session metadata."""
        out: dict[str, str] = {}
        if self.kinematics is not None:
            out[topics.PSM_JACOBIAN] = (
                f"computed from {topics.PSM_MEASURED_JS} with the {self.kinematics.tool} tool's "
                "kinematic model (the streamer sends body/jacobian as null)"
            )
        else:
            out[topics.PSM_JACOBIAN] = (
                "absent: no tool configured ([psm] tool), so the body Jacobian is not computed"
            )
        if "measured_cs" in self.heard_at_open:
            out[topics.PSM_MEASURED_CF] = (
                "from measured_cs (dVRK >= 2.4): Force rotated from the base into the body frame "
                "with the message's Position rotation; periods with ForceIsValid false omitted"
            )
        else:
            out[topics.PSM_MEASURED_CF] = (
                "absent: the streamer sends no measured_cs (dVRK <= 2.3 streams no wrench "
                "estimate; body/measured_cf is always null)"
            )
        return out

    def device_info(self) -> DeviceInfo:
        return DeviceInfo(
            driver=self.name,
            address=self.address(),
            model=f"dVRK {self.settings.arm} (sawSocketStreamer)",
            streams=self.streams(),
        )

    def notices(self) -> list[str]:
        """Once per command: the streamer sent it as ``null`` (not provided; not an error)."""
        out: list[str] = []
        for command in sorted(tuple(self.parser.not_provided)):  # read by another thread
            if command in self._noticed or command not in NOT_SERIALISED:
                continue
            self._noticed.add(command)
            out.append(
                f"{self.describe()}: {command} is null from the streamer (not provided; "
                f"{COMMAND_TOPICS[command]} is derived instead)"
            )
        return out

    def _jacobians_of(self, states: Sequence[JointState]) -> list[Jacobian | None]:
        """The body Jacobians of a batch of joint states (``None`` where the state has not 6
        joints or no tool is configured), each computed with scalar floats: a read holds about
        4 states, too few for numpy's per-call overhead to pay off."""
        kin = self.kinematics
        out: list[Jacobian | None] = [None] * len(states)
        if kin is None:
            return out
        for i, state in enumerate(states):
            if len(state.position) != 6:
                continue
            out[i] = checked_message(
                Jacobian,
                {
                    "device_time_s": state.device_time_s,
                    "rows": 6,
                    "cols": 6,
                    "data": kinematics.body_jacobian_one(kin, state.position),
                    "valid": state.valid,
                },
            )
        return out

    def _receive(self, timeout_s: float) -> list[Sample | Frame]:
        sock, receiver = self._sock, self._receiver
        if sock is None or receiver is None:
            return []
        ready, _, _ = select.select([sock], [], [], max(timeout_s, 0.0))
        if not ready:
            return []
        result = ParseResult()  # the whole read's messages and counts
        parse_into, messages = self.parser.parse_into, result.messages
        stamps: list[int] = []  # each message's datagram arrival time
        self.backlog = True  # unless the socket is found empty below
        # Drain what is queued, bounded so a flood cannot starve stop.
        for _ in range(MAX_DATAGRAMS_PER_READ // DATAGRAMS_PER_CALL):
            try:
                batch = receiver.recv_batch(MAX_DATAGRAM_BYTES, DATAGRAMS_PER_CALL)
            except OSError:
                result.rejected += 1
                self.backlog = False
                break
            for datagram, host_ns in batch:
                parse_into(datagram, result)
                new = len(messages) - len(stamps)
                if new == 1:
                    stamps.append(host_ns)
                elif new:
                    stamps.extend([host_ns] * new)
            if len(batch) < DATAGRAMS_PER_CALL:
                self.backlog = False
                break
        # The Jacobians of the read, each stamped like its measured_js.
        states = [
            (message, host_ns)
            for (topic, message), host_ns in zip(messages, stamps, strict=True)
            if topic == topics.PSM_MEASURED_JS and isinstance(message, JointState)
        ]
        jacobians = self._jacobians_of([state for state, _ in states]) if states else []
        for (_, host_ns), jacobian in zip(states, jacobians, strict=True):
            if jacobian is not None:
                messages.append((topics.PSM_JACOBIAN, jacobian))
                stamps.append(host_ns)
        # Then every message stamped and numbered (per topic, from 0) in one pass.
        out: list[Sample | Frame] = []
        sequences = self._sequences
        for (topic, message), host_ns in zip(messages, stamps, strict=True):
            seq = sequences.get(topic, 0)
            sequences[topic] = seq + 1
            out.append(Sample(topic, message, host_ns, seq))
        self.ignored += result.ignored
        self.counters.add(received=len(out), rejected=result.rejected, dropped=result.dropped)
        return out

    def _recv(self, timeout_s: float) -> list[Sample | Frame]:
        return self._receive(timeout_s)

    def _close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
            self._receiver = None
