"""Operating a job in the stream control (motion_planner.stopping.StreamControl), without ROS:
pause -> hold -> resume runs to the job's end as the bridges' link accepts it, an underrun
leaves rest samples instead of a gap, and a rest at the end of the released plan (a program
pause point) pauses and resumes from where it is."""
import numpy as np
import pytest

from motion_planner.setpoint_schedule import SampleChunk
from motion_planner.stopping import PAUSED, RUNNING, StreamControl

INTERVAL = 0.001
SPEED = 0.2          # rad/s of both actuators while cruising
DECEL = 20.0         # rad/s^2 into the rest at the plan's end


def _line_chunk(start_s: float, n: int, end_of_job=False) -> SampleChunk:
    t = start_s + np.arange(n) * INTERVAL
    pos = np.stack([SPEED * t, -SPEED * t], 1)
    vel = np.tile([SPEED, -SPEED], (n, 1))
    return SampleChunk(start_s, INTERVAL, pos, vel, np.zeros_like(vel), pos.copy(),
                       np.full(n, 3, np.uint32), end_of_job)


def _decelerating_chunk(start_s: float) -> SampleChunk:
    """From cruise at start_s to rest at start_s + SPEED / DECEL, the rest sample excluded (the
    sampler keeps the sample at a plan's end for the next piece)."""
    duration = SPEED / DECEL
    n = round(duration / INTERVAL)
    u = np.arange(n) * INTERVAL
    s = SPEED * start_s + SPEED * u - 0.5 * DECEL * u ** 2
    v = SPEED - DECEL * u
    pos, vel = np.stack([s, -s], 1), np.stack([v, -v], 1)
    acc = np.tile([-DECEL, DECEL], (n, 1))
    return SampleChunk(start_s, INTERVAL, pos, vel, acc, pos.copy(), np.full(n, 4, np.uint32), False)


def _accepted(outs):
    """The bridges' rules (motor_driver_bridge/link.py): a plain chunk continues exactly where
    the stream ends, a replacement starts within what was sent, nothing follows the stream's
    end but a replacement (the stream still runs on the driver). Returns the executed samples (index -> position, velocity)."""
    samples, sent_until, ended = {}, None, False
    for out in outs:
        k0 = round(out.start_s / INTERVAL)
        assert not ended or out.replace, f"a chunk at sample {k0} after the stream's end"
        if out.replace:
            assert sent_until is not None and k0 <= sent_until, "a replacement outside what was sent"
            samples = {k: v for k, v in samples.items() if k < k0}
        elif sent_until is not None:
            assert k0 == sent_until, f"chunk at sample {k0}, the stream continues at {sent_until}"
        for i in range(len(out.chunk)):
            samples[k0 + i] = (out.chunk.positions[i], out.chunk.velocities[i])
        sent_until = k0 + len(out.chunk)
        ended = out.chunk.end_of_job
    keys = sorted(samples)
    assert keys == list(range(keys[0], keys[-1] + 1)), "the executed stream has a gap"
    return (np.array([samples[k][0] for k in keys]), np.array([samples[k][1] for k in keys]), ended)


def _release_until(control, plan_until_s, outs, now=None):
    t = control.released.end_time_s or 0.0
    while t < plan_until_s - 1e-9:
        n = min(50, round((plan_until_s - t) / INTERVAL))
        outs.append(control.release(_line_chunk(t, n, end_of_job=t + n * INTERVAL >= plan_until_s - 1e-9
                                                 and plan_until_s >= 3.0), now))
        t = outs[-1].chunk.end_time_s


def test_pause_hold_resume_runs_to_the_end_as_the_bridges_accept_it():
    control = StreamControl(INTERVAL, stop_time_s=0.15, latency_s=0.08)
    outs = []
    _release_until(control, 1.5, outs)
    outs += control.halt(0.5, end_job=False)
    for now in np.arange(0.5, 3.0, 0.01):
        outs += control.hold_more(now, lead_s=1.0, chunk_samples=50)
    outs += control.resume(3.0)
    assert not any(o.chunk.end_of_job for o in outs), "a resume must not end the stream"
    # the plan goes on after what was released before the pause, shifted by the pause
    t = control.released.end_time_s
    while t < 3.0 - 1e-9:
        outs.append(control.release(_line_chunk(t, 50, end_of_job=t + 0.05 >= 3.0 - 1e-9)))
        t = outs[-1].chunk.end_time_s
    positions, velocities, ended = _accepted(outs)
    assert ended
    assert np.abs(velocities).max() <= SPEED + 1e-9
    step = np.abs(np.diff(positions, axis=0)).max()
    assert step <= SPEED * INTERVAL * 1.01, "a jump in the executed stream"
    assert positions[-1][0] == pytest.approx(SPEED * (3.0 - INTERVAL), abs=1e-9), "the whole plan ran"
    assert np.all(velocities[round(0.8 / INTERVAL):round(3.0 / INTERVAL)] == 0.0), "held while paused"


def test_a_pause_replaces_as_promptly_as_a_halt_and_a_resume_from_start_latency_on():
    """A feed hold is a stop: it replaces from latency_s on, not from the (longer) start latency
    that a resume, which has no deadline, waits for."""
    control = StreamControl(INTERVAL, stop_time_s=0.15, latency_s=0.08, start_latency_s=0.25)
    outs = []
    _release_until(control, 1.5, outs)
    stop = control.halt(0.5, end_job=False)
    assert len(stop) == 1 and stop[0].replace
    assert stop[0].start_s == pytest.approx(0.58)
    for now in np.arange(0.5, 1.0, 0.01):
        control.hold_more(now, lead_s=1.0, chunk_samples=50)
    start = control.resume(1.0)
    assert start[0].replace and start[0].start_s == pytest.approx(1.25)


def test_a_pause_during_the_last_chunks_resumes_to_the_job_end():
    control = StreamControl(INTERVAL, stop_time_s=0.15, latency_s=0.08)
    outs = []
    _release_until(control, 3.0, outs)          # the job's end is released already
    outs += control.halt(2.5, end_job=False)
    for now in np.arange(2.5, 4.0, 0.01):
        outs += control.hold_more(now, lead_s=1.0, chunk_samples=50)
    outs += control.resume(4.0)
    positions, _, ended = _accepted(outs)
    assert ended and positions[-1][0] == pytest.approx(SPEED * (3.0 - INTERVAL), abs=1e-9)


def test_an_underrun_at_rest_holds_then_the_late_plan_goes_on_without_a_gap():
    control = StreamControl(INTERVAL, stop_time_s=0.15, latency_s=0.08)
    outs = []
    _release_until(control, 1.0, outs)
    outs.append(control.release(_decelerating_chunk(1.0)))    # the planner flushed to rest
    rest_end = control.released.end_time_s
    for now in np.arange(0.0, 2.0, 0.01):                    # the path arrives only at 2 s
        outs += control.underrun(now, lead_s=1.0, chunk_samples=50)
    assert control.resting and control.plan_time(2.0) == pytest.approx(rest_end)
    late = _line_chunk(rest_end, 50)
    late.positions -= late.positions[0] - outs[-1].chunk.positions[-1]   # it starts at the rest
    outs.append(control.release(late, 2.0))
    assert outs[-1].replace and outs[-1].start_s == pytest.approx(2.08)
    positions, velocities, _ = _accepted(outs)
    assert np.abs(np.diff(positions, axis=0)).max() <= SPEED * INTERVAL * 1.01
    assert np.all(velocities[round(1.2 / INTERVAL):round(2.08 / INTERVAL)] == 0.0)
    assert not control.resting and control.mode == RUNNING


def test_an_underrun_while_moving_stops_on_the_path_and_resumes_by_itself():
    control = StreamControl(INTERVAL, stop_time_s=0.15, latency_s=0.08)
    outs = []
    _release_until(control, 1.0, outs)
    for now in np.arange(0.7, 1.5, 0.01):
        outs += control.underrun(now, lead_s=1.0, chunk_samples=50)
        outs += control.hold_more(now, lead_s=1.0, chunk_samples=50)
    assert control.mode == PAUSED and control.starved
    outs += control.resume(1.5)
    outs.append(control.release(_line_chunk(1.0, 50)))
    positions, velocities, _ = _accepted(outs)
    assert np.abs(velocities).max() <= SPEED + 1e-9
    assert np.abs(np.diff(positions, axis=0)).max() <= SPEED * INTERVAL * 1.01
    assert positions[-1][0] == pytest.approx(SPEED * (1.05 - INTERVAL), abs=1e-9)


def test_a_pause_point_rest_pauses_and_resumes_where_it_is():
    """The ingest holds the path back after a pause point: the plan rests there (resting), the
    job goes PAUSED, and after the resume the rest of the path starts from that rest."""
    control = StreamControl(INTERVAL, stop_time_s=0.15, latency_s=0.08)
    outs = []
    _release_until(control, 1.0, outs)
    outs.append(control.release(_decelerating_chunk(1.0)))
    for now in np.arange(0.5, 1.5, 0.01):
        outs += control.underrun(now, lead_s=1.0, chunk_samples=50)
    assert control.resting
    assert control.halt(1.5, end_job=False) == []              # PAUSED: it is at rest already
    for now in np.arange(1.5, 5.0, 0.01):
        outs += control.hold_more(now, lead_s=1.0, chunk_samples=50)
    assert control.resume(5.0) == [] and control.resting and control.mode == RUNNING
    after = _line_chunk(control.released.end_time_s, 50, end_of_job=True)
    after.positions -= after.positions[0] - outs[-1].chunk.positions[-1]
    outs.append(control.release(after, 5.0))
    positions, velocities, ended = _accepted(outs)
    assert ended and outs[-1].replace and outs[-1].start_s == pytest.approx(5.08)
    assert np.abs(np.diff(positions, axis=0)).max() <= SPEED * INTERVAL * 1.01


def test_cancel_while_resting_ends_at_the_rest():
    control = StreamControl(INTERVAL)
    outs = []
    _release_until(control, 1.0, outs)
    outs.append(control.release(_decelerating_chunk(1.0)))
    for now in np.arange(0.9, 1.3, 0.01):
        outs += control.underrun(now, lead_s=0.3, chunk_samples=50)
    end = control.halt(1.3, end_job=True)
    assert len(end) == 1 and end[0].chunk.end_of_job and end[0].replace
    positions, velocities, ended = _accepted(outs + end)
    assert ended and np.all(velocities[-1] == 0.0) and np.allclose(positions[-1], outs[-1].chunk.positions[-1])
    assert control.mode == "stopped" and control.finished(control.sent_until_s)


def test_a_rest_begins_where_the_plan_ends_and_a_path_soon_after_goes_on_from_it():
    """The hold is queued before the machine reaches the plan's end: the job's time goes on until
    it gets there (the ingest judges a pause point by it); a chunk that comes meanwhile starts
    start_latency_s after it came, replacing the rest samples queued from there."""
    control = StreamControl(INTERVAL, stop_time_s=0.15, latency_s=0.08, start_latency_s=0.25)
    outs = []
    _release_until(control, 1.0, outs)
    outs.append(control.release(_decelerating_chunk(1.0)))
    rest_end = control.released.end_time_s
    outs += control.underrun(rest_end - 0.2, lead_s=1.0, chunk_samples=50)
    assert control.resting and outs[-1].start_s > rest_end
    assert control.plan_time(rest_end - 0.2) == pytest.approx(rest_end - 0.2)
    assert control.plan_time(rest_end + 0.5) == pytest.approx(rest_end)
    soon = _line_chunk(rest_end, 50)
    soon.positions -= soon.positions[0] - outs[-1].chunk.positions[-1]
    outs.append(control.release(soon, rest_end - 0.15))
    assert outs[-1].replace and outs[-1].start_s == pytest.approx(rest_end + 0.1)
    assert control.shift_s == pytest.approx(0.1)
    _accepted(outs)


PAUSE_PROGRAM = """G21
G90
G0 X20 Y20 F6000
G1 X80 Y20 F6000
G1 X80 Y60
M600
G1 X20 Y60
G1 X20 Y100
"""


def test_a_pause_point_rests_at_its_stop_row_and_the_job_goes_on_to_its_end(tmp_path):
    """The trapezoid planner under the schedule and the stream control, as the planner node runs
    them, with the path held back after M600 (as the ingest does): the machine rests exactly at
    the stop row's position; after the resume the rest of the path follows from that rest, and
    the stream ends once, at the job's end, as the bridges' link accepts it."""
    from machine_models.config import load_machine
    from motion_planner import ingest, planners
    from motion_planner.job_stream import chunks
    from motion_planner.program_points import ProgramPoints
    from motion_planner.setpoint_schedule import SetpointSchedule
    from motion_planner.trapezoid.limits import to_actuators

    machine = load_machine("corexy_printer")
    job = tmp_path / "pause.gcode"
    job.write_text(PAUSE_PROGRAM)
    check = ingest.validate_job(str(job), machine)
    points = ProgramPoints.from_check(check.pauses, check.feed_overrides, "pause.gcode", True)
    parts = list(chunks(ingest.iter_moves(str(job), machine), 200, points))
    assert parts[0].pause is not None and parts[0].pause.line == 6
    planner, sampler = planners.load_planner("trapezoid", machine, {"sample_interval_s": INTERVAL})
    schedule = SetpointSchedule(planner, sampler, 50)
    control = StreamControl(INTERVAL, stop_time_s=0.15, latency_s=0.08, start_latency_s=0.25)
    lead, outs, now = 1.0, [], -1.0
    schedule.offer(0, parts[0].moves, parts[0].end_of_job)

    def cycle(now):
        schedule.plan(None if control.sent_until_s is None else control.plan_time(now), lead, 0.01)
        if control.mode != RUNNING:
            outs.extend(control.hold_more(now, lead, 50))
            return
        while (chunk := schedule.next_chunk(control.plan_time(now), lead)) is not None:
            outs.append(control.release(chunk, now))
        outs.extend(control.underrun(now, lead, 50))

    while not (control.resting and control.plan_time(now) >= schedule.progress.planned_time_s):
        cycle(now)
        now += 0.01
        assert now < 5.0, "the plan never came to rest at the pause point"
    outs.extend(control.halt(now, end_job=False))           # the ingest: PAUSED
    for _ in range(100):
        cycle(now)
        now += 0.01
    outs.extend(control.resume(now))                          # the operator: resume
    for part in parts[1:]:
        schedule.offer(part.sequence, part.moves, part.end_of_job)
    while not control.job_end_released:
        cycle(now)
        now += 0.01
        assert now < 15.0, "the job did not reach its end"
    positions, velocities, ended = _accepted(outs)
    assert ended
    stop_row = to_actuators(machine, np.array([[0.080, 0.060, 0.0, 0.0]]))[0]
    resting = np.all(velocities == 0.0, axis=1)
    held = positions[resting & (np.arange(len(positions)) > 100)]
    assert np.allclose(held[0], stop_row, atol=1e-3), "held at the stop row (within 5 um on the belts)"
    end = to_actuators(machine, np.array([[0.020, 0.100, 0.0, 0.0]]))[0]
    assert np.allclose(positions[-1], end, atol=1e-9)
    reach = np.maximum(np.abs(velocities[1:]), np.abs(velocities[:-1])) * INTERVAL
    assert (np.abs(np.diff(positions, axis=0)) - reach).max() <= 5e-3
