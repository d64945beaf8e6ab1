"""Checksums of the records MCAP reads without checking: metadata and attachments.

MCAP gives a metadata record no CRC, so the writer adds a ``crc32`` key to each (the CRC-32 of
the record's other keys and values, ``metadata_crc``). An attachment carries a CRC-32 in its
record, which the MCAP library writes but skips on reading; ``attachment_crc_problem`` checks it.
Files written before the ``crc32`` key existed (or with a zero attachment CRC) read as "not
checked", never as damaged.
"""

from __future__ import annotations

import struct
import zlib

from sessions.records import Buffer

METADATA_CRC_KEY = "crc32"
"""The metadata key holding the CRC-32 (8 hex digits) of the record's other keys and values."""


def metadata_crc(values: dict[str, str]) -> str:
    """CRC-32 of a metadata map without its ``crc32`` key: keys sorted, each key and value
    UTF-8 encoded and NUL-terminated, so the same map always gives the same CRC."""
    crc = 0
    for key in sorted(values):
        if key != METADATA_CRC_KEY:
            crc = zlib.crc32(key.encode() + b"\0" + values[key].encode() + b"\0", crc)
    return f"{crc:08x}"


def with_crc(values: dict[str, str]) -> dict[str, str]:
    """``values`` plus its ``crc32`` key."""
    return {**values, METADATA_CRC_KEY: metadata_crc(values)}


def metadata_crc_problem(name: str, values: dict[str, str]) -> str | None:
    """Why metadata record ``name`` fails its ``crc32`` key, or None (matches, or no key)."""
    stored = values.get(METADATA_CRC_KEY)
    if stored is None:
        return None  # written before the key existed: not checked
    actual = metadata_crc(values)
    if stored.lower() != actual:
        return f"metadata record {name!r}: crc32 {stored} stored, {actual} computed"
    return None


def attachment_crc_problem(name: str, buf: Buffer, body: int, end: int) -> str | None:
    """Why the attachment ``name`` whose record body is ``buf[body:end]`` fails its CRC, or None.

    The CRC is the record's last 4 bytes, over everything before it; 0 means none was written.
    """
    if end - body < 4:
        return f"attachment {name!r}: record too short for its CRC"
    (stored,) = struct.unpack_from("<I", buf, end - 4)
    if stored == 0:
        return None
    actual = zlib.crc32(buf[body : end - 4])
    if actual != stored:
        return f"attachment {name!r}: CRC {stored:08x} stored, {actual:08x} computed"
    return None
