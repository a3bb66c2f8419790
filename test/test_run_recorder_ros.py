"""A crashed recorder does not stop the job: `run` restarts it into bag.1 beside the first bag,
recovers the bag cut short (description kept) and summarises both. Full graph (slow)."""
from __future__ import annotations

import json
import os
import signal
import time

from recording.reader import BagReader
from test_run_supervision_ros import START_S, children, kill_all, start_run, wait_for_line


def recorder_pid(run_pid: int) -> int:
    for pid in children(run_pid):
        with open(f"/proc/{pid}/cmdline", "rb") as stream:
            if b"recording.bag_recorder_node" in stream.read():
                return pid
    raise AssertionError("no bag_recorder among run's children")


def test_a_killed_recorder_is_restarted_and_the_job_finishes(tmp_path):
    run = start_run(tmp_path)
    nodes: set[int] = set()
    try:
        wait_for_line(run, "running", START_S)
        nodes = children(run.pid)
        time.sleep(3.0)
        os.kill(recorder_pid(run.pid), signal.SIGKILL)
        out, err = run.communicate(timeout=400)
        assert run.returncode == 0, out + err
        assert "recording goes on in" in err
        folder = tmp_path / "run"
        assert (folder / "bag.1").is_dir() and (folder / "bag.recovered").is_dir()
        summary = json.loads((folder / "summary.json").read_text())
        assert summary["done"]          # chunks sent while the new recorder starts are not in any bag
        assert summary["bags"] == [str(folder / "bag.recovered"), str(folder / "bag.1")]
        for bag in ("bag.recovered", "bag.1"):
            with BagReader(folder / bag) as reader:
                assert "machine cartesian_mill" in reader.info().description
    finally:
        kill_all(nodes)
        run.kill()
        run.wait()
