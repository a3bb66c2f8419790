"""The planner seam: every registered planner runs under SetpointSchedule, the way the node and
`motion-control plan` run it, and keeps the contract (motion_planner.setpoint_schedule)."""
import numpy as np
import pytest

from machine_models.config import load_machine
from motion_planner import planners
from motion_planner.ingest.moves import MoveBatch
from motion_planner.setpoint_schedule import Planner, Sampler, SetpointSchedule

PLANNERS = ["trapezoid"]   # each planner whose load_planner exists
OPTIONS = {"sample_interval_s": 0.001}
LEAD_S = 0.3
CYCLE_S = 0.01


@pytest.fixture(scope="module")
def machine():
    return load_machine("corexy_printer")


def zigzag(n_moves, start=(0.05, 0.05), feed=0.15):
    """Short moves with sharp and shallow corners and some extrusion: where dynamics bind."""
    x = start[0] + 0.004 * np.arange(n_moves + 1)
    y = start[1] + 0.003 * (np.arange(n_moves + 1) % 2)
    vertices = np.zeros((n_moves + 1, 4))
    vertices[:, 0], vertices[:, 1] = x, y
    vertices[:, 3] = np.linspace(0.0, 0.002, n_moves + 1)
    return MoveBatch.from_arrays(vertices[:-1], vertices[1:], np.full(n_moves, feed),
                                 line=np.arange(1, n_moves + 1))


def run_job(schedule, batches, limit_s=60.0):
    """Offer the batches one cycle apart and release chunks on a simulated job clock."""
    chunks, t, pending = [], -LEAD_S, list(batches)
    while schedule.progress.end_time_s is None and t < limit_s:
        if pending:
            sequence, batch, last = pending.pop(0)
            schedule.offer(sequence, batch, end_of_job=last)
        schedule.plan(t if chunks else None, LEAD_S, CYCLE_S)
        while (chunk := schedule.next_chunk(t, LEAD_S)) is not None:
            chunks.append(chunk)
        t += CYCLE_S
    return chunks


@pytest.mark.parametrize("name", PLANNERS)
def test_planner_and_sampler_keep_the_protocol(name, machine):
    planner, sampler = planners.load_planner(name, machine, OPTIONS)
    assert isinstance(planner, Planner) and isinstance(sampler, Sampler)
    assert planner.name == name
    assert planner.model_version == 1
    assert planner.warm_up() >= 0.0
    assert planner.pending == 0 and planner.free_slots > 0 and not planner.finished
    assert isinstance(planner.cost, float)
    assert planner.fallbacks == 0 and planner.last_fallback == ""
    assert sampler.next_time_s is None and sampler.available() == 0 and not sampler.done


@pytest.mark.parametrize("name", PLANNERS)
def test_a_job_streams_in_order_and_ends_at_rest_once(name, machine):
    planner, sampler = planners.load_planner(name, machine, OPTIONS)
    schedule = SetpointSchedule(planner, sampler, chunk_samples=50)
    chunks = run_job(schedule, [(0, zigzag(30), False), (1, zigzag(30, start=(0.17, 0.05)), True)])
    assert chunks, "no setpoints"
    times = np.concatenate([c.times for c in chunks])
    assert times[0] == 0.0
    assert np.allclose(np.diff(times), 0.001)                      # contiguous, in order
    assert [c.end_of_job for c in chunks].count(True) == 1 and chunks[-1].end_of_job
    last = chunks[-1]
    assert not last.velocities[-1].any() and not last.accelerations[-1].any()   # at rest
    positions = np.vstack([c.positions for c in chunks])
    assert np.all(np.isfinite(positions))
    assert schedule.progress.last_sequence == 1 and schedule.progress.underruns == 0
    assert planner.finished and sampler.done
    assert schedule.next_chunk(times[-1] + 1.0, LEAD_S) is None   # nothing after the end


@pytest.mark.parametrize("name", PLANNERS)
def test_a_job_without_moves_ends_at_rest(name, machine):
    planner, sampler = planners.load_planner(name, machine, OPTIONS)
    schedule = SetpointSchedule(planner, sampler, chunk_samples=50)
    empty = MoveBatch.from_arrays(np.zeros((0, 4)), np.zeros((0, 4)), np.zeros(0))
    chunks = run_job(schedule, [(0, empty, True)])
    assert len(chunks) == 1 and chunks[0].end_of_job and not chunks[0].velocities.any()


def test_unknown_planner_names_the_known_ones(machine):
    known = "unknown planner 'bogus'; known planners: trapezoid, optimizer"
    with pytest.raises(planners.PlannerLoadError, match=known):
        planners.load_planner("bogus", machine, OPTIONS)


def test_a_planner_module_without_load_planner_is_a_clear_error(machine, monkeypatch):
    monkeypatch.setitem(planners.PLANNERS, "kinematics_only", "machine_models.kinematics")
    with pytest.raises(planners.PlannerLoadError, match="machine_models.kinematics has no load_planner"):
        planners.load_planner("kinematics_only", machine, OPTIONS)
    monkeypatch.setitem(planners.PLANNERS, "missing", "motion_planner.no_such_module")
    assert "cannot import motion_planner.no_such_module" in planners.planner_problem("missing")


def test_trapezoid_options_are_checked(machine):
    with pytest.raises(ValueError, match="sample_interval_s is required"):
        planners.load_planner("trapezoid", machine, {})
    with pytest.raises(ValueError, match="buffer_blocks must be an integer"):
        planners.load_planner("trapezoid", machine, {"sample_interval_s": 0.001, "buffer_blocks": 2.5})


@pytest.mark.parametrize("name", PLANNERS)
def test_the_schedule_lock_is_free_while_the_planner_works(name, machine):
    """The node's timer takes the lock to release chunks: a long solve must not hold it."""
    planner, sampler = planners.load_planner(name, machine, OPTIONS)
    calls = []

    class Watched:
        def __getattr__(self, attribute):
            value = getattr(planner, attribute)
            if attribute in ("add", "finish", "flush", "step", "adopt_model"):
                def watched(*args):
                    calls.append((attribute, schedule.lock.locked()))
                    return value(*args)
                return watched
            return value

    schedule = SetpointSchedule(Watched(), sampler, chunk_samples=50)
    run_job(schedule, [(0, zigzag(10), True)])
    assert {attribute for attribute, _ in calls} >= {"add", "finish", "step"}
    assert not any(locked for _, locked in calls)
