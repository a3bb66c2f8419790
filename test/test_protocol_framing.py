"""Framing of the driver link: the CRC, COBS frames, and the streaming decoder under abuse."""
import random
from itertools import accumulate

import pytest
from crc import Calculator
from hypothesis import given, settings
from hypothesis import strategies as st

from motor_driver_bridge import framing
from motor_driver_bridge.framing import FrameDecoder, crc16, encode_frame

# derandomize: a CRC-16 lets about 1 in 65536 corrupted frames through, so a random run
# could (rarely) produce a real false accept; fixed examples keep the suite deterministic.
FUZZ = settings(max_examples=150, derandomize=True, deadline=None)

payloads = st.binary(min_size=framing.MIN_PAYLOAD, max_size=300)


def split_at(data: bytes, cuts: list[int]) -> list[bytes]:
    """data in chunks, cut at the given positions (taken modulo the length)."""
    points = sorted({c % (len(data) + 1) for c in cuts})
    edges = [0, *points, len(data)]
    return [data[a:b] for a, b in zip(edges, edges[1:])]


def feed_chunks(decoder: FrameDecoder, chunks) -> list[bytes]:
    return [payload for chunk in chunks for payload in decoder.feed(chunk)]


def segments_expected(data: bytes) -> int:
    """How many frames a decoder must account for: every complete non-empty segment, plus an
    unfinished one already too long."""
    *complete, tail = data.split(b"\x00")
    return sum(1 for s in complete if s) + (len(tail) > framing.MAX_ENCODED)


def test_crc_check_value():
    assert crc16(b"123456789") == 0x29B1
    assert framing.CRC16.value.polynomial == 0x1021
    assert framing.CRC16.value.init_value == 0xFFFF
    assert framing.CRC16.value.final_xor_value == 0
    assert not framing.CRC16.value.reverse_input and not framing.CRC16.value.reverse_output


@FUZZ
@given(st.binary(max_size=200))
def test_crc_agrees_with_an_independent_implementation(data):
    # the crc package's catalogue implementation is the reference
    assert crc16(data) == Calculator(framing.CRC16).checksum(data)


def test_frame_layout():
    payload = bytes([0x09, 0x00, 0x02, 0x01, 0x00, 0x00])
    wire = encode_frame(payload)
    assert wire.endswith(b"\x00") and wire.count(0) == 1
    assert wire.hex(" ") == "02 09 03 02 01 01 03 aa 9c 00"


def test_largest_frame_round_trips_and_one_more_byte_is_refused():
    payload = (bytes(range(1, 256)) * 5)[:framing.MAX_PAYLOAD]
    wire = encode_frame(payload)
    assert len(wire) <= framing.MAX_WIRE
    assert FrameDecoder().feed(wire) == [payload]
    with pytest.raises(ValueError):
        encode_frame(payload + b"\x01")


@FUZZ
@given(st.lists(payloads, min_size=1, max_size=6), st.lists(st.integers(0, 10_000), max_size=12))
def test_frames_split_anywhere_decode_in_order(frames, cuts):
    wire = b"".join(encode_frame(p) for p in frames)
    decoder = FrameDecoder()
    assert feed_chunks(decoder, split_at(wire, cuts)) == frames
    assert decoder.rejected == 0 and decoder.accepted == len(frames)


@FUZZ
@given(st.binary(max_size=3000), st.lists(st.integers(0, 10_000), max_size=8))
def test_random_bytes_are_all_accounted_for(data, cuts):
    decoder = FrameDecoder()
    chunked = feed_chunks(decoder, split_at(data, cuts))
    assert decoder.accepted + decoder.rejected == segments_expected(data)
    whole = FrameDecoder()
    assert whole.feed(data) == chunked
    assert whole.errors == decoder.errors


@FUZZ
@given(st.lists(payloads, min_size=2, max_size=5), st.data())
def test_truncated_frames_are_counted_and_the_next_frame_survives(frames, data):
    decoder = FrameDecoder()
    wire = b""
    for payload in frames:
        encoded = encode_frame(payload)[:-1]
        wire += encoded[:data.draw(st.integers(1, len(encoded) - 1))] + b"\x00"
    good = encode_frame(frames[0])
    assert decoder.feed(wire + good) == [frames[0]]
    assert decoder.rejected == len(frames)


@FUZZ
@given(st.lists(payloads, min_size=3, max_size=5, unique=True), st.data())
def test_a_bit_flip_loses_only_the_frames_it_touches(frames, data):
    encoded = [encode_frame(p) for p in frames]
    wire = bytearray(b"".join(encoded))
    bit = data.draw(st.integers(0, len(wire) * 8 - 1))
    wire[bit // 8] ^= 1 << (bit % 8)
    decoder = FrameDecoder()
    accepted = decoder.feed(bytes(wire))
    hit = next(i for i, end in enumerate(accumulate(map(len, encoded))) if bit // 8 < end)
    untouched = [p for i, p in enumerate(frames) if i not in (hit, hit + 1)]
    assert all(p in accepted for p in untouched)
    assert frames[hit] not in accepted
    assert all(p in frames for p in accepted)
    assert decoder.accepted + decoder.rejected == segments_expected(bytes(wire))


@FUZZ
@given(st.lists(payloads, min_size=3, max_size=5))
def test_frames_missing_their_delimiter_are_one_bad_frame(frames):
    # With init 0xFFFF the merged frame fails the CRC; with XMODEM's init 0 it would pass
    # whenever the first frame's last COBS run is short (the CRC register is 0 after a frame).
    merged = b"".join(encode_frame(p)[:-1] for p in frames[:-1]) + b"\x00"
    decoder = FrameDecoder()
    assert decoder.feed(merged + encode_frame(frames[-1])) == [frames[-1]]
    assert decoder.rejected == 1


def test_oversize_segment_is_counted_once_and_dropped_unbuffered():
    decoder = FrameDecoder()
    for _ in range(10):
        decoder.feed(b"\x55" * 1000)
    assert decoder.errors == {framing.OVERSIZE: 1}
    assert len(decoder._pending) == 0
    payload = bytes(range(1, 40))
    assert decoder.feed(b"\x00" + encode_frame(payload)) == [payload]
    assert decoder.errors == {framing.OVERSIZE: 1}


def test_each_reason_is_counted():
    decoder = FrameDecoder()
    good = encode_frame(bytes(range(1, 20)))
    bad_crc = bytearray(good)
    bad_crc[3] ^= 0x01
    decoder.feed(b"\x05\x01\x00")            # code byte promises more than there is
    decoder.feed(b"\x03\x01\x02\x00")        # valid COBS, but 2 bytes: no header and CRC
    decoder.feed(bytes(bad_crc))
    decoder.feed(b"\x00\x00\x00")            # empty segments are idle line, not errors
    assert decoder.errors == {framing.COBS_ERROR: 1, framing.TOO_SHORT: 1, framing.CRC_ERROR: 1}
    assert decoder.accepted == 0


def test_false_accepts_stay_at_the_crc_rate():
    """Corrupt 1 to 8 bytes (never to 0x00) of 3000 frames: a CRC-16 should let about
    3000 / 65536 of them through; more than a few means the checks are broken."""
    rng = random.Random(7)
    decoder = FrameDecoder()
    false_accepts = 0
    for _ in range(3000):
        payload = rng.randbytes(rng.randint(framing.MIN_PAYLOAD, 60))
        wire = bytearray(encode_frame(payload))
        for position in rng.sample(range(len(wire) - 1), rng.randint(1, min(8, len(wire) - 1))):
            wire[position] = rng.randint(1, 255)
        accepted = decoder.feed(bytes(wire))
        false_accepts += sum(1 for p in accepted if p != payload)
    assert false_accepts <= 3
    assert decoder.accepted + decoder.rejected == 3000
