"""The quantized model in an ERT project's model image: :func:`fixed_from_image` rebuilds the
:class:`~hwcodesign.quantize.FixedERT` that :func:`.ert_layout.model_image` (and, for leaves in
device memory, :func:`.ert_layout.leaf_rows`) was written from, so that ``verify`` can run the
emulator again on exactly the model the kernel loads."""

from __future__ import annotations

import numpy as np

from ..errors import ExportError
from ..quantize.fixed_ert import FixedCascade, FixedERT
from .ert_layout import KernelLayout, read_model_image


def _trees(values: np.ndarray, lay: KernelLayout, c: int, trees: int) -> np.ndarray:
    """A per-lane memory's (lanes, C * G * k, ...) values of cascade c as (trees, k, ...)."""
    lanes, g = lay.lanes, lay.groups
    per = values.reshape((lanes, lay.n_cascades, g, -1) + values.shape[2:])[:, c]
    return np.moveaxis(per, 0, 1).reshape((g * lanes,) + per.shape[2:])[:trees]


def _codebook(memories: dict, lay: KernelLayout, c: int, row: list, spec):
    """The VQ or DL leaves of cascade c (``row``: its CASCADE entry), or None."""
    from ..quantize.leaf_codebooks import FixedDLLeaves, FixedVQLeaves

    trees, _, depth, _, shift, size, slots = row
    leaves = 1 << depth
    if lay.kind == "vq":
        index = _trees(memories["CODE"]["i"], lay, c, trees)[:, :leaves, 0]
        words = memories["CODEBOOK"]["v"][0].reshape(lay.n_cascades, lay.codewords, -1)
        exps = None
        if lay.per_leaf:
            exps = memories["CODEWORD_EXP"]["e"][0].reshape(lay.n_cascades, -1)[c, :size]
        return FixedVQLeaves(words[c, :size, :lay.n_values], exps, index,
                             spec.shape_frac - shift)
    if lay.kind == "dl":
        coef = _trees(memories["DL_CODE"]["c"], lay, c, trees)[:, :leaves, :slots]
        atom = _trees(memories["DL_CODE"]["a"], lay, c, trees)[:, :leaves, :slots]
        atoms = memories["DICTIONARY"]["a"][0].reshape(lay.n_cascades, lay.n_values, -1)
        return FixedDLLeaves(atoms[c, :, :size], atom, coef, 0, 0, shift)
    return None


def fixed_from_image(lay: KernelLayout, image: np.ndarray, spec, rows: np.ndarray | None = None,
                     fractions: dict | None = None) -> FixedERT:
    """The FixedERT of a model image of layout ``lay`` and QuantSpec ``spec``; ``rows``: the
    leaf rows (``leaves.bin`` values) of leaf_storage 'ddr'; ``fractions``: per DL cascade
    ``atom_frac`` and ``code_frac`` lists (not in the image: they do not enter the
    arithmetic)."""
    mem = read_model_image(lay, image)
    n_cascades, recip = (int(v) for v in mem["header"])
    table = mem["CASCADE"]
    mean = np.stack([mem["MEAN"]["x"][0, :, 0], mem["MEAN"]["y"][0, :, 0]], axis=1)
    fq = np.stack([mem["FQ"]["x"][0, :, 0], mem["FQ"]["y"][0, :, 0]], axis=1)
    cascades, first = [], 0
    for c in range(n_cascades):
        row = [int(table[f][0, c, 0]) for f in ("trees", "groups", "depth", "pool", "shift",
                                                "size", "slots")]
        trees, _, depth, pool, shift, _, _ = row
        splits, leaves = (1 << depth) - 1, 1 << depth
        p = slice(c * lay.pool, c * lay.pool + pool)
        split = {f: _trees(mem["SPLIT"][f], lay, c, trees)[:, :splits, 0] for f in "abt"}
        book = _codebook(mem, lay, c, row, spec)
        leaf_exp = None
        if lay.kind == "rom":
            words = _trees(mem["LEAF"]["v"], lay, c, trees)
            leaves_q = words.reshape(trees, lay.leaves, -1)[:, :leaves, :lay.n_values]
        elif lay.kind == "ddr":
            width = lay.words_per_row * lay.values_per_word
            block = rows.reshape(-1, width)[first:first + leaves * trees]
            leaves_q = block.reshape(leaves, trees, width).transpose(1, 0, 2)[:, :, :lay.n_values]
            first += leaves * trees
        elif lay.kind == "vq":
            leaves_q, leaf_exp = book.leaves_q(), book.leaf_exp()
        else:
            leaves_q = np.zeros((trees, leaves, 0), np.int64)
        if lay.kind in ("rom", "ddr") and lay.per_leaf:
            leaf_exp = _trees(mem["LEAF_EXP"]["e"], lay, c, trees)[:, :leaves, 0]
        if book is not None and lay.kind == "dl" and fractions:
            book.atom_frac, book.code_frac = (int(fractions["atom_frac"][c]),
                                              int(fractions["code_frac"][c]))
        frac = spec.shape_frac - (0 if lay.kind == "dl" else shift)
        cascades.append(FixedCascade(
            anchor_idx=mem["POOL"]["anchor"][0, p, 0], deltas_q=np.stack(
                [mem["POOL"]["dx"][0, p, 0], mem["POOL"]["dy"][0, p, 0]], axis=1),
            split_idx=np.stack([split["a"], split["b"]], axis=2), thresh_q=split["t"],
            leaves_q=np.ascontiguousarray(leaves_q), leaf_frac=frac,
            leaf_shift=0 if lay.kind == "dl" else shift, leaf_exp=leaf_exp, codebook=book))
    if len(cascades) != lay.n_cascades:
        raise ExportError(f"the model image holds {len(cascades)} cascades, the layout "
                          f"{lay.n_cascades}")
    return FixedERT(spec, mean.astype(np.int64), fq.astype(np.int64), recip, cascades)
