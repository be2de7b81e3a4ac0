"""Bit-exact emulator of the fixed-point ERT kernel, batched over faces, with operation counters.

It computes exactly the integer arithmetic of :mod:`hwcodesign.quantize.fixed_ert` (the HLS
kernel's), in numpy int64, and counts what the hardware does: multiplies, comparisons, leaf
additions, image reads and bytes read from each memory, per cascade.  The counters increase with
the operations the emulator actually performs (element counts of its array operations), so a
test can hold them against the cost model's formulas.  Leaf codebooks (a cascade's
``codebook``): VQ leaves are added as plain leaves (their codewords), DL leaves through the
L-vector and the dictionary product (:func:`_dl_step`), with their own counters.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..ert.predictor import FaceBatch
from ..quantize.fixed_ert import FixedERT
from ..quantize.scaling import sat, wrap

COUNTER_KEYS = ("transform_macs", "feature_macs", "comparisons", "leaf_adds", "image_reads",
                "bytes_image", "bytes_splits", "bytes_leaves", "bytes_leaf_exps", "bytes_pool")
#: counted as well (every cascade) when the model has leaf codebooks: DL coefficient adds into
#: the L-vector, DL dictionary-product MACs, and codeword / atom bytes read
CODEBOOK_KEYS = ("code_adds", "decode_macs", "bytes_codebook")
#: up to this many faces a batch gathers its leaves (:func:`_accumulate_gathered`); more share
#: one pass over the leaf table (:func:`_accumulate`)
GATHER_FACES = 4


def index_bytes(count: int) -> int:
    """Bytes of the narrowest unsigned integer that indexes ``count`` items."""
    return (max(1, (count - 1).bit_length()) + 7) // 8


@dataclass
class Counters:
    """Operation and memory-traffic counts of one emulated batch, per cascade and in total."""

    faces: int = 0
    per_cascade: list[dict] = field(default_factory=list)
    output_macs: int = 0

    def add(self, cascade: int, count: dict) -> None:
        if cascade == len(self.per_cascade):
            self.per_cascade.append(dict.fromkeys(count, 0))
        for key, value in count.items():
            self.per_cascade[cascade][key] = self.per_cascade[cascade].get(key, 0) + value

    def total(self) -> dict:
        keys = dict.fromkeys(k for c in self.per_cascade for k in c) or dict.fromkeys(COUNTER_KEYS)
        out = {k: sum(c.get(k, 0) for c in self.per_cascade) for k in keys}
        out["output_macs"] = self.output_macs
        return out

    def per_face(self) -> dict:
        """Totals divided by the number of faces (exact: every face does the same work)."""
        return {k: v // max(1, self.faces) for k, v in self.total().items()}


def emulate(fixed: FixedERT, images, boxes=None, counters: Counters | None = None) -> np.ndarray:
    """Landmarks (B, N, 2) int32 in image pixels, Q ``out_frac``, exactly as the kernel computes
    them.  ``images`` is one uint8 image with ``boxes`` (B, 4) inclusive (left, top, right,
    bottom), or a list of (image, boxes) with ``boxes=None``.  ``counters``, if given, is filled
    with what the hardware does."""
    spec = fixed.spec
    s, c_frac, r_frac, d_frac = spec.shape_frac, spec.coef_frac, spec.recip_frac, spec.delta_frac
    items = [(images, boxes)] if boxes is not None else list(images)
    batch = FaceBatch.from_items(items)  # one flat pixel buffer, each image once
    n = fixed.n_landmarks
    pixels, zero = batch.pixels, batch.outside
    base, width, height = batch.base, batch.width.astype(np.int64), batch.height.astype(np.int64)
    width_u, height_u = width.astype(np.uint64), height.astype(np.uint64)
    box = batch.boxes
    faces = len(box)
    left, top = box[:, 0:1], box[:, 1:2]
    w, h = box[:, 2:3] - left, box[:, 3:4] - top
    if counters is not None:
        counters.faces += faces
    if faces == 0:
        return np.zeros((0, n, 2), np.int32)

    acc_bits, half = spec.shape_bits, np.int64(1) << np.int64(s - 1)
    cur = np.broadcast_to(fixed.mean_q, (faces, n, 2)).astype(np.int64).copy()
    fqx, fqy = fixed.fq[:, 0], fixed.fq[:, 1]
    k = c_frac + d_frac - s
    rows = np.arange(faces)[:, None]
    leaf_bytes = (spec.leaf_bits + 7) // 8
    exp_bytes = (spec.leaf_exponent_bits + 7) // 8  # 0 without per-leaf shifts
    keys = COUNTER_KEYS + (CODEBOOK_KEYS if any(c.codebook is not None for c in fixed.cascades)
                           else ())
    for ci, cas in enumerate(fixed.cascades):
        count = dict.fromkeys(keys, 0)
        # 1. similarity from the mean shape to the current shape
        if n > 1:
            dot_p = cur[:, :, 0] @ fqx + cur[:, :, 1] @ fqy
            dot_q = cur[:, :, 1] @ fqx - cur[:, :, 0] @ fqy
            shift, room = s + r_frac - c_frac, 62 - fixed.recip_bits
            dp = sat(dot_p >> spec.mean_frac, room)
            dq = sat(dot_q >> spec.mean_frac, room)
            p = sat((dp * fixed.recip) >> shift, spec.coef_bits)[:, None]
            q = sat((dq * fixed.recip) >> shift, spec.coef_bits)[:, None]
            count["transform_macs"] += faces * (4 * n + 2)
        else:
            p = np.full((faces, 1), 1 << c_frac, np.int64)
            q = np.zeros((faces, 1), np.int64)
        # 2. feature pixels
        dx, dy = cas.deltas_q[:, 0], cas.deltas_q[:, 1]
        flat_shape = cur.reshape(faces, 2 * n)
        ax, ay = flat_shape[:, 2 * cas.anchor_idx], flat_shape[:, 2 * cas.anchor_idx + 1]
        ux = p * dx
        ux -= q * dy
        ux >>= k
        ux += ax
        uy = q * dx
        uy += p * dy
        uy >>= k
        uy += ay
        px = w * ux
        px += (left << s) + half
        px >>= s
        py = h * uy
        py += (top << s) + half
        py >>= s
        pool = cas.feature_pool_size
        count["feature_macs"] += faces * pool * 6
        # 0 <= px < width as one unsigned compare (a negative px is >= 2^63 as uint64)
        inside = (px.view(np.uint64) < width_u) & (py.view(np.uint64) < height_u)
        feat = pixels[np.where(inside, base + py * width + px, zero)].astype(np.int16)
        count["image_reads"] += feat.size
        count["bytes_image"] += feat.size
        count["bytes_pool"] += faces * pool * (index_bytes(n) + 2 * ((spec.delta_bits + 7) // 8))
        # 3. trees, all at once a level at a time
        t, n_split = cas.thresh_q.shape
        node = np.zeros((faces, t), dtype=np.intp)
        tree_base = np.arange(t) * n_split
        split_bytes = 2 * index_bytes(pool) + (spec.threshold_bits + 7) // 8
        i1, i2, th = _split_tables(cas)
        flat_feat, feat_row = feat.reshape(-1), rows * pool
        for _ in range(cas.depth):
            at = tree_base + node
            go_left = flat_feat[feat_row + i1[at]] - flat_feat[feat_row + i2[at]] > th[at]
            node = 2 * node + 2 - go_left
            count["comparisons"] += go_left.size
            count["bytes_splits"] += go_left.size * split_bytes
        leaf = node - n_split  # (B, T)
        flat_cur = cur.reshape(faces, 2 * n)
        code = cas.codebook
        if code is not None and code.method == "dl":
            flat_cur = _dl_step(flat_cur, code, leaf, acc_bits, spec.acc_overflow)
            count["code_adds"] += faces * t * code.nonzeros
            count["decode_macs"] += faces * 2 * n * code.size
            count["leaf_adds"] += faces * 2 * n
            count["bytes_leaves"] += faces * t * code.nonzeros * (
                index_bytes(code.size) + (spec.code_bits + 7) // 8)
            count["bytes_codebook"] += faces * 2 * n * code.size * ((spec.atom_bits + 7) // 8)
        else:
            chosen = leaf + (np.arange(t) * (n_split + 1))
            if faces <= GATHER_FACES:
                flat_cur = _accumulate_gathered(flat_cur, cas, chosen, acc_bits,
                                                spec.acc_overflow)
            else:
                flat_cur = _accumulate(flat_cur, _leaf_matrix(cas), chosen, cas.leaf_shift,
                                       acc_bits, spec.acc_overflow)
            count["leaf_adds"] += faces * t * 2 * n
            if code is None:
                count["bytes_leaves"] += faces * t * 2 * n * leaf_bytes
                count["bytes_leaf_exps"] += faces * t * exp_bytes
            else:  # VQ: the leaf's code, then its codeword (and the codeword's shift)
                count["bytes_leaves"] += faces * t * index_bytes(code.size)
                count["bytes_codebook"] += faces * t * (
                    2 * n * ((spec.codeword_bits + 7) // 8) + exp_bytes)
        cur = flat_cur.reshape(faces, n, 2)
        if counters is not None:
            counters.add(ci, count)
    out = np.empty((faces, n, 2), dtype=np.int64)
    out[:, :, 0] = ((left << s) + w * cur[:, :, 0]) >> (s - spec.out_frac)
    out[:, :, 1] = ((top << s) + h * cur[:, :, 1]) >> (s - spec.out_frac)
    if counters is not None:
        counters.output_macs += faces * 2 * n
    return wrap(out, 32).astype(np.int32)


def _cached(cas, key: str, sources: tuple, make):
    """``make()``, kept on the cascade object under ``key`` while ``sources`` (its arrays) are the
    same objects: the emulator converts a model's tables once, not on every call."""
    hit = cas.__dict__.get(key)
    if hit is None or len(hit[0]) != len(sources) or any(a is not b for a, b in
                                                          zip(hit[0], sources)):
        hit = (sources, make())
        cas.__dict__[key] = hit
    return hit[1]


def _split_tables(cas):
    """A cascade's split pixel indices (both intp) and integer thresholds (int16), flat over
    (tree, node)."""
    return _cached(cas, "_emulator_splits", (cas.split_idx, cas.thresh_q), lambda: (
        cas.split_idx[:, :, 0].reshape(-1).astype(np.intp),
        cas.split_idx[:, :, 1].reshape(-1).astype(np.intp),
        cas.thresh_q.reshape(-1).astype(np.int16)))


def _leaf_matrix(cas):
    """(matrix, k): a plain or VQ cascade's leaf values v (T·L, 2N) in the float form of the
    one-hot product of :func:`_accumulate`, which is exact because every partial sum of one
    leaf per tree is an integer the float type holds:

    - float32 v, k None, where ``leaf_bound`` < 2^24;
    - float32 [v >> k | v & (2^k - 1)] (T·L, 4N), where T·2^k <= 2^24 bounds the low parts'
      sums and leaf_bound / 2^k + T < 2^24 the high parts' (float32 products are about twice
      as fast as float64 ones);
    - else float64 v, k None (sums below 2^53, which quantizing guarantees)."""
    def make():
        values = cas.leaf_values.reshape(-1, cas.leaf_values.shape[-1])
        trees, bound = cas.leaf_values.shape[0], int(cas.leaf_bound.max(initial=0))
        if bound < 1 << 24:
            return values.astype(np.float32), None
        k = ((1 << 24) // max(1, trees)).bit_length() - 1
        if k >= 1 and (bound >> k) + trees < 1 << 24:
            return np.concatenate([values >> k, values & ((1 << k) - 1)],
                                  axis=1).astype(np.float32), k
        return values.astype(np.float64), None
    return _cached(cas, "_emulator_leaves", (cas.leaves_q, cas.leaf_exp), make)


def _accumulate(cur, leaves, chosen, shift, bits, overflow):
    """cur (B, D) + the exact sum of the chosen leaves (B, T), shifted, with the accumulator's
    overflow rule applied once (step 3 of the spec).

    The sum is one matrix product of the faces' one-hot leaf choices with the leaf table
    ``leaves`` = (matrix, k) of :func:`_leaf_matrix`, exact in its float type."""
    matrix, k = leaves
    faces = chosen.shape[0]
    onehot = np.zeros((faces, matrix.shape[0]), dtype=matrix.dtype)
    onehot.reshape(-1)[(np.arange(faces)[:, None] * matrix.shape[0] + chosen).reshape(-1)] = 1
    total = (onehot @ matrix).astype(np.int64)
    if k is not None:
        half = matrix.shape[1] // 2
        total = (total[:, :half] << np.int64(k)) + total[:, half:]
    total <<= np.int64(shift)
    return wrap(cur + total, bits) if overflow == "wrap" else sat(cur + total, bits)


def _accumulate_gathered(cur, cas, chosen, bits, overflow):
    """:func:`_accumulate` for a few faces: the chosen leaves (B, T) gathered as int64 and
    summed (exact, the same integers), then shifted and the overflow rule applied once.  For one
    face this reads T leaves instead of the whole (T·L, 2N) leaf table that the one-hot product
    streams through."""
    values = cas.leaf_values.reshape(-1, cas.leaf_values.shape[-1])
    total = values[chosen].sum(axis=1)
    total <<= np.int64(cas.leaf_shift)
    return wrap(cur + total, bits) if overflow == "wrap" else sat(cur + total, bits)


def _dl_step(cur, code, leaf, bits, overflow):
    """cur (B, 2N) plus a DL cascade's increment for the reached leaves ``leaf`` (B, T): the
    L-vector of summed coefficients, the dictionary product, the rounding shift, the overflow
    rule once (step 3, DL, of the spec).

    The L-vector is a bincount with float64 weights, exact because every partial sum is an
    integer below ``code_bound`` < 2^(code_acc_bits - 1) <= 2^39; the product is int64 and
    cannot overflow (quantizing checked atom_bits + code_acc_bits + log2 L <= 64)."""
    faces, trees = leaf.shape
    t = np.arange(trees)
    idx, val = code.atom_idx[t, leaf], code.codes_q[t, leaf]          # (B, T, alpha)
    flat = (np.arange(faces)[:, None, None] * code.size + idx).reshape(-1)
    lam = np.bincount(flat, weights=val.reshape(-1).astype(np.float64),
                      minlength=faces * code.size).astype(np.int64).reshape(faces, code.size)
    dot = lam @ code.atoms_q.T                                          # (B, 2N) int64
    r = code.decode_shift
    step = (dot + (np.int64(1) << np.int64(r - 1) if r > 0 else 0)) >> np.int64(r)
    return wrap(cur + step, bits) if overflow == "wrap" else sat(cur + step, bits)


def to_pixels(landmarks_q: np.ndarray, out_frac: int) -> np.ndarray:
    """Fixed-point landmarks (Q ``out_frac``) as float64 image pixels."""
    return landmarks_q.astype(np.float64) / float(1 << out_frac)
