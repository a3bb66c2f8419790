"""Supervision of the graph (issue 9 section 2): no node outlives its supervisor, however the
supervisor ends, and an interrupted `run` halts, summarises and exits with 130 without a traceback.

Real node processes over DDS in a domain of the test's own; the full-graph tests are slow (the
mill's graph: seven processes). The 1 s bound is the requirement itself, not a speed measure."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from ros_helpers import RosNode, fresh_domain_id, ros_env

GONE_WITHIN_S = 1.0
START_S = 240.0       # first run on a busy machine: the simulator compiles for tens of seconds


def children(pid: int) -> set[int]:
    found = set()
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as stream:
                found |= {int(p) for p in stream.read().split()}
    except OSError:
        pass
    return found


def alive(pid: int) -> bool:
    """Running (a zombie waiting to be reaped by whoever adopted it does not count)."""
    try:
        with open(f"/proc/{pid}/stat") as stream:
            return stream.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def wait_all_gone(pids: set[int], within_s: float) -> set[int]:
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        left = {pid for pid in pids if alive(pid)}
        if not left:
            return set()
        time.sleep(0.02)
    return {pid for pid in pids if alive(pid)}


def kill_all(pids) -> None:
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass


INGEST = "motion_planner.gcode_ingest_node"


def test_a_node_whose_parent_dies_shuts_itself_down(tmp_path):
    """The node's own watch (the layer that also holds under a launch file): its parent here is a
    plain Python process with no parent-death signal for it, killed with SIGKILL."""
    domain = fresh_domain_id()
    parent_code = ("import subprocess, sys, time\n"
                   f"p = subprocess.Popen([sys.executable, '-m', '{INGEST}'], stdout=open('{tmp_path}/ingest.log', 'wb'),"
                   " stderr=subprocess.STDOUT)\n"
                   "print(p.pid, flush=True)\n"
                   "time.sleep(600)\n")
    parent = subprocess.Popen([sys.executable, "-c", parent_code], stdout=subprocess.PIPE, text=True,
                              env=ros_env(domain))
    node_pid = int(parent.stdout.readline())
    try:
        with RosNode(domain) as ros:
            ros.spin_until(lambda: "gcode_ingest" in ros.node.get_node_names(), "the ingest node", START_S)
        parent.kill()
        parent.wait()
        left = wait_all_gone({node_pid}, GONE_WITHIN_S)
        assert not left, f"the node outlived its parent by {GONE_WITHIN_S} s"
        assert "parent process" in (tmp_path / "ingest.log").read_text()
    finally:
        kill_all({node_pid})
        parent.kill()


def start_run(tmp_path, *arguments) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "motion_control.cli", "run", "--machine", "cartesian_mill",
                             "--out", str(tmp_path / "run"), *arguments], env=ros_env(fresh_domain_id()),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for_line(process: subprocess.Popen, text: str, timeout_s: float) -> list[str]:
    """stdout lines up to and including the first that holds text."""
    lines = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = process.stdout.readline()
        if not line:
            raise AssertionError(f"run ended before {text!r}:\n{''.join(lines)}{process.stderr.read()}")
        lines.append(line)
        if text in line:
            return lines
    raise AssertionError(f"no {text!r} within {timeout_s} s")


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGHUP])
def test_a_killed_run_leaves_no_node_running(tmp_path, sig):
    run = start_run(tmp_path)
    nodes: set[int] = set()
    try:
        wait_for_line(run, "running", START_S)     # the job moves the machine
        nodes = children(run.pid)
        assert len(nodes) == 7                       # sim_machine, 3 bridges, recorder, planner, ingest
        run.send_signal(sig)
        run.wait()
        left = wait_all_gone(nodes, GONE_WITHIN_S)
        assert not left, f"{len(left)} node(s) still running {GONE_WITHIN_S} s after {sig.name} of run"
    finally:
        kill_all(nodes)
        run.kill()
        run.wait()


def test_one_interrupt_halts_summarises_and_exits_130(tmp_path):
    """SIGTERM of run behaves as one Ctrl-C (both are counted alike)."""
    run = start_run(tmp_path)
    nodes: set[int] = set()
    try:
        wait_for_line(run, "running", START_S)
        nodes = children(run.pid)
        time.sleep(3.0)                               # into the job: setpoints recorded
        run.send_signal(signal.SIGTERM)
        out, err = run.communicate(timeout=120)
        assert run.returncode == 130, out + err
        assert "Traceback" not in out + err
        assert "halting the job" in err and "halted by an interrupt" in out
        assert "job time" in out and "tracking error" in out and "start-up" in out
        assert "the job did not run" not in err
        assert (tmp_path / "run" / "summary.json").is_file()
        assert not wait_all_gone(nodes, GONE_WITHIN_S)
    finally:
        kill_all(nodes)
        run.kill()
        run.wait()


def test_two_interrupts_are_an_emergency_stop_and_exit_at_once(tmp_path):
    run = start_run(tmp_path)
    nodes: set[int] = set()
    try:
        wait_for_line(run, "running", START_S)
        nodes = children(run.pid)
        run.send_signal(signal.SIGINT)
        time.sleep(0.2)
        run.send_signal(signal.SIGINT)
        out, err = run.communicate(timeout=60)
        assert run.returncode == 130, out + err
        assert "Traceback" not in out + err
        assert "emergency stop" in err
        assert not wait_all_gone(nodes, GONE_WITHIN_S)
    finally:
        kill_all(nodes)
        run.kill()
        run.wait()
