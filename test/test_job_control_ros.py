"""Operating a job in the whole graph on the simulated printer (`motion-control run`): an
operator's pause mid-move, held, resumed, runs to DONE with a continuous setpoint stream; a
program pause point (M600) pauses the job with its reason and waits for `motion-control resume`,
on both planners, and M220 halves the feeds after it. Full-graph runs (about a minute each on
the 2-core machine): every figure is read from the recording."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from motion_control_msgs.msg import JobStatus
from std_srvs.srv import Trigger

from machine_models import kinematics
from machine_models.config import load_machine
from motion_control.fault_campaign import bags_to_read
from motion_control.ros import qos
from motion_control.run_report import recorded
from motion_control.run_summary import series_from_chunks
from ros_helpers import RosNode, fresh_domain_id, ros_env, run_module

MACHINE = load_machine("corexy_printer")
START_S = 240.0       # to the job's start: the graph starts and the simulator compiles
END_S = 180.0
HOLD_S = 2.0          # held this long while paused
TRACKING_MM = 0.5     # tracking error allowed over the whole run (the demo job: about 0.13 mm)
# Executed step between two samples beyond what the faster of their velocities covers in one
# interval (a trapezoid turns a corner within a sample, so the step is compared with the larger
# speed, not the mean): a jump of 25 um on the belts (196 rad/m) would show; a rest held a sample
# short of a plan's end differs by its a dt^2 / 2, a few um.
STEP_RAD = 5e-3
FEED_MM_MIN = 6000.0
PAUSE_JOB = """G21
G90
G0 X20 Y20 F6000
G1 X80 Y20 F6000
G1 X80 Y60
M600
G1 X20 Y60
M220 S50
G1 X20 Y160
G1 X140 Y160
"""
PAUSE_LINE = 6
M220_LINE = 8


def domain() -> int:
    return int(os.environ.get("ROS_DOMAIN_ID") or fresh_domain_id())


class Run:
    """`motion-control run` in the background, an operator node beside it."""

    def __init__(self, tmp_path, args: list[str]):
        self.out = tmp_path / "run"
        self.log = open(tmp_path / "run.log", "w")
        self.process = subprocess.Popen([sys.executable, "-m", "motion_control.cli", "run", "--out", str(self.out),
                                         *args], env=ros_env(domain()), stdout=self.log, stderr=subprocess.STDOUT)
        self.ros = RosNode(domain(), "job_control_test")
        self.statuses: list[tuple[float, JobStatus]] = []
        self.ros.node.create_subscription(JobStatus, "/job/status", self._on_status, qos.LATCHED)

    def __enter__(self) -> "Run":
        return self

    def __exit__(self, *exc_info) -> None:
        """Whatever happened, nothing of the run is left (run stops its graph on SIGINT)."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        if not self.log.closed:
            self.ros.close()
            self.log.close()

    def _on_status(self, message: JobStatus) -> None:
        self.statuses.append((time.monotonic(), message))

    @property
    def state(self) -> int | None:
        return self.statuses[-1][1].state if self.statuses else None

    def wait_state(self, state: int, timeout_s: float) -> JobStatus:
        self.ros.spin_until(lambda: self.state == state or self.process.poll() is not None,
                            f"job state {state}", timeout_s)
        assert self.state == state, f"run exited ({self.process.poll()}) before state {state}: {self.tail()}"
        return self.statuses[-1][1]

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        self.ros.spin_until(lambda: time.monotonic() > end, "the hold", seconds + 5)

    def call(self, service: str) -> Trigger.Response:
        client = self.ros.node.create_client(Trigger, service)
        self.ros.spin_until(client.service_is_ready, service)
        future = client.call_async(Trigger.Request())
        self.ros.spin_until(future.done, f"{service}'s answer")
        return future.result()

    def finish(self) -> int:
        try:
            code = self.process.wait(timeout=END_S)
        finally:
            if self.process.poll() is None:
                self.process.kill()
                self.process.wait()
            self.ros.close()
            self.log.close()
        return code

    def tail(self) -> str:
        self.log.flush()
        with open(self.log.name) as stream:
            return "".join(stream.readlines()[-15:])


def executed(run_dir) -> tuple:
    """The setpoints the drivers executed (replacements applied), the axes' positions, the summary."""
    series = series_from_chunks(recorded(bags_to_read(str(run_dir)), "/planner/setpoints"))
    summary = json.loads((run_dir / "summary.json").read_text())
    axes = np.asarray(kinematics.forward_kinematics(MACHINE.kinematic_params, series.positions), dtype=float)
    return series, axes, summary


def check_continuous(series) -> None:
    steps = np.diff(series.time_s)
    assert np.allclose(steps, 0.001, atol=1e-7), f"a gap in the executed setpoints: {steps.max():.4f} s"
    reach = np.maximum(np.abs(series.velocities[1:]), np.abs(series.velocities[:-1])) * 0.001
    jump = (np.abs(np.diff(series.positions, axis=0)) - reach).max()
    assert jump <= STEP_RAD, f"the executed setpoints jump by {jump * 1e3:.2f} mrad"


def check_tracking(summary) -> None:
    worst = max(summary["tracking_error_max_m"].values())
    assert worst * 1e3 <= TRACKING_MM, summary["tracking_error_max_m"]


def test_pause_mid_move_hold_and_resume_runs_to_done(tmp_path):
    with Run(tmp_path, ["--planner", "trapezoid"]) as run:
        run.wait_state(JobStatus.RUNNING, START_S)
        run.spin(3.0)                                  # well inside the demo part's outline
        answer = run.call("/gcode_ingest/pause")
        assert answer.success, answer.message
        paused_at = time.monotonic()
        run.wait_state(JobStatus.PAUSED, 5.0)
        paused_s = time.monotonic() - paused_at
        run.spin(HOLD_S)
        assert run.state == JobStatus.PAUSED
        answer = run.call("/gcode_ingest/resume")
        assert answer.success, answer.message
        run.wait_state(JobStatus.DONE, END_S)
        assert run.finish() == 0, run.tail()
        series, axes, summary = executed(run.out)
        check_continuous(series)
        check_tracking(summary)
        # it was moving when paused, then rested on the path for the hold
        speed = np.linalg.norm(np.gradient(axes[:, :3], 0.001, axis=0), axis=1)
        held = speed < 1e-9
        longest = max((len(run_) for run_ in np.split(held, np.flatnonzero(np.diff(held.astype(int))) + 1)
                       if run_.all()), default=0)
        assert longest * 0.001 >= HOLD_S - 0.2, f"longest rest {longest} ms"
        assert summary["setpoint_sequence_gaps"] == 0
        print(f"paused {paused_s:.2f} s after the request; longest rest {longest} ms; "
              f"tracking max {max(summary['tracking_error_max_m'].values()) * 1e3:.3f} mm")


@pytest.mark.parametrize("planner", ["trapezoid", "optimizer"])
def test_a_pause_point_pauses_with_its_reason_until_resumed_and_m220_halves_the_feed(tmp_path, planner):
    job = tmp_path / "pause.gcode"
    job.write_text(PAUSE_JOB)
    with Run(tmp_path, ["--planner", planner, "--job", str(job)]) as run:
        status = run.wait_state(JobStatus.PAUSED, START_S)
        assert status.reason == f"M600 filament change at pause.gcode:{PAUSE_LINE}"
        run.spin(HOLD_S)
        assert run.state == JobStatus.PAUSED, "a pause point waits for the resume"
        shown = run_module("motion_control.cli", ["status"], domain(), timeout_s=60)
        assert shown.returncode == 0 and f"paused    M600 filament change at pause.gcode:{PAUSE_LINE}" in shown.stdout, shown
        resumed = run_module("motion_control.cli", ["resume"], domain(), timeout_s=60)
        assert resumed.returncode == 0, resumed.stdout + resumed.stderr
        run.wait_state(JobStatus.DONE, END_S)
        assert any(abs(s.feed_override - 0.5) < 1e-6 for _, s in run.statuses), "M220 S50 became the feed override"
        assert run.finish() == 0, run.tail()
        series, axes, summary = executed(run.out)
        check_continuous(series)
        check_tracking(summary)
        # at rest at the pause point (80, 60) mm itself for the hold, not at the last sample before
        # it (that held 7-11 um short with the optimizer's hard braking there)
        at_point = np.linalg.norm(axes[:, :2] - [0.080, 0.060], axis=1) < 1e-7
        assert at_point.sum() * 0.001 >= HOLD_S, f"at the pause point {at_point.sum()} ms"
        # the 100 mm move after M220 S50 runs at half the feed (it reaches its cruise)
        speed = np.linalg.norm(np.gradient(axes[:, :2], 0.001, axis=0), axis=1)
        on_move = (np.abs(axes[:, 0] - 0.020) < 1e-6) & (axes[:, 1] > 0.070) & (axes[:, 1] < 0.150)
        half = FEED_MM_MIN / 60e3 * 0.5
        assert on_move.any() and speed[on_move].max() <= half * 1.02, speed[on_move].max()
        assert speed[on_move].max() >= half * 0.9
        print(f"{planner}: held at the pause point {at_point.sum()} ms; after M220 S50 "
              f"{speed[on_move].max() * 1e3:.1f} mm/s (feed {FEED_MM_MIN / 60:.0f} mm/s); tracking max "
              f"{max(summary['tracking_error_max_m'].values()) * 1e3:.3f} mm")
