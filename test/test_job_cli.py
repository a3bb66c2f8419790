"""`motion-control status/pause/resume/cancel/feed`: the text and the argument checks, without
ROS (the commands against a running graph: test_job_control_ros.py)."""
import pytest

from motion_control import cli, job_cli
from motion_planner import job_states


def _status(**fields):
    status = dict(state=job_states.RUNNING, job_id="part-1", source="/jobs/part.gcode", progress=0.25,
                  current_line=30, total_lines=120, feed_override=1.0, reason="", fault="")
    status.update(fields)
    return status


def test_status_shows_state_progress_feed_and_the_bridges():
    text = job_cli.status_text(_status(feed_override=0.5), {"b": "ready", "a": "ready"})
    assert text.splitlines() == ["job       part-1: running", "source    /jobs/part.gcode",
                                 "progress  25.0%, line 30 of 120", "feed      50%",
                                 "bridges   a: ready  b: ready"]


def test_status_shows_why_a_job_is_paused_and_what_failed_it():
    paused = job_cli.status_text(_status(state=job_states.PAUSED, reason="M600 filament change at part.gcode:123"), {})
    assert "paused    M600 filament change at part.gcode:123" in paused.splitlines()
    assert "bridges   none heard" in paused
    failed = job_cli.status_text(_status(state=job_states.FAILED, reason="motor b: link lost", fault="b"),
                                 {"b": "faulted: waiting for reset"})
    assert "job       part-1: failed" in failed and "reason    motor b: link lost" in failed
    assert "fault     b" in failed and "b: faulted: waiting for reset" in failed


def test_status_without_a_job():
    text = job_cli.status_text(_status(state=job_states.IDLE, job_id="", source="", total_lines=0, progress=0.0), {})
    assert text.splitlines()[0] == "job       (none): idle" and "progress  0.0%" in text


@pytest.mark.parametrize("text, factor", [("150", 1.5), ("0", 0.0), ("200%", 2.0), ("12.5", 0.125)])
def test_feed_takes_a_percentage(text, factor):
    assert job_cli.percent_factor(text) == pytest.approx(factor)


@pytest.mark.parametrize("text, message", [("250", "within 0 to 200"), ("-1", "within 0 to 200"),
                                           ("fast", "number of percent")])
def test_feed_refuses_what_is_not_0_to_200_percent(text, message, capsys):
    with pytest.raises(ValueError, match=message):
        job_cli.percent_factor(text)
    assert cli.main(["feed", text]) == 2
    assert message in capsys.readouterr().err


def test_the_commands_are_listed():
    usage = cli.usage()
    for name in ("status", "pause", "resume", "cancel", "feed"):
        assert f"  {name} " in usage
