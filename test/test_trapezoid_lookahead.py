"""Bounded streaming look-ahead: equal to a one-block-at-a-time GRBL buffer, ends at rest with
any buffer size, keeps every limit, and does not depend on how the moves are batched."""
import numpy as np
import pytest

from machine_fixtures import hand_limits_machine
from motion_planner.ingest.moves import MoveBatch
from motion_planner.trapezoid import Blocks, PlannerSettings, TrapezoidPlanner, plan_moves, sample_blocks
from motion_planner.trapezoid.limits import to_actuators

ACCEL = 3.0  # x acceleration of corexy_printer


@pytest.fixture(scope="module")
def machine():
    return hand_limits_machine("corexy_printer")


def collinear_job(rng, n):
    """Moves along +x with random lengths and feeds: every junction is capped by the slower
    feed only, and short moves make the reverse pass reach far back. Some moves dwell."""
    lengths = rng.choice([2e-5, 3e-4, 2e-3, 0.03], n)
    feeds = rng.choice([0.01, 0.05, 0.1, 0.25], n)
    dwell = np.where(rng.random(n) < 0.03, 0.1, 0.0)
    x = np.concatenate([[0.0], np.cumsum(lengths)])
    points = np.zeros((n + 1, 4))
    points[:, 0] = x
    return MoveBatch.from_arrays(points[:-1], points[1:], feeds, dwell=dwell, line=np.arange(1, n + 1))


def reference_speeds2(batch, buffer_size):
    """Junction speeds squared of a GRBL buffer fed one block at a time in plain Python: when
    full the oldest block is released with the current plan, the tail planned to end at rest."""
    lengths = (batch.end[:, 0] - batch.start[:, 0]).tolist()
    feeds2 = (batch.feed ** 2).tolist()
    caps = [0.0] + [0.0 if batch.dwell[j - 1] > 0 else min(feeds2[j - 1], feeds2[j])
                    for j in range(1, len(lengths))]
    final, buffer = [0.0], []

    def plan():
        speeds = [final[-1]] + [0.0] * len(buffer)
        for i in range(len(buffer) - 1, 0, -1):  # reverse pass from rest at the tail
            speeds[i] = min(caps[buffer[i]], speeds[i + 1] + 2 * ACCEL * lengths[buffer[i]])
        for i in range(1, len(buffer) + 1):      # forward pass from the fixed entry
            speeds[i] = min(speeds[i], speeds[i - 1] + 2 * ACCEL * lengths[buffer[i - 1]])
        return speeds

    for j in range(len(lengths)):
        if len(buffer) == buffer_size:
            final.append(plan()[1])
            buffer.pop(0)
        buffer.append(j)
    final.extend(plan()[1:])
    return np.array(final)


def planned_speeds2(blocks: Blocks):
    return np.append(blocks.v_entry, blocks.v_exit[-1]) ** 2


@pytest.mark.parametrize("buffer_size", [1, 2, 3, 8, 33])
def test_equals_a_grbl_buffer_fed_one_block_at_a_time(machine, buffer_size):
    batch = collinear_job(np.random.default_rng(buffer_size), 400)
    blocks = plan_moves(machine, [batch], PlannerSettings(buffer_size=buffer_size))
    np.testing.assert_allclose(planned_speeds2(blocks), reference_speeds2(batch, buffer_size),
                               rtol=1e-9, atol=1e-14)


def test_a_larger_buffer_is_never_slower(machine):
    batch = collinear_job(np.random.default_rng(7), 600)
    times = [plan_moves(machine, [batch], PlannerSettings(buffer_size=n)).duration.sum()
             for n in (1, 2, 4, 16, 64, 1024)]
    assert all(later <= earlier * (1 + 1e-12) for earlier, later in zip(times, times[1:]))
    assert times[-1] < times[0]


def mixed_job(rng, n):
    """Random xy(z) moves with extrusion, retracts (e only), rapids, dwells and stops."""
    steps = rng.normal(size=(n, 4)) * [4e-3, 4e-3, 1e-4, 0.0]
    steps[:, 3] = np.abs(steps[:, :2]).sum(axis=1) * 0.04
    retract = rng.random(n) < 0.05
    steps[retract, :3] = 0.0
    steps[retract, 3] = rng.choice([-8e-4, 8e-4], retract.sum())
    steps[rng.random(n) < 0.01] = 0.0  # zero-length stops
    points = 0.1 + np.concatenate([np.zeros((1, 4)), np.cumsum(steps, axis=0)])
    rapid = (rng.random(n) < 0.1) & ~retract
    feed = np.where(rapid, np.inf, rng.choice([0.02, 0.06, 0.15, 0.4], n))
    dwell = np.where(rng.random(n) < 0.01, 0.2, 0.0)
    return MoveBatch.from_arrays(points[:-1], points[1:], feed, rapid=rapid, dwell=dwell,
                                 line=np.arange(1, n + 1))


def assert_within_limits(machine, blocks: Blocks, batch: MoveBatch):
    limits, tol = machine.limits, 1 + 1e-9
    unit = blocks.unit
    assert np.all(blocks.v_peak[:, None] * np.abs(unit) <= limits.max_velocity_m_s * tol)
    assert np.all(blocks.accel[:, None] * np.abs(unit) <= limits.max_accel_m_s2 * tol)
    rates = np.abs(to_actuators(machine, unit)) * blocks.v_peak[:, None]
    bounded = limits.actuator_max_velocity_rad_s > 0
    assert np.all(rates[:, bounded] <= limits.actuator_max_velocity_rad_s[bounded] * tol)
    feed = np.where(batch.rapid, limits.rapid_velocity_m_s, batch.feed)
    assert np.all(blocks.v_peak <= feed * tol)
    assert np.all(np.maximum(blocks.v_entry, blocks.v_exit) <= blocks.v_peak * tol)
    reach = 2 * blocks.accel * blocks.length
    assert np.all(blocks.v_exit ** 2 <= blocks.v_entry ** 2 + reach + 1e-12)
    assert np.all(blocks.v_entry ** 2 <= blocks.v_exit ** 2 + reach + 1e-12)
    ramps = (blocks.v_entry + blocks.v_peak) / 2 * blocks.t_accel + (blocks.v_exit + blocks.v_peak) / 2 * blocks.t_decel
    np.testing.assert_allclose(ramps + blocks.v_peak * blocks.t_cruise, blocks.length, rtol=1e-9, atol=1e-15)
    np.testing.assert_array_equal(blocks.v_exit[:-1], blocks.v_entry[1:])
    assert np.all(blocks.v_exit[blocks.dwell > 0] == 0.0)


@pytest.mark.parametrize("buffer_size", [1, 2, 5, 64])
def test_any_buffer_ends_at_rest_within_limits(machine, buffer_size):
    batch = mixed_job(np.random.default_rng(buffer_size), 3000)
    blocks = plan_moves(machine, [batch], PlannerSettings(buffer_size=buffer_size))
    assert len(blocks) == len(batch) and blocks.end_of_job
    assert blocks.v_entry[0] == 0.0 and blocks.v_exit[-1] == 0.0
    assert_within_limits(machine, blocks, batch)


def test_sampled_mixed_job_keeps_axis_and_actuator_limits(machine):
    """Analytic per-axis velocities and accelerations of every 1 ms sample, and actuator
    velocities (CoreXY motors), stay within their limits."""
    batch = mixed_job(np.random.default_rng(5), 1500)
    chunks = list(sample_blocks(machine, plan_moves(machine, [batch], PlannerSettings(buffer_size=4))))
    inverse = np.linalg.inv(machine.kinematic_params.matrix).T
    velocity = np.concatenate([c.velocities for c in chunks])
    accel = np.concatenate([c.accelerations for c in chunks]) @ inverse
    limits, tol = machine.limits, 1 + 1e-9
    assert np.all(np.abs(velocity @ inverse) <= limits.max_velocity_m_s * tol)
    assert np.all(np.abs(accel) <= limits.max_accel_m_s2 * tol)
    assert np.all(np.abs(velocity) <= limits.actuator_max_velocity_rad_s * tol)
    assert np.abs(accel).max(axis=0)[:2] == pytest.approx(limits.max_accel_m_s2[:2], rel=1e-9)


def stream(machine, batch, cuts, buffer_size, rng):
    """Feed the batch cut at `cuts`, popping at random moments; also checks the buffer bound."""
    planner = TrapezoidPlanner(machine, PlannerSettings(buffer_size=buffer_size))
    parts = []
    for begin, stop in zip(cuts[:-1], cuts[1:]):
        planner.add(batch.slice(begin, stop))
        assert planner.pending < buffer_size
        if rng.random() < 0.5:
            parts.append(planner.pop_final())
    planner.finish()
    parts.append(planner.pop_final())
    assert planner.done
    return Blocks.concatenate(parts)


@pytest.mark.parametrize("buffer_size", [3, 64])
def test_streaming_equals_one_batch(machine, buffer_size):
    rng = np.random.default_rng(11)
    batch = mixed_job(rng, 2000)
    whole = plan_moves(machine, [batch], PlannerSettings(buffer_size=buffer_size))
    cuts = np.unique(np.concatenate([[0, len(batch)], rng.integers(0, len(batch), 150)]))
    streamed = stream(machine, batch, cuts, buffer_size, rng)
    one_by_one = stream(machine, batch, np.arange(len(batch) + 1), buffer_size, rng)
    for other in (streamed, one_by_one):
        for name in ("v_entry", "v_peak", "v_exit", "t_accel", "t_cruise", "t_decel"):
            np.testing.assert_allclose(getattr(other, name), getattr(whole, name), rtol=1e-9, atol=1e-12)
        np.testing.assert_array_equal(other.line, whole.line)


def test_blocks_become_final_before_the_buffer_fills(machine):
    """GRBL's planned pointer: a junction at its cap cannot change, so the block before it is
    released at once; only the provisional tail stays in the buffer."""
    points = np.array([[0, 0, 0, 0], [0.05, 0, 0, 0], [0.05, 0.05, 0, 0], [0.1, 0.05, 0, 0]], float)
    planner = TrapezoidPlanner(machine, PlannerSettings(buffer_size=64))
    planner.add(MoveBatch.from_arrays(points[:-1], points[1:], [0.1, 0.1, 0.1]))
    assert len(planner.pop_final()) == 2 and planner.pending == 1
    assert planner.free_slots == 63 and planner.has_room()
    planner.finish()
    last = planner.pop_final()
    assert len(last) == 1 and last.end_of_job and last.v_exit[0] == 0.0
    with pytest.raises(RuntimeError):
        planner.add(MoveBatch.from_arrays(points[:1], points[1:2], [0.1]))


def test_a_move_without_feed_is_refused(machine):
    batch = MoveBatch.from_arrays([[0, 0, 0, 0]], [[0.01, 0, 0, 0]], [0.0], line=[7])
    with pytest.raises(ValueError, match="line 7"):
        TrapezoidPlanner(machine).add(batch)


def test_unpopped_blocks_use_up_free_slots(machine):
    batch = collinear_job(np.random.default_rng(3), 100)
    planner = TrapezoidPlanner(machine, PlannerSettings(buffer_size=16))
    planner.add(batch)
    assert planner.free_slots == 0 and not planner.has_room()
    planner.pop_final()
    assert planner.free_slots == 16 - planner.pending
