"""The persistent compilation cache is set for a process that imported JAX before, and for one
that imports it after (through the environment JAX reads at import); the command line's
commands use it."""
import json
import os
import subprocess
import sys

from motion_control.jax_cache import CACHE_DIR

CHECK = ("import jax; print(jax.config.jax_compilation_cache_dir, "
         "jax.config.jax_persistent_cache_min_compile_time_secs, jax.config.jax_persistent_cache_min_entry_size_bytes)")


def settings_seen(jax_first: bool) -> list[str]:
    code = (("import jax\n" if jax_first else "import sys; assert 'jax' not in sys.modules\n")
            + "from motion_control.jax_cache import enable_compilation_cache\nenable_compilation_cache()\n" + CHECK)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()


def test_the_cache_is_set_when_jax_was_imported_first():
    assert settings_seen(jax_first=True) == [CACHE_DIR, "0.0", "0"]


def test_the_cache_is_set_for_a_later_import_of_jax():
    assert settings_seen(jax_first=False) == [CACHE_DIR, "0.0", "0"]


def test_the_command_line_keeps_its_compiled_programs(tmp_path):
    job = tmp_path / "square.gcode"
    job.write_text("G21\nG90\nG1 F6000 X50 Y50\nG1 X60\nG1 Y60\nG1 X50\nG1 Y50\n")
    completed = subprocess.run([sys.executable, "-m", "motion_control.cli", "plan", str(job), "--planner", "trapezoid",
                                "--json"], env=dict(os.environ, HOME=str(tmp_path)), capture_output=True, text=True)
    assert completed.returncode == 0, completed.stderr
    assert json.loads(completed.stdout)["bound_time_s"] > 0     # the bound's reference was jitted
    cache = tmp_path / ".cache" / "motion_control" / "jax"
    assert cache.is_dir() and any(path.is_file() for path in cache.iterdir())
