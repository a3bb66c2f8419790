"""The solver's kept lowerings (motion_planner/optimizer/program_cache.py): traced once, then
loaded; keyed on what the trace depends on; a damaged entry is traced again; nothing kept when
the compilation cache is off."""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from motion_planner.optimizer import program_cache


class Pair(NamedTuple):
    left: jax.Array
    right: jax.Array


program_cache.register(Pair)
ARGUMENTS = [Pair(jax.ShapeDtypeStruct((4,), jnp.float32), jax.ShapeDtypeStruct((4,), jnp.float32)),
             jax.ShapeDtypeStruct((), jnp.float32)]
VALUES = (Pair(jnp.arange(4.0), jnp.ones(4)), jnp.asarray(2.0))


@pytest.fixture
def cache_dir(tmp_path):
    before = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", str(tmp_path))
    try:
        yield tmp_path
    finally:
        jax.config.update("jax_compilation_cache_dir", before)


def counted():
    traces = []

    def function(pair: Pair, scale):
        traces.append(1)
        return Pair(pair.left * scale, jnp.cumsum(pair.right)), jnp.sum(pair.left)

    return function, traces


def entries(directory):
    return sorted((directory / "exported").glob(f"*{program_cache.SUFFIX}"))


def expected():
    return (Pair(VALUES[0].left * 2.0, jnp.cumsum(VALUES[0].right)), jnp.sum(VALUES[0].left))


def same(result, wanted) -> None:
    for got, want in zip(jax.tree.leaves(result), jax.tree.leaves(wanted)):
        np.testing.assert_allclose(np.asarray(got), np.asarray(want))
    assert jax.tree.structure(result) == jax.tree.structure(wanted)


def test_a_program_is_traced_once_then_loaded_with_the_same_results(cache_dir):
    function, traces = counted()
    first = program_cache.compiled("pair", function, ARGUMENTS, "settings", [])
    assert len(traces) == 1 and len(entries(cache_dir)) == 1
    again, traces_again = counted()
    second = program_cache.compiled("pair", again, ARGUMENTS, "settings", [])
    assert traces_again == []                               # loaded, not traced
    same(first(*VALUES), expected())
    same(second(*VALUES), expected())


def test_the_key_follows_settings_shapes_and_sources(cache_dir, tmp_path_factory):
    source = tmp_path_factory.mktemp("package")
    (source / "model.py").write_text("GAIN = 1\n")
    function, _ = counted()
    program_cache.compiled("pair", function, ARGUMENTS, "settings", [str(source)])
    program_cache.compiled("pair", function, ARGUMENTS, "other settings", [str(source)])
    wider = [Pair(jax.ShapeDtypeStruct((8,), jnp.float32), jax.ShapeDtypeStruct((8,), jnp.float32)), ARGUMENTS[1]]
    program_cache.compiled("pair", function, wider, "settings", [str(source)])
    (source / "model.py").write_text("GAIN = 2\n")                 # an edited model is traced again
    program_cache.compiled("pair", function, ARGUMENTS, "settings", [str(source)])
    assert len(entries(cache_dir)) == 4


def test_a_damaged_entry_is_traced_again_and_replaced(cache_dir):
    function, _ = counted()
    program_cache.compiled("pair", function, ARGUMENTS, "settings", [])
    [entry] = entries(cache_dir)
    entry.write_bytes(b"not a program")
    again, traces = counted()
    program = program_cache.compiled("pair", again, ARGUMENTS, "settings", [])
    assert len(traces) == 1
    same(program(*VALUES), expected())
    assert entry.read_bytes() != b"not a program"


def test_nothing_is_kept_without_the_compilation_cache(tmp_path):
    before = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", None)
    try:
        function, traces = counted()
        same(program_cache.compiled("pair", function, ARGUMENTS, "settings", [])(*VALUES), expected())
        assert len(traces) == 1
    finally:
        jax.config.update("jax_compilation_cache_dir", before)
    assert not (tmp_path / "exported").exists()
