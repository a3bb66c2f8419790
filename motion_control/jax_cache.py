"""JAX's persistent compilation cache, for every process that jits (the nodes through
motion_control.ros.spin.run): a second run loads its compiled programs from disk instead of
compiling them again (the simulator's loops take about 14 s to compile on this machine)."""
from __future__ import annotations

import os

CACHE_DIR = os.path.join(os.path.expanduser("~"), ".cache", "motion_control", "jax")


def enable_compilation_cache(directory: str = CACHE_DIR) -> str:
    import jax

    os.makedirs(directory, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", directory)
    # Every program, however quick to compile: start-up is many small ones.
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return directory
