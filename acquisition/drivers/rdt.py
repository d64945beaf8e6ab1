"""Codecs of the ATI Net F/T wire formats (``docs/protocols.md``): RDT over UDP, READCALINFO
over TCP, and the ``/netftapi2.xml`` settings page.

One small codec per record: a frozen dataclass with symmetric ``pack``/``unpack`` and its
layout written once as a ``struct`` format. Every field on the wire is big-endian. Decoding
untrusted bytes raises ``RdtDecodeError`` (an ``AcquisitionError`` and a ``ValueError``) that
names the record and what was wrong; the driver turns it into a count of rejected input.
"""

from __future__ import annotations

import struct
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import ClassVar, Self

from acquisition.errors import AcquisitionError
from schemas.ati import RDT_STATUS_ERROR_BIT

RDT_HEADER = 0x1234
"""First field of every RDT request and of the READCALINFO answer."""

RDT_PORT = 49152
CALIBRATION_PORT = 49151
MAX_BUFFER_SIZE = 40
"""``comrdtbsiz`` upper bound: records per buffered datagram."""
MAX_RATE_HZ = 7000
STATUS_ERROR_BIT = RDT_STATUS_ERROR_BIT
"""Status word bit 31: an error or a latched monitor condition (``schemas.ati``)."""


class RdtDecodeError(AcquisitionError, ValueError):
    """Bytes that are not the record they claim to be (size, header or field)."""


class RdtCommand(IntEnum):
    """``command`` of an RDT request."""

    STOP = 0x0000
    START_REALTIME = 0x0002
    START_BUFFERED = 0x0003
    START_MULTI_UNIT = 0x0004
    RESET_THRESHOLD_LATCH = 0x0041
    SET_SOFTWARE_BIAS = 0x0042


@dataclass(frozen=True)
class RdtRequest:
    """The 8-byte request a client sends to UDP 49152."""

    FORMAT: ClassVar[struct.Struct] = struct.Struct(
        ">"
        "H"  # header, always 0x1234
        "H"  # command (RdtCommand)
        "I"  # sample_count: records to send, 0 = until stopped
    )
    SIZE: ClassVar[int] = FORMAT.size

    command: int
    sample_count: int = 0

    def pack(self) -> bytes:
        """The request as sent on the wire."""
        return self.FORMAT.pack(RDT_HEADER, self.command, self.sample_count)

    @classmethod
    def unpack(cls, data: bytes) -> Self:
        """Parse a request; the header must be 0x1234 and the size 8 bytes."""
        if len(data) != cls.SIZE:
            raise RdtDecodeError(f"RDT request: {len(data)} bytes, expected {cls.SIZE}")
        header, command, count = cls.FORMAT.unpack(data)
        if header != RDT_HEADER:
            raise RdtDecodeError(f"RDT request: header 0x{header:04x}, expected 0x{RDT_HEADER:04x}")
        return cls(command, count)


@dataclass(frozen=True)
class RdtRecord:
    """One 36-byte RDT record: sequence numbers, status word and six counts."""

    FORMAT: ClassVar[struct.Struct] = struct.Struct(
        ">"
        "I"  # rdt_sequence: per record of this stream, from 1
        "I"  # ft_sequence: the sensor's internal sample counter
        "I"  # status: 0 healthy, bit 31 = error / latched monitor condition
        "6i"  # Fx Fy Fz Tx Ty Tz in counts (divide by counts-per-force / -torque)
    )
    SIZE: ClassVar[int] = FORMAT.size

    rdt_sequence: int
    ft_sequence: int
    status: int
    counts: tuple[int, int, int, int, int, int]

    def pack(self) -> bytes:
        """The record as sent on the wire."""
        return self.FORMAT.pack(self.rdt_sequence, self.ft_sequence, self.status, *self.counts)

    @classmethod
    def unpack(cls, data: bytes) -> Self:
        """Parse exactly one record."""
        if len(data) != cls.SIZE:
            raise RdtDecodeError(f"RDT record: {len(data)} bytes, expected {cls.SIZE}")
        rdt, ft, status, *counts = cls.FORMAT.unpack(data)
        return cls(
            rdt, ft, status, (counts[0], counts[1], counts[2], counts[3], counts[4], counts[5])
        )

    @property
    def is_error(self) -> bool:
        """Whether status bit 31 is set."""
        return bool(self.status & STATUS_ERROR_BIT)


def pack_datagram(records: list[RdtRecord]) -> bytes:
    """A datagram of records back to back (1 in real-time mode, ``comrdtbsiz`` if buffered)."""
    return b"".join(r.pack() for r in records)


RdtFields = tuple[int, int, int, int, int, int, int, int, int]
"""One record's fields as unpacked: rdt_sequence, ft_sequence, status, six counts."""


def unpack_fields(data: bytes) -> list[RdtFields]:
    """The records of an RDT datagram as field tuples (``RdtRecord.FORMAT`` order), checked as
    ``unpack_datagram`` checks them: for a reader of thousands of records a second."""
    size = RdtRecord.SIZE
    if not data or len(data) % size:
        raise RdtDecodeError(f"RDT datagram: {len(data)} bytes, not a non-zero multiple of {size}")
    n = len(data) // size
    if n > MAX_BUFFER_SIZE:
        raise RdtDecodeError(f"RDT datagram: {n} records, more than {MAX_BUFFER_SIZE}")
    fields: list[RdtFields] = list(RdtRecord.FORMAT.iter_unpack(data))
    return fields


def unpack_datagram(data: bytes) -> list[RdtRecord]:
    """Parse an RDT datagram: a non-empty multiple of 36 bytes, at most 40 records."""
    return [
        RdtRecord(rdt, ft, status, (c[0], c[1], c[2], c[3], c[4], c[5]))
        for rdt, ft, status, *c in unpack_fields(data)
    ]


@dataclass(frozen=True, slots=True)
class RecordRun:
    """The records of consecutive datagrams, each one step after the one before in both
    counters: what a healthy stream delivers between two reads."""

    records: list[RdtFields]
    rdt_sequence: list[int]
    ft_sequence: list[int]
    per_datagram: int
    """Records in each datagram (1 in real-time mode)."""


_MASK = 0xFFFFFFFF


def unpack_run(datagrams: Sequence[bytes]) -> RecordRun | None:
    """The records of ``datagrams`` as one ``RecordRun``, unpacked in one ``iter_unpack``, if
    every datagram is a valid one of the same size and both counters advance by exactly one
    (modulo 2³²) from each record to the next; ``None`` otherwise, and the caller takes the
    datagrams one at a time (``unpack_fields``) to find and count what is wrong."""
    if not datagrams:
        return None
    size = len(datagrams[0])
    per = size // RdtRecord.SIZE
    if not per or size % RdtRecord.SIZE or per > MAX_BUFFER_SIZE:
        return None
    if any(len(d) != size for d in datagrams):
        return None
    records: list[RdtFields] = list(RdtRecord.FORMAT.iter_unpack(b"".join(datagrams)))
    rdt = [r[0] for r in records]
    ft = [r[1] for r in records]
    rdt0, ft0 = rdt[0], ft[0]
    steps = range(len(records))
    if rdt != [(rdt0 + i) & _MASK for i in steps] or ft != [(ft0 + i) & _MASK for i in steps]:
        return None
    return RecordRun(records=records, rdt_sequence=rdt, ft_sequence=ft, per_datagram=per)


# -- TCP 49151: READCALINFO ------------------------------------------------------------------

#: Force unit codes of the READCALINFO answer.
FORCE_UNITS: dict[int, str] = {1: "lbf", 2: "N", 3: "klbf", 4: "kN", 5: "kgf", 6: "gf"}
#: Torque unit codes of the READCALINFO answer.
TORQUE_UNITS: dict[int, str] = {
    1: "lbf-in",
    2: "lbf-ft",
    3: "N-m",
    4: "N-mm",
    5: "kgf-cm",
    6: "kN-m",
}

#: Multiply a value in the named unit by this to get SI (N or N·m).
FORCE_TO_N: dict[str, float] = {
    "lbf": 4.4482216152605,
    "N": 1.0,
    "klbf": 4448.2216152605,
    "kN": 1000.0,
    "kgf": 9.80665,
    "gf": 0.00980665,
}
TORQUE_TO_NM: dict[str, float] = {
    "lbf-in": 0.1129848290276167,
    "lbf-ft": 1.3558179483314004,
    "N-m": 1.0,
    "Nm": 1.0,
    "N-mm": 0.001,
    "Nmm": 0.001,
    "kgf-cm": 0.0980665,
    "kN-m": 1000.0,
    "kNm": 1000.0,
}

READ_CAL_INFO = 1
"""First byte of the 20-byte calibration command."""


@dataclass(frozen=True)
class CalInfoRequest:
    """The 20-byte command sent to TCP 49151."""

    FORMAT: ClassVar[struct.Struct] = struct.Struct(
        ">"
        "B"  # command: 1 = READCALINFO
        "19x"  # reserved, zero
    )
    SIZE: ClassVar[int] = FORMAT.size

    command: int = READ_CAL_INFO

    def pack(self) -> bytes:
        """The command as sent on the wire."""
        return self.FORMAT.pack(self.command)

    @classmethod
    def unpack(cls, data: bytes) -> Self:
        """Parse a calibration command (the reserved bytes are not checked)."""
        if len(data) != cls.SIZE:
            raise RdtDecodeError(f"calibration command: {len(data)} bytes, expected {cls.SIZE}")
        (command,) = cls.FORMAT.unpack(data)
        return cls(command)


@dataclass(frozen=True)
class CalInfoResponse:
    """The 24-byte READCALINFO answer."""

    FORMAT: ClassVar[struct.Struct] = struct.Struct(
        ">"
        "H"  # header, always 0x1234
        "B"  # force_units code (FORCE_UNITS)
        "B"  # torque_units code (TORQUE_UNITS)
        "I"  # counts_per_force
        "I"  # counts_per_torque
        "6H"  # scale_factors, one per axis
    )
    SIZE: ClassVar[int] = FORMAT.size

    force_units: int
    torque_units: int
    counts_per_force: int
    counts_per_torque: int
    scale_factors: tuple[int, int, int, int, int, int] = (1, 1, 1, 1, 1, 1)

    def pack(self) -> bytes:
        """The answer as sent on the wire."""
        return self.FORMAT.pack(
            RDT_HEADER,
            self.force_units,
            self.torque_units,
            self.counts_per_force,
            self.counts_per_torque,
            *self.scale_factors,
        )

    @classmethod
    def unpack(cls, data: bytes) -> Self:
        """Parse an answer; header 0x1234, non-zero counts and known unit codes are required."""
        if len(data) != cls.SIZE:
            raise RdtDecodeError(f"READCALINFO answer: {len(data)} bytes, expected {cls.SIZE}")
        header, fu, tu, cpf, cpt, *sf = cls.FORMAT.unpack(data)
        if header != RDT_HEADER:
            raise RdtDecodeError(
                f"READCALINFO answer: header 0x{header:04x}, expected 0x{RDT_HEADER:04x}"
            )
        if fu not in FORCE_UNITS or tu not in TORQUE_UNITS:
            raise RdtDecodeError(f"READCALINFO answer: unknown unit codes force={fu} torque={tu}")
        if cpf == 0 or cpt == 0:
            raise RdtDecodeError("READCALINFO answer: counts per force/torque is zero")
        return cls(fu, tu, cpf, cpt, (sf[0], sf[1], sf[2], sf[3], sf[4], sf[5]))

    @property
    def force_unit(self) -> str:
        """Force unit name (``N``, ``lbf``, ...)."""
        return FORCE_UNITS[self.force_units]

    @property
    def torque_unit(self) -> str:
        """Torque unit name (``N-m``, ``lbf-in``, ...)."""
        return TORQUE_UNITS[self.torque_units]


# -- HTTP: /netftapi2.xml ---------------------------------------------------------------------

#: XML element names of the settings page, in one place. ``serial`` and ``firmware``
#: are *unverified* element names.
XML_TAGS: dict[str, str] = {
    "counts_per_force": "cfgcpf",
    "counts_per_torque": "cfgcpt",
    "force_unit": "scfgfu",
    "torque_unit": "scfgtu",
    "product": "prodname",
    "rate_hz": "comrdtrate",
    "buffer_size": "comrdtbsiz",
    "bias": "setbias",
    "serial": "setserial",
    "firmware": "setfwver",
}


@dataclass(frozen=True)
class NetFTConfig:
    """What ``/netftapi2.xml`` tells: calibration, units, RDT rate and buffer size, identity."""

    counts_per_force: int
    counts_per_torque: int
    rate_hz: int
    buffer_size: int
    force_unit: str = "N"
    torque_unit: str = "Nm"
    product: str = ""
    serial: str = ""
    firmware: str = ""
    bias: tuple[int, ...] = field(default=(0, 0, 0, 0, 0, 0))

    def pack(self) -> bytes:
        """The settings page as the device serves it (one flat ``<netft>`` element)."""
        root = ET.Element("netft")
        values = {
            "counts_per_force": str(self.counts_per_force),
            "counts_per_torque": str(self.counts_per_torque),
            "force_unit": self.force_unit,
            "torque_unit": self.torque_unit,
            "product": self.product,
            "rate_hz": str(self.rate_hz),
            "buffer_size": str(self.buffer_size),
            "bias": ";".join(str(b) for b in self.bias),
            "serial": self.serial,
            "firmware": self.firmware,
        }
        for key, tag in XML_TAGS.items():
            ET.SubElement(root, tag).text = values[key]
        body = ET.tostring(root, encoding="unicode")
        return ('<?xml version="1.0" encoding="utf-8"?>\n' + body).encode("utf-8")

    @classmethod
    def unpack(cls, data: bytes) -> Self:
        """Parse the settings page; unknown elements are ignored, missing required ones raise."""
        try:
            root = ET.fromstring(data)
        except ET.ParseError as exc:
            raise RdtDecodeError(f"netftapi2.xml: not XML: {exc}") from exc
        except (LookupError, ValueError) as exc:
            # An unknown or unusable encoding in the XML declaration (``encoding="utf-9"``).
            raise RdtDecodeError(f"netftapi2.xml: unreadable encoding: {exc}") from exc
        if root.tag != "netft":
            raise RdtDecodeError(f"netftapi2.xml: root element <{root.tag}>, expected <netft>")
        text: dict[str, str] = {}
        for key, tag in XML_TAGS.items():
            node = root.find(tag)
            if node is not None:
                text[key] = (node.text or "").strip()

        def integer(key: str, lo: int, hi: int) -> int:
            if key not in text:
                raise RdtDecodeError(f"netftapi2.xml: missing <{XML_TAGS[key]}>")
            try:
                value = int(text[key])
            except ValueError:
                raise RdtDecodeError(
                    f"netftapi2.xml: <{XML_TAGS[key]}> is {text[key]!r}, not an integer"
                ) from None
            if not lo <= value <= hi:
                raise RdtDecodeError(
                    f"netftapi2.xml: <{XML_TAGS[key]}> = {value} outside [{lo}, {hi}]"
                )
            return value

        bias: tuple[int, ...] = (0, 0, 0, 0, 0, 0)
        if text.get("bias"):
            try:
                bias = tuple(int(v) for v in text["bias"].split(";") if v.strip())
            except ValueError:
                raise RdtDecodeError(f"netftapi2.xml: <setbias> is {text['bias']!r}") from None
        return cls(
            counts_per_force=integer("counts_per_force", 1, 2**32 - 1),
            counts_per_torque=integer("counts_per_torque", 1, 2**32 - 1),
            rate_hz=integer("rate_hz", 1, MAX_RATE_HZ),
            buffer_size=integer("buffer_size", 1, MAX_BUFFER_SIZE),
            force_unit=text.get("force_unit") or "N",
            torque_unit=text.get("torque_unit") or "Nm",
            product=text.get("product", ""),
            serial=text.get("serial", ""),
            firmware=text.get("firmware", ""),
            bias=bias,
        )


def force_scale_to_n(unit: str) -> float:
    """Factor from the device's force unit to N; raises ``RdtDecodeError`` for unknown units."""
    try:
        return FORCE_TO_N[unit]
    except KeyError:
        raise RdtDecodeError(f"unknown force unit {unit!r}") from None


def torque_scale_to_nm(unit: str) -> float:
    """Factor from the device's torque unit to N·m; raises ``RdtDecodeError`` for unknown units."""
    try:
        return TORQUE_TO_NM[unit]
    except KeyError:
        raise RdtDecodeError(f"unknown torque unit {unit!r}") from None
