"""The small base every device driver shares (style: python-can's ``BusABC``).

The base owns opening and closing (context manager, idempotent ``close()``), the receive call
with its timeout, and the counters every stream reports (received, rejected, dropped). A
concrete driver fills in three hooks: ``_open`` (connect, read calibration, start streaming;
raise ``DeviceConnectionError`` naming the device and address if it does not answer),
``_recv`` (wait up to ``timeout_s`` for input and return what it parsed) and ``_close``.

Rejected input (garbage, wrong header, truncated records) is counted, never raised: a driver
must not die of a bad datagram. Drivers register by name in ``DRIVERS`` so a rig configuration
picks them (``driver = "netft"``).

A driver is generic over its settings type (``Driver[DvrkSettings]``); every settings type
declares ``silence_timeout_s``, how long the stream may stay quiet before the recorder reports
it silent (``DriverSettings``).
"""

from __future__ import annotations

import threading
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from types import TracebackType
from typing import ClassVar, Generic, Protocol, Self, TypeVar

import numpy as np
import numpy.typing as npt

from acquisition.clock import HostClock
from acquisition.errors import AcquisitionError
from schemas.messages import Message
from schemas.session import DeviceInfo


@dataclass(slots=True)
class Sample:
    """One parsed message, ready for the session writer; never changed once made (not
    ``frozen``: a frozen dataclass's ``__init__`` costs three times as much, and readers make
    thousands a second)."""

    topic: str
    message: Message
    host_time_ns: int
    """Host receive time, UNIX ns (the MCAP log_time)."""
    sequence: int = 0


@dataclass(frozen=True)
class Frame:
    """One raw camera frame; it is encoded off the reader's thread."""

    image: npt.NDArray[np.uint8]
    """(height, width, 3) BGR."""
    frame_index: int
    device_time_s: float | None
    host_time_ns: int
    dropped_before: int = 0


@dataclass
class Counters:
    """Per-stream counters, safe to read from another thread."""

    received: int = 0
    rejected: int = 0
    dropped: int = 0
    last_receive_ns: int | None = None
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def add(self, *, received: int = 0, rejected: int = 0, dropped: int = 0) -> None:
        """Add to the counters atomically."""
        with self._lock:
            self.received += received
            self.rejected += rejected
            self.dropped += dropped

    def snapshot(self) -> tuple[int, int, int]:
        """(received, rejected, dropped) read together."""
        with self._lock:
            return self.received, self.rejected, self.dropped


class DriverSettings(Protocol):
    """What the base and the recorder need of a device's settings."""

    @property
    def silence_timeout_s(self) -> float:
        """Seconds without input after which the stream counts as silent."""
        ...


S_co = TypeVar("S_co", bound=DriverSettings, covariant=True)


class Driver(ABC, Generic[S_co]):
    """Base of every device driver. Subclasses set ``name`` and ``device`` and fill the hooks."""

    name: ClassVar[str]
    """Registry key, as written in a rig configuration (``netft``, ``dvrk``, ...)."""
    device: ClassVar[str]
    """The rig role it fills: ``force_sensor``, ``psm`` or ``camera``."""
    batch_wait_s: ClassVar[float] = 0.0
    """Seconds the recorder lets input gather between two reads (0: read again at once).

    Non-zero only for devices whose input waits in an OS buffer (a UDP socket): the reader
    then wakes once per batch, not once per datagram, which is most of a reader's CPU at
    1-7 kHz. Such a driver stamps each datagram when it drains it, so log times of one batch
    lie within about this much of their arrival."""

    def __init__(self, settings: S_co, clock: HostClock) -> None:
        self.settings: S_co = settings
        self.clock = clock
        self.backlog = False
        """Whether the last read stopped at its batch bound with input still waiting (a flood,
        or a reader starved for a while): what the next read returns may have arrived before
        this one began, though never before what this one returned (the socket keeps arrival
        order). The recorder's reorder watermark relies on it."""
        self.counters = Counters()
        self._opened = False
        self._closed = False

    def held_since_ns(self) -> int | None:
        """Host time (UNIX ns) of the oldest input this driver has read but holds back (a
        sequence jump awaiting confirmation), which a later read returns with that stamp; None
        when it holds nothing. The recorder's floor for the stream never passes it."""
        return None

    # -- lifecycle ---------------------------------------------------------------------------
    def open(self) -> None:
        """Connect and start streaming; raises ``DeviceConnectionError`` if the device is mute."""
        if self._closed:
            raise AcquisitionError(f"{self.describe()}: driver already closed")
        if not self._opened:
            try:
                self._open()
            except BaseException:
                self._close()
                self._closed = True
                raise
            self._opened = True

    def close(self) -> None:
        """Stop streaming and release sockets; safe to call more than once."""
        if not self._closed:
            self._closed = True
            self._close()

    @property
    def is_open(self) -> bool:
        """Whether ``open()`` succeeded and ``close()`` has not been called."""
        return self._opened and not self._closed

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- receiving ---------------------------------------------------------------------------
    def read(self, timeout_s: float) -> list[Sample | Frame]:
        """Wait up to ``timeout_s`` for input; return what parsed (maybe nothing)."""
        if not self.is_open:
            raise AcquisitionError(f"{self.describe()}: read() on a driver that is not open")
        out = self._recv(timeout_s)
        if out:
            self.counters.last_receive_ns = self.clock.now_ns()
        return out

    def describe(self) -> str:
        """``device (driver) at address``, for messages."""
        return f"{self.device} ({self.name}) at {self.address()}"

    # -- hooks -------------------------------------------------------------------------------
    @abstractmethod
    def address(self) -> str:
        """Where the device is, as configured (``udp://192.168.1.1:49152``)."""

    @abstractmethod
    def _open(self) -> None: ...

    @abstractmethod
    def _recv(self, timeout_s: float) -> list[Sample | Frame]: ...

    @abstractmethod
    def _close(self) -> None: ...

    def device_info(self) -> DeviceInfo:
        """What the device told about itself (serial, firmware), for the session metadata."""
        return DeviceInfo(driver=self.name, address=self.address())

    def attachments(self) -> dict[str, bytes]:
        """Calibration and settings as read from the device, by file name, for the session."""
        return {}

    def set_bias(self) -> None:
        """Zero the device's software bias, where it has one."""

    def notices(self) -> list[str]:
        """Facts about the stream to tell the operator once (not errors), new since the last
        call; the recorder adds them to its events."""
        return []


AnyDriver = Driver[DriverSettings]
"""A driver of any device, as the recorder holds it."""

_D = TypeVar("_D", bound=type[AnyDriver])

#: Driver classes by rig-configuration name.
DRIVERS: dict[str, type[AnyDriver]] = {}


def register_driver(cls: _D) -> _D:
    """Class decorator: add a driver to ``DRIVERS`` under its ``name``."""
    if cls.name in DRIVERS:
        raise AcquisitionError(f"driver name {cls.name!r} registered twice")
    DRIVERS[cls.name] = cls
    return cls


def driver_class(name: str) -> type[AnyDriver]:
    """The driver registered as ``name``; the error lists the known names."""
    try:
        return DRIVERS[name]
    except KeyError:
        known = ", ".join(sorted(DRIVERS)) or "none"
        raise AcquisitionError(f"no driver named {name!r} (known: {known})") from None
