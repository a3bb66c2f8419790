"""Property tests: whatever the bytes, the ingest answers with located errors or valid moves,
never with another exception, and both passes agree on whether the job is valid."""
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_ingest_support import assert_errors_located, concatenate, machine

from motion_planner import ingest

SETTINGS = settings(max_examples=200, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

VALID = b"""G21 G90 M83
G92 E0
G1 X10 Y10 F1200
G1 X20 Y10.5 E1.25 ; extrude
G2 X30 Y10.5 I5 J0 E0.5
G3 X20 Y10.5 R5
G1 Z2 F300
G0 X50 Y50
G4 P100
N7 G1 X60*81
M104 S200
G17 G2 X60 Y50 I-5 J0 Z3
G91
G1 X-10 Y-10
M2
"""

WORDS = st.sampled_from([
    "G0", "G1", "G2", "G3", "G4", "G17", "G18", "G19", "G20", "G21", "G28", "G90", "G91", "G92",
    "G64", "G43", "G80", "M0", "M2", "M82", "M83", "M104", "M204", "M600", "T0", "S100", "N1",
    "X", "Y", "Z", "E", "F", "I", "J", "K", "R", "P", "X-1", "Y.5", "Z1e3", "F0", "F600", "I5",
    "J-5", "R-5", "R0", "P0.5", "(", ")", "(msg,x)", ";", "*", "*12", "#1", "[1]", "%", "/",
    "o100", "\t", " ", "\n", "\x00", "1.2.3", "é", "\udcff", "X1e", "E-", "G1.5", "M862.3 P\"X\"",
])
NUMBERS = st.floats(min_value=-500, max_value=500, allow_nan=False).map(lambda v: f"{v:.3f}")
SOUP = st.lists(st.one_of(WORDS, st.tuples(st.sampled_from("XYZEFIJKRP"), NUMBERS).map("".join)),
                max_size=60).map(lambda words: " ".join(words).encode("utf-8", "surrogateescape"))


def mutate(data: bytes, edits) -> bytes:
    out = bytearray(data)
    for position, action, byte in edits:
        if not out:
            out.append(byte)
            continue
        index = position % len(out)
        if action == 0:
            out[index] = byte
        elif action == 1:
            out.insert(index, byte)
        else:
            del out[index]
    return bytes(out)


MUTATED = st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 2), st.integers(0, 255)),
                   min_size=1, max_size=8).map(lambda edits: mutate(VALID, edits))
MACHINES = st.sampled_from([None, "corexy_printer", "cartesian_mill"])


def both_passes(tmp_path, data: bytes, machine_name, name="fuzz.gcode"):
    path = tmp_path / name
    path.write_bytes(data)
    config = machine(machine_name) if machine_name else None
    options = ingest.IngestOptions(batch_size=16, homing="start")
    result = ingest.validate_job(str(path), config, options)
    assert_errors_located(result, path)
    try:
        moves = concatenate(ingest.iter_moves(str(path), config, options))
    except ingest.JobError as error:
        # pass 1 may move its first outside-the-volume error to the front, saying whether the
        # program fits the machine; where pass 2 stopped, pass 1 found the same errors
        def where(errors):
            return {(e.line, e.column, e.word) for e in errors}
        assert not result.ok and where(error.errors) <= where(result.errors)
        return result
    assert result.ok, "pass 2 ran a job pass 1 refused"
    assert len(moves) == result.move_count
    assert np.all(np.isfinite(moves.start)) and np.all(np.isfinite(moves.end))
    assert np.array_equal(moves.start[1:], moves.end[:-1])
    return result


@SETTINGS
@given(data=st.binary(max_size=400), machine_name=MACHINES)
def test_random_bytes(tmp_path, data, machine_name):
    both_passes(tmp_path, data, machine_name)


@SETTINGS
@given(data=SOUP, machine_name=MACHINES)
def test_word_soup(tmp_path, data, machine_name):
    both_passes(tmp_path, data, machine_name, name="soup.ngc")


@SETTINGS
@given(data=MUTATED, machine_name=MACHINES)
def test_mutations_of_a_valid_file(tmp_path, data, machine_name):
    both_passes(tmp_path, data, machine_name)


@SETTINGS
@given(data=st.binary(max_size=300), name=st.sampled_from(["fuzz.csv", "fuzz.json"]))
def test_random_point_files(tmp_path, data, name):
    both_passes(tmp_path, data, "corexy_printer", name=name)


def test_the_valid_seed_is_valid(tmp_path):
    assert both_passes(tmp_path, VALID, "corexy_printer").ok
