"""The blended path on real slicer output and on random move soups: well-formed everywhere."""
import importlib.resources

import numpy as np
import pytest

from machine_models.config import load_machine
from motion_planner import ingest
from motion_planner.ingest.moves import MoveBatch
from motion_planner.optimizer.path import BlendedPath, GridSettings

DATA = importlib.resources.files("pyGCodeDecode").joinpath("examples/data")


@pytest.fixture(scope="module")
def printer():
    return load_machine("corexy_printer")


def slicer_batches(name):
    return list(ingest.iter_moves(str(DATA / name), None, ingest.IngestOptions(homing="start")))


def move_soup(seed, n=400):
    """Random moves with every kind of row: stop rows, dwells, extruder-only moves, reversals,
    repeated directions, micrometre and nanometre moves, rapids."""
    rng = np.random.default_rng(seed)
    steps = rng.uniform(-0.003, 0.003, (n, 4))
    steps[:, 3] = np.abs(steps[:, 3]) * 0.03
    kind = rng.integers(0, 8, n)
    steps[kind == 0] = 0.0                                   # stop rows
    steps[kind == 1, :3] = 0.0                               # extruder-only
    steps[kind == 1, 3] = rng.choice([-1e-3, 1e-3], np.count_nonzero(kind == 1))
    steps[kind == 2] = -np.roll(steps, 1, axis=0)[kind == 2]  # reversals
    steps[kind == 3] = np.roll(steps, 1, axis=0)[kind == 3]   # straight on
    steps[kind == 4, :3] *= 1e-3                              # micrometre moves
    steps[kind == 5, :3] *= 1e-6                              # nanometre moves
    points = np.vstack([np.zeros(4), np.cumsum(steps, axis=0)])
    dwell = np.where(kind == 0, rng.choice([0.0, 0.2], n), 0.0)
    rapid = kind == 6
    feed = np.where(rapid, np.inf, rng.uniform(0.01, 0.3, n))
    return MoveBatch.from_arrays(points[:-1], points[1:], feed, rapid=rapid, dwell=dwell,
                                 line=np.arange(1, n + 1))


def check_well_formed(machine, batches, settings=GridSettings()):
    path = BlendedPath(machine)
    for batch in batches:
        path.add(batch)
        assert path.start_s <= path.final_s <= path.end_s
    path.finish()
    pieces = path.pieces
    last = batches[-1]
    for name in ("s_begin", "length", "start", "unit", "radial", "radius", "feed"):
        assert np.all(np.isfinite(getattr(pieces, name))), name
    # contiguous in position (every axis), s exactly chained
    ends = path.evaluate(pieces.s_end, hi=pieces.s_end).position
    np.testing.assert_allclose(ends[:-1], pieces.start[1:], atol=1e-9)
    np.testing.assert_array_equal(pieces.s_end[:-1], pieces.s_begin[1:])
    np.testing.assert_allclose(ends[-1], last.end[-1, :machine.n_axes], atol=1e-9)
    # unit tangents on xyz pieces; arcs within the tolerance of their corner
    middle = 0.5 * (pieces.s_begin + pieces.s_end)
    tangent = path.evaluate(middle, pieces.s_begin, pieces.s_end).tangent
    xyz = np.linalg.norm(pieces.unit[:, :3], axis=1) > 0.5
    np.testing.assert_allclose(np.linalg.norm(tangent[xyz, :3], axis=1), 1.0, atol=1e-9)
    arcs = pieces.radius > 0
    half = 0.5 * pieces.length[arcs] / pieces.radius[arcs]
    deviation = pieces.radius[arcs] * (1 / np.cos(half) - 1)
    assert np.all(deviation <= machine.limits.blend_tolerance_m * (1 + 1e-9))
    # grids along the whole job: steps positive and bounded, turning bounded, rests on points
    s0, rests = 0.0, path.rest_points()
    while s0 < path.end_s:
        horizon = path.horizon(s0, 1024, settings)
        grid, count = horizon.grid, horizon.grid.count
        s = horizon.s[:count]
        assert count >= 2
        assert np.all(grid.ds[:count - 1] > 0) and np.all(grid.ds[:count - 1] <= settings.max_ds_m * (1 + 1e-9))
        step_piece = np.searchsorted(pieces.s_begin, 0.5 * (s[1:] + s[:-1]), side="right") - 1
        radius = pieces.radius[step_piece]
        turning = np.degrees(grid.ds[:count - 1][radius > 0] / radius[radius > 0])
        assert np.all(turning <= settings.max_turn_deg * (1 + 1e-6))  # s is 30 m in: rounding
        inside = rests[(rests >= s[0]) & (rests <= s[-1])]
        assert np.all(np.min(np.abs(inside[:, None] - s[None, :]), axis=1) <= 1e-12)
        assert np.all(grid.speed_limit[:count][np.isin(s, inside)] == 0)
        assert np.all(np.isfinite(grid.position)) and np.all(np.isfinite(grid.curvature))
        s0 = float(s[-1])
    return path


@pytest.mark.parametrize("name", ["triangle.gcode", "bee.gcode", "cubhelix.gcode"])
def test_slicer_files_give_a_well_formed_path_resting_only_where_they_must(printer, name):
    batches = slicer_batches(name)
    path = check_well_formed(printer, batches)
    moves = MoveBatch.empty()
    for batch in batches:
        moves = moves.concatenate(batch)
    delta = moves.end - moves.start
    xyz = np.linalg.norm(delta[:, :3], axis=1)
    extruder_only = (xyz == 0) & (delta[:, 3] != 0)
    direction = delta[:, :3] / np.maximum(xyz, 1e-300)[:, None]
    reversals = (xyz[:-1] > 0) & (xyz[1:] > 0) & (np.sum(direction[:-1] * direction[1:], axis=1) < -0.9998)
    # the start, the end, both ends of every retraction, the stops and reversals: no more
    most = 2 + 2 * np.count_nonzero(extruder_only) + np.count_nonzero(moves.stops()) + np.count_nonzero(reversals)
    assert len(path.rest_points()) <= most
    assert np.count_nonzero(path.pieces.radius > 0) > len(moves) / 3


@pytest.mark.parametrize("seed", range(6))
def test_random_move_soups_give_a_well_formed_path(printer, seed):
    soup = move_soup(seed)
    batches = [soup.slice(begin, begin + size) for begin, size in
               zip(range(0, len(soup), 37), [37] * len(soup))]
    check_well_formed(printer, batches, GridSettings(max_ds_m=1e-3, max_turn_deg=10.0))


def test_mill_soup_without_extruder():
    mill = load_machine("cartesian_mill")
    path = check_well_formed(mill, [move_soup(3)])
    assert path.pieces.start.shape[1] == 3
