"""Bit-exact emulator of the fixed-point ERT kernel, batched over faces, with operation counters.

It computes exactly the integer arithmetic of :mod:`hwcodesign.quantize.fixed_ert` (the HLS
kernel's), in numpy int64, and counts what the hardware does: multiplies, comparisons, leaf
additions, image reads and bytes read from each memory, per cascade.  The counters increase with
the operations the emulator actually performs: each counter adds the element count of the
array operation that did the work (:func:`_tally`), never a formula of the model's sizes, so
that a test can hold them against the cost model's formulas and the kernel's own counters.
Leaf codebooks (a cascade's ``codebook``): VQ leaves are added as plain leaves (their
codewords), DL leaves through the L-vector and the dictionary product (:func:`_dl_step`), with
their own counters.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..bitwidth import byte_count, index_byte_count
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


def _tally(count: dict, key: str, *arrays, per: int = 1) -> None:
    """Add to ``count[key]`` the elements of the arrays an operation computed (times ``per``,
    the work of each element: values added per chosen leaf, bytes per value read)."""
    count[key] += per * sum(int(np.size(a)) for a in arrays)


def emulate(fixed: FixedERT, images, boxes=None, counters: Counters | None = None) -> np.ndarray:
    """Landmarks (B, N, 2) int32 in image pixels, Q ``out_frac``, exactly as the kernel computes
    them.  ``images`` is one uint8 image with ``boxes`` (B, 4) inclusive (left, top, right,
    bottom), or a list of (image, boxes) with ``boxes=None``.  ``counters``, if given, is filled
    with what the hardware does."""
    spec = fixed.spec
    s = spec.shape_frac
    items = [(images, boxes)] if boxes is not None else list(images)
    faces = _Faces(FaceBatch.from_items(items))  # one flat pixel buffer, each image once
    n = fixed.n_landmarks
    if counters is not None:
        counters.faces += faces.count
    if faces.count == 0:
        return np.zeros((0, n, 2), np.int32)
    cur = np.broadcast_to(fixed.mean_q, (faces.count, n, 2)).astype(np.int64).copy()
    keys = COUNTER_KEYS + (CODEBOOK_KEYS if any(c.codebook is not None for c in fixed.cascades)
                           else ())
    for ci, cas in enumerate(fixed.cascades):
        count = dict.fromkeys(keys, 0)
        p, q = _similarity(fixed, cur, count)
        feat = _feature_pixels(fixed, cas, cur, p, q, faces, count)
        leaf = _walk(cas, feat, spec, count)
        cur = _add_leaves(fixed, cas, cur, leaf, count)
        if counters is not None:
            counters.add(ci, count)
    left, top, w, h = faces.left, faces.top, faces.w, faces.h
    out = np.empty((faces.count, n, 2), dtype=np.int64)
    out[:, :, 0] = ((left << s) + w * cur[:, :, 0]) >> (s - spec.out_frac)
    out[:, :, 1] = ((top << s) + h * cur[:, :, 1]) >> (s - spec.out_frac)
    if counters is not None:
        counters.output_macs += faces.count * 2 * n
    return wrap(out, 32).astype(np.int32)


class _Faces:
    """The batch's pixels and boxes in the integer forms the kernel's steps use."""

    def __init__(self, batch: FaceBatch) -> None:
        self.pixels, self.zero, self.base = batch.pixels, batch.outside, batch.base
        self.width, self.height = batch.width.astype(np.int64), batch.height.astype(np.int64)
        self.width_u, self.height_u = self.width.astype(np.uint64), self.height.astype(np.uint64)
        box = batch.boxes
        self.count = len(box)
        self.left, self.top = box[:, 0:1], box[:, 1:2]
        self.w, self.h = box[:, 2:3] - self.left, box[:, 3:4] - self.top


def _similarity(fixed: FixedERT, cur: np.ndarray, count: dict) -> tuple[np.ndarray, np.ndarray]:
    """Step 1: the similarity (p, q), each (B, 1) Q coef_frac, from the mean shape to ``cur``."""
    spec, faces, n = fixed.spec, cur.shape[0], cur.shape[1]
    if n == 1:
        return (np.full((faces, 1), 1 << spec.coef_frac, np.int64),
                np.zeros((faces, 1), np.int64))
    fqx, fqy = fixed.fq[:, 0], fixed.fq[:, 1]
    x, y = cur[:, :, 0], cur[:, :, 1]
    dot_p = x @ fqx + y @ fqy
    dot_q = y @ fqx - x @ fqy
    _tally(count, "transform_macs", x, y, y, x)  # one MAC per element of each product
    shift, room = spec.shape_frac + spec.recip_frac - spec.coef_frac, 62 - fixed.recip_bits
    dp = sat(dot_p >> spec.mean_frac, room)
    dq = sat(dot_q >> spec.mean_frac, room)
    p = sat((dp * fixed.recip) >> shift, spec.coef_bits)[:, None]
    q = sat((dq * fixed.recip) >> shift, spec.coef_bits)[:, None]
    _tally(count, "transform_macs", p, q)  # the two products with the reciprocal
    return p, q


def _feature_pixels(fixed: FixedERT, cas, cur, p, q, faces: _Faces, count: dict) -> np.ndarray:
    """Step 2: the cascade's feature-pool pixels (B, P) int16 (0 outside the image)."""
    spec, n = fixed.spec, fixed.n_landmarks
    s, k = spec.shape_frac, spec.coef_frac + spec.delta_frac - spec.shape_frac
    half = np.int64(1) << np.int64(s - 1)
    dx, dy = cas.deltas_q[:, 0], cas.deltas_q[:, 1]
    flat_shape = cur.reshape(faces.count, 2 * n)
    ax, ay = flat_shape[:, 2 * cas.anchor_idx], flat_shape[:, 2 * cas.anchor_idx + 1]
    ux = p * dx
    qdy = q * dy
    ux -= qdy
    ux >>= k
    ux += ax
    uy = q * dx
    pdy = p * dy
    uy += pdy
    uy >>= k
    uy += ay
    px = faces.w * ux
    px += (faces.left << s) + half
    px >>= s
    py = faces.h * uy
    py += (faces.top << s) + half
    py >>= s
    # the 2x2 rotation's four products (ux, qdy, uy, pdy held them) and the two box scalings
    _tally(count, "feature_macs", ux, qdy, uy, pdy, px, py)
    # 0 <= px < width as one unsigned compare (a negative px is >= 2^63 as uint64)
    inside = (px.view(np.uint64) < faces.width_u) & (py.view(np.uint64) < faces.height_u)
    feat = faces.pixels[np.where(inside, faces.base + py * faces.width + px,
                                 faces.zero)].astype(np.int16)
    _tally(count, "image_reads", feat)
    _tally(count, "bytes_image", feat)  # uint8 pixels
    _tally(count, "bytes_pool", ax, per=index_byte_count(n) + 2 * byte_count(spec.delta_bits))
    return feat


def _walk(cas, feat: np.ndarray, spec, count: dict) -> np.ndarray:
    """Step 3: every tree walked, all at once a level at a time; the leaf (B, T) each reaches."""
    faces, pool = feat.shape
    t, n_split = cas.thresh_q.shape
    node = np.zeros((faces, t), dtype=np.intp)
    tree_base = np.arange(t) * n_split
    split_bytes = 2 * index_byte_count(pool) + byte_count(spec.threshold_bits)
    i1, i2, th = _split_tables(cas)
    flat_feat, feat_row = feat.reshape(-1), np.arange(faces)[:, None] * pool
    for _ in range(cas.depth):
        at = tree_base + node
        go_left = flat_feat[feat_row + i1[at]] - flat_feat[feat_row + i2[at]] > th[at]
        node = 2 * node + 2 - go_left
        _tally(count, "comparisons", go_left)
        _tally(count, "bytes_splits", go_left, per=split_bytes)
    return node - n_split


def _add_leaves(fixed: FixedERT, cas, cur: np.ndarray, leaf: np.ndarray, count: dict
                ) -> np.ndarray:
    """Step 4: the reached leaves summed exactly and added to the shape under the overflow
    rule (plain and VQ leaves as leaf vectors, DL leaves through the dictionary)."""
    spec = fixed.spec
    faces, n = cur.shape[0], cur.shape[1]
    t, n_split = cas.thresh_q.shape
    exp_bytes = byte_count(spec.leaf_exponent_bits)  # 0 without per-leaf shifts
    flat_cur = cur.reshape(faces, 2 * n)
    code = cas.codebook
    if code is not None and code.method == "dl":
        flat_cur = _dl_step(flat_cur, code, leaf, spec, count)
        return flat_cur.reshape(faces, n, 2)
    chosen = leaf + (np.arange(t) * (n_split + 1))
    if faces <= GATHER_FACES:
        flat_cur = _accumulate_gathered(flat_cur, cas, chosen, spec.shape_bits,
                                        spec.acc_overflow)
    else:
        flat_cur = _accumulate(flat_cur, _leaf_matrix(cas), chosen, cas.leaf_shift,
                               spec.shape_bits, spec.acc_overflow)
    values = cas.leaves_q.shape[2]  # each chosen leaf adds its 2N values
    _tally(count, "leaf_adds", chosen, per=values)
    if code is None:
        _tally(count, "bytes_leaves", chosen, per=values * byte_count(spec.leaf_bits))
        _tally(count, "bytes_leaf_exps", chosen, per=exp_bytes)
    else:  # VQ: the leaf's code, then its codeword (and the codeword's shift)
        _tally(count, "bytes_leaves", chosen, per=index_byte_count(code.size))
        _tally(count, "bytes_codebook", chosen,
               per=values * byte_count(spec.codeword_bits) + exp_bytes)
    return flat_cur.reshape(faces, n, 2)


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


def _dl_step(cur, code, leaf, spec, count):
    """cur (B, 2N) plus a DL cascade's increment for the reached leaves ``leaf`` (B, T): the
    L-vector of summed coefficients, the dictionary product, the rounding shift, the overflow
    rule once (step 3, DL, of the spec).

    The L-vector is a bincount with float64 weights, exact because every partial sum is an
    integer below ``code_bound`` < 2^(code_acc_bits - 1) <= 2^39; the product is int64 and
    cannot overflow (quantizing checked atom_bits + code_acc_bits + log2 L <= 64).  ``count``
    takes the coefficients added, the product's MACs, the coordinates updated and the bytes
    of the codes and atoms read."""
    faces, trees = leaf.shape
    t = np.arange(trees)
    idx, val = code.atom_idx[t, leaf], code.codes_q[t, leaf]          # (B, T, alpha)
    _tally(count, "code_adds", val)
    _tally(count, "bytes_leaves", val, per=index_byte_count(code.size)
           + byte_count(spec.code_bits))
    flat = (np.arange(faces)[:, None, None] * code.size + idx).reshape(-1)
    lam = np.bincount(flat, weights=val.reshape(-1).astype(np.float64),
                      minlength=faces * code.size).astype(np.int64).reshape(faces, code.size)
    dot = lam @ code.atoms_q.T                                          # (B, 2N) int64
    # each of the B x 2N dot products runs over the L atoms
    _tally(count, "decode_macs", dot, per=code.size)
    _tally(count, "bytes_codebook", dot, per=code.size * byte_count(spec.atom_bits))
    r = code.decode_shift
    if r >= 0:
        step = (dot + (np.int64(1) << np.int64(r - 1) if r > 0 else 0)) >> np.int64(r)
    else:   # coarser than the shape: exact (|dot| << -r < 2^63, checked when quantizing)
        step = dot << np.int64(-r)
    _tally(count, "leaf_adds", step)  # one add into the shape per coordinate
    bits = spec.shape_bits
    return wrap(cur + step, bits) if spec.acc_overflow == "wrap" else sat(cur + step, bits)


def to_pixels(landmarks_q: np.ndarray, out_frac: int) -> np.ndarray:
    """Fixed-point landmarks (Q ``out_frac``) as float64 image pixels."""
    return landmarks_q.astype(np.float64) / float(1 << out_frac)
