"""A node that exits while a job runs is a fault the moment `run` sees it (issue 9: a dead
bridge is a fault with its name), not only once a liveness deadline has run out: `run`
publishes it on /motors/faults, the ingest fails the job and the planner halts it on its path.
Full graph on the simulated mill (slow)."""
from __future__ import annotations

import json
import os
import signal
import time

from test_run_supervision_ros import START_S, children, kill_all, start_run, wait_for_line


def node_pid(run_pid: int, name: str) -> int:
    for pid in children(run_pid):
        with open(f"/proc/{pid}/cmdline", "rb") as stream:
            if f"__node:={name}".encode() in stream.read():
                return pid
    raise AssertionError(f"no {name} among run's children")


def test_a_killed_bridge_fails_the_job_by_its_exit_not_by_a_deadline(tmp_path):
    run = start_run(tmp_path, "--planner", "trapezoid")
    nodes: set[int] = set()
    try:
        wait_for_line(run, "running", START_S)
        nodes = children(run.pid)
        time.sleep(2.0)
        os.kill(node_pid(run.pid, "driver_bridge_y"), signal.SIGKILL)
        out, err = run.communicate(timeout=300)
        assert run.returncode != 0, out + err
        # The exit, not a silence: the planner's deadline would have said "silent for".
        assert "FAILED: motor y: driver_bridge_y exited with code -9" in err, out + err
        summary = json.loads((tmp_path / "run" / "summary.json").read_text())
        assert not summary["done"]
    finally:
        kill_all(nodes)
        run.kill()
        run.wait()
