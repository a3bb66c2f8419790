import numpy as np
import pytest

from motion_planner.ingest.moves import MoveBatch
from motion_planner.job_stream import chunks
from motion_planner.trajectory_messages import from_message, to_message


def polyline_batches(total, batch_size):
    vertices = np.cumsum(np.ones((total + 1, 4)) * [0.001, 0.002, 0.0, 0.0001], axis=0)
    moves = MoveBatch.from_arrays(vertices[:-1], vertices[1:], np.full(total, 0.05),
                                  line=np.arange(1, total + 1))
    return [moves.slice(i, i + batch_size) for i in range(0, total, batch_size)]


def test_chunks_keep_every_move_in_order():
    out = list(chunks(polyline_batches(1000, 77), 200))
    assert [len(c.moves) for c in out] == [200] * 5
    lines = np.concatenate([c.moves.line for c in out])
    assert np.array_equal(lines, np.arange(1, 1001))


def test_last_chunk_carries_end_of_job():
    out = list(chunks(polyline_batches(450, 100), 200))
    assert [(c.sequence, len(c.moves), c.end_of_job) for c in out] == [
        (0, 200, False), (1, 200, False), (2, 50, True)]


def test_job_without_moves_still_ends():
    out = list(chunks([], 200))
    assert len(out) == 1 and out[0].end_of_job and len(out[0].moves) == 0


@pytest.mark.parametrize("axes", [("x", "y", "z", "e"), ("x", "y", "z")])
def test_trajectory_message_round_trip(axes):
    moves = polyline_batches(10, 10)[0]
    if "e" not in axes:
        moves.start[:, 3] = moves.end[:, 3] = 0.0
    moves.rapid[3] = True
    moves.feed[3] = np.inf
    moves.dwell[5] = 0.25
    moves.current_scale[:] = 0.5
    message = to_message(moves, "job", 7, True, axes)
    assert message.sequence == 7 and message.end_of_job
    assert len(message.points) == 11 * len(axes)
    back = from_message(message)
    for original, restored in zip(moves.fields(), back.fields()):
        assert np.array_equal(original, restored)


def test_inconsistent_trajectory_message_is_refused():
    message = to_message(polyline_batches(4, 4)[0], "job", 0, False, ("x", "y", "z", "e"))
    message.points = message.points[:-1]
    with pytest.raises(ValueError, match="point values"):
        from_message(message)
