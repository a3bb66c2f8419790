"""The planner node's loop without ROS: chunks in, due setpoint chunks out, underruns to rest."""
import numpy as np
import pytest

from machine_models.config import load_machine
from motion_planner.ingest.moves import MoveBatch
from motion_planner.setpoint_schedule import SetpointSchedule
from motion_planner.trapezoid import PlannerSettings, SetpointSampler, TrapezoidPlanner


@pytest.fixture(scope="module")
def machine():
    return load_machine("corexy_printer")


def square(n_moves, start=(0.05, 0.05)):
    corners = np.array([[0.0, 0.0], [0.02, 0.0], [0.02, 0.02], [0.0, 0.02]])
    xy = np.array(start) + corners[np.arange(n_moves + 1) % 4]
    vertices = np.zeros((n_moves + 1, 4))
    vertices[:, :2] = xy
    return MoveBatch.from_arrays(vertices[:-1], vertices[1:], np.full(n_moves, 0.1),
                                 line=np.arange(1, n_moves + 1))


def schedule_for(machine, buffer_size=16):
    planner = TrapezoidPlanner(machine, PlannerSettings(buffer_size=buffer_size))
    return SetpointSchedule(planner, SetpointSampler(machine, 0.001), chunk_samples=50)


def drain(schedule, lead_s=0.2, step_s=0.01, limit_s=60.0):
    chunks, t = [], 0.0
    while schedule.progress.end_time_s is None and t < limit_s:
        schedule.plan(t, lead_s)
        while (chunk := schedule.next_chunk(t, lead_s)) is not None:
            chunks.append(chunk)
        t += step_s
    return chunks


def test_chunks_are_contiguous_and_released_within_the_lead(machine):
    schedule = schedule_for(machine)
    schedule.offer(0, square(40), end_of_job=True)
    chunks = drain(schedule)
    starts = np.array([c.start_time_s for c in chunks])
    assert np.allclose(np.diff(starts), 0.05)
    assert chunks[-1].end_of_job
    assert schedule.progress.underruns == 0
    assert schedule.line_at(starts[3] + 0.001) == chunks[3].line[1]


def test_chunks_out_of_order_are_an_error(machine):
    schedule = schedule_for(machine)
    schedule.offer(0, square(4), end_of_job=False)
    with pytest.raises(ValueError, match="arrived, expected 1"):
        schedule.offer(2, square(4), end_of_job=False)


def test_a_chunk_sent_again_is_dropped_and_the_path_is_planned_once(machine):
    schedule = schedule_for(machine)
    assert schedule.offer(0, square(40), end_of_job=False)
    assert not schedule.offer(0, square(40), end_of_job=False)      # the ingest's resend
    assert schedule.offer(1, square(40), end_of_job=True)
    assert not schedule.offer(1, square(40), end_of_job=True)
    chunks = drain(schedule)
    once = schedule_for(machine)
    once.offer(0, square(40), end_of_job=False)
    once.offer(1, square(40), end_of_job=True)
    assert sum(len(c.line) for c in chunks) == sum(len(c.line) for c in drain(once))


def test_a_starved_planner_stops_at_rest_then_continues(machine):
    """The second chunk of the path arrives late: the planner brings the machine to rest at the
    end of what it has, counts an underrun, and the rest of the job starts from rest."""
    schedule = schedule_for(machine, buffer_size=64)
    first = square(8)
    schedule.offer(0, first, end_of_job=False)
    chunks = drain(schedule, limit_s=3.0)
    assert schedule.progress.underruns == 1
    # The sample at the stop itself waits for the next block (it may still be a junction), so
    # the last one out is one interval before rest: within one interval's worth of acceleration.
    last = chunks[-1]
    peak_accel = max(np.max(np.abs(c.accelerations)) for c in chunks)
    assert np.all(np.abs(last.velocities[-1]) <= peak_accel * last.interval_s)
    second = square(8)
    schedule.offer(1, second, end_of_job=True)
    more = drain(schedule)
    assert more[-1].end_of_job
    velocities = np.vstack([c.velocities for c in chunks + more])
    speed_limit = machine.limits.actuator_max_velocity_rad_s[:2]
    assert np.all(np.abs(velocities[:, :2]) <= speed_limit * (1 + 1e-9))
