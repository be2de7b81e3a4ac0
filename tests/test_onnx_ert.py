"""ONNX export of ERT models: onnxruntime against the float predictor (<= 1e-4 px) and against
the bit-exact emulator (equal), on dlib's models and the shared faces and on random models;
the integer helpers at their edge values; the file's checks, shapes and errors."""

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
ort = pytest.importorskip("onnxruntime")

from hwcodesign.data import group_by_image, load_gray, load_imglab  # noqa: E402
from hwcodesign.emit.onnx_ert import _floor_shift, _Graph, _sat, _wrap, export_ert_onnx  # noqa: E402
from hwcodesign.errors import ExportError  # noqa: E402
from hwcodesign.ert import ShapePredictor, load_dat, random_model  # noqa: E402
from hwcodesign.quantize import QuantSpec, quantize_ert, sat, wrap  # noqa: E402
from hwcodesign.verify import emulate  # noqa: E402

FLOAT_TOLERANCE_PX = 1e-4


@pytest.fixture(autouse=True)
def one_blas_thread():
    """The emulator's leaf sums are BLAS products of small matrices: on a busy machine several
    BLAS threads make them an order of magnitude slower, so this module uses one."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # only slower
        yield
        return
    with threadpool_limits(limits=1, user_api="blas"):
        yield


def session(path):
    """An onnxruntime CPU session of an exported file (one thread: the test machine is shared)."""
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def run(graph, image, boxes):
    """The landmarks of the faces ``boxes`` of one image, from a session or an exported file."""
    graph = graph if isinstance(graph, ort.InferenceSession) else session(graph)
    return graph.run(None, {"image": image, "boxes": np.asarray(boxes, np.int64)})[0]


@pytest.fixture(scope="module")
def shared_faces(dlib_faces):
    """[(grey image, boxes (B, 4) int64)] of every annotated image, train + test: 43 faces."""
    out = []
    for xml in ("training_with_face_landmarks.xml", "testing_with_face_landmarks.xml"):
        for image_path, samples in group_by_image(load_imglab(dlib_faces / xml)):
            out.append((load_gray(image_path), np.array([s.box for s in samples], np.int64)))
    assert sum(len(boxes) for _, boxes in out) == 43
    return out


def check_against_references(model, fixed, faces, tmp_path):
    """Export both variants, run them on ``faces``; float within tolerance, fixed equal."""
    float_graph = session(export_ert_onnx(model, tmp_path / "float.onnx"))
    predictor = ShapePredictor(model)
    worst = 0.0
    for image, boxes in faces:
        got = run(float_graph, image, boxes)
        assert got.dtype == np.float32 and got.shape == (len(boxes), model.n_landmarks, 2)
        worst = max(worst, float(np.abs(got - predictor.predict(image, boxes)).max()))
    assert worst <= FLOAT_TOLERANCE_PX
    fixed_graph = session(export_ert_onnx(fixed, tmp_path / "fixed.onnx"))
    for image, boxes in faces:
        got = run(fixed_graph, image, boxes)
        assert got.dtype == np.int32
        np.testing.assert_array_equal(got, emulate(fixed, image, boxes))


def test_dlib_68_point_model(dlib_model_path, shared_faces, tmp_path):
    model = load_dat(dlib_model_path("shape_predictor_68_face_landmarks.dat"))
    # per-cascade leaf scales keep the emulator's exact leaf sum in float32 (fast) on this
    # model; the default spec is held against it on the 5-point and the random models
    fixed = quantize_ert(model, QuantSpec(leaf_scale="per_cascade"))
    check_against_references(model, fixed, shared_faces, tmp_path)


def test_dlib_5_point_model(dlib_model_path, shared_faces, tmp_path):
    model = load_dat(dlib_model_path("shape_predictor_5_face_landmarks.dat"))
    check_against_references(model, quantize_ert(model), shared_faces, tmp_path)


def awkward_boxes(height: int, width: int) -> np.ndarray:
    """Boxes inside, across every edge, wholly outside, one pixel wide and larger than the
    image, in the inclusive (left, top, right, bottom) form."""
    return np.array([
        [5, 4, 40, 38], [0, 0, width - 1, height - 1], [-15, -12, 20, 25],
        [width - 20, height - 18, width + 15, height + 10], [-60, 5, -10, 45],
        [width + 5, height + 5, width + 50, height + 60], [10, 10, 10, 10], [12, 3, 13, 40],
        [-width, -height, 2 * width, 2 * height], [20, 15, 60, 30],
    ], dtype=np.int64)


CONFIGS = [  # (random_model arguments, quant spec fields)
    (dict(n_landmarks=5, n_cascades=3, n_trees=10, depth=3), {}),
    (dict(n_landmarks=1, n_cascades=2, n_trees=6, depth=2), {}),
    (dict(n_landmarks=2, n_cascades=3, n_trees=5, depths=[1, 4, 2]), dict(out_frac=0)),
    (dict(n_landmarks=7, n_cascades=2, n_trees=8, depth=3, pool_size=9),
     dict(acc_overflow="wrap", leaf_bits=10, shape_bits=24, shape_frac=20,
          leaf_scale="per_cascade")),
    (dict(n_landmarks=4, n_cascades=2, n_trees=12, depth=2),
     dict(out_frac=12, shape_bits=20, shape_frac=12, coef_bits=16, coef_frac=12, delta_bits=8,
          delta_frac=6, mean_frac=10, recip_frac=12, leaf_bits=8, leaf_scale="per_model")),
]


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("config", range(len(CONFIGS)), ids=lambda i: f"config{i}")
def test_random_models(seed, config, tmp_path):
    kwargs, spec = CONFIGS[config]
    model = random_model(seed, **kwargs)
    rng = np.random.default_rng(seed)
    height, width = int(rng.integers(40, 90)), int(rng.integers(40, 90))
    image = rng.integers(0, 256, (height, width), dtype=np.uint8)
    faces = [(image, awkward_boxes(height, width))]
    check_against_references(model, quantize_ert(model, QuantSpec(**spec)), faces, tmp_path)


def test_accumulator_overflow_rules(tmp_path):
    """Leaves large enough to leave the accumulator's range: saturate and wrap both equal the
    emulator, and the two rules give different landmarks (so the overflow happened)."""
    model = random_model(3, n_landmarks=3, n_cascades=2, n_trees=12, depth=2)
    for cas in model.cascades:
        cas.leaves *= np.float32(300)
    image = np.random.default_rng(3).integers(0, 256, (50, 70), dtype=np.uint8)
    boxes = awkward_boxes(50, 70)
    outputs = {}
    for rule in ("saturate", "wrap"):
        fixed = quantize_ert(model, QuantSpec(shape_bits=16, shape_frac=12, acc_overflow=rule))
        got = run(export_ert_onnx(fixed, tmp_path / f"{rule}.onnx"), image, boxes)
        np.testing.assert_array_equal(got, emulate(fixed, image, boxes))
        outputs[rule] = got
    assert not np.array_equal(outputs["saturate"], outputs["wrap"])


def test_integer_helpers_at_edge_values(tmp_path):
    """Floor shifts of negatives, saturation and wrapping in the graph equal numpy's ``>>``,
    ``sat`` and ``wrap`` on the edges of each width and of int64."""
    from onnx import TensorProto, helper

    big = np.iinfo(np.int64)
    values = [0, 1, -1, 2, -2, big.min, big.max, big.min + 1, big.max - 1, -(1 << 62), 1 << 62]
    for k in (1, 3, 8, 28, 62):
        values += [(1 << k) + d for d in (-1, 0, 1)] + [-(1 << k) + d for d in (-1, 0, 1)]
    values += np.random.default_rng(0).integers(big.min, big.max, 200, dtype=np.int64).tolist()
    v = np.array(values, dtype=np.int64)
    g = _Graph("helpers")
    outputs, expected = [], []
    for k in (0, 1, 3, 8, 28, 55, 62):
        outputs.append(_floor_shift(g, "v", k))
        expected.append(v >> np.int64(k))
    small = np.clip(v, -(1 << 60), 1 << 60)  # wrap adds 2^(bits-1) first: keep it in int64
    g.op("Identity", "v", out="v_small")
    g.nodes[-1] = helper.make_node("Clip", ["v", g.const(np.int64(-(1 << 60))),
                                            g.const(np.int64(1 << 60))], ["v_small"])
    for bits in (8, 16, 27, 32):
        outputs.append(_sat(g, "v", bits))
        expected.append(sat(v, bits))
        outputs.append(_wrap(g, "v_small", bits))
        expected.append(wrap(small, bits))
    graph = helper.make_graph(
        g.nodes, "helpers", [helper.make_tensor_value_info("v", TensorProto.INT64, ["n"])],
        [helper.make_tensor_value_info(o, TensorProto.INT64, ["n"]) for o in outputs],
        initializer=g.initializers)
    proto = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    onnx.checker.check_model(proto, full_check=True)
    session = ort.InferenceSession(proto.SerializeToString(), providers=["CPUExecutionProvider"])
    for got, want in zip(session.run(None, {"v": v}), expected):
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("opset", [17, 18])
def test_file_checks_with_inferred_shapes(opset, tmp_path):
    model = random_model(1, n_landmarks=6, n_cascades=2, n_trees=4, depth=3)
    for variant, out_type in ((model, np.float32), (quantize_ert(model), np.int32)):
        path = export_ert_onnx(variant, tmp_path / "m.onnx", opset=opset)
        proto = onnx.load(path)
        onnx.checker.check_model(proto, full_check=True)
        assert [o.version for o in proto.opset_import if o.domain in ("", "ai.onnx")] == [opset]
        assert {n.domain for n in proto.graph.node} <= {""}

        def dims(value):
            return [d.dim_param or d.dim_value for d in value.type.tensor_type.shape.dim]

        assert [dims(i) for i in proto.graph.input] == [["H", "W"], ["F", 4]]
        assert dims(proto.graph.output[0]) == ["F", 6, 2]
        assert proto.graph.output[0].type.tensor_type.elem_type == \
            onnx.helper.np_dtype_to_tensor_dtype(np.dtype(out_type))
        # every intermediate carries an inferred type and rank
        assert proto.graph.value_info and all(v.type.tensor_type.HasField("shape")
                                              for v in proto.graph.value_info)
        # any number of faces, none included
        image = np.zeros((30, 20), np.uint8)
        assert run(path, image, np.zeros((0, 4), np.int64)).shape == (0, 6, 2)


def test_no_cascades_gives_the_mean_shape(tmp_path):
    model = random_model(2, n_landmarks=3, n_cascades=1)
    model.cascades = []
    box = np.array([[10, 20, 110, 70]])
    got = run(export_ert_onnx(model, tmp_path / "m.onnx"), np.zeros((5, 5), np.uint8), box)
    want = model.mean_shape.astype(np.float64) * [100, 50] + [10, 20]
    assert np.abs(got[0] - want).max() <= FLOAT_TOLERANCE_PX


def test_bad_input_is_an_export_error_and_writes_nothing(tmp_path):
    model = random_model(0, n_cascades=1, n_trees=2, depth=2)
    out = tmp_path / "m.onnx"
    with pytest.raises(ExportError, match="must be an ERTModel or a FixedERT, got dict"):
        export_ert_onnx({"mean_shape": 0}, out)
    with pytest.raises(ExportError, match=r"opset must be an integer in \[17, "):
        export_ert_onnx(model, out, opset=13)
    with pytest.raises(ExportError, match="is a directory"):
        export_ert_onnx(model, tmp_path)
    broken = random_model(0, n_cascades=1, n_trees=2, depth=2)
    broken.cascades[0].split_idx[0, 0, 0] = 99
    with pytest.raises(ExportError, match="cascade 0: split pixel index outside the pool"):
        export_ert_onnx(broken, out)
    fixed = quantize_ert(model)
    fixed.cascades[0].anchor_idx = fixed.cascades[0].anchor_idx + 50
    with pytest.raises(ExportError, match="cascade 0: anchor index outside 0..4"):
        export_ert_onnx(fixed, out)
    fixed = quantize_ert(model)
    fixed.cascades[0].leaves_q = fixed.cascades[0].leaves_q[:, :3]
    with pytest.raises(ExportError, match="inconsistent shapes"):
        export_ert_onnx(fixed, out)
    (tmp_path / "file").write_text("x")
    with pytest.raises(ExportError, match="cannot write"):
        export_ert_onnx(model, tmp_path / "file" / "m.onnx")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
