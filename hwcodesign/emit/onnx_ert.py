"""ONNX export of an ERT model (float :class:`~hwcodesign.ert.ERTModel` or fixed-point
:class:`~hwcodesign.quantize.FixedERT`), to run on onnxruntime's CPU or CUDA provider.

The graph does what :class:`~hwcodesign.ert.ShapePredictor` (float) or
:func:`~hwcodesign.verify.ert_emulator.emulate` (fixed point) does, cascade by cascade and batched
over the faces of one image, with standard ONNX ops only (opset 17 and later)::

    inputs   image      uint8 (H, W)   grey image, H and W dynamic
             boxes      int64 (F, 4)   dlib's inclusive (left, top, right, bottom), F dynamic
    output   landmarks  float32 (F, N, 2) image pixels            (ERTModel)
                        int32   (F, N, 2) image pixels, Q out_frac (FixedERT)

    >>> export_ert_onnx(load_dat("shape_predictor_68_face_landmarks.dat"), "ert68.onnx")
    >>> session = onnxruntime.InferenceSession("ert68.onnx")
    >>> session.run(None, {"image": gray, "boxes": np.array([[l, t, r, b]])})[0]  # (1, 68, 2)

Per cascade: the similarity fit from the mean shape (MatMul), the feature-pool pixel positions
(elementwise), the pixel reads (Gather from the flattened image with one extra zero pixel that
every out-of-image read is sent to), the tree walk (a Gather of each tree's split and a
Greater per level, on a flat node index ``s`` that goes to ``2 s + 2 - tree_base - go_left``)
and the leaf sum (a Gather of the reached leaves; for float, a Scan over the trees adds them
one tree after another as dlib does, since float32 rounding depends on that order; the fixed
point sums them exactly, ReduceSum in int64, and applies the accumulator's overflow rule once).

The float graph keeps the predictor's types step by step (float64 for the fit and the
pixel mapping, float32 for the shape), so its landmarks equal the predictor's up to the final
float32 rounding.  The fixed graph is int64 throughout; ``>>`` (a floor shift, also of
negatives) is ``(v - Mod(v, 2^k)) / 2^k`` with Mod's integer (floor) semantics, since ONNX's
integer Div truncates toward zero and BitShift is for unsigned types only.  (TensorRT has
no float64, which the float graph needs to match dlib.)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._io import atomic_write_bytes
from ..errors import ExportError, ModelFormatError
from ..ert.model import ERTModel
from ..quantize.fixed_ert import FixedERT

MIN_OPSET = 17
INPUT_IMAGE, INPUT_BOXES, OUTPUT_LANDMARKS = "image", "boxes", "landmarks"


def export_ert_onnx(model, out_path, *, opset: int = MIN_OPSET) -> Path:
    """Write ``model`` (an :class:`ERTModel` or a :class:`FixedERT`) as an ONNX file at
    ``out_path`` (atomically) and return its path.

    The graph is checked with ``onnx.checker.check_model(full_check=True)`` and carries its
    inferred shapes.  Raises :class:`ExportError` for a model of another type or with
    inconsistent arrays, an unsupported ``opset`` or a path that cannot be written.
    """
    import onnx

    newest = onnx.defs.onnx_opset_version()
    if isinstance(opset, bool) or not isinstance(opset, int) or not MIN_OPSET <= opset <= newest:
        raise ExportError(f"ONNX export: opset must be an integer in [{MIN_OPSET}, {newest}], "
                          f"got {opset!r}")
    out = Path(out_path)
    if out.is_dir():
        raise ExportError(f"ONNX export: {out} is a directory; give a file path")
    if isinstance(model, ERTModel):
        try:
            model.validate()
        except ModelFormatError as exc:
            raise ExportError(f"ONNX export: {exc}") from None
        graph, kind = _float_graph(model), "ert-float"
    elif isinstance(model, FixedERT):
        _check_fixed(model)
        graph, kind = _fixed_graph(model), "ert-fixed"
    else:
        raise ExportError("ONNX export: model must be an ERTModel or a FixedERT, got "
                          f"{type(model).__name__}")
    data = _to_model_bytes(graph, model, kind, opset)
    try:
        atomic_write_bytes(out, data)
    except OSError as exc:
        raise ExportError(f"ONNX export: cannot write {out} ({exc.strerror or exc})") from None
    return out


# --- graph construction --------------------------------------------------------------------


class _Graph:
    """Nodes and initializers of one ONNX graph under construction, with unique names."""

    def __init__(self, name: str):
        self.name = name
        self.nodes: list = []
        self.initializers: list = []
        self._count = 0
        self._scalars: dict = {}
        self.nbytes = 0  # of the initializers' data

    def fresh(self, hint: str) -> str:
        self._count += 1
        return f"{hint}_{self._count}"

    def const(self, value, hint: str = "c") -> str:
        """An initializer holding ``value`` (a numpy array or scalar of the wanted dtype);
        small scalars are shared."""
        from onnx import numpy_helper

        arr = np.asarray(value)
        key = (arr.dtype.str, arr.shape, arr.tobytes()) if arr.size <= 2 else None
        if key is not None and key in self._scalars:
            return self._scalars[key]
        name = self.fresh(hint)
        self.initializers.append(numpy_helper.from_array(arr.copy(order="C"), name))
        self.nbytes += arr.nbytes
        if key is not None:
            self._scalars[key] = name
        return name

    def op(self, op_type: str, *inputs: str, hint: str | None = None, out: str | None = None,
           **attrs) -> str:
        """Append a one-output node and return its output's name (``out``, or a fresh one)."""
        from onnx import helper

        out = out or self.fresh(hint or op_type.lower())
        self.nodes.append(helper.make_node(op_type, list(inputs), [out], **attrs))
        return out


def _i64(v) -> np.ndarray:
    return np.asarray(v, dtype=np.int64)


def _column(g: _Graph, x: str, j: int, axis: int, hint: str) -> str:
    """``x[..., j, ...]`` along ``axis`` (the axis removed)."""
    return g.op("Gather", x, g.const(_i64(j)), axis=axis, hint=hint)


def _image_reader(g: _Graph):
    """Names of the padded flat image, the index of its zero pixel, and H, W (int64 scalars)."""
    shape = g.op("Shape", INPUT_IMAGE, hint="image_shape")
    height = _column(g, shape, 0, 0, "height")
    width = _column(g, shape, 1, 0, "width")
    flat = g.op("Reshape", INPUT_IMAGE, g.const(_i64([-1])), hint="image_flat")
    padded = g.op("Concat", flat, g.const(np.zeros(1, np.uint8), "zero_pixel"), axis=0,
                  hint="image_padded")
    outside = g.op("Mul", height, width, hint="outside_index")
    return padded, outside, height, width


def _box_columns(g: _Graph, boxes: str):
    """(left, top, width, height) columns (F, 1) of ``boxes`` in its dtype; width and height are
    dlib's right - left and bottom - top."""
    cols = [g.op("Slice", boxes, g.const(_i64([j])), g.const(_i64([j + 1])), g.const(_i64([1])),
                 hint=h) for j, h in enumerate(("left", "top", "right", "bottom"))]
    left, top, right, bottom = cols
    return left, top, g.op("Sub", right, left, hint="box_w"), g.op("Sub", bottom, top,
                                                                     hint="box_h")


def _initial_shape(g: _Graph, flat_mean: np.ndarray) -> str:
    """The mean shape (2N,) repeated for every face: (F, 2N)."""
    faces = g.op("Slice", g.op("Shape", INPUT_BOXES), g.const(_i64([0])), g.const(_i64([1])),
                 hint="n_faces")
    shape = g.op("Concat", faces, g.const(_i64([flat_mean.size])), axis=0, hint="shape_dims")
    return g.op("Expand", g.const(flat_mean[None], "mean_shape"), shape, hint="shape")


def _walk_trees(g: _Graph, feat: str, split_idx: np.ndarray, thresh: np.ndarray) -> str:
    """Flat leaf rows (F, T) reached by every face in every tree.

    ``feat`` (F, P) holds the pool pixels in the dtype of ``thresh`` (T, S); a split goes to
    the first child when ``feat[idx1] - feat[idx2] > thresh``.  The node of a tree is tracked
    as its flat split index s = t*S + i; the children of i are 2i+1 and 2i+2, so the next s is
    ``2 s + 2 - t*S - go_left``; after the last level the leaf row is ``s - S + t``.
    """
    from onnx import TensorProto

    n_trees, n_splits = thresh.shape
    depth = (n_splits + 1).bit_length() - 1
    base = _i64(np.arange(n_trees) * n_splits)
    idx1 = _i64(split_idx[:, :, 0].reshape(-1))
    idx2 = _i64(split_idx[:, :, 1].reshape(-1))
    flat_thresh = thresh.reshape(-1)
    step = g.const(_i64(2) - base, "child_offset")
    s = None
    for level in range(depth):
        if level == 0:  # every face at the root: the split operands are constants
            v1 = g.op("Gather", feat, g.const(idx1[base], "root_idx1"), axis=1, hint="px1")
            v2 = g.op("Gather", feat, g.const(idx2[base], "root_idx2"), axis=1, hint="px2")
            th = g.const(flat_thresh[base], "root_thresh")
        else:
            i1 = g.op("Gather", g.const(idx1, "split_idx1"), s, hint="idx1")
            i2 = g.op("Gather", g.const(idx2, "split_idx2"), s, hint="idx2")
            v1 = g.op("GatherElements", feat, i1, axis=1, hint="px1")
            v2 = g.op("GatherElements", feat, i2, axis=1, hint="px2")
            th = g.op("Gather", g.const(flat_thresh, "split_thresh"), s, hint="thresh")
        go = g.op("Cast", g.op("Greater", g.op("Sub", v1, v2, hint="diff"), th, hint="go_left"),
                  to=TensorProto.INT64, hint="go_left_i")
        if level == 0:
            s = g.op("Sub", g.const(base + 2, "root_child"), go, hint="node")  # 2s + 2 - s - go
        else:
            s = g.op("Sub", g.op("Add", g.op("Mul", s, g.const(_i64(2))), step), go,
                     hint="node")
    return g.op("Add", s, g.const(_i64(np.arange(n_trees) - n_splits), "leaf_offset"),
                hint="leaf_row")


def _add_leaves_in_order(g: _Graph, start: str, table: str, rows: str, onnx_type: int,
                         width: int) -> str:
    """``start`` (F, D) plus ``table[rows[f, t]]`` for t = 0, 1, ..., one tree after another,
    so that the float32 rounding is dlib's.  (It matters: a ReduceSum over the trees instead
    put every one of the 43 shared faces more than 1e-4 px, and some 0.2 px, off the 68-point
    predictor, as the changed roundings move sample points across pixel boundaries.)

    The reached leaves are gathered tree-major (T, F, D), then a Scan over the trees adds them
    with a one-Add body.  (Gathering inside the body instead saves that intermediate but costs
    a second node per tree; it measured slower for the few faces of one image.)"""
    from onnx import helper

    chosen = g.op("Gather", table, g.op("Transpose", rows, perm=[1, 0]), hint="leaf_rows")
    body = helper.make_graph(
        [helper.make_node("Add", ["acc_in", "tree_leaves"], ["acc_out"])], "add_tree",
        [helper.make_tensor_value_info("acc_in", onnx_type, ["F", width]),
         helper.make_tensor_value_info("tree_leaves", onnx_type, ["F", width])],
        [helper.make_tensor_value_info("acc_out", onnx_type, ["F", width])])
    return g.op("Scan", start, chosen, body=body, num_scan_inputs=1, hint="shape")


def _float_graph(model: ERTModel) -> _Graph:
    """The float predictor's steps (see :mod:`hwcodesign.ert.predictor`) as a graph."""
    from onnx import TensorProto

    f64, f32 = TensorProto.DOUBLE, TensorProto.FLOAT
    g = _Graph("ert_float")
    n = model.n_landmarks
    padded, outside, height, width = _image_reader(g)
    outside_f = g.op("Cast", outside, to=f64)
    height_f, width_f = g.op("Cast", height, to=f64), g.op("Cast", width, to=f64)
    left, top, box_w, box_h = _box_columns(g, g.op("Cast", INPUT_BOXES, to=f64, hint="boxes_f"))
    cur = _initial_shape(g, model.mean_shape.astype(np.float32).reshape(-1))

    ref = model.mean_shape.astype(np.float64)
    ref = ref - ref.mean(axis=0)
    norm = float((ref * ref).sum())
    fit = n > 1 and norm != 0
    zero_f64, half = g.const(np.float64(0)), g.const(np.float64(0.5))
    for c, cas in enumerate(model.cascades):
        pts = g.op("Reshape", cur, g.const(_i64([0, n, 2])), hint=f"c{c}_points")
        cur_x, cur_y = _column(g, pts, 0, 2, "cur_x"), _column(g, pts, 1, 2, "cur_y")
        dx = g.const(cas.deltas[:, 0].astype(np.float32), f"c{c}_dx")
        dy = g.const(cas.deltas[:, 1].astype(np.float32), f"c{c}_dy")
        anchor = g.const(_i64(cas.anchor_idx), f"c{c}_anchor")
        ax = g.op("Gather", cur_x, anchor, axis=1, hint="anchor_x")
        ay = g.op("Gather", cur_y, anchor, axis=1, hint="anchor_y")
        if fit:
            p, q = _float_similarity(g, pts, ref, norm)
            ux = g.op("Add", g.op("Sub", g.op("Mul", p, dx), g.op("Mul", q, dy)), ax, hint="ux")
            uy = g.op("Add", g.op("Add", g.op("Mul", q, dx), g.op("Mul", p, dy)), ay, hint="uy")
        else:  # the identity transform
            ux = g.op("Add", dx, ax, hint="ux")
            uy = g.op("Add", dy, ay, hint="uy")
        px = g.op("Floor", g.op("Add", g.op("Add", g.op("Mul", box_w, g.op("Cast", ux, to=f64)),
                                            left), half), hint="px")
        py = g.op("Floor", g.op("Add", g.op("Add", g.op("Mul", box_h, g.op("Cast", uy, to=f64)),
                                            top), half), hint="py")
        feat = _read_pixels(g, padded, outside_f, px, py, width_f, height_f, zero_f64, f32)
        rows = _walk_trees(g, feat, cas.split_idx, cas.split_thresh.astype(np.float32))
        leaves = g.const(cas.leaves.astype(np.float32).reshape(-1, 2 * n), f"c{c}_leaves")
        cur = _add_leaves_in_order(g, cur, leaves, rows, f32, 2 * n)
    pts64 = g.op("Cast", g.op("Reshape", cur, g.const(_i64([0, n, 2]))), to=f64)
    scale = g.op("Unsqueeze", g.op("Concat", box_w, box_h, axis=1), g.const(_i64([1])))
    offset = g.op("Unsqueeze", g.op("Concat", left, top, axis=1), g.const(_i64([1])))
    out = g.op("Add", g.op("Mul", scale, pts64), offset, hint="landmarks_f64")
    g.op("Cast", out, to=f32, out=OUTPUT_LANDMARKS)
    return g


def _float_similarity(g: _Graph, pts: str, ref: np.ndarray, norm: float) -> tuple[str, str]:
    """p, q (F, 1) float32 of the least-squares similarity [[p, -q], [q, p]] from the centred
    mean shape ``ref`` (N, 2) to the shapes ``pts`` (F, N, 2): in float64, then rounded to
    float32, as :func:`hwcodesign.ert.predictor.similarity_to` (dlib) computes it."""
    from onnx import TensorProto

    n = ref.shape[0]
    pts64 = g.op("Cast", pts, to=TensorProto.DOUBLE)
    centroid = g.op("Div", g.op("ReduceSum", pts64, g.const(_i64([1])), keepdims=1),
                    g.const(np.float64(n)), hint="centroid")
    t = g.op("Sub", pts64, centroid, hint="centred")
    tx, ty = _column(g, t, 0, 2, "tx"), _column(g, t, 1, 2, "ty")
    fx, fy = g.const(ref[:, 0:1].copy(), "ref_x"), g.const(ref[:, 1:2].copy(), "ref_y")
    nrm = g.const(np.float64(norm), "ref_norm")
    p = g.op("Div", g.op("Add", g.op("MatMul", tx, fx), g.op("MatMul", ty, fy)), nrm)
    q = g.op("Div", g.op("Sub", g.op("MatMul", ty, fx), g.op("MatMul", tx, fy)), nrm)
    return (g.op("Cast", p, to=TensorProto.FLOAT, hint="p"),
            g.op("Cast", q, to=TensorProto.FLOAT, hint="q"))


def _read_pixels(g: _Graph, padded: str, outside: str, px: str, py: str, width: str,
                 height: str, zero: str, feat_type: int) -> str:
    """Pool pixels (F, P) at (px, py), 0 outside the image, cast to ``feat_type``.

    ``px``, ``py`` and the sizes share one type (float64 whole numbers or int64); the flat index
    is formed in that type and sent to the zero pixel where the position is outside."""
    from onnx import TensorProto

    inside = g.op("And", g.op("And", g.op("GreaterOrEqual", px, zero),
                              g.op("GreaterOrEqual", py, zero)),
                  g.op("And", g.op("Less", px, width), g.op("Less", py, height)), hint="inside")
    flat = g.op("Add", g.op("Mul", py, width), px, hint="pixel_index")
    index = g.op("Where", inside, flat, outside, hint="pixel_index_in")
    index = g.op("Cast", index, to=TensorProto.INT64)
    return g.op("Cast", g.op("Gather", padded, index, axis=0, hint="pixels"), to=feat_type,
                hint="feat")


# --- fixed point ----------------------------------------------------------------------------


def _floor_shift(g: _Graph, v: str, k: int) -> str:
    """``v >> k`` for int64 ``v`` of either sign (floor division by 2^k).

    Mod of integers (fmod=0) has the divisor's sign, so ``v - Mod(v, 2^k)`` is the largest
    multiple of 2^k not above v (no overflow: it lies between v and INT64_MIN) and the Div by
    2^k that follows is exact."""
    if not 0 <= k <= 62:
        raise ExportError(f"ONNX export: a shift by {k} bits is outside 0..62 (int64)")
    if k == 0:
        return v
    d = g.const(np.int64(1) << np.int64(k))
    return g.op("Div", g.op("Sub", v, g.op("Mod", v, d, fmod=0)), d, hint="shr")


def _sat(g: _Graph, v: str, bits: int) -> str:
    """Clamp int64 ``v`` to the ``bits``-bit signed range."""
    lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    return g.op("Clip", v, g.const(np.int64(lo)), g.const(np.int64(hi)), hint="sat")


def _wrap(g: _Graph, v: str, bits: int) -> str:
    """The low ``bits`` bits of int64 ``v`` as a two's-complement integer."""
    if bits >= 64:
        return v
    half = g.const(np.int64(1) << np.int64(bits - 1))
    mod = g.const(np.int64(1) << np.int64(bits))
    return g.op("Sub", g.op("Mod", g.op("Add", v, half), mod, fmod=0), half, hint="wrap")


def _fixed_graph(fixed: FixedERT) -> _Graph:
    """The emulator's integer steps (see :mod:`hwcodesign.quantize.fixed_ert`) as a graph."""
    from onnx import TensorProto

    i64, i32 = TensorProto.INT64, TensorProto.INT32
    spec = fixed.spec
    s = spec.shape_frac
    n = fixed.n_landmarks
    g = _Graph("ert_fixed")
    padded, outside, height, width = _image_reader(g)
    left, top, box_w, box_h = _box_columns(g, INPUT_BOXES)
    cur = _initial_shape(g, _i64(fixed.mean_q).reshape(-1))
    half = g.const(np.int64(1) << np.int64(s - 1))
    zero = g.const(np.int64(0))
    one_s = g.const(np.int64(1) << np.int64(s))
    left_q = g.op("Add", g.op("Mul", left, one_s), half, hint="left_q")  # (left << S) + 2^(S-1)
    top_q = g.op("Add", g.op("Mul", top, one_s), half, hint="top_q")
    k = spec.coef_frac + spec.delta_frac - s
    for c, cas in enumerate(fixed.cascades):
        pts = g.op("Reshape", cur, g.const(_i64([0, n, 2])), hint=f"c{c}_points")
        cur_x, cur_y = _column(g, pts, 0, 2, "cur_x"), _column(g, pts, 1, 2, "cur_y")
        p, q = _fixed_similarity(g, fixed, cur_x, cur_y)
        dx = g.const(_i64(cas.deltas_q[:, 0]), f"c{c}_dx")
        dy = g.const(_i64(cas.deltas_q[:, 1]), f"c{c}_dy")
        anchor = g.const(_i64(cas.anchor_idx), f"c{c}_anchor")
        ax = g.op("Gather", cur_x, anchor, axis=1, hint="anchor_x")
        ay = g.op("Gather", cur_y, anchor, axis=1, hint="anchor_y")
        ux = g.op("Add", _floor_shift(g, g.op("Sub", g.op("Mul", p, dx), g.op("Mul", q, dy)), k),
                  ax, hint="ux")
        uy = g.op("Add", _floor_shift(g, g.op("Add", g.op("Mul", q, dx), g.op("Mul", p, dy)), k),
                  ay, hint="uy")
        px = _floor_shift(g, g.op("Add", g.op("Mul", box_w, ux), left_q), s)
        py = _floor_shift(g, g.op("Add", g.op("Mul", box_h, uy), top_q), s)
        feat = _read_pixels(g, padded, outside, px, py, width, height, zero, i32)
        rows = _walk_trees(g, feat, cas.split_idx, _i64(cas.thresh_q).astype(np.int32))
        table = _leaf_values(cas).reshape(-1, 2 * n)
        table = table.astype(next(t for t in (np.int16, np.int32, np.int64)
                                  if _fits(table, 8 * np.dtype(t).itemsize)))
        chosen = g.op("Gather", g.const(table, f"c{c}_leaves"), rows, hint="leaf_rows")
        # the exact leaf sum (integers: any order), shifted, then the overflow rule once
        total = g.op("ReduceSum", g.op("Cast", chosen, to=i64), g.const(_i64([1])), keepdims=0,
                     hint="leaf_sum")
        if cas.leaf_shift:
            total = g.op("Mul", total, g.const(np.int64(1) << np.int64(cas.leaf_shift)))
        cur = g.op("Add", cur, total, hint="shape_sum")
        if spec.acc_overflow == "wrap":
            cur = _wrap(g, cur, spec.shape_bits)
        else:
            cur = _sat(g, cur, spec.shape_bits)
    pts = g.op("Reshape", cur, g.const(_i64([0, n, 2])), hint="final_points")
    scale = g.op("Unsqueeze", g.op("Concat", box_w, box_h, axis=1), g.const(_i64([1])))
    offset = g.op("Unsqueeze", g.op("Concat", g.op("Mul", left, one_s), g.op("Mul", top, one_s),
                                     axis=1), g.const(_i64([1])))
    out = _floor_shift(g, g.op("Add", offset, g.op("Mul", scale, pts)), s - spec.out_frac)
    g.op("Cast", _wrap(g, out, 32), to=i32, out=OUTPUT_LANDMARKS)
    return g


def _leaf_values(cas) -> np.ndarray:
    """(T, L, 2N) int64 leaves at Q leaf_frac: ``leaves_q << leaf_exp`` where the cascade has
    per-leaf shifts (block floating point), else ``leaves_q``."""
    leaves = _i64(cas.leaves_q)
    exp = getattr(cas, "leaf_exp", None)
    return leaves if exp is None else leaves << _i64(exp)[:, :, None]


def _fixed_similarity(g: _Graph, fixed: FixedERT, cur_x: str, cur_y: str) -> tuple[str, str]:
    """The similarity coefficients p, q (F, 1) of step 1 (Q coef_frac), from the current shape's
    coordinates (F, N): ``sat((sat(dot >> M, room) * recip) >> shift, coef_bits)``."""
    spec = fixed.spec
    if fixed.n_landmarks == 1:
        return g.const(_i64([[1 << spec.coef_frac]]), "p_identity"), g.const(_i64([[0]]))
    fx = g.const(_i64(fixed.fq[:, 0:1]), "fq_x")
    fy = g.const(_i64(fixed.fq[:, 1:2]), "fq_y")
    dot_p = g.op("Add", g.op("MatMul", cur_x, fx), g.op("MatMul", cur_y, fy), hint="dot_p")
    dot_q = g.op("Sub", g.op("MatMul", cur_y, fx), g.op("MatMul", cur_x, fy), hint="dot_q")
    room = 62 - fixed.recip_bits
    shift = spec.shape_frac + spec.recip_frac - spec.coef_frac
    recip = g.const(np.int64(fixed.recip), "recip")
    coef = []
    for dot in (dot_p, dot_q):
        scaled = _sat(g, _floor_shift(g, dot, spec.mean_frac), room)
        coef.append(_sat(g, _floor_shift(g, g.op("Mul", scaled, recip), shift), spec.coef_bits))
    return coef[0], coef[1]


def _fits(v: np.ndarray, bits: int) -> bool:
    lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
    return v.size == 0 or (int(v.min()) >= lo and int(v.max()) <= hi)


def _check_fixed(fixed: FixedERT) -> None:
    """Shapes, dtypes and index ranges of a FixedERT's arrays; ExportError naming the part."""
    def fail(what: str):
        raise ExportError(f"ONNX export: FixedERT {what}")

    mean = np.asarray(fixed.mean_q)
    if mean.ndim != 2 or mean.shape[1] != 2 or mean.shape[0] < 1 or mean.dtype.kind not in "iu":
        fail(f"mean_q must be integer (N, 2), got {mean.dtype} {mean.shape}")
    n = mean.shape[0]
    if np.asarray(fixed.fq).shape != (n, 2) or np.asarray(fixed.fq).dtype.kind not in "iu":
        fail(f"fq must be integer ({n}, 2)")
    if n > 1 and not 0 < int(fixed.recip) < (1 << 40):
        fail(f"recip must be in (0, 2^40) for {n} landmarks, got {fixed.recip}")
    for c, cas in enumerate(fixed.cascades):
        where = f"cascade {c}"
        arrays = (cas.anchor_idx, cas.deltas_q, cas.split_idx, cas.thresh_q, cas.leaves_q)
        if any(np.asarray(a).dtype.kind not in "iu" for a in arrays):
            fail(f"{where}: every array must be integer")
        p = np.asarray(cas.anchor_idx).shape[0] if np.asarray(cas.anchor_idx).ndim == 1 else 0
        t = np.asarray(cas.split_idx).shape[0]
        n_leaves = np.asarray(cas.leaves_q).shape[1] if np.asarray(cas.leaves_q).ndim == 3 else 0
        if (p < 1 or np.asarray(cas.deltas_q).shape != (p, 2) or t < 1 or n_leaves < 2
                or n_leaves & (n_leaves - 1)
                or np.asarray(cas.split_idx).shape != (t, n_leaves - 1, 2)
                or np.asarray(cas.thresh_q).shape != (t, n_leaves - 1)
                or np.asarray(cas.leaves_q).shape != (t, n_leaves, 2 * n)):
            fail(f"{where}: arrays of inconsistent shapes (complete trees expected)")
        if np.asarray(cas.anchor_idx).min() < 0 or np.asarray(cas.anchor_idx).max() >= n:
            fail(f"{where}: anchor index outside 0..{n - 1}")
        if np.asarray(cas.split_idx).min() < 0 or np.asarray(cas.split_idx).max() >= p:
            fail(f"{where}: split pixel index outside the pool 0..{p - 1}")
        if not _fits(_i64(cas.thresh_q), 32):
            fail(f"{where}: thresholds outside the int32 range")
        if not 0 <= int(cas.leaf_shift) < 63:
            fail(f"{where}: leaf_shift {cas.leaf_shift} outside 0..62")
        exp = getattr(cas, "leaf_exp", None)
        if exp is not None and (np.asarray(exp).shape != (t, n_leaves)
                                or np.asarray(exp).dtype.kind not in "iu"
                                or np.asarray(exp).min() < 0 or np.asarray(exp).max() > 62):
            fail(f"{where}: leaf_exp must be integer ({t}, {n_leaves}) shifts in 0..62")


# --- the model proto -----------------------------------------------------------------------


def _to_model_bytes(g: _Graph, model, kind: str, opset: int) -> bytes:
    """The serialized, checked ONNX model of graph ``g``, with inferred shapes and metadata."""
    import onnx
    from onnx import TensorProto, helper

    n = model.n_landmarks
    out_type = TensorProto.FLOAT if kind == "ert-float" else TensorProto.INT32
    graph = helper.make_graph(
        g.nodes, g.name,
        [helper.make_tensor_value_info(INPUT_IMAGE, TensorProto.UINT8, ["H", "W"]),
         helper.make_tensor_value_info(INPUT_BOXES, TensorProto.INT64, ["F", 4])],
        [helper.make_tensor_value_info(OUTPUT_LANDMARKS, out_type, ["F", n, 2])],
        initializer=g.initializers)
    meta = {"hwcodesign.kind": kind, "landmarks": str(n), "cascades": str(model.n_cascades),
            "boxes": "inclusive left, top, right, bottom (dlib rectangles)"}
    if kind == "ert-fixed":
        meta["out_frac"] = str(model.spec.out_frac)
        graph.doc_string = (f"Fixed-point ERT: landmarks are int32 image pixels times "
                            f"2^{model.spec.out_frac}, equal to hwcodesign's emulator.")
    else:
        graph.doc_string = "Float ERT: landmarks are float32 image pixels (dlib's predictor)."
    proto = helper.make_model(graph, opset_imports=[helper.make_opsetid("", opset)],
                              producer_name="hwcodesign")
    # the oldest IR version that carries this opset: runtimes refuse IRs newer than theirs
    proto.ir_version = helper.find_min_ir_version_for(proto.opset_import)
    helper.set_model_props(proto, meta)
    if g.nbytes >= (2 << 30) - (64 << 20):
        raise ExportError(f"ONNX export: the model's constants are {g.nbytes >> 20} MiB, over "
                          "protobuf's 2 GiB limit for one file")
    try:  # on bytes: the model is large, serialize it as few times as possible
        proto = onnx.shape_inference.infer_shapes(proto, check_type=True, strict_mode=True,
                                                  data_prop=True)
        data = proto.SerializeToString()
        onnx.checker.check_model(data, full_check=True)
    except (onnx.checker.ValidationError, onnx.shape_inference.InferenceError) as exc:
        raise ExportError(f"ONNX export: the generated graph does not check ({exc})") from None
    return data


__all__ = ["INPUT_BOXES", "INPUT_IMAGE", "MIN_OPSET", "OUTPUT_LANDMARKS", "export_ert_onnx"]
