"""The HLS emit stage of the fixed-point ERT: a Vitis HLS project that computes, bit for bit,
what :func:`hwcodesign.verify.emulator.emulate` computes.

:func:`export_hls` fills the hand-written templates of ``hls_kernels/ert/`` (``{{name}}``
placeholders, no template engine) and writes, atomically::

    <out>/firmware/<name>.cpp, <name>.h, <name>_data.h, fixed_point.h
    <out>/tb/<name>_tb.cpp
    <out>/tb_data/faces.bin, expected.bin (and leaves.bin for leaf_storage 'ddr')
    <out>/build.tcl, README.md, hwcodesign.yaml, .hwcodesign-export (the marker)

The binary layouts of ``tb_data/`` are written and read by :func:`write_faces`,
:func:`write_landmarks` / :func:`read_landmarks` and :func:`write_leaves` (all little-endian):

- ``faces.bin``: ``b"HWCFACE1"``, u32 n_images, u32 n_faces, then per image u32 width, u32
  height, u32 n_boxes, n_boxes x 4 i32 (left, top, right, bottom), width*height u8 pixels.
- ``expected.bin`` / ``output.bin``: ``b"HWCLMRK1"``, u32 n_faces, u32 n_values (2N), then
  n_faces x n_values i32 (x0, y0, x1, y1, ... Q out_frac).
- ``leaves.bin``: ``b"HWCLEAF1"``, u32 bytes per value (1, 2 or 4), u32 count, then count
  signed values: every cascade's leaves in order, leaf-major (leaf l of every tree, then leaf
  l + 1), tree, coordinate.  Leaf-major puts the rows that one cascade reads in fewer memory
  pages than tree-major (each tree's leaf rows side by side) would: on dlib's 68-point model
  and the shared faces, a cascade's 500 rows touch 342 4-KiB pages on average instead of 449.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import struct
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from .. import __version__
from ..errors import ConfigError, ExportError
from ..quantize.fixed_ert import FixedERT
from ..resources import bundled
from .identifiers import c_comment, c_identifier, c_string_literal

LEAF_STORAGES = ("bram", "uram", "ddr")
#: File that marks a folder as a hwcodesign export (an export may be replaced, nothing else).
MARKER = ".hwcodesign-export"
FACES_MAGIC, LANDMARKS_MAGIC, LEAVES_MAGIC = b"HWCFACE1", b"HWCLMRK1", b"HWCLEAF1"
DEFAULT_STEPS = ("csim", "csynth")
_PART = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$")
_PLACEHOLDER = re.compile(r"\{\{\s*([A-Za-z_][A-Za-z0-9_]*)\s*\}\}")
_INT32 = (-(1 << 31), (1 << 31) - 1)
#: Names the generated kernel, testbench and C driver define beside the top function: a top
#: function of one of these names would clash with them (c_identifier appends ``_id``).
KERNEL_NAMES = frozenset("""
    cascade similarity accumulate leaf_sum_t shift_leaf Box Reader put_u32 fail leaf_table
    free_leaf_table HUGE_PAGE
    hwc_predict hwc_set_leaves hwc_n_landmarks shape_t fq_t delta_t leaf_t thresh_t
    pool_idx_t landmark_idx_t leaf_exp_t codeword_idx_t atom_idx_t atom_t
""".split())


# ---------------------------------------------------------------------------------------------
# templates


def render(text: str, values: dict, source: str = "template") -> str:
    """Replace every ``{{key}}`` of ``text`` by ``values[key]`` in one pass (a value is never
    scanned again, so user text cannot inject placeholders); a key without a value is an
    ExportError."""
    missing = []

    def sub(match: re.Match) -> str:
        key = match.group(1)
        if key not in values:
            missing.append(key)
            return match.group(0)
        return str(values[key])

    out = _PLACEHOLDER.sub(sub, text)
    if missing:
        raise ExportError(f"{source}: no value for placeholder(s) "
                          + ", ".join(sorted(set(missing))))
    return out


def template(relative: str) -> str:
    """The text of a bundled template, e.g. ``"ert/kernel.cpp.tmpl"``."""
    path = bundled("hls_kernels") / relative
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ExportError(f"HLS template {path} cannot be read ({exc.strerror}); is the "
                          "package installed with its hls_kernels data?") from None


# ---------------------------------------------------------------------------------------------
# tb_data binary files


def write_faces(faces: list[tuple[np.ndarray, np.ndarray]]) -> bytes:
    """``faces.bin`` for a list of (uint8 (H, W) image, (B, 4) int boxes)."""
    parts = [FACES_MAGIC, struct.pack("<II", len(faces), sum(len(b) for _, b in faces))]
    for image, boxes in faces:
        h, w = image.shape
        parts.append(struct.pack("<III", w, h, len(boxes)))
        parts.append(np.ascontiguousarray(boxes, dtype="<i4").tobytes())
        parts.append(np.ascontiguousarray(image, dtype=np.uint8).tobytes())
    return b"".join(parts)


def write_landmarks(landmarks: np.ndarray) -> bytes:
    """``expected.bin`` for (F, N, 2) int32 landmarks."""
    lm = np.asarray(landmarks)
    f = lm.shape[0]
    flat = lm.reshape(f, -1)
    return (LANDMARKS_MAGIC + struct.pack("<II", f, flat.shape[1])
            + np.ascontiguousarray(flat, dtype="<i4").tobytes())


def read_landmarks(path: str | os.PathLike, n_landmarks: int | None = None) -> np.ndarray:
    """(F, N, 2) int32 landmarks from an ``expected.bin`` / ``output.bin`` file."""
    p = Path(path)
    data = p.read_bytes()
    if len(data) < 16 or data[:8] != LANDMARKS_MAGIC:
        raise ExportError(f"{p}: not a hwcodesign landmark file")
    f, n_values = struct.unpack_from("<II", data, 8)
    if n_values % 2 or len(data) != 16 + 4 * f * n_values:
        raise ExportError(f"{p}: truncated or inconsistent ({f} faces x {n_values} values)")
    if n_landmarks is not None and n_values != 2 * n_landmarks:
        raise ExportError(f"{p}: holds {n_values // 2} landmarks per face, expected "
                          f"{n_landmarks}")
    return np.frombuffer(data, dtype="<i4", offset=16).astype(np.int32).reshape(f, -1, 2)


def leaf_bytes(leaf_bits: int) -> int:
    """Bytes of the container of one leaf value (in leaves.bin and on the DDR port)."""
    return 1 if leaf_bits <= 8 else 2 if leaf_bits <= 16 else 4


def padded_trees(n_trees: int, trees_in_parallel: int) -> int:
    """Trees of a cascade in the kernel: rounded up to a multiple of ``trees_in_parallel`` (the
    padding trees have zero leaves, which change nothing)."""
    return -(-n_trees // trees_in_parallel) * trees_in_parallel


def _padded(cas, factor: int):
    """(split_idx, thresh_q, leaves_q, leaf_exp or None) of a cascade padded with zero-leaf
    trees."""
    extra = padded_trees(cas.n_trees, factor) - cas.n_trees
    if not extra:
        return cas.split_idx, cas.thresh_q, cas.leaves_q, cas.leaf_exp
    pad = lambda a: np.concatenate([a, np.zeros((extra,) + a.shape[1:], a.dtype)])  # noqa: E731
    return (pad(cas.split_idx), pad(cas.thresh_q), pad(cas.leaves_q),
            None if cas.leaf_exp is None else pad(cas.leaf_exp))


def leaf_table(fixed: FixedERT, trees_in_parallel: int = 1) -> np.ndarray:
    """Every cascade's leaves (padded to ``trees_in_parallel``) as one flat int64 array:
    cascade, leaf, tree, coordinate (leaf-major; the kernel reads the row of tree t's leaf l of
    a cascade at ``C<c>_LEAF_OFFSET + (l * TREES + t) * 2N``)."""
    return np.concatenate([_padded(c, trees_in_parallel)[2].transpose(1, 0, 2).reshape(-1)
                           for c in fixed.cascades]).astype(np.int64)


def write_leaves(fixed: FixedERT, trees_in_parallel: int = 1) -> bytes:
    """``leaves.bin``: the leaf table a 'ddr' kernel reads through its ``leaves`` port."""
    size = leaf_bytes(fixed.spec.leaf_bits)
    table = leaf_table(fixed, trees_in_parallel)
    return (LEAVES_MAGIC + struct.pack("<II", size, len(table))
            + table.astype(f"<i{size}").tobytes())


def read_leaves(path: str | os.PathLike) -> np.ndarray:
    """The int64 leaf table of a ``leaves.bin`` file."""
    p = Path(path)
    data = p.read_bytes()
    if len(data) < 16 or data[:8] != LEAVES_MAGIC:
        raise ExportError(f"{p}: not a hwcodesign leaf table")
    size, count = struct.unpack_from("<II", data, 8)
    if size not in (1, 2, 4) or len(data) != 16 + size * count:
        raise ExportError(f"{p}: truncated or inconsistent leaf table")
    return np.frombuffer(data, dtype=f"<i{size}", offset=16).astype(np.int64)


def default_tb_faces(seed: int = 2024) -> list[tuple[np.ndarray, np.ndarray]]:
    """A small deterministic testbench set: random images with boxes inside, partly and wholly
    outside the image, huge and degenerate, and 1x1 and 2x2 images."""
    rng = np.random.default_rng(seed)
    big = rng.integers(0, 256, (40, 56), dtype=np.uint8)
    return [
        (big, np.array([[8, 6, 40, 34], [-12, -9, 20, 25], [30, 20, 75, 60],
                        [100, 90, 140, 150], [-3000, -2000, 4000, 5000]], np.int64)),
        (rng.integers(0, 256, (1, 1), dtype=np.uint8), np.array([[0, 0, 0, 0], [-1, -1, 1, 1]])),
        (rng.integers(0, 256, (2, 2), dtype=np.uint8), np.array([[0, 0, 1, 1], [-3, 0, 5, 2]])),
    ]


def _check_faces(tb_faces) -> list[tuple[np.ndarray, np.ndarray]]:
    if not isinstance(tb_faces, (list, tuple)):
        raise ExportError("tb_faces must be a list of (uint8 grey image, boxes) pairs, got "
                          f"{type(tb_faces).__name__}")
    out = []
    for i, item in enumerate(tb_faces):
        try:
            image, boxes = item
        except (TypeError, ValueError):
            raise ExportError(f"tb_faces[{i}] must be an (image, boxes) pair") from None
        image = np.asarray(image)
        if image.dtype != np.uint8 or image.ndim != 2:
            raise ExportError(f"tb_faces[{i}]: the image must be uint8 grey (H, W), got "
                              f"{image.dtype} {image.shape}")
        if max(image.shape) > _INT32[1]:
            raise ExportError(f"tb_faces[{i}]: the image is too large for int width/height")
        b = np.asarray(boxes)
        if b.size == 0:
            b = np.zeros((0, 4), np.int64)
        if b.dtype.kind not in "iu" or b.ndim not in (1, 2) or b.shape[-1] != 4:
            raise ExportError(f"tb_faces[{i}]: boxes must be integers (left, top, right, "
                              f"bottom), one box or (B, 4), got {b.dtype} {b.shape}")
        b = b.reshape(-1, 4)
        if b.size and (int(b.min()) < _INT32[0] or int(b.max()) > _INT32[1]):
            raise ExportError(f"tb_faces[{i}]: box coordinates must fit int32 (the kernel's "
                              "int arguments)")
        out.append((image, b.astype(np.int64)))
    if not sum(len(b) for _, b in out):
        raise ExportError("tb_faces holds no face: the testbench needs at least one box")
    return out


# ---------------------------------------------------------------------------------------------
# C text


def _int_type(bits: int, signed: bool) -> str:
    for width in (8, 16, 32, 64):
        if bits <= width:
            return f"{'' if signed else 'u'}int{width}_t"
    raise ExportError(f"no standard integer type holds {bits} bits")


def _bits_signed(values: np.ndarray) -> int:
    """Two's-complement bits that hold every value."""
    if values.size == 0:
        return 1
    lo, hi = int(values.min()), int(values.max())
    return max(1, max(hi.bit_length(), (-lo - 1).bit_length() if lo < 0 else 0) + 1)


def _c_init(a: np.ndarray, per_line: int | None = None, level: int = 1) -> str:
    """A brace initializer of an integer array of any rank (nested braces, wrapped lines)."""
    if per_line is None:
        widest = max((len(str(v)) for v in (a.min(), a.max())), default=1) if a.size else 1
        per_line = max(4, min(16, 90 // (widest + 2)))
    pad = "    " * level
    if a.ndim == 1:
        values = [str(v) for v in a.tolist()]
        if len(values) <= per_line:
            return "{" + ", ".join(values) + "}"
        lines = [", ".join(values[i:i + per_line]) for i in range(0, len(values), per_line)]
        return "{\n" + pad + (",\n" + pad).join(lines) + "\n" + "    " * (level - 1) + "}"
    inner = [_c_init(sub, per_line, level + 1) for sub in a]
    return ("{\n" + pad + (",\n" + pad).join(inner) + "\n" + "    " * (level - 1) + "}")


def _banner(prefix: str, title: str, model_text: str) -> str:
    lines = [f"{title}", f"Generated by hwcodesign {__version__}; model: {model_text}.",
             "Do not edit: re-export instead (hwcodesign.emit.export_hls)."]
    return "\n".join(f"{prefix} {c_comment(line, 300)}" for line in lines)


def _types(fixed: FixedERT, ap_types: bool) -> dict[str, tuple[int, bool]]:
    """Storage type name -> (bits, signed)."""
    spec = fixed.spec
    pool = max(c.feature_pool_size for c in fixed.cascades)
    return {
        "shape_t": (spec.shape_bits, True),
        "fq_t": (_bits_signed(fixed.fq), True),
        "delta_t": (spec.delta_bits, True),
        "leaf_t": (spec.leaf_bits, True),
        "thresh_t": (spec.threshold_bits, True),
        "pool_idx_t": (max(1, (pool - 1).bit_length()), False),
        "landmark_idx_t": (max(1, (fixed.n_landmarks - 1).bit_length()), False),
        **({"leaf_exp_t": (spec.leaf_exponent_bits, False)} if _has_exps(fixed) else {}),
        **_codebook_types(fixed),
    }


def codebook_method(fixed: FixedERT) -> str | None:
    """``"vq"`` or ``"dl"`` when every cascade's leaves are codes of that kind, None for plain
    leaves (ExportError for a mix, which the kernel has no form of)."""
    methods = {None if c.codebook is None else c.codebook.method for c in fixed.cascades}
    if len(methods) > 1:
        raise ExportError("the cascades mix plain and codebook leaves; the kernel needs one "
                          "kind for all of them")
    return methods.pop()


def _codebook_types(fixed: FixedERT) -> dict[str, tuple[int, bool]]:
    """The leaf-codebook storage types (leaf_t then holds codewords or DL coefficients)."""
    spec, method = fixed.spec, codebook_method(fixed)
    if method == "vq":
        words = max(c.codebook.size + 1 for c in fixed.cascades)  # + the padding trees' zero
        return {"leaf_t": (spec.codeword_bits, True),
                "codeword_idx_t": (max(1, (words - 1).bit_length()), False)}
    if method == "dl":
        atoms = max(c.codebook.size for c in fixed.cascades)
        return {"leaf_t": (spec.code_bits, True), "atom_t": (spec.atom_bits, True),
                "atom_idx_t": (max(1, (atoms - 1).bit_length()), False)}
    return {}


def _has_exps(fixed: FixedERT) -> bool:
    """Whether the leaves carry per-leaf shifts (``per_leaf`` leaf scales)."""
    return any(c.leaf_exp is not None for c in fixed.cascades)


_TYPE_DOC = {
    "shape_t": "landmark coordinates, Q SHAPE_FRAC (mean shape, current shape)",
    "fq_t": "centred mean shape, Q MEAN_FRAC",
    "delta_t": "feature-pool offsets, Q DELTA_FRAC",
    "leaf_t": "leaf values, Q of each cascade's leaf fraction",
    "thresh_t": "split thresholds, integer pixel differences",
    "pool_idx_t": "index into a cascade's feature pool",
    "landmark_idx_t": "index of a landmark",
    "leaf_exp_t": "per-leaf left shift to the cascade's leaf fraction",
    "codeword_idx_t": "a VQ leaf: the index of its codeword",
    "atom_t": "DL dictionary entries, Q of each cascade's atom fraction",
    "atom_idx_t": "index of a DL atom in its cascade's dictionary",
}
#: what leaf_t holds with leaf codebooks
_LEAF_T_DOC = {"vq": "VQ codewords, Q of each cascade's codeword fraction",
               "dl": "DL leaf coefficients, Q of each cascade's code fraction"}


def _typedefs(types: dict, ap_types: bool, method: str | None = None) -> str:
    lines = []
    docs = dict(_TYPE_DOC, **({"leaf_t": _LEAF_T_DOC[method]} if method else {}))
    for name, (bits, signed) in types.items():
        if ap_types:
            ctype = f"ap_{'' if signed else 'u'}int<{bits}>"
        else:
            ctype = _int_type(bits, signed)
        lines.append(f"typedef {ctype} {name};{' ' * max(1, 30 - len(ctype) - len(name))}"
                     f"// {bits} bits: {docs[name]}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# the export


def check_project_args(part, clock_mhz, extra_config) -> None:
    """ConfigError unless ``part`` is a plain FPGA part name, ``clock_mhz`` a frequency in
    (0, 2000] and ``extra_config`` a mapping or None (the arguments every HLS export takes)."""
    if not isinstance(part, str) or not _PART.match(part):
        raise ConfigError(f"part must be an FPGA part name of letters, digits, '_', '.', '-' "
                          f"(e.g. xczu9eg-ffvb1156-2-e), got {part!r}")
    if (isinstance(clock_mhz, bool) or not isinstance(clock_mhz, (int, float, np.number))
            or not math.isfinite(float(clock_mhz)) or not 0 < float(clock_mhz) <= 2000):
        raise ConfigError(f"clock_mhz must be a frequency in (0, 2000] MHz, got {clock_mhz!r}")
    if extra_config is not None and not isinstance(extra_config, dict):
        raise ConfigError(f"extra_config must be a mapping, got {type(extra_config).__name__}")


def _check_args(fixed, name, trees_in_parallel, leaf_storage, ap_types, part, clock_mhz,
                extra_config):
    if not isinstance(fixed, FixedERT):
        raise ExportError(f"export_hls needs a FixedERT (hwcodesign.quantize.quantize_ert), got "
                          f"{type(fixed).__name__}")
    if not fixed.cascades:
        raise ExportError("the model has no cascades: nothing to export")
    if not isinstance(name, str):
        raise ConfigError(f"name must be a string, got {type(name).__name__}")
    if isinstance(trees_in_parallel, bool) or not isinstance(trees_in_parallel, (int, np.integer)):
        raise ConfigError(f"trees_in_parallel must be an integer, got {trees_in_parallel!r}")
    max_trees = max(c.n_trees for c in fixed.cascades)
    if not 1 <= int(trees_in_parallel) <= max(1, max_trees):
        raise ConfigError(f"trees_in_parallel = {trees_in_parallel} must be between 1 and the "
                          f"largest number of trees in a cascade ({max_trees})")
    if leaf_storage not in LEAF_STORAGES:
        raise ConfigError(f"leaf_storage must be one of {', '.join(LEAF_STORAGES)}, got "
                          f"{leaf_storage!r}")
    if not isinstance(ap_types, (bool, np.bool_)):
        raise ConfigError(f"ap_types must be True or False, got {ap_types!r}")
    check_project_args(part, clock_mhz, extra_config)
    if leaf_storage == "ddr" and codebook_method(fixed):
        raise ExportError("leaf codebooks are kept on chip: export them with leaf_storage "
                          "'bram' or 'uram', not 'ddr'")
    spec = fixed.spec
    shifts = {
        "shape_frac + recip_frac - coef_frac (the similarity shift)":
            spec.shape_frac + spec.recip_frac - spec.coef_frac,
        "coef_frac + delta_frac - shape_frac (the feature shift)":
            spec.coef_frac + spec.delta_frac - spec.shape_frac,
        "shape_frac - out_frac (the output shift)": spec.shape_frac - spec.out_frac,
    }
    shifts.update({f"cascade {i}'s leaf shift": c.leaf_shift
                   for i, c in enumerate(fixed.cascades)})
    for what, value in shifts.items():
        if not 0 <= value < 64:
            raise ExportError(f"quant spec: {what} is {value}; the kernel (and the spec's "
                              "arithmetic shifts) need it in 0..63")


def _yaml_safe(value, where: str):
    """extra_config as plain YAML types (numpy scalars and arrays, tuples converted)."""
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise ExportError(f"extra_config{where}: keys must be strings, got {k!r}")
            out[k] = _yaml_safe(v, f"{where}.{k}")
        return out
    if isinstance(value, (list, tuple)):
        return [_yaml_safe(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, np.ndarray):
        return _yaml_safe(value.tolist(), where)
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise ExportError(f"extra_config{where}: {type(value).__name__} cannot be written to YAML")


def _merge(base: dict, extra: dict, where: str = "") -> dict:
    """``extra`` merged into ``base``: new keys are added, mappings merged recursively; a value
    that would replace one the exporter wrote is an error (the export's facts are not
    overridden silently)."""
    out = dict(base)
    for key, value in extra.items():
        if key not in out:
            out[key] = value
        elif isinstance(out[key], dict) and isinstance(value, dict):
            out[key] = _merge(out[key], value, f"{where}{key}.")
        elif out[key] != value:
            raise ExportError(f"extra_config: {where}{key} = {value!r} would replace the "
                              f"exported value {out[key]!r}")
    return out


def _data_block(head: str, lines: list[str], arrays: list[tuple]) -> str:
    """A cascade's section of the data header: its constants, then its arrays with comments."""
    text = head + "\n".join(lines) + "\n"
    for ctype, decl, values, doc in arrays:
        if doc:
            text += f"// {doc}\n"
        text += f"static const {ctype} {decl} = {_c_init(np.asarray(values))};\n"
    return text


def _pool_and_split_arrays(i: int, cas, split_idx, thresh_q) -> list[tuple]:
    """(C type, declaration, values, comment) of cascade i's feature pool and (padded) splits."""
    splits = f"(1 << C{i}_DEPTH) - 1"
    return [
        ("landmark_idx_t", f"C{i}_ANCHOR[C{i}_POOL]", cas.anchor_idx,
         "the landmark each pool pixel hangs from"),
        ("delta_t", f"C{i}_DELTA_X[C{i}_POOL]", cas.deltas_q[:, 0], "offsets, Q DELTA_FRAC"),
        ("delta_t", f"C{i}_DELTA_Y[C{i}_POOL]", cas.deltas_q[:, 1], None),
        ("pool_idx_t", f"C{i}_SPLIT_A[C{i}_TREES][{splits}]", split_idx[:, :, 0],
         "per tree and split: the pool pixels compared, pixel[A] - pixel[B] > THRESH"),
        ("pool_idx_t", f"C{i}_SPLIT_B[C{i}_TREES][{splits}]", split_idx[:, :, 1], None),
        ("thresh_t", f"C{i}_THRESH[C{i}_TREES][{splits}]", thresh_q, None),
    ]


def _cascade_data(i: int, cas, spec, ddr: bool, offset: int, factor: int) -> str:
    if cas.codebook is not None:
        return _codebook_cascade_data(i, cas, factor)
    n2 = cas.leaves_q.shape[2]
    split_idx, thresh_q, leaves_q, leaf_exp = _padded(cas, factor)
    padded = len(split_idx)
    head = (f"\n// ---- cascade {i}: {cas.n_trees} trees of depth {cas.depth}, "
            f"{cas.feature_pool_size} feature-pool pixels; leaves Q{cas.leaf_frac}, "
            f"<< {cas.leaf_shift} to Q SHAPE_FRAC\n")
    pad_note = (f"  // {cas.n_trees} + {padded - cas.n_trees} zero-leaf trees: a multiple of "
                "TREES_IN_PARALLEL" if padded != cas.n_trees else "")
    lines = [
        f"constexpr int C{i}_TREES = {padded};{pad_note}",
        f"constexpr int C{i}_DEPTH = {cas.depth};",
        f"constexpr int C{i}_POOL = {cas.feature_pool_size};",
        f"constexpr int C{i}_LEAF_FRAC = {cas.leaf_frac};",
        f"constexpr int C{i}_LEAF_SHIFT = {cas.leaf_shift};  // SHAPE_FRAC - C{i}_LEAF_FRAC",
        f"constexpr int C{i}_SUM_BITS = {cas.leaf_sum_bits};  // holds any sum of one leaf per "
        "tree",
    ]
    if ddr:
        lines.append(f"constexpr int64_t C{i}_LEAF_OFFSET = {offset};  // first leaf_t of this "
                     "cascade on the leaves port")
    arrays = _pool_and_split_arrays(i, cas, split_idx, thresh_q)
    if not ddr:
        arrays.append(("leaf_t", f"C{i}_LEAF[C{i}_TREES][1 << C{i}_DEPTH][2 * N_LANDMARKS]",
                       leaves_q, f"per tree and leaf: the 2N = {n2} shape increments"))
    if leaf_exp is not None:
        arrays.append(("leaf_exp_t", f"C{i}_LEAF_EXP[C{i}_TREES][1 << C{i}_DEPTH]", leaf_exp,
                       "per tree and leaf: its left shift to Q leaf_frac (per-leaf scales; on "
                       "chip also when the leaves are in DDR)"))
    return _data_block(head, lines, arrays)


def _cascade_call(i: int, cas, storage: str, factor: int) -> str:
    if cas.codebook is not None:
        return _codebook_cascade_call(i, cas, storage, factor)
    lines = [f"    // cascade {i}: {cas.n_trees} trees of depth {cas.depth}, "
             f"{cas.feature_pool_size} pool pixels"]
    if storage != "ddr":
        lines.append(f"#pragma HLS BIND_STORAGE variable=C{i}_LEAF type=rom_2p impl={storage}")
    exps = cas.leaf_exp is not None
    if factor > 1:
        arrays = [f"C{i}_SPLIT_A", f"C{i}_SPLIT_B", f"C{i}_THRESH"] + ([f"C{i}_LEAF_EXP"] if exps
                                                                       else [])
        if storage != "ddr":
            arrays.append(f"C{i}_LEAF")
        lines += [f"#pragma HLS ARRAY_PARTITION variable={a} type=cyclic factor={factor} dim=1"
                  for a in arrays]
    targs = f"C{i}_TREES, C{i}_DEPTH, C{i}_POOL, C{i}_LEAF_SHIFT, C{i}_SUM_BITS"
    leaf = "leaves"
    if storage == "ddr":
        targs += f", C{i}_LEAF_OFFSET"
    else:
        leaf = f"C{i}_LEAF"
    lines.append(f"    cascade<{targs}>(\n        C{i}_ANCHOR, C{i}_DELTA_X, C{i}_DELTA_Y, "
                 f"C{i}_SPLIT_A, C{i}_SPLIT_B, C{i}_THRESH, {leaf}, "
                 f"{f'C{i}_LEAF_EXP, ' if exps else ''}image, box, cur);")
    return "\n".join(lines) + "\n"


def _codebook_kernel_values(fixed: FixedERT) -> dict:
    """The cascade template's leaf parameters and leaf reads for VQ or DL leaves (none for
    plain leaves): a VQ leaf reads its codeword through its code, with the codeword's shift
    under per-leaf scales; a DL cascade takes its codes and dictionary (step 3b is
    ``dl_sum.inc.tmpl``)."""
    method = codebook_method(fixed)
    pad = "\n                    "
    if method == "vq":
        word = "codebook[leaf_code[t][leaf_of[t]]]"
        read = ("static_cast<leaf_sum_t<SUM_BITS>>(\n                    " + word + "[j])"
                if _has_exps(fixed) else "static_cast<leaf_sum_t<SUM_BITS>>(" + word + "[j])")
        return {
            "leaf_tparam": ", int CODEWORDS",
            "leaf_param": ("const codeword_idx_t leaf_code[TREES][1 << DEPTH]," + pad
                           + "const leaf_t codebook[CODEWORDS][2 * N_LANDMARKS]"),
            "exp_param": ("," + pad + "const leaf_exp_t codeword_exp[CODEWORDS]"
                          if _has_exps(fixed) else ""),
            "leaf_row": word + "[0]",
            "leaf_term": (("shift_leaf(" + read + ",\n                                "
                           "static_cast<int>(codeword_exp[leaf_code[t][leaf_of[t]]]))")
                          if _has_exps(fixed) else read),
        }
    if method == "dl":
        return {
            "leaf_tparam": ",\n          int ATOMS, int NONZEROS, int DECODE_SHIFT",
            "leaf_param": ("const atom_idx_t code_atom[TREES][1 << DEPTH][NONZEROS]," + pad
                           + "const leaf_t code[TREES][1 << DEPTH][NONZEROS]," + pad
                           + "const atom_t dictionary[2 * N_LANDMARKS][ATOMS]"),
            "exp_param": "",
        }
    return {}


def _pad_trees(values: np.ndarray, n_trees: int, factor: int, fill: int = 0) -> np.ndarray:
    """Per-tree ``values`` (T, ...) padded with ``fill`` to a multiple of ``factor`` trees."""
    extra = padded_trees(n_trees, factor) - n_trees
    if not extra:
        return values
    return np.concatenate([values, np.full((extra,) + values.shape[1:], fill, values.dtype)])


def _codebook_cascade_data(i: int, cas, factor: int) -> str:
    """The data header's constants and arrays of a VQ or DL cascade."""
    code = cas.codebook
    padded = padded_trees(cas.n_trees, factor)
    split_idx = _pad_trees(cas.split_idx, cas.n_trees, factor)
    thresh_q = _pad_trees(cas.thresh_q, cas.n_trees, factor)
    pad_note = (f"  // {cas.n_trees} + {padded - cas.n_trees} trees whose leaves add nothing: a "
                "multiple of TREES_IN_PARALLEL" if padded != cas.n_trees else "")
    lines = [f"constexpr int C{i}_TREES = {padded};{pad_note}",
             f"constexpr int C{i}_DEPTH = {cas.depth};",
             f"constexpr int C{i}_POOL = {cas.feature_pool_size};"]
    arrays = _pool_and_split_arrays(i, cas, split_idx, thresh_q)
    if code.method == "vq":
        words, exps = code.codebook_q, code.codeword_exp
        if padded != cas.n_trees:   # the padding trees' leaves point at a zero codeword
            words = np.concatenate([words, np.zeros((1, words.shape[1]), words.dtype)])
            exps = None if exps is None else np.concatenate([exps, np.zeros(1, exps.dtype)])
        head = (f"\n// ---- cascade {i}: {cas.n_trees} trees of depth {cas.depth}, "
                f"{cas.feature_pool_size} feature-pool pixels; VQ leaves: {code.size} codewords "
                f"Q{cas.leaf_frac}, << {cas.leaf_shift} to Q SHAPE_FRAC\n")
        lines += [f"constexpr int C{i}_CODEWORDS = {len(words)};",
                  f"constexpr int C{i}_LEAF_FRAC = {cas.leaf_frac};  // of the codewords",
                  f"constexpr int C{i}_LEAF_SHIFT = {cas.leaf_shift};  // SHAPE_FRAC - "
                  f"C{i}_LEAF_FRAC",
                  f"constexpr int C{i}_SUM_BITS = {cas.leaf_sum_bits};  // holds any sum of one "
                  "codeword per tree"]
        arrays.append(("codeword_idx_t", f"C{i}_LEAF_CODE[C{i}_TREES][1 << C{i}_DEPTH]",
                       _pad_trees(code.index, cas.n_trees, factor, code.size),
                       "per tree and leaf: the index of its codeword"))
        arrays.append(("leaf_t", f"C{i}_CODEBOOK[C{i}_CODEWORDS][2 * N_LANDMARKS]", words,
                       f"the codewords: 2N = {words.shape[1]} shape increments each"))
        if exps is not None:
            arrays.append(("leaf_exp_t", f"C{i}_CODEWORD_EXP[C{i}_CODEWORDS]", exps,
                           "per codeword: its left shift to Q C<c>_LEAF_FRAC (per-leaf scales)"
                           .replace("<c>", str(i))))
    else:
        head = (f"\n// ---- cascade {i}: {cas.n_trees} trees of depth {cas.depth}, "
                f"{cas.feature_pool_size} feature-pool pixels; DL leaves: {code.nonzeros} "
                f"coefficients Q{code.code_frac} over {code.size} atoms Q{code.atom_frac}\n")
        lines += [f"constexpr int C{i}_ATOMS = {code.size};",
                  f"constexpr int C{i}_NONZEROS = {code.nonzeros};  // coefficients per leaf",
                  f"constexpr int C{i}_CODE_FRAC = {code.code_frac};",
                  f"constexpr int C{i}_ATOM_FRAC = {code.atom_frac};",
                  f"constexpr int C{i}_DECODE_SHIFT = {code.decode_shift};  // C{i}_ATOM_FRAC + "
                  f"C{i}_CODE_FRAC - SHAPE_FRAC",
                  f"constexpr int C{i}_LEAF_SHIFT = 0;  // DL: the increment reaches Q "
                  f"SHAPE_FRAC by C{i}_DECODE_SHIFT",
                  f"constexpr int C{i}_SUM_BITS = {code.code_sum_bits};  // holds any sum of "
                  "the coefficients of one leaf per tree"]
        arrays += [
            ("atom_idx_t", f"C{i}_CODE_ATOM[C{i}_TREES][1 << C{i}_DEPTH][C{i}_NONZEROS]",
             _pad_trees(code.atom_idx, cas.n_trees, factor),
             "per tree, leaf and slot: the atom of a coefficient"),
            ("leaf_t", f"C{i}_CODE[C{i}_TREES][1 << C{i}_DEPTH][C{i}_NONZEROS]",
             _pad_trees(code.codes_q, cas.n_trees, factor), "... and the coefficient"),
            ("atom_t", f"C{i}_DICTIONARY[2 * N_LANDMARKS][C{i}_ATOMS]", code.atoms_q,
             "the dictionary: one atom per column"),
        ]
    return _data_block(head, lines, arrays)


def _codebook_cascade_call(i: int, cas, storage: str, factor: int) -> str:
    """The top function's call of a VQ or DL cascade, with the pragmas of its memories."""
    code = cas.codebook
    if code.method == "vq":
        what = f"VQ leaves, {code.size} codewords" + (
            "\n    // (in one dual-port ROM: the tree lanes share its two ports)" if factor > 2
            else "")
        roms = [f"C{i}_LEAF_CODE", f"C{i}_CODEBOOK"]
        per_tree = [f"C{i}_LEAF_CODE"]
        targs = f", C{i}_CODEWORDS"
        args = f"C{i}_LEAF_CODE, C{i}_CODEBOOK, " + (f"C{i}_CODEWORD_EXP, "
                                                       if code.codeword_exp is not None else "")
    else:
        what = f"DL leaves, {code.nonzeros} of {code.size} atoms"
        roms = [f"C{i}_CODE_ATOM", f"C{i}_CODE", f"C{i}_DICTIONARY"]
        per_tree = [f"C{i}_CODE_ATOM", f"C{i}_CODE"]
        targs = f", C{i}_ATOMS, C{i}_NONZEROS, C{i}_DECODE_SHIFT"
        args = f"C{i}_CODE_ATOM, C{i}_CODE, C{i}_DICTIONARY, "
    lines = [f"    // cascade {i}: {cas.n_trees} trees of depth {cas.depth}, "
             f"{cas.feature_pool_size} pool pixels, {what}"]
    lines += [f"#pragma HLS BIND_STORAGE variable={a} type=rom_2p impl={storage}" for a in roms]
    if factor > 1:
        lines += [f"#pragma HLS ARRAY_PARTITION variable={a} type=cyclic factor={factor} dim=1"
                  for a in [f"C{i}_SPLIT_A", f"C{i}_SPLIT_B", f"C{i}_THRESH"] + per_tree]
    lines.append(f"    cascade<C{i}_TREES, C{i}_DEPTH, C{i}_POOL, C{i}_LEAF_SHIFT, C{i}_SUM_BITS,"
                 f"\n            {targs.lstrip(', ')}>(\n        C{i}_ANCHOR, C{i}_DELTA_X, "
                 f"C{i}_DELTA_Y, C{i}_SPLIT_A, C{i}_SPLIT_B, C{i}_THRESH,\n        {args}image, "
                 "box, cur);")
    return "\n".join(lines) + "\n"


def _model_text(name: str, fixed: FixedERT) -> str:
    return (f"{c_string_literal(name)}, {fixed.n_landmarks} landmarks, "
            f"{fixed.n_cascades} cascades")


#: kernel.h's include of Xilinx's ap_int.h (ap_types=True)
_AP_INCLUDE = """#include <cstdint>

// Xilinx's arbitrary-precision integers.  g++ reports flow warnings (an uninitialized read in
// ap_private's default constructor) inside the header's own code once it is inlined here; they
// are silenced for that header only.
#if defined(__GNUC__) && !defined(__clang__) && !defined(__SYNTHESIS__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
#include "ap_int.h"
#if defined(__GNUC__) && !defined(__clang__) && !defined(__SYNTHESIS__)
#pragma GCC diagnostic pop
#endif"""

#: the testbench's loading of tb_data/leaves.bin (leaf_storage 'ddr')
_TB_LOAD_LEAVES = """\
    // the leaf table behind the leaves port, as the host would copy it to device memory
    std::vector<leaf_t> leaves;
    {
        Reader file(dir + "/leaves.bin");
        if (!file.ok || !file.magic("HWCLEAF1")) return fail("cannot read " + dir + "/leaves.bin");
        const int size = static_cast<int>(file.u32());
        const uint32_t count = file.u32();
        if (static_cast<int64_t>(count) != LEAF_WORDS || (size != 1 && size != 2 && size != 4))
            return fail("leaves.bin does not belong to this kernel");
        std::vector<unsigned char> raw(static_cast<size_t>(count) * size);
        if (!raw.empty()) file.bytes(raw.data(), raw.size());
        if (!file.ok) return fail("leaves.bin is truncated");
        leaves.resize(count);
        const int64_t half = INT64_C(1) << (8 * size - 1);
        for (uint32_t k = 0; k < count; ++k) {
            uint32_t u = 0;
            for (int i = 0; i < size; ++i)
                u |= static_cast<uint32_t>(raw[static_cast<size_t>(k) * size + i]) << (8 * i);
            const int64_t v = static_cast<int64_t>(u);
            leaves[k] = static_cast<leaf_t>(v >= half ? v - 2 * half : v);
        }
    }
"""

_STORAGE_NOTES = {
    "bram": "leaves in on-chip ROMs: `static const` arrays, `BIND_STORAGE type=rom_2p impl=bram`",
    "uram": "leaves in on-chip ROMs: `static const` arrays, `BIND_STORAGE type=rom_2p impl=uram`",
    "ddr": "leaves in device memory behind the m_axi port `leaves` (bundle gmem1); the host "
           "loads `tb_data/leaves.bin` there",
}


@dataclass
class _Export:
    """Everything the files of one export are rendered from."""

    fixed: FixedERT
    ident: str
    name: str
    factor: int
    storage: str
    ap_types: bool
    part: str
    clock_mhz: float
    faces: list
    expected: np.ndarray

    @property
    def spec(self):
        return self.fixed.spec

    @property
    def ddr(self) -> bool:
        return self.storage == "ddr"

    @property
    def ns(self) -> str:
        return f"{self.ident}_model"

    @property
    def period_ns(self) -> float:
        return 1000.0 / self.clock_mhz

    @property
    def period_text(self) -> str:
        return f"{self.period_ns:.4f}".rstrip("0").rstrip(".")

    @property
    def offsets(self) -> list[int]:
        """First leaf of each cascade in the flat (padded) leaf table, and the total."""
        sizes = [padded_trees(c.n_trees, self.factor) * c.leaves_q[0].size
                 for c in self.fixed.cascades]
        return [int(v) for v in np.cumsum([0] + sizes)]

    @property
    def types(self) -> dict:
        return _types(self.fixed, self.ap_types)

    @property
    def type_note(self) -> str:
        return ("ap_int/ap_uint at the spec's widths" if self.ap_types
                else "the narrowest <cstdint> types that hold the spec's widths")

    def banner(self, prefix: str, title: str) -> str:
        return _banner(prefix, title, _model_text(self.name, self.fixed))

    def common(self) -> dict:
        return {"name": self.ident, "ns": self.ns, "guard": self.ident.upper(),
                "name_literal": c_string_literal(self.name), "trees_in_parallel": self.factor,
                "acc_overflow": self.spec.acc_overflow,
                "leaves_param": f",\n    const {self.ns}::leaf_t *leaves" if self.ddr else ""}


def _constants(e: _Export) -> str:
    spec, fixed = e.spec, e.fixed
    lines = [
        f"constexpr int N_LANDMARKS = {fixed.n_landmarks};",
        f"constexpr int N_CASCADES = {fixed.n_cascades};",
        f"constexpr int SHAPE_BITS = {spec.shape_bits};   // shape accumulator width",
        f"constexpr int SHAPE_FRAC = {spec.shape_frac};   // S: landmarks in box units",
        f"constexpr int MEAN_FRAC = {spec.mean_frac};    // M: centred mean shape",
        f"constexpr int COEF_BITS = {spec.coef_bits};    // similarity coefficients p, q",
        f"constexpr int COEF_FRAC = {spec.coef_frac};    // C",
        f"constexpr int RECIP_FRAC = {spec.recip_frac};   // R: reciprocal of sum |FQ|^2",
        f"constexpr int DELTA_BITS = {spec.delta_bits};   // feature-pool offsets",
        f"constexpr int DELTA_FRAC = {spec.delta_frac};   // D",
        f"constexpr int LEAF_BITS = {spec.leaf_bits};",
        f"constexpr int THRESHOLD_BITS = {spec.threshold_bits};",
        f"constexpr int OUT_FRAC = {spec.out_frac};      // O: output landmarks, image pixels",
        f"constexpr bool ACC_SATURATE = {'true' if spec.acc_overflow == 'saturate' else 'false'};"
        f"  // acc_overflow: {spec.acc_overflow}",
        f"constexpr int64_t RECIP = INT64_C({fixed.recip});  "
        "// round(2^(R + 2M) / sum |FQ|^2), 0 for one landmark",
        f"constexpr int RECIP_BITS = {fixed.recip_bits};",
        "constexpr int SIM_ROOM_BITS = 62 - RECIP_BITS;  // clamp of the similarity dot products",
        "constexpr int SIM_SHIFT = SHAPE_FRAC + RECIP_FRAC - COEF_FRAC;",
        "constexpr int FEATURE_SHIFT = COEF_FRAC + DELTA_FRAC - SHAPE_FRAC;",
        "constexpr int OUT_SHIFT = SHAPE_FRAC - OUT_FRAC;",
        "constexpr int64_t HALF = INT64_C(1) << (SHAPE_FRAC - 1);  // rounds to the nearest pixel",
        f"constexpr int TREES_IN_PARALLEL = {e.factor};",
    ]
    if e.ddr:
        lines.append(f"constexpr int64_t LEAF_WORDS = {e.offsets[-1]};  // leaf_t values on the "
                     "leaves port (tb_data/leaves.bin)")
    lines.append('static_assert(SIM_SHIFT >= 0 && FEATURE_SHIFT >= 0 && OUT_SHIFT >= 0, '
                 '"shifts");')
    return "\n".join(lines)


def _header(e: _Export) -> str:
    return render(template("ert/kernel.h.tmpl"), {
        **e.common(), "banner": e.banner("//", f"{e.ident}.h: top-level signature"),
        "includes": _AP_INCLUDE if e.ap_types else "#include <cstdint>",
        "type_note": e.type_note,
        "typedefs": _typedefs(e.types, e.ap_types, codebook_method(e.fixed)),
        "constants": _constants(e),
        "leaves_doc": ("\n// leaves: m_axi (bundle gmem1), the LEAF_WORDS leaf values of "
                       "tb_data/leaves.bin, which the\n// host copies to device memory."
                       if e.ddr else ""),
    }, "kernel.h.tmpl")


def _data(e: _Export) -> str:
    offsets = e.offsets
    cascades = "".join(_cascade_data(i, c, e.spec, e.ddr, offsets[i], e.factor)
                       for i, c in enumerate(e.fixed.cascades))
    return render(template("ert/data.h.tmpl"), {
        **e.common(), "banner": e.banner("//", f"{e.ident}_data.h: model constants"),
        "leaf_note": ("leaves (the leaves are in tb_data/leaves.bin: leaf_storage 'ddr')"
                      if e.ddr else "leaves"),
        "mean": _c_init(e.fixed.mean_q.reshape(-1)),
        "fq_x": _c_init(e.fixed.fq[:, 0]), "fq_y": _c_init(e.fixed.fq[:, 1]),
        "cascades": cascades,
    }, "data.h.tmpl")


_LEAF_SUM_STD = (
    "template <int BITS>\n"
    "using leaf_sum_t = typename std::conditional<(BITS <= 32), int32_t, int64_t>::type;\n\n"
    "// v << s, for a per-leaf shift that the exporter proved to stay within T: shifted\n"
    "// unsigned, so that no signed shift is undefined (the conversion back is modulo 2^N, as\n"
    "// GCC, Clang and Vitis HLS define it).\n"
    "template <typename T>\n"
    "static inline T shift_leaf(T v, int s) {\n"
    "    return static_cast<T>(static_cast<typename std::make_unsigned<T>::type>(v) << s);\n"
    "}")
_LEAF_SUM_AP = ("template <int BITS>\nusing leaf_sum_t = ap_int<BITS>;\n\n"
                "// v << s, for a per-leaf shift that the exporter proved to stay within v's\n"
                "// type.\n"
                "template <int BITS>\n"
                "static inline ap_int<BITS> shift_leaf(ap_int<BITS> v, int s) { return v << s; }")


def _kernel(e: _Export) -> str:
    image_depth = max(1, max(im.size for im, _ in e.faces))
    interface = [f"#pragma HLS INTERFACE m_axi port=image offset=slave bundle=gmem0 "
                 f"depth={image_depth}"]
    if e.ddr:
        interface.append(f"#pragma HLS INTERFACE m_axi port=leaves offset=slave bundle=gmem1 "
                         f"depth={e.offsets[-1]}")
    interface += [f"#pragma HLS INTERFACE s_axilite port={p}"
                  for p in ("width", "height", "left", "top", "right", "bottom", "landmarks",
                            "return")]
    if e.ddr:
        leaf = {"leaf_tparam": ", int64_t LEAF_OFFSET", "leaf_param": "const leaf_t *leaves",
                "leaf_read": ("leaves[LEAF_OFFSET + (static_cast<int64_t>(leaf_of[t]) * TREES "
                              "+ t) *\n                                       "
                              "(2 * N_LANDMARKS) + j]"),
                "leaf_row": ("leaves[LEAF_OFFSET + (static_cast<int64_t>(leaf_of[t]) * TREES + "
                             "t) * (2 * N_LANDMARKS)]")}
    else:
        leaf = {"leaf_tparam": "",
                "leaf_param": "const leaf_t leaves[TREES][1 << DEPTH][2 * N_LANDMARKS]",
                "leaf_read": "leaves[t][leaf_of[t]][j]", "leaf_row": "leaves[t][leaf_of[t]][0]"}
    values = {
        **leaf,
        "exp_param": (",\n                    const leaf_exp_t leaf_exp[TREES][1 << DEPTH]"
                      if _has_exps(e.fixed) else ""),
        "leaf_term": (("shift_leaf(static_cast<leaf_sum_t<SUM_BITS>>(" + leaf["leaf_read"]
                       + "),\n                                "
                       "static_cast<int>(leaf_exp[t][leaf_of[t]]))")
                      if _has_exps(e.fixed)
                      else "static_cast<leaf_sum_t<SUM_BITS>>(" + leaf["leaf_read"] + ")"),
        **_codebook_kernel_values(e.fixed),
    }
    step = "dl_sum.inc.tmpl" if codebook_method(e.fixed) == "dl" else "leaf_sum.inc.tmpl"
    values["leaf_step"] = render(template(f"ert/{step}"), values, step).removesuffix("\n")
    return render(template("ert/kernel.cpp.tmpl"), {
        **e.common(), **values, "banner": e.banner("//", f"{e.ident}.cpp: the kernel"),
        "leaf_sum_type": (_LEAF_SUM_AP if e.ap_types else _LEAF_SUM_STD),
        "leaf_of_partition": (f"\n#pragma HLS ARRAY_PARTITION variable=leaf_of type=cyclic "
                              f"factor={e.factor} dim=1" if e.factor > 1 else ""),
        "interface_pragmas": "\n".join(interface),
        "cascade_calls": "".join(_cascade_call(i, c, e.storage, e.factor)
                                 for i, c in enumerate(e.fixed.cascades)),
    }, "kernel.cpp.tmpl")


def _testbench(e: _Export) -> str:
    return render(template("ert/tb.cpp.tmpl"), {
        **e.common(), "banner": e.banner("//", f"{e.ident}_tb.cpp: testbench"),
        "leaves_layout": ("\n//   leaves.bin   \"HWCLEAF1\", u32 bytes per value (1, 2, 4), "
                          "u32 count, count signed values" if e.ddr else ""),
        "leaves_load": _TB_LOAD_LEAVES if e.ddr else "",
        "leaves_arg": ", leaves.data()" if e.ddr else "",
    }, "tb.cpp.tmpl")


def _build_tcl(e: _Export) -> str:
    return render(template("ert/build.tcl.tmpl"), {
        **e.common(), "banner": e.banner("#", "build.tcl: Vitis HLS build"),
        "part": e.part, "clock_period_ns": e.period_text, "clock_mhz": f"{e.clock_mhz:g}",
        "default_steps": " ".join(DEFAULT_STEPS),
    }, "build.tcl.tmpl")


def _readme(e: _Export) -> str:
    from ..quantize import fixed_ert

    spec, fixed = e.spec, e.fixed
    n = fixed.n_landmarks
    cascade_rows = "\n".join(
        f"| cascade {i} | {c.n_trees} trees, depth {c.depth}, pool {c.feature_pool_size}, "
        + (f"leaves Q{c.leaf_frac}" if c.codebook is None else
           f"VQ leaves: {c.codebook.size} codewords Q{c.leaf_frac}" if c.codebook.method == "vq"
           else f"DL leaves: {c.codebook.nonzeros} coefficients Q{c.codebook.code_frac} over "
                f"{c.codebook.size} atoms Q{c.codebook.atom_frac}")
        + " |" for i, c in enumerate(fixed.cascades))
    leaves_interface = ""
    if e.ddr:
        leaves_interface = (f"- `leaves`: m_axi (bundle gmem1), {e.offsets[-1]} `leaf_t` values "
                            f"({e.types['leaf_t'][0]}-bit) from `tb_data/leaves.bin`.\n")
    readme_name = re.sub(r"([\\`*_{}\[\]()#+\-.!<>|~])", r"\\\1", c_comment(e.name))
    return render(template("ert/README.md.tmpl"), {
        **e.common(),
        "version": __version__,
        "model_text": f"the model \"{readme_name}\"" if e.name else "an unnamed model",
        "n_landmarks": n, "n_cascades": fixed.n_cascades, "n_values": f"2 * {n}",
        "default_steps": " ".join(DEFAULT_STEPS), "part": e.part,
        "clock_mhz": f"{e.clock_mhz:g}", "clock_period_ns": e.period_text,
        "ap_include_flag": "-isystem <hls4ml>/templates/vivado/ap_types " if e.ap_types else "",
        "leaves_signature": ",\n    const leaf_t *leaves" if e.ddr else "",
        "file_rows": _file_rows(e.ident, e.ddr),
        "out_frac": spec.out_frac, "out_scale": f"2^{spec.out_frac} = {1 << spec.out_frac}",
        "leaves_interface": leaves_interface,
        "leaf_storage": e.storage, "leaf_storage_note": _STORAGE_NOTES[e.storage],
        "ap_types": str(e.ap_types).lower(), "type_note": e.type_note,
        "uram_note": ("\nUltraScale+ URAM content cannot be initialised by the bitstream; if "
                      "vitis_hls will not map these ROMs to URAM, use `bram` or `ddr`.\n"
                      if e.storage == "uram" else ""),
        "cascade_rows": cascade_rows,
        "spec_rows": "\n".join(f"| {k} | {v} |" for k, v in spec.to_dict().items()),
        "recip": fixed.recip, "recip_frac": spec.recip_frac, "recip_bits": fixed.recip_bits,
        "sim_shift": spec.shape_frac + spec.recip_frac - spec.coef_frac,
        "feature_shift": spec.coef_frac + spec.delta_frac - spec.shape_frac,
        "out_shift": spec.shape_frac - spec.out_frac,
        "leaf_fracs": ", ".join(str(c.leaf_frac) for c in fixed.cascades),
        "arithmetic": _arithmetic_text(fixed_ert.__doc__ or ""),
        "tb_images": len(e.faces), "tb_faces": int(e.expected.shape[0]),
        "leaves_layout": ("- `leaves.bin`: `\"HWCLEAF1\"`, u32 bytes per value (1, 2 or 4), u32 "
                          "count, then count signed values: the leaves of cascade 0, 1, ...,\n"
                          "  leaf-major: leaf 0 of every tree (padded with zero-leaf trees to a "
                          "multiple of trees_in_parallel),\n  then leaf 1, ..., each 2N "
                          "coordinates (x0, y0, ...); tree t's leaf l of cascade c starts at\n"
                          "  `C<c>_LEAF_OFFSET + (l * TREES + t) * 2N`, so that the rows one cascade "
                          "reads lie in fewer memory pages"
                          + (" (with per-leaf scales these are the mantissas; their shifts "
                             "`C<c>_LEAF_EXP` are on chip, in the data header)"
                             if _has_exps(e.fixed) else "") + ".\n" if e.ddr else ""),
    }, "README.md.tmpl")


def _config(e: _Export, extra_config: dict | None) -> str:
    spec, fixed, ident = e.spec, e.fixed, e.ident
    config = {
        "hwcodesign_export": 1,
        "kind": "ert_hls",
        "name": e.name,
        "identifier": ident,
        "generator": f"hwcodesign {__version__}",
        "files": {
            "kernel": f"firmware/{ident}.cpp", "header": f"firmware/{ident}.h",
            "data": f"firmware/{ident}_data.h", "testbench": f"tb/{ident}_tb.cpp",
            "tb_data": "tb_data", "build": "build.tcl",
        },
        "model": {
            "landmarks": fixed.n_landmarks,
            "cascades": fixed.n_cascades,
            "trees": [c.n_trees for c in fixed.cascades],
            "depths": [c.depth for c in fixed.cascades],
            "feature_pool_sizes": [c.feature_pool_size for c in fixed.cascades],
            "leaf_frac": [c.leaf_frac for c in fixed.cascades],
            "leaf_shift": [c.leaf_shift for c in fixed.cascades],
            "kernel_trees": [padded_trees(c.n_trees, e.factor) for c in fixed.cascades],
            "leaf_sum_bits": [c.leaf_sum_bits for c in fixed.cascades],
            **_codebook_config(fixed),
            "recip": int(fixed.recip),
            "recip_bits": fixed.recip_bits,
            "splits": int(sum(c.thresh_q.size for c in fixed.cascades)),
            "leaf_values": e.offsets[-1],
        },
        "quant_spec": spec.to_dict(),
        "design": {
            "trees_in_parallel": e.factor,
            "leaf_storage": e.storage,
            "ap_types": e.ap_types,
            "types": {k: (f"ap_{'' if s else 'u'}int<{b}>" if e.ap_types else _int_type(b, s))
                      for k, (b, s) in e.types.items()},
            "leaf_port_bytes_per_value": leaf_bytes(spec.leaf_bits) if e.ddr else None,
        },
        "target": {
            "part": e.part,
            "clock_mhz": e.clock_mhz,
            "clock_period_ns": round(e.period_ns, 6),
        },
        "testbench": {"images": len(e.faces), "faces": int(e.expected.shape[0]),
                      "steps_default": list(DEFAULT_STEPS)},
    }
    if extra_config:
        config = _merge(config, _yaml_safe(extra_config, ""))
    return yaml.dump(config, Dumper=_Dumper, sort_keys=False, allow_unicode=True, width=100)


def _render_files(e: _Export, extra_config: dict | None) -> dict:
    """Relative path -> text or bytes of every file of the export."""
    ident = e.ident
    files: dict[str, str | bytes] = {
        f"firmware/{ident}.h": _header(e),
        f"firmware/{ident}_data.h": _data(e),
        f"firmware/{ident}.cpp": _kernel(e),
        "firmware/fixed_point.h": template("fixed_point.h"),
        f"tb/{ident}_tb.cpp": _testbench(e),
        "tb_data/faces.bin": write_faces(e.faces),
        "tb_data/expected.bin": write_landmarks(e.expected),
    }
    if e.ddr:
        files["tb_data/leaves.bin"] = write_leaves(e.fixed, e.factor)
    files["build.tcl"] = _build_tcl(e)
    files["README.md"] = _readme(e)
    files["hwcodesign.yaml"] = _config(e, extra_config)
    files[MARKER] = ("This folder was written by hwcodesign.emit.export_hls; a new export to "
                     "the same path replaces it.\n")
    return files


def _codebook_config(fixed: FixedERT) -> dict:
    """hwcodesign.yaml's record of leaf codebooks (ModelDims.codebooks and the fractions)."""
    method = codebook_method(fixed)
    if method is None:
        return {}
    books = [c.codebook for c in fixed.cascades]
    if method == "vq":
        return {"codebooks": [["vq", b.size] for b in books]}
    return {"codebooks": [["dl", b.size, b.nonzeros] for b in books],
            "atom_frac": [b.atom_frac for b in books], "code_frac": [b.code_frac for b in books],
            "decode_shift": [b.decode_shift for b in books],
            "code_sum_bits": [b.code_sum_bits for b in books]}


def _file_rows(ident: str, ddr: bool) -> str:
    rows = [
        (f"firmware/{ident}.cpp", f"the kernel (top function {ident}, one face per call)"),
        (f"firmware/{ident}.h", "its signature, storage types and constants"),
        (f"firmware/{ident}_data.h", "the model constants (mean shape, feature pools, splits"
         + (")" if ddr else ", leaves)")),
        ("firmware/fixed_point.h", "integer helpers (arithmetic shift, sat, wrap, 64-bit ops)"),
        (f"tb/{ident}_tb.cpp", "testbench: reads tb_data/, runs the kernel, compares"),
        ("tb_data/", "testbench inputs and the emulator's expected outputs (below)"
         + ("; leaves.bin" if ddr else "")),
        ("build.tcl", "vitis_hls script: csim, csynth, cosim, export"),
        ("hwcodesign.yaml", "model sizes, quantization spec, design parameters, target"),
    ]
    width = max(len(r[0]) for r in rows) + 2
    return "\n".join(f"{path:<{width}}{what}" for path, what in rows)


class _Dumper(yaml.SafeDumper):
    """Block mappings, lists on one line."""


_Dumper.add_representer(
    list, lambda dumper, data: dumper.represent_sequence("tag:yaml.org,2002:seq", data,
                                                         flow_style=True))


def _arithmetic_text(doc: str) -> str:
    """The arithmetic part of the fixed_ert docstring, for the README."""
    text = doc.strip()
    start = text.find("Notation:")
    return text[start:] if start >= 0 else text


def _check_target(out: Path) -> None:
    if out.is_symlink():
        raise ExportError(f"{out} is a symbolic link; give the export folder itself")
    if out.exists():
        if not out.is_dir():
            raise ExportError(f"{out} exists and is not a folder; refusing to replace it")
        if not (out / MARKER).is_file() and any(out.iterdir()):
            raise ExportError(f"{out} exists and is not a hwcodesign export (no {MARKER}); "
                              "refusing to overwrite it: remove it or choose another folder")


def _publish(out: Path, files: dict) -> None:
    """Write ``files`` into a temporary folder beside ``out`` and rename it into place; an
    existing export (or empty folder) at ``out`` is replaced, nothing is left behind on error."""
    parent = out.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=parent))
    except OSError as exc:
        raise ExportError(f"cannot create the export folder beside {out}: {exc}") from None
    old = None
    try:
        for rel, content in files.items():
            path = tmp / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            if isinstance(content, str):
                path.write_text(content, encoding="utf-8", newline="\n")
            else:
                path.write_bytes(content)
        _check_target(out)  # again: it may have changed while we were writing
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=parent))
            os.rmdir(old)
            os.rename(out, old)
        try:
            os.rename(tmp, out)
        except OSError:
            if old is not None:
                os.rename(old, out)
                old = None
            raise
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise ExportError(f"cannot write the HLS project {out}: {exc}") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def kernel_identifier(name: str) -> str:
    """The top function's name for a user's ``name``: ``c_identifier`` with the generated
    project's own names reserved."""
    return c_identifier(name, reserved=KERNEL_NAMES)


def export_hls(fixed: FixedERT, out_dir: str | os.PathLike, *, name: str = "ert_predictor",
               trees_in_parallel: int = 1, leaf_storage: str = "bram", ap_types: bool = False,
               part: str = "xczu9eg-ffvb1156-2-e", clock_mhz: float = 300.0,
               tb_faces: list | None = None, extra_config: dict | None = None,
               expected=None) -> Path:
    """Write a Vitis HLS project of ``fixed`` to ``out_dir`` and return its path.

    - ``name``: any string; the top function and file names use :func:`kernel_identifier`
      (``c_identifier`` minus the project's own names; both are in ``hwcodesign.yaml``).
    - ``trees_in_parallel``: trees walked and accumulated at a time (1 .. trees per cascade).
    - ``leaf_storage``: ``"bram"`` / ``"uram"`` (on-chip ROMs) or ``"ddr"`` (an m_axi port;
      the leaf table goes to ``tb_data/leaves.bin``).
    - ``ap_types``: storage types as ``ap_int<W>`` / ``ap_uint<W>`` at the spec's widths
      instead of ``<cstdint>`` types (needs ``ap_int.h`` to compile).
    - ``part``, ``clock_mhz``: the target of ``build.tcl``.
    - ``tb_faces``: the testbench's (uint8 grey image, (B, 4) boxes) pairs; default
      :func:`default_tb_faces`.
    - ``expected``: the emulator's landmarks (F, N, 2) int32 for those faces, which the
      testbench must reproduce.  The verify stage computes them (the emit stage does not
      import it): use :func:`hwcodesign.verify.export_verified`, which also estimates costs.
    - ``extra_config``: merged into ``hwcodesign.yaml`` (new keys and sub-keys only).

    The project is written to a temporary folder beside ``out_dir`` and renamed into place: an
    existing export there is replaced, any other non-empty folder is refused (ExportError).
    Bad arguments raise ConfigError, an unexportable model or spec ExportError.
    """
    _check_args(fixed, name, trees_in_parallel, leaf_storage, ap_types, part, clock_mhz,
                extra_config)
    out = Path(out_dir)
    if out.name in ("", ".", ".."):
        raise ConfigError(f"out_dir {str(out_dir)!r} must name a folder")
    out = out.parent.resolve() / out.name
    _check_target(out)
    faces = default_tb_faces() if tb_faces is None else _check_faces(tb_faces)
    n_faces = sum(len(b) for _, b in faces)
    expected = np.asarray(expected) if expected is not None else None
    if expected is None or expected.shape != (n_faces, fixed.n_landmarks, 2) \
            or expected.dtype != np.int32:
        got = "nothing" if expected is None else f"{expected.dtype} {expected.shape}"
        raise ExportError(f"export_hls needs the emulator's int32 landmarks for the "
                          f"{n_faces} testbench faces as expected=, got {got}")
    export = _Export(fixed, kernel_identifier(name), name, int(trees_in_parallel), leaf_storage,
                     bool(ap_types), part, float(clock_mhz), faces, expected)
    files = _render_files(export, extra_config)
    _publish(out, files)
    return out

