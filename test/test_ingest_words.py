"""The G-code tokenizer: words, columns, comments, checksums, and located lexical errors."""
from functools import reduce
from operator import xor

import pytest

from motion_planner.ingest.codes import m_owns_rest
from motion_planner.ingest.errors import ErrorLog
from motion_planner.ingest.words import Tokenizer


def tokenize(text):
    log = ErrorLog("t.gcode")
    words = Tokenizer(log, m_owns_rest("reprap")).words(text, 7)
    return words, log.errors


def summary(text):
    words, errors = tokenize(text)
    assert not errors, [str(e) for e in errors]
    return [(w.letter, w.value, w.column) for w in words]


def with_checksum(line):
    return f"{line}*{reduce(xor, line.encode(), 0)}"


def test_compact_and_spaced_words_read_alike():
    assert summary("g1x10y-2.5") == [("G", 1.0, 1), ("X", 10.0, 3), ("Y", -2.5, 6)]
    assert summary("G1 X 10  Y.5") == [("G", 1.0, 1), ("X", 10.0, 4), ("Y", 0.5, 10)]
    assert summary("G01 X+3.") == [("G", 1.0, 1), ("X", 3.0, 5)]


def test_comments_are_dropped_wherever_they_stand():
    assert summary("G17 G2 (270 360) I0 J7 ; tail") == [
        ("G", 17.0, 1), ("G", 2.0, 5), ("I", 0.0, 18), ("J", 7.0, 21)]
    assert summary("(msg,note axis positions)") == []
    assert summary("; only a comment") == []


def test_letters_without_numbers_are_flag_words():
    assert summary("G28 X Y") == [("G", 28.0, 1), ("X", None, 5), ("Y", None, 7)]


def test_reprap_m_codes_take_the_rest_of_the_line_unread():
    words, errors = tokenize('M862.3 P "MINI" ; printer model check')
    assert not errors and len(words) == 1 and words[0].rest == 'P "MINI"'
    words, errors = tokenize("M486 A3DBenchy.stl")
    assert not errors and words[0].rest == "A3DBenchy.stl"


def test_linuxcnc_m_codes_share_their_line():
    assert summary("S3500 M3 F16.0") == [("S", 3500.0, 1), ("M", 3.0, 7), ("F", 16.0, 10)]


def test_a_g_word_in_m_code_parameters_is_an_error_not_a_silent_skip():
    _, errors = tokenize("M104 S200 G1 X5")
    assert [(e.line, e.column, e.word) for e in errors] == [(7, 11, "G1")]


def test_good_checksum_passes_and_bad_checksum_is_located():
    line = with_checksum("N10 G1 X5")
    assert summary(line) == [("N", 10.0, 1), ("G", 1.0, 5), ("X", 5.0, 8)]
    bad = line[:-1] + str((int(line[-1]) + 1) % 10)
    _, errors = tokenize(bad)
    assert [(e.column, e.word) for e in errors] == [(10, bad[9:])]
    assert "bad checksum" in errors[0].message


def test_checksum_on_an_m_code_line_is_verified_too():
    assert not tokenize(with_checksum("N3 M104 S200"))[1]
    assert tokenize("N3 M104 S200*1")[1][0].column == 13


@pytest.mark.parametrize("text, column, word, message", [
    ("G1 X1.2.3", 4, "X1.2.3", "malformed number"),
    ("G1 X-", 4, "X-", "malformed number after X"),
    ("G1 Xabc Y1", 4, "Xabc", "malformed number after X"),
    ("G1 X1e5", 4, "X1e5", "exponent notation"),
    ("G1 XNaN", 4, "XNaN", "malformed number after X"),
    ("G1 X" + "9" * 400, 4, "X" + "9" * 400, "number out of range"),
    ("G1 X#1", 5, "#1", "parameters (#)"),
    ("G1 X[1+2]", 5, "[1+2]", "expressions ([ ])"),
    ("o100 sub", 1, "o100", "O-word"),
    ("G1 X1 (unclosed", 7, "(", "not closed"),
    ("G1 (a (b) c) X1", 7, "(", "nested comment"),
    ("G1 X1 @", 7, "@", "unexpected character"),
    ("G1 5", 4, "5", "number without a letter"),
    ("GET_POSITION", 1, "GET_POSITION", "unknown command"),
    ("G1 X1\x00", 6, "\\x00", "non-text byte 0x00"),
    ("G1 X1 \udc9f", 7, "\udc9f", "non-text byte 0x9f"),
    ("G1 X1*", 6, "*", "malformed checksum"),
])
def test_lexical_errors_are_located(text, column, word, message):
    words, errors = tokenize(text)
    assert words is None
    assert [(e.line, e.column, e.word) for e in errors] == [(7, column, word)]
    assert message in errors[0].message


def test_every_bad_chunk_of_a_line_is_reported():
    _, errors = tokenize("G1 X1.2.3 Y#2 Z[3]")
    assert [(e.column, e.word) for e in errors] == [(4, "X1.2.3"), (12, "#2"), (16, "[3]")]


def test_undecodable_bytes_inside_comments_are_tolerated():
    assert summary("G1 X1 ; caf\udce9") == [("G", 1.0, 1), ("X", 1.0, 4)]
    assert summary("(\udce9) G1") == [("G", 1.0, 5)]
