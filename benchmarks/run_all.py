"""`make bench`: run every benchmarks/bench_*.py in turn; each prints its figures and ends with
one JSON line. This prints them as they come, then one combined JSON line {bench: figures}."""
from __future__ import annotations

import glob
import json
import os
import subprocess
import sys


def main() -> int:
    here = os.path.dirname(os.path.abspath(__file__))
    results, failed = {}, []
    for path in sorted(glob.glob(os.path.join(here, "bench_*.py"))):
        name = os.path.basename(path)[len("bench_"):-3]
        print(f"=== {name}", flush=True)
        completed = subprocess.run([sys.executable, path], capture_output=True, text=True)
        sys.stdout.write(completed.stdout)
        if completed.returncode != 0:
            sys.stdout.write(completed.stderr)
            failed.append(name)
            continue
        last = completed.stdout.strip().splitlines()[-1]
        results[name] = json.loads(last)
    print(json.dumps(results))
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
