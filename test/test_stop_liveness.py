"""The liveness deadlines (motor_driver_bridge.liveness), on an explicit clock."""
import pytest

from motor_driver_bridge.liveness import Deadlines, Miss


def test_a_stream_silent_past_its_deadline_is_missed_once_until_heard_again():
    deadlines = Deadlines()
    deadlines.watch("planner", 0.15, now_s=10.0)
    deadlines.heard("planner", 10.1)
    assert deadlines.check(10.2) == []
    assert deadlines.check(10.3) == [Miss("planner", pytest.approx(0.2), 0.15)]
    assert deadlines.check(10.5) == []                  # reported once
    deadlines.heard("planner", 10.6)
    assert deadlines.check(10.7) == []
    assert [m.name for m in deadlines.check(10.8)] == ["planner"]


def test_each_stream_has_its_own_deadline_and_a_forgotten_one_is_not_watched():
    deadlines = Deadlines()
    deadlines.watch("bridge a", 0.02, 0.0)
    deadlines.watch("bridge b", 0.02, 0.0)
    deadlines.heard("bridge a", 0.015)
    assert [m.name for m in deadlines.check(0.03)] == ["bridge b"]
    deadlines.forget("bridge a")
    deadlines.heard("bridge a", 0.05)                  # not watched: ignored
    assert deadlines.check(1.0) == [] and not deadlines.watching("bridge a")


def test_a_deadline_must_be_positive():
    with pytest.raises(ValueError, match="planner"):
        Deadlines().watch("planner", 0.0, 0.0)
