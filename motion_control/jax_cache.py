"""JAX's persistent compilation cache, for every process that jits (the nodes through
motion_control.ros.spin.run): a second run loads its compiled programs from disk instead of
compiling them again (the simulator's loops take about 14 s to compile on this machine)."""
from __future__ import annotations

import os
import sys

CACHE_DIR = os.path.join(os.path.expanduser("~"), ".cache", "motion_control", "jax")
# Every program, however quick to compile or small: start-up is many small ones.
SETTINGS = {"jax_compilation_cache_dir": CACHE_DIR,
            "jax_persistent_cache_min_compile_time_secs": 0.0,
            "jax_persistent_cache_min_entry_size_bytes": 0}


def enable_compilation_cache() -> None:
    """Set the cache for this process: through jax.config when JAX is imported already, else
    through the environment JAX reads when it is imported (a process that never imports JAX
    does not pay for importing it here)."""
    os.makedirs(CACHE_DIR, exist_ok=True)
    if "jax" in sys.modules:
        jax = sys.modules["jax"]
        for name, value in SETTINGS.items():
            jax.config.update(name, value)
    else:
        for name, value in SETTINGS.items():
            os.environ[name.upper()] = str(value)
