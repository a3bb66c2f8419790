"""Setpoint sampling: continuity across chunks and streams, the end at rest, dwells, actuator
mapping through the kinematics, analytic values, and the measured junction overshoot."""
import math

import numpy as np
import pytest

from machine_fixtures import hand_limits_machine
from motion_planner.ingest.moves import MoveBatch
from motion_planner.setpoint_schedule import SampleChunk
from motion_planner.trapezoid import (PlannerSettings, SetpointSampler, TrapezoidPlanner, plan_moves,
                                      sample_blocks)
from motion_planner.trapezoid.limits import replace_limits

DT = 0.001


@pytest.fixture(scope="module")
def machine():
    return hand_limits_machine("corexy_printer")


def polyline(points, feed, **extra):
    points = np.asarray(points, float)
    return MoveBatch.from_arrays(points[:-1], points[1:], np.broadcast_to(feed, len(points) - 1), **extra)


ZIGZAG = [[0.0, 0.0, 0.0, 0.0], [0.04, 0.0, 0.0, 0.002], [0.04, 0.03, 0.0, 0.0035],
          [0.01, 0.01, 0.001, 0.005], [0.01, 0.01, 0.001, 0.0042], [0.05, 0.05, 0.001, 0.0042]]


def zigzag_job():
    return polyline(ZIGZAG, [0.1, 0.1, 0.15, 0.03, np.inf], rapid=[0, 0, 0, 0, 1],
                    dwell=[0.0, 0.0, 0.25, 0.0, 0.0], line=[10, 11, 12, 13, 14])


def join(chunks):
    return {name: np.concatenate([getattr(c, name) for c in chunks]) for name in SampleChunk.ARRAYS}


def test_chunks_of_any_size_and_streamed_blocks_give_the_same_samples(machine):
    batch = zigzag_job()
    whole = join(list(sample_blocks(machine, plan_moves(machine, [batch]), DT)))
    planner, sampler = TrapezoidPlanner(machine, PlannerSettings(buffer_size=2)), SetpointSampler(machine, DT)
    rng, chunks = np.random.default_rng(0), []
    for i in range(len(batch)):
        planner.add(batch.slice(i, i + 1))
        sampler.add(planner.pop_final())
        while (chunk := sampler.take(int(rng.integers(1, 400)))) is not None:
            assert chunk.start_time_s == pytest.approx(sum(len(c) for c in chunks) * DT, abs=1e-12)
            chunks.append(chunk)
    planner.finish()
    sampler.add(planner.pop_final())
    while (chunk := sampler.take(int(rng.integers(1, 400)))) is not None:
        chunks.append(chunk)
    assert sampler.done and chunks[-1].end_of_job and not any(c.end_of_job for c in chunks[:-1])
    streamed = join(chunks)
    for name, values in whole.items():
        np.testing.assert_allclose(streamed[name], values, rtol=1e-9, atol=1e-12)


def test_job_ends_at_rest_at_its_last_point_on_the_first_sample_after_the_end(machine):
    blocks = plan_moves(machine, [zigzag_job()])
    samples = join(list(sample_blocks(machine, blocks, DT)))
    assert len(samples["line"]) == math.ceil(blocks.duration.sum() / DT) + 1
    np.testing.assert_allclose(samples["axis_positions"][-1], ZIGZAG[-1], atol=1e-15)
    assert not samples["velocities"][-1].any() and not samples["accelerations"][-1].any()
    np.testing.assert_allclose(samples["axis_positions"][0], ZIGZAG[0], atol=1e-15)


def test_dwell_holds_still_with_line_zero(machine):
    blocks = plan_moves(machine, [zigzag_job()])
    begin = np.concatenate([[0.0], np.cumsum(blocks.duration)])
    samples = join(list(sample_blocks(machine, blocks, DT)))
    times = np.arange(len(samples["line"])) * DT
    dwelling = (times >= begin[2] + blocks.motion_time[2]) & (times < begin[3])
    assert dwelling.sum() == pytest.approx(0.25 / DT, abs=1)
    assert np.all(samples["line"][dwelling] == 0)
    assert np.ptp(samples["positions"][dwelling], axis=0).max() == 0.0
    moving = (times > 0) & (times < begin[2] + blocks.motion_time[2])
    assert set(samples["line"][moving]) == {10, 11, 12}


def test_actuator_values_are_the_inverse_kinematics_of_the_axis_values(machine):
    chunk = next(sample_blocks(machine, plan_moves(machine, [zigzag_job()]), DT))
    matrix = machine.kinematic_params.matrix
    np.testing.assert_allclose(chunk.positions, chunk.axis_positions @ matrix.T, rtol=1e-12, atol=1e-12)
    assert chunk.positions.dtype == np.float64


def test_analytic_velocity_and_acceleration_match_differences_inside_phases(machine):
    """Inside a phase (away from its ends) central differences of positions equal the
    analytic values: positions are exact quadratics of time there."""
    blocks = plan_moves(machine, [polyline([[0, 0, 0, 0], [0.05, 0.02, 0, 0.001]], 0.1)])
    chunk = next(sample_blocks(machine, blocks, DT))
    p, v, a = chunk.positions, chunk.velocities, chunk.accelerations
    mid_v = (p[2:] - p[:-2]) / (2 * DT)
    mid_a = (p[2:] - 2 * p[1:-1] + p[:-2]) / DT ** 2
    bounds = np.cumsum([blocks.t_accel[0], blocks.t_cruise[0], blocks.t_decel[0]])
    times = chunk.times[1:-1]
    inside = np.min(np.abs(times[:, None] - np.concatenate([[0.0], bounds])[None, :]), axis=1) > 1.5 * DT
    scale = np.abs(a).max()
    np.testing.assert_allclose(mid_v[inside], v[1:-1][inside], atol=1e-9 * np.abs(v).max())
    np.testing.assert_allclose(mid_a[inside], a[1:-1][inside], atol=1e-5 * scale)


def test_a_job_without_moves_is_one_sample_at_rest_at_the_start(machine):
    sampler = SetpointSampler(machine, DT)
    assert sampler.next_time_s is None and sampler.take(10) is None
    planner = TrapezoidPlanner(machine)
    planner.finish()
    sampler.add(planner.pop_final())
    chunk = sampler.take(10)
    assert len(chunk) == 1 and chunk.end_of_job and sampler.done
    np.testing.assert_array_equal(chunk.axis_positions[0], machine.start_position_m)


def test_samples_wait_for_the_block_after_the_last_known_one(machine):
    """A sample at the very end of the known blocks belongs to the next block: not yet."""
    planner, sampler = TrapezoidPlanner(machine), SetpointSampler(machine, DT)
    planner.add(zigzag_job())
    blocks = planner.pop_final()
    sampler.add(blocks)
    known = blocks.duration.sum()
    assert sampler.available() == math.ceil(known / DT - 1e-12)
    assert (sampler.available() - 1) * DT < known


def test_junction_overshoot_of_differenced_accelerations_is_measured(machine, record_property):
    """A junction-deviation corner changes direction instantly at v_j, so second differences of
    sampled positions see a jump of v_j over one interval, far above the axis limit that the
    analytic accelerations keep. Measured on right-angle corners of a cartesian-limited
    machine at the 1 ms sample interval; the ratio is recorded as a test property."""
    square = replace_limits(machine, actuator_max_velocity_rad_s=np.zeros(4))
    points = [[0, 0, 0, 0], [0.03, 0, 0, 0], [0.03, 0.03, 0, 0], [0, 0.03, 0, 0], [0, 0, 0, 0]]
    blocks = plan_moves(square, [polyline(points, 0.1)])
    corner_speed = blocks.v_exit[0]
    chunks = list(sample_blocks(square, blocks, DT))
    x = np.concatenate([c.axis_positions for c in chunks])[:, :2]
    limit = square.limits.max_accel_m_s2[:2]
    differenced = np.abs(x[2:] - 2 * x[1:-1] + x[:-2]) / DT ** 2
    ratio = float((differenced / limit).max())
    axis_acc = np.concatenate([c.accelerations for c in chunks]) @ np.linalg.inv(square.kinematic_params.matrix).T
    analytic_ratio = float((np.abs(axis_acc[:, :2]) / limit).max())
    record_property("junction_overshoot_ratio", ratio)
    print(f"junction overshoot: differenced/limit = {ratio:.2f} at v_j = {corner_speed * 1e3:.2f} mm/s, "
          f"analytic/limit = {analytic_ratio:.3f}")
    # the jump v_j lands within two second differences, so the peak lies between these bounds
    predicted = corner_speed / DT / limit.min()
    assert 0.5 * predicted <= ratio <= predicted + 1.0
    assert ratio > 1.0 and analytic_ratio == pytest.approx(1.0, rel=1e-9)
