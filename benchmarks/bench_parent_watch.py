"""The cost of a node's parent watch (motion_control.ros.spin.ParentWatch): CPU time of a process
that holds the watch for a few seconds against the same process without it, measured in the same
run (ratios are what to read on this shared machine). Prints the figures and one JSON line."""
from __future__ import annotations

import json
import os
import subprocess
import sys

HOLD_S = 5.0
REPEATS = 3
CHILD = """
import sys, threading, time
if sys.argv[1] == "watch":
    from motion_control.ros.spin import ParentWatch
    ParentWatch(threading.Event())
else:
    import motion_control.ros.spin  # the same imports, no watch
start = time.process_time()
time.sleep({hold})
print(time.process_time() - start)
"""


def cpu_seconds(mode: str) -> float:
    """CPU time of the child's hold, as it measured it (imports excluded)."""
    completed = subprocess.run([sys.executable, "-c", CHILD.format(hold=HOLD_S), mode], capture_output=True,
                               text=True, check=True)
    return float(completed.stdout.split()[-1])


def main() -> None:
    with_watch = min(cpu_seconds("watch") for _ in range(REPEATS))
    without = min(cpu_seconds("plain") for _ in range(REPEATS))
    per_second_us = (with_watch - without) / HOLD_S * 1e6
    share = (with_watch - without) / HOLD_S
    print(f"parent watch: {with_watch * 1e3:.2f} ms CPU in {HOLD_S:.0f} s held, without {without * 1e3:.2f} ms: "
          f"{per_second_us:.0f} us per second ({share * 100:.3f}% of a core); load average {os.getloadavg()[0]:.1f}")
    print(json.dumps({"watch_cpu_ms": round(with_watch * 1e3, 3), "plain_cpu_ms": round(without * 1e3, 3),
                      "watch_cost_us_per_s": round(per_second_us, 1), "core_share": round(share, 6),
                      "hold_s": HOLD_S}))


if __name__ == "__main__":
    main()
