"""Read and write dlib's ``shape_predictor`` serialization (the ``.dat`` files).

The file is, in order: ``int version`` (1); ``matrix<float,0,1> initial_shape``;
``vector<vector<regression_tree>> forests``; ``vector<vector<unsigned long>> anchor_idx``;
``vector<vector<vector<float,2>>> deltas``.  A regression tree is ``vector<split_feature>``
(``unsigned long idx1, idx2; float thresh``) followed by ``vector<matrix<float,0,1>>`` leaves.
A vector is its ``unsigned long`` length then its items; a matrix is ``-rows, -cols`` (negated:
dlib's current matrix format) then its items row by row.

Every number is one dlib integer token: a control byte (bit 7 sign, bits 0-3 the count n of
magnitude bytes) and n little-endian bytes.  A float is two tokens, the mantissa (int64) first
and the exponent (int16) second, value = mantissa * 2^exponent; dlib writes the 24-bit frexp
mantissa with trailing zero bytes shifted off, and exponents 32000/32001/32002 for +inf/-inf/nan.

Decoding splits the token stream in C (:mod:`._native`, with a pure-Python fallback) and
parses the structure with numpy a cascade at a time; encoding is fully vectorised.  The writer is
canonical, so decoding then encoding a file dlib wrote gives the same bytes.
"""

from __future__ import annotations

import mmap
import os
import stat
import warnings
from pathlib import Path

import numpy as np

from .._io import atomic_open
from ..errors import ModelFormatError
from .model import Cascade, ERTModel

try:
    from ._native import encode as _c_encode
    from ._native import tokenize as _c_tokenize
except ImportError:  # pragma: no cover - exercised only without a C compiler at install time
    _c_encode = _c_tokenize = None

VERSION = 1
_INF_EXP, _NINF_EXP, _NAN_EXP = 32000, 32001, 32002
_FLOAT_DIGITS = 24  # std::numeric_limits<float>::digits
_TREES_PER_PART = 64  # trees encoded at a time when writing
#: largest model file read (10x dlib's 68-point model): its tokens take ~5x its size in memory
MAX_DAT_BYTES = 1 << 30
_HEADER_BYTES = 256  # the version token and a dlib object's name tag, read before the rest


# ---------------------------------------------------------------------------------------------
# tokens
# ---------------------------------------------------------------------------------------------

def _py_tokenize(data: bytes, start: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Pure-Python twin of the C tokenizer (slow; used when the extension is not built)."""
    values, lengths = [], []
    i, n = start, len(data)
    while i < n:
        control = data[i]
        size = control & 0x0F
        if control & 0x70 or not 1 <= size <= 8:
            raise ValueError(f"{i}:invalid integer control byte 0x{control:02x}")
        if i + 1 + size > n:
            raise ValueError(f"{i}:integer needs {size} bytes but the data ends")
        if size == 8 and data[i + 8] & 0x80:
            raise ValueError(f"{i}:integer does not fit in 63 bits")
        magnitude = int.from_bytes(data[i + 1:i + 1 + size], "little")
        values.append(-magnitude if control & 0x80 else magnitude)
        lengths.append(1 + size)
        i += 1 + size
    return np.array(values, dtype=np.int64), np.array(lengths, dtype=np.uint8)


def _tokenize(data: bytes, start: int) -> tuple[np.ndarray, np.ndarray]:
    if _c_tokenize is None:
        warnings.warn("hwcodesign's C decoder is not built; loading .dat files will be slow "
                      "(reinstall with a C compiler available)", RuntimeWarning, stacklevel=3)
        return _py_tokenize(data, start)
    values, lengths = _c_tokenize(data, start)
    return np.frombuffer(values, dtype=np.int64), np.frombuffer(lengths, dtype=np.uint8)


def encode_ints(values: np.ndarray) -> bytes:
    """Encode int64 values as dlib integer tokens (C, or vectorised numpy without it)."""
    v = np.ascontiguousarray(values, dtype=np.int64).ravel()
    if _c_encode is not None:
        return _c_encode(v)
    return _np_encode_ints(v)


def _np_encode_ints(v: np.ndarray) -> bytes:
    mag = np.abs(v).astype(np.uint64)
    nbytes = np.ones(v.shape, dtype=np.int64)
    for k in range(1, 8):
        nbytes += mag >= np.uint64(1 << (8 * k))
    starts = np.zeros(v.shape, dtype=np.int64)
    np.cumsum(1 + nbytes[:-1], out=starts[1:])
    out = np.zeros(int(starts[-1] + 1 + nbytes[-1]) if v.size else 0, dtype=np.uint8)
    out[starts] = (nbytes | np.where(v < 0, 0x80, 0)).astype(np.uint8)
    for k in range(8):
        sel = nbytes > k
        byte = (mag[sel] >> np.uint64(8 * k)) & np.uint64(0xFF)
        out[starts[sel] + 1 + k] = byte.astype(np.uint8)
    return out.tobytes()


def encode_floats(x: np.ndarray) -> np.ndarray:
    """dlib's (mantissa, exponent) pairs for float32 values, shape x.shape + (2,)."""
    x = np.asarray(x, dtype=np.float32)
    mant = np.zeros(x.shape, dtype=np.int64)
    exp = np.zeros(x.shape, dtype=np.int64)
    finite = np.isfinite(x)
    m, e = np.frexp(x[finite])
    fm = (m.astype(np.float64) * float(1 << _FLOAT_DIGITS)).astype(np.int64)
    fe = e.astype(np.int64) - _FLOAT_DIGITS
    for _ in range(8):  # shift off trailing zero bytes, as dlib does, at most 8 times
        zero = (fm & 0xFF) == 0
        if not zero.any():
            break
        fm[zero] >>= 8
        fe[zero] += 8
    mant[finite], exp[finite] = fm, fe
    exp[np.isposinf(x)] = _INF_EXP
    exp[np.isneginf(x)] = _NINF_EXP
    exp[np.isnan(x)] = _NAN_EXP
    return np.stack([mant, exp], axis=-1)


def _decode_floats(mant: np.ndarray, exp: np.ndarray) -> np.ndarray:
    special = exp >= _INF_EXP
    with np.errstate(over="ignore"):  # huge exponents are +-inf, as ldexp gives in C
        out = np.ldexp(mant.astype(np.float64), np.where(special, 0, exp)).astype(np.float32)
    if special.any():
        out[exp == _INF_EXP] = np.inf
        out[exp == _NINF_EXP] = -np.inf
        out[exp >= _NAN_EXP] = np.nan
    return out


# ---------------------------------------------------------------------------------------------
# decoding
# ---------------------------------------------------------------------------------------------

class _Tokens:
    """A cursor over the token stream that reports errors with their byte offsets."""

    def __init__(self, values: np.ndarray, lengths: np.ndarray, start: int, source: str):
        self.v, self.lengths, self.start, self.source = values, lengths, start, source
        self.k = 0

    def offset(self, k: int | None = None) -> int:
        k = self.k if k is None else k
        return self.start + int(self.lengths[:k].sum(dtype=np.int64))

    def error(self, what: str, k: int | None = None) -> ModelFormatError:
        return ModelFormatError(f"{self.source}: byte {self.offset(k)}: {what}")

    def remaining(self) -> int:
        return len(self.v) - self.k

    def take(self, count: int, what: str) -> np.ndarray:
        if count > self.remaining():
            raise self.error(f"{what}: needs {count} numbers but the file ends after "
                             f"{self.remaining()} (truncated or corrupt)")
        out = self.v[self.k:self.k + count]
        self.k += count
        return out

    def uint(self, what: str, limit: int | None = None) -> int:
        value = int(self.take(1, what)[0])
        if value < 0:
            raise self.error(f"{what} is negative ({value})", self.k - 1)
        if limit is not None and value > limit:
            raise self.error(f"{what} is {value}, more than the {limit} the rest of the file "
                             "can hold", self.k - 1)
        return value

    def floats(self, count: int, what: str) -> np.ndarray:
        k0 = self.k
        pairs = self.take(2 * count, what).reshape(count, 2)
        _check_exponents(pairs[:, 1], self, k0, what)
        return _decode_floats(pairs[:, 0], pairs[:, 1])


def _check_exponents(exp: np.ndarray, tokens: _Tokens, k0: int, what: str) -> None:
    bad = np.flatnonzero(np.abs(exp) > 32767)
    if bad.size:
        # exponents sit at every other token starting at k0 + 1 for plain float runs; report
        # the first offending value (position is approximate for strided layouts)
        raise tokens.error(f"{what}: float exponent {int(exp.flat[bad[0]])} is outside int16",
                           k0)


def _decode_cascade(tok: _Tokens, c: int, n2: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    where = f"cascade {c}"
    n_trees = tok.uint(f"{where}: tree count", tok.remaining())
    if n_trees == 0:
        raise tok.error(f"{where} has no trees")
    k_tree = tok.k
    n_splits = tok.uint(f"{where} tree 0: split count", tok.remaining())
    n_leaves = n_splits + 1
    if n_leaves & (n_leaves - 1):
        raise tok.error(f"{where} tree 0: {n_splits} splits do not make a complete binary tree",
                        k_tree)
    tok.k = k_tree
    leaf_tokens = 2 + 2 * n2
    per_tree = 1 + 4 * n_splits + 1 + n_leaves * leaf_tokens
    block = tok.take(n_trees * per_tree, f"{where}: {n_trees} trees of depth "
                     f"{n_leaves.bit_length() - 1}").reshape(n_trees, per_tree)

    def first_bad(ok: np.ndarray, column: int, describe) -> None:
        bad = np.flatnonzero(~ok)
        if bad.size:
            t = int(bad[0])
            raise tok.error(f"{where} tree {t}: {describe(t)} (trees of one cascade must have "
                            "the same depth and leaf size)", k_tree + t * per_tree + column)

    col = 1 + 4 * n_splits
    first_bad(block[:, 0] == n_splits, 0,
              lambda t: f"{int(block[t, 0])} splits, expected {n_splits}")
    first_bad(block[:, col] == n_leaves, col,
              lambda t: f"{int(block[t, col])} leaves, expected {n_leaves}")
    leaf_block = block[:, col + 1:].reshape(n_trees, n_leaves, leaf_tokens)
    header_ok = (leaf_block[:, :, 0] == -n2) & (leaf_block[:, :, 1] == -1)
    first_bad(header_ok.all(axis=1), col + 1, lambda t: f"a leaf is not a {n2}x1 float matrix")

    splits = block[:, 1:col].reshape(n_trees, n_splits, 4)
    split_idx = splits[:, :, :2]
    if split_idx.size and split_idx.min() < 0:
        raise tok.error(f"{where}: negative split pixel index", k_tree)
    exps = np.concatenate([splits[:, :, 3].ravel(), leaf_block[:, :, 3::2].ravel()])
    _check_exponents(exps, tok, k_tree, f"{where} trees")
    thresh = _decode_floats(splits[:, :, 2], splits[:, :, 3])
    leaves = _decode_floats(leaf_block[:, :, 2::2], leaf_block[:, :, 3::2])
    return split_idx.astype(np.int64), thresh, leaves


def _first_token(data: bytes, at: int) -> tuple[int, int] | None:
    """(value, length) of the token at byte ``at``, or None if there is no valid one."""
    if at >= len(data):
        return None
    try:
        values, lengths = _py_tokenize(data[at:at + 1 + (data[at] & 0x0F)])
    except ValueError:
        return None
    return (int(values[0]), int(lengths[0])) if values.size == 1 else None


def _check_header(data: bytes, source: str) -> int:
    """Refuse files that are not shape predictors before decoding them; return where the
    tokens after the version start."""
    version = _first_token(data, 0)
    if version is None or version[0] != VERSION:
        found = "unreadable" if version is None else version[0]
        raise ModelFormatError(f"{source}: byte 0: not a dlib shape_predictor file (version "
                               f"field is {found}, expected {VERSION})")
    rows = _first_token(data, version[1])
    if rows is not None and 0 < rows[0] <= 200:
        # dlib's other objects (DNNs, detectors) start with a serialized string naming them
        name = data[version[1] + rows[1]:version[1] + rows[1] + rows[0]]
        if name.isascii() and name.decode("ascii").isprintable():
            raise ModelFormatError(f"{source}: not a dlib shape_predictor file (it holds a "
                                   f"dlib object tagged {name.decode('ascii')!r})")
    return version[1]


def decode_dat(data: bytes, source: str = "<bytes>") -> ERTModel:
    """Decode the bytes of a dlib shape_predictor file (``bytes``, or a buffer such as an
    ``mmap``) into an :class:`ERTModel`."""
    if not isinstance(data, bytes | mmap.mmap):
        data = bytes(data)
    if not data:
        raise ModelFormatError(f"{source}: empty file, not a dlib shape predictor")
    start = _check_header(data, source)
    try:
        values, lengths = _tokenize(data, start)
    except ValueError as exc:
        offset, _, reason = str(exc).partition(":")
        raise ModelFormatError(f"{source}: byte {offset}: {reason} (truncated or corrupt "
                               "file)") from None
    tok = _Tokens(values, lengths, start, source)

    rows, cols = int(tok.take(1, "initial_shape rows")[0]), int(tok.take(1, "initial_shape "
                                                                            "cols")[0])
    if rows >= 0 or cols != -1 or (-rows) % 2 or -rows > tok.remaining():
        raise tok.error(f"initial_shape must be a column of 2N floats in dlib's matrix format, "
                        f"header is ({rows}, {cols})", 0)
    n2 = -rows
    mean_shape = tok.floats(n2, "initial_shape").reshape(-1, 2)

    n_cascades = tok.uint("cascade count", tok.remaining())
    forests = [_decode_cascade(tok, c, n2) for c in range(n_cascades)]

    n_anchor = tok.uint("anchor_idx cascade count", tok.remaining())
    if n_anchor != n_cascades:
        raise tok.error(f"anchor_idx has {n_anchor} cascades, forests have {n_cascades}",
                        tok.k - 1)
    anchors = []
    for c in range(n_cascades):
        p = tok.uint(f"cascade {c}: feature pool size", tok.remaining())
        k0 = tok.k
        a = tok.take(p, f"cascade {c}: anchor_idx").astype(np.int64)
        if a.size and (a.min() < 0 or a.max() >= n2 // 2):
            raise tok.error(f"cascade {c}: anchor index outside 0..{n2 // 2 - 1}", k0)
        anchors.append(a)
    n_deltas = tok.uint("deltas cascade count", tok.remaining())
    if n_deltas != n_cascades:
        raise tok.error(f"deltas has {n_deltas} cascades, forests have {n_cascades}", tok.k - 1)
    cascades = []
    for c, ((split_idx, thresh, leaves), a) in enumerate(zip(forests, anchors)):
        p = tok.uint(f"cascade {c}: delta count", tok.remaining())
        if p != a.size:
            raise tok.error(f"cascade {c}: {p} deltas for {a.size} anchors", tok.k - 1)
        deltas = tok.floats(2 * p, f"cascade {c}: deltas").reshape(p, 2)
        if split_idx.size and split_idx.max() >= p:
            raise ModelFormatError(f"{source}: cascade {c}: split pixel index "
                                   f"{int(split_idx.max())} outside the feature pool of {p}")
        cascades.append(Cascade(a, deltas, split_idx, thresh, leaves))
    if tok.remaining():
        raise tok.error(f"{tok.remaining()} unexpected numbers after the end of the model")
    try:
        return ERTModel(mean_shape, cascades)
    except ModelFormatError as exc:  # e.g. a NaN leaf: name the file too
        raise ModelFormatError(f"{source}: {exc}") from None


def load_dat(path: str | os.PathLike) -> ERTModel:
    """Load a dlib ``shape_predictor`` ``.dat`` file; raise ModelFormatError if it is not one.

    The cost is bounded before any work: only a regular file is read (a FIFO, device or
    folder is refused without blocking), its header is checked from its first bytes, a file
    over :data:`MAX_DAT_BYTES` is refused, and the rest is mapped, not copied, into memory."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise ModelFormatError(f"{path}: cannot read model file ({exc.strerror})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            kind = "a folder" if stat.S_ISDIR(info.st_mode) else "not a regular file"
            raise ModelFormatError(f"{path}: {kind}; a model is a .dat file")
        if info.st_size == 0:
            raise ModelFormatError(f"{path}: empty file, not a dlib shape predictor")
        _check_header(os.pread(fd, _HEADER_BYTES, 0), str(path))
        if info.st_size > MAX_DAT_BYTES:
            raise ModelFormatError(f"{path}: {info.st_size:,} bytes, more than the "
                                   f"{MAX_DAT_BYTES:,} a shape predictor may have (dlib's "
                                   "68-point model has 99,693,937)")
        try:
            data = mmap.mmap(fd, 0, access=mmap.ACCESS_READ)
        except (OSError, ValueError) as exc:
            raise ModelFormatError(f"{path}: cannot read model file ({exc})") from None
    finally:
        os.close(fd)
    try:
        return decode_dat(data, str(path))
    finally:
        data.close()


# ---------------------------------------------------------------------------------------------
# encoding
# ---------------------------------------------------------------------------------------------

def _float_tokens(x: np.ndarray) -> np.ndarray:
    return encode_floats(x).reshape(-1)


def encode_dat(model: ERTModel) -> bytes:
    """Encode a model in dlib's shape_predictor format (the bytes dlib itself would write)."""
    return b"".join(_encode_parts(model))


def _encode_parts(model: ERTModel):
    """The encoding in pieces, a cascade at a time, so temporaries stay one cascade's size."""
    model.validate()
    n2 = 2 * model.n_landmarks

    def ints(*parts) -> bytes:
        return encode_ints(np.concatenate([np.asarray(p, dtype=np.int64).reshape(-1)
                                           for p in parts]))

    yield ints([VERSION, -n2, -1], _float_tokens(model.mean_shape), [model.n_cascades])
    for cas in model.cascades:
        t, n_leaves = cas.leaves.shape[:2]
        s = n_leaves - 1
        yield ints([t])
        for a in range(0, t, _TREES_PER_PART):
            part = slice(a, a + _TREES_PER_PART)
            idx, thresh, leaves = cas.split_idx[part], cas.split_thresh[part], cas.leaves[part]
            m = len(leaves)
            splits = np.concatenate([idx.astype(np.int64), encode_floats(thresh)],
                                    axis=2).reshape(m, 4 * s)
            leaf_tokens = np.concatenate([
                np.broadcast_to(np.array([-n2, -1], dtype=np.int64), (m, n_leaves, 2)),
                encode_floats(leaves).reshape(m, n_leaves, 2 * n2)], axis=2).reshape(m, -1)
            yield ints(np.concatenate([np.full((m, 1), s, dtype=np.int64), splits,
                                       np.full((m, 1), n_leaves, dtype=np.int64), leaf_tokens],
                                      axis=1))
    yield ints([model.n_cascades], *[np.concatenate([[c.feature_pool_size], c.anchor_idx])
                                     for c in model.cascades])
    yield ints([model.n_cascades], *[np.concatenate([[c.feature_pool_size],
                                                      _float_tokens(c.deltas)])
                                     for c in model.cascades])


def save_dat(model: ERTModel, path: str | os.PathLike) -> None:
    """Write ``model`` to ``path`` in dlib's format, atomically (streamed a cascade at a time)."""
    with atomic_open(path, "wb") as f:
        for part in _encode_parts(model):
            f.write(part)
