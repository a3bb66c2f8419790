"""Pytrees of small arrays packed into one float64 vector, and back.

A jitted call on the CPU costs some microseconds per argument and per result array, so the
simulator's state (about 30 small arrays), constants and firmware settings each cross the jit
boundary as a single vector. Integers, booleans and the raw PRNG key (uint32) are exact in
float64. The Layout is hashable, so it can be a static argument of jit.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import numpy as np


class Layout(NamedTuple):
    treedef: Any
    shapes: tuple
    dtypes: tuple
    offsets: tuple      # start of each leaf in the vector, then the total size


def layout_of(tree) -> Layout:
    leaves, treedef = jax.tree.flatten(tree)
    shapes = tuple(tuple(np.shape(leaf)) for leaf in leaves)
    dtypes = tuple(np.dtype(getattr(leaf, "dtype", np.float64)).name for leaf in leaves)
    offsets = tuple(int(x) for x in np.cumsum([0] + [int(np.prod(s)) for s in shapes]))
    return Layout(treedef, shapes, dtypes, offsets)


def pack(tree, xp=np):
    """The leaves of tree, flattened into one float64 vector (xp: numpy or jax.numpy)."""
    leaves = jax.tree.leaves(tree)
    return xp.concatenate([xp.ravel(xp.asarray(leaf)).astype(np.float64) for leaf in leaves])


def unpack(layout: Layout, vector):
    """The pytree of layout from vector (numpy or jax array), each leaf in its own dtype."""
    leaves = []
    for k, (shape, dtype) in enumerate(zip(layout.shapes, layout.dtypes)):
        piece = vector[layout.offsets[k]:layout.offsets[k + 1]].reshape(shape)
        leaves.append(piece.astype(dtype))
    return jax.tree.unflatten(layout.treedef, leaves)


def views(layout: Layout, vector: np.ndarray):
    """The pytree of layout as numpy views into vector (every leaf float64): writing a view
    writes the vector, so a host can fill a packed argument in place."""
    if any(dtype != "float64" for dtype in layout.dtypes):
        raise ValueError("views need a layout of float64 leaves only")
    leaves = [vector[layout.offsets[k]:layout.offsets[k + 1]].reshape(shape) for k, shape in enumerate(layout.shapes)]
    return jax.tree.unflatten(layout.treedef, leaves)
