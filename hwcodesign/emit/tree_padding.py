"""A cascade's trees as the HLS kernel holds them: padded to a multiple of
``trees_in_parallel`` with trees that change nothing (zero leaves, or codes that point at a
zero codeword), so that every unrolled tree lane has the same number of trees.  The kernel's
data header (:mod:`.hls_ert`) and the DDR leaf table (:mod:`.tb_data`) pad the same way."""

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


def padded_cascade(cas, trees_in_parallel: int):
    """(split_idx, thresh_q, leaves_q, leaf_exp or None) of a FixedCascade padded with
    zero-leaf trees (the padding trees' splits and shifts are 0 as well)."""
    pad = lambda a: pad_trees(a, trees_in_parallel)  # noqa: E731
    return (pad(cas.split_idx), pad(cas.thresh_q), pad(cas.leaves_q),
            None if cas.leaf_exp is None else pad(cas.leaf_exp))
