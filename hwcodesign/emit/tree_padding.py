"""A cascade's trees as the HLS kernel holds them: padded to a multiple of
``trees_in_parallel`` with trees that change nothing (zero leaves, codes that point at a zero
codeword, no DL coefficient), so that every tree lane has the same number of trees.  The
model image of :mod:`.ert_layout` pads this way."""

from __future__ import annotations

import numpy as np


def padded_trees(n_trees: int, trees_in_parallel: int) -> int:
    """Trees of a cascade in the kernel: ``n_trees`` rounded up to a multiple of
    ``trees_in_parallel``."""
    return -(-n_trees // trees_in_parallel) * trees_in_parallel


def pad_trees(values: np.ndarray, trees_in_parallel: int, fill: int = 0) -> np.ndarray:
    """Per-tree ``values`` (T, ...) with ``padded_trees(T, trees_in_parallel) - T`` rows of
    ``fill`` appended (same dtype); ``values`` itself when T already is a multiple."""
    n_trees = len(values)
    extra = padded_trees(n_trees, trees_in_parallel) - n_trees
    if not extra:
        return values
    return np.concatenate([values, np.full((extra,) + values.shape[1:], fill, values.dtype)])


def lane_major(values: np.ndarray, trees_in_parallel: int, groups: int, fill: int = 0
               ) -> np.ndarray:
    """Per-tree values (T, ...) as (lanes, groups, ...) int64: tree t at [t % L, t // L],
    padded with ``fill`` to ``groups`` trees per lane."""
    lanes = trees_in_parallel
    out = np.full((groups * lanes,) + values.shape[1:], fill, dtype=np.int64)
    padded = pad_trees(np.asarray(values, np.int64), lanes, fill)
    out[:len(padded)] = padded
    return np.moveaxis(out.reshape((groups, lanes) + values.shape[1:]), 1, 0)
