"""Point trajectories: CSV and JSON files, and arrays from the nav_msgs/Path adapter."""
import json

import numpy as np
import pytest
from test_ingest_support import assert_contiguous, check, located, machine, machine_starting_at, moves, only_error

from motion_planner import ingest


def test_csv_with_header_and_feeds(tmp_path):
    batch = moves(tmp_path, "x, y, z, feed_m_s\n0.01, 0.02, 0, 0.05\n0.03,0.02,0.001,0.1\n", name="p.csv")
    assert batch.end[:, :3].tolist() == [[0.01, 0.02, 0.0], [0.03, 0.02, 0.001]]
    assert batch.feed.tolist() == [0.05, 0.1] and batch.line.tolist() == [2, 3]
    assert not batch.rapid.any()
    assert_contiguous(batch, start=[0, 0, 0, 0])


def test_csv_without_header_uses_the_default_feed(tmp_path):
    batch = moves(tmp_path, "1e-3,0,0\n\n2e-3,0,0\n", name="p.csv", point_feed_m_s=0.02)
    assert batch.feed.tolist() == [0.02, 0.02] and batch.line.tolist() == [1, 3]


def test_csv_repeated_points_are_dropped(tmp_path):
    batch = moves(tmp_path, "0,0,0,0.1\n0.01,0,0,0.1\n0.01,0,0,0.1\n0.02,0,0,0.1\n", name="p.csv")
    assert batch.line.tolist() == [2, 4]


def test_csv_starts_from_the_machine_start(tmp_path):
    printer = machine_starting_at("corexy_printer", [0.1, 0.1, 0.0, 0.003])
    batch = moves(tmp_path, "0.11,0.1,0,0.1\n", name="p.csv", machine=printer)
    assert batch.start[0].tolist() == [0.1, 0.1, 0.0, 0.003] and batch.end[0, 3] == 0.003


def test_csv_streams_in_batches(tmp_path):
    rows = "".join(f"{i * 1e-4},0,0,0.01\n" for i in range(1, 101))
    path = tmp_path / "p.csv"
    path.write_text(rows)
    batches = list(ingest.iter_moves(str(path), None, ingest.IngestOptions(batch_size=30)))
    assert [len(b) for b in batches] == [30, 30, 30, 10]
    assert np.array_equal(batches[1].start[0], batches[0].end[-1])


@pytest.mark.parametrize("text, where, message", [
    ("x,y,z\n0,0,abc\n", (2, 5, "abc"), "not a finite number"),
    ("0,0,nan,0.1\n", (1, 5, "nan"), "not a finite number"),
    ("0,0,1_0,0.1\n", (1, 5, "1_0"), "not a finite number"),
    ("0,0,0,0.1\n0,0\n", (2, 1, "0"), "2 fields"),
    ("0, 0, 0.001\n", (1, 7, ""), "no feed"),
    ("0,0,0.001,0\n", (1, 11, "0.0"), "feed must be > 0"),
    ("a,b,c\n", (1, 1, "a"), "header must name"),
    ("0,0.5,0,0.1\n", (1, 3, "0.5"), "outside the work volume"),
    ("0,0,0,0.1\x07\n", (1, 10, ""), "non-text byte"),
])
def test_csv_errors_are_located(tmp_path, text, where, message):
    error = only_error(tmp_path, text, name="p.csv", machine=machine("corexy_printer"))
    assert located(error) == where and message in error.message


def test_json_with_default_and_per_point_feeds(tmp_path):
    document = {"points": [[0.01, 0, 0], [0.02, 0, 0, 0.2]], "feed_m_s": 0.05}
    batch = moves(tmp_path, json.dumps(document, indent=1), name="p.json")
    assert batch.feed.tolist() == [0.05, 0.2]
    assert batch.end[:, 0].tolist() == [0.01, 0.02]


def test_json_lines_are_those_of_the_points(tmp_path):
    text = '{\n  "feed_m_s": 0.1,\n  "points": [\n    [0.01, 0, 0],\n    [0.02, 0, 0]\n  ]\n}\n'
    assert moves(tmp_path, text, name="p.json").line.tolist() == [4, 5]


@pytest.mark.parametrize("text, where, message", [
    ('{"points": [[0, 0, 0],\n  [0, 0]], "feed_m_s": 1}', (2, 3, "[0, 0]"), "a point is"),
    ('{"points": [[0, 0, NaN]], "feed_m_s": 1}', (1, 13, "[0, 0, NaN]"), "finite"),
    ('{"points": [[0, 0, true]], "feed_m_s": 1}', (1, 13, "[0, 0, true]"), "a point is"),
    ('{"points": [[0, 0, 0]]}', (1, 13, ""), "no feed"),
    ('{"points": [], "feed_m_s": -1}', (1, 28, "-1"), "feed_m_s must be"),
    ('{"points": [], "speed": 1}', (1, 25, "speed"), "unknown key"),
    ('{"points": [[0, 0, 0]]\n,,}', (2, 2, ""), "JSON: Expecting"),
    ('[[0, 0, 0]]', (1, 1, ""), 'holds an object'),
    ('{"points": [[0.5, 0, 0, 1]]}', (1, 13, "0.5"), "outside the work volume"),
])
def test_json_errors_are_located(tmp_path, text, where, message):
    error = only_error(tmp_path, text, name="p.json", machine=machine("corexy_printer"))
    assert located(error) == where and message in error.message


def test_points_array_to_moves():
    positions = np.array([[0.01, 0, 0], [0.01, 0, 0], [0.02, 0.01, 0]])
    batches = ingest.moves_from_points(positions, 0.05, machine("corexy_printer"))
    batch = batches[0]
    assert len(batches) == 1 and batch.line.tolist() == [1, 3]
    assert batch.feed.tolist() == [0.05, 0.05]
    assert_contiguous(batch, start=[0, 0, 0, 0])


def test_points_array_with_per_point_feeds_and_batches():
    positions = np.column_stack([np.linspace(0.001, 0.1, 50), np.zeros(50), np.zeros(50)])
    batches = ingest.moves_from_points(positions, np.full(50, 0.02), None, ingest.IngestOptions(batch_size=20))
    assert [len(b) for b in batches] == [20, 20, 10]
    assert np.array_equal(batches[2].start[0], batches[1].end[-1])


def test_points_array_errors_name_point_and_coordinate():
    positions = [[0.0, 0.0, 0.0], [0.0, np.nan, 0.0], [0.5, 0.0, 0.0]]
    with pytest.raises(ingest.JobError) as raised:
        ingest.moves_from_points(positions, [0.1, 0.1, 0.0], machine("corexy_printer"))
    assert [(e.line, e.column) for e in raised.value.errors] == [(2, 2), (3, 4), (3, 1)]


@pytest.mark.parametrize("positions", [[[0.0, 0.0]], [[[0.0, 0.0, 0.0]]], [["a", 0, 0]]])
def test_points_array_of_the_wrong_shape_is_refused(positions):
    with pytest.raises(ingest.JobError, match=r"\(n, 3\) array"):
        ingest.moves_from_points(positions, 0.1)


def test_no_points_is_no_moves():
    assert ingest.moves_from_points(np.zeros((0, 3)), 0.1) == []


def test_point_file_check_summary(tmp_path):
    result = check(tmp_path, "0.03,0.04,0,0.1\n", name="p.csv")
    assert result.ok and result.path_length_m == pytest.approx(0.05)
    assert result.bounds_m == [[0.0, 0.0, 0.0], [0.03, 0.04, 0.0]] and result.line_count == 1
