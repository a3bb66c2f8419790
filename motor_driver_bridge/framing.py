"""Byte framing of the driver link: CRC-16/CCITT-FALSE, then COBS, then a 0x00 delimiter.

A payload (header + body, docs/driver-protocol.md section 2) goes on the wire as
COBS(payload + crc16(payload) little-endian) + b"\\x00". FrameDecoder takes the received bytes
in chunks of any size and returns the payloads whose CRC checks; every other non-empty
delimited segment is counted once, by reason, and dropped.
"""
from __future__ import annotations

import binascii
from collections import Counter

from cobs import cobs
from crc import Crc16

# CRC-16/CCITT-FALSE (catalogue name CRC-16/IBM-3740): poly 0x1021, init 0xFFFF,
# no reflection, xorout 0x0000; check value over b"123456789" is 0x29B1.
# The crc package names the parameters (and the tests check against its Calculator); the
# checksum itself is the standard library's C implementation of the same CRC, about 60x faster
# than the pure-Python package: 1 kHz telemetry from four drivers needs that.
CRC16 = Crc16.IBM_3740
_INIT = 0xFFFF

DELIMITER = b"\x00"
CRC_SIZE = 2
HEADER_SIZE = 6
MIN_PAYLOAD = HEADER_SIZE            # header, no body (CRC not included)
MAX_FRAME = 1024                     # decoded bytes: header + body + CRC
MAX_PAYLOAD = MAX_FRAME - CRC_SIZE   # header + body
# COBS adds one byte per started 254-byte run; the delimiter is one more on the wire.
MAX_ENCODED = MAX_FRAME + (MAX_FRAME + 253) // 254
MAX_WIRE = MAX_ENCODED + 1

# Reasons a segment is rejected here; protocol.MessageDecoder adds the last two.
COBS_ERROR = "cobs"
CRC_ERROR = "crc"
TOO_SHORT = "too_short"
OVERSIZE = "oversize"
UNKNOWN_TYPE = "unknown_type"
BAD_LENGTH = "bad_length"
REJECT_REASONS = (COBS_ERROR, CRC_ERROR, TOO_SHORT, OVERSIZE, UNKNOWN_TYPE, BAD_LENGTH)


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of data."""
    return binascii.crc_hqx(bytes(data), _INIT)


def encode_frame(payload: bytes) -> bytes:
    """Wire bytes of one payload: COBS(payload + CRC) followed by the delimiter."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    framed = bytes(payload) + crc16(payload).to_bytes(CRC_SIZE, "little")
    return cobs.encode(framed) + DELIMITER


def check_segment(segment: bytes) -> tuple[bytes | None, str | None]:
    """(payload, None) for a good delimited segment, else (None, reason)."""
    if len(segment) > MAX_ENCODED:
        return None, OVERSIZE
    try:
        framed = cobs.decode(segment)
    except cobs.DecodeError:
        return None, COBS_ERROR
    if len(framed) < MIN_PAYLOAD + CRC_SIZE:
        return None, TOO_SHORT
    payload, received = framed[:-CRC_SIZE], framed[-CRC_SIZE:]
    if crc16(payload) != int.from_bytes(received, "little"):
        return None, CRC_ERROR
    return payload, None


class FrameDecoder:
    """Streaming decoder: feed() any chunks, get back the payloads that passed COBS and CRC.

    A segment longer than a maximal frame is counted as oversize as soon as it is seen and the
    rest of it, up to the next delimiter, is discarded without being buffered.
    """

    def __init__(self, errors: Counter | None = None):
        self.errors = Counter() if errors is None else errors
        self.accepted = 0
        self._pending = bytearray()
        self._discarding = False

    @property
    def rejected(self) -> int:
        return sum(self.errors.values())

    def reject(self, reason: str) -> None:
        self.errors[reason] += 1

    def feed(self, data: bytes) -> list[bytes]:
        payloads = []
        pieces = bytes(data).split(DELIMITER)
        for piece in pieces[:-1]:
            self._append(piece)
            if self._pending and not self._discarding:
                payloads.extend(self._check(bytes(self._pending)))
            self._pending.clear()
            self._discarding = False
        self._append(pieces[-1])
        return payloads

    def _append(self, piece: bytes) -> None:
        """Add piece to the pending segment unless that makes it oversize."""
        if self._discarding:
            return
        self._pending += piece
        if len(self._pending) > MAX_ENCODED:
            self.reject(OVERSIZE)
            self._pending.clear()
            self._discarding = True

    def _check(self, segment: bytes) -> list[bytes]:
        payload, reason = check_segment(segment)
        if reason is not None:
            self.reject(reason)
            return []
        self.accepted += 1
        return [payload]
