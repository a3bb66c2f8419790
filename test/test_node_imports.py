"""The nodes that compute nothing with JAX do not load it: each would pay about 1.5 s of import
and 200 MB in every process, and a process that has loaded JAX takes the kernel about 90 ms to
tear down when it is killed, which is when its death is noticed (docs/faults.md)."""
import subprocess
import sys

import pytest


@pytest.mark.parametrize("module", ["motor_driver_bridge.driver_bridge_node", "motion_planner.gcode_ingest_node",
                                    "recording.bag_recorder_node"])
def test_a_node_without_jax_work_does_not_import_jax(module):
    code = f"import sys, {module}; print(sorted(m for m in sys.modules if m == 'jax' or m.startswith('jax.')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
