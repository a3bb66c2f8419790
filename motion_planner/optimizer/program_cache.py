"""Lowered programs kept on disk beside JAX's persistent compilation cache.

The compilation cache saves XLA's compile, but every process still traces and lowers the
solver's programs before it can look there: 2.8 s of the optimizer's 4.4 s warm-up on this
CPU (quiet), more while the graph's other nodes start beside it. jax.export keeps the lowered
program (StableHLO) itself, so a start that finds it skips the trace and the lowering and
compiles the deserialised program, which the compilation cache then answers.

The key holds everything a trace depends on: the JAX version and backend (an export is for
one platform), the program's name and static settings, the arguments' structure, shapes and dtypes, and the source of the packages the
trace runs through, so an edited model or solver is traced again. Nothing is kept where the
compilation cache is off (jax_compilation_cache_dir unset): that process compiles as usual.
"""
from __future__ import annotations

import hashlib
import logging
import os
import pathlib
import tempfile

import jax
from jax import export

LOG = logging.getLogger(__name__)
SUFFIX = ".jaxexport"


def register(*namedtuple_types) -> None:
    """Make NamedTuple argument and result types serialisable (once per process and type)."""
    for kind in namedtuple_types:
        try:
            export.register_namedtuple_serialization(kind, serialized_name=f"{kind.__module__}.{kind.__qualname__}")
        except ValueError:   # registered already (a module imported twice under two names)
            pass


def compiled(name: str, function, arguments: list, static: str, sources: list[str]):
    """function jitted and compiled for arguments (ShapeDtypeStructs, any pytree), through a
    kept lowering where there is one. static: the settings the trace closes over, as text;
    sources: package directories whose .py files the trace runs through."""
    directory = _directory()
    if directory is None:
        return jax.jit(function).lower(*arguments).compile()
    path = directory / f"{name}-{_key(name, arguments, static, sources)}{SUFFIX}"
    exported = _load(path)
    if exported is None:
        exported = export.export(jax.jit(function))(*arguments)
        _store(path, exported.serialize())
    return jax.jit(exported.call).lower(*arguments).compile()


def _directory() -> pathlib.Path | None:
    cache = jax.config.jax_compilation_cache_dir
    if not cache:
        return None
    directory = pathlib.Path(cache) / "exported"
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        LOG.warning("no kept programs: %s", error)
        return None
    return directory


def _key(name: str, arguments: list, static: str, sources: list[str]) -> str:
    digest = hashlib.sha256()
    leaves, structure = jax.tree.flatten(arguments)
    for part in (jax.__version__, jax.default_backend(), name, static, str(structure),
                 *(f"{leaf.shape}:{leaf.dtype}" for leaf in leaves)):
        digest.update(part.encode())
        digest.update(b"\0")
    for source in sources:
        for path in sorted(pathlib.Path(source).rglob("*.py")):
            digest.update(str(path.relative_to(source)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:32]


def _load(path: pathlib.Path):
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as error:
        LOG.warning("kept program %s unreadable (%s): tracing again", path, error)
        return None
    try:
        return export.deserialize(bytearray(data))
    except Exception as error:   # a damaged entry must never stop a start: trace again and replace it
        LOG.warning("kept program %s does not load (%s: %s): tracing again", path, type(error).__name__, error)
        return None


def _store(path: pathlib.Path, data: bytes) -> None:
    """Atomically (a concurrent start reads a whole entry or none)."""
    try:
        with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".part", delete=False) as part:
            part.write(data)
        os.replace(part.name, path)
    except OSError as error:
        LOG.warning("kept program %s not written: %s", path, error)
