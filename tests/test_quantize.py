"""Fixed-point ERT: the spec, exact thresholds, the emulator against a literal reference, its
counters, and the measured cost of quantization (fidelity to the float model)."""

import numpy as np
import pytest

from hwcodesign.errors import ConfigError
from hwcodesign.ert import ShapePredictor, load_dat, random_model
from hwcodesign.quantize import QuantSpec, quantize_ert, sat, wrap
from hwcodesign.verify import Counters, emulate, to_pixels


def test_spec_defaults_yaml_round_trip_and_errors(tmp_path):
    spec = QuantSpec(leaf_bits=12, acc_overflow="wrap")
    path = tmp_path / "q.yaml"
    spec.save(path)
    assert QuantSpec.load(path) == spec
    for text, message in [("leaf_bits: 40\n", "leaf_bits must be an integer in [4, 24], got 40"),
                          ("leaf_scale: per_tree\n",
                           "leaf_scale must be one of per_leaf, per_cascade"),
                          ("leaf_bit: 8\n", "unknown field 'leaf_bit'; known fields: "),
                          ("leaf_bits: '8'\n", "leaf_bits must be an integer"),
                          ("leaf_bits: 8.0\n", "leaf_bits must be an integer in [4, 24], got 8.0"),
                          ("- 8\n", "expected a mapping of field: value"),
                          ("shape_frac: 29\nshape_bits: 30\n", "must leave at least 2"),
                          ("leaf_bits: [8\n", "not valid YAML")]:
        path.write_text(text)
        with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace("[", r"\[")):
            QuantSpec.load(path)
    with pytest.raises(ConfigError, match="coef_frac \\+ delta_frac"):
        QuantSpec(coef_frac=8, delta_frac=8, shape_frac=20)


def test_wrap_and_sat_at_the_edges():
    v = np.array([-129, -128, -1, 0, 127, 128, 255, 256], dtype=np.int64)
    assert wrap(v, 8).tolist() == [127, -128, -1, 0, 127, -128, -1, 0]
    assert sat(v, 8).tolist() == [-128, -128, -1, 0, 127, 127, 127, 127]


def test_integer_thresholds_give_the_float_decisions():
    model = random_model(0, n_trees=50, depth=4, pool_size=30)
    rng = np.random.default_rng(0)
    model.cascades[0].split_thresh[:] = rng.uniform(-300, 300, model.cascades[0].split_thresh.shape)
    model.cascades[1].split_thresh[:] = rng.integers(-70, 70, model.cascades[1].split_thresh.shape)
    fixed = quantize_ert(model, QuantSpec())
    diffs = np.arange(-255, 256)[:, None]
    for cas, fcas in zip(model.cascades, fixed.cascades):
        t = cas.split_thresh.reshape(1, -1)
        assert np.array_equal(diffs > t.astype(np.float32), diffs > fcas.thresh_q.reshape(1, -1))


def reference_emulate(fixed, image, box):
    """The module docstring's arithmetic, literally, one face, Python integers."""
    spec = fixed.spec
    s, m, c, r, d, o = (spec.shape_frac, spec.mean_frac, spec.coef_frac, spec.recip_frac,
                        spec.delta_frac, spec.out_frac)
    left, top, right, bottom = (int(v) for v in box)
    w, h = right - left, bottom - top
    height, width = image.shape

    def clamp(v, bits):
        return max(-(1 << (bits - 1)), min((1 << (bits - 1)) - 1, v))

    def wrapped(v, bits):
        return ((v + (1 << (bits - 1))) % (1 << bits)) - (1 << (bits - 1))

    over = clamp if spec.acc_overflow == "saturate" else wrapped
    n = fixed.n_landmarks
    cur = [[int(v) for v in row] for row in fixed.mean_q]
    for cas in fixed.cascades:
        if n > 1:
            fq = [[int(v) for v in row] for row in fixed.fq]
            dot_p = sum(fq[i][0] * cur[i][0] + fq[i][1] * cur[i][1] for i in range(n))
            dot_q = sum(fq[i][0] * cur[i][1] - fq[i][1] * cur[i][0] for i in range(n))
            room = 62 - fixed.recip_bits
            p = clamp((clamp(dot_p >> m, room) * fixed.recip) >> (s + r - c), spec.coef_bits)
            q = clamp((clamp(dot_q >> m, room) * fixed.recip) >> (s + r - c), spec.coef_bits)
        else:
            p, q = 1 << c, 0
        k = c + d - s
        pixel = []
        for (dx, dy), a in zip(cas.deltas_q.tolist(), cas.anchor_idx.tolist()):
            ux = ((p * dx - q * dy) >> k) + cur[a][0]
            uy = ((q * dx + p * dy) >> k) + cur[a][1]
            px = ((left << s) + w * ux + (1 << (s - 1))) >> s
            py = ((top << s) + h * uy + (1 << (s - 1))) >> s
            pixel.append(int(image[py, px]) if 0 <= px < width and 0 <= py < height else 0)
        n_split = cas.thresh_q.shape[1]
        leaf_sum = [0] * (2 * n)
        for t in range(cas.n_trees):
            i = 0
            while i < n_split:
                a, b = cas.split_idx[t, i]
                i = 2 * i + 1 if pixel[a] - pixel[b] > cas.thresh_q[t, i] else 2 * i + 2
            leaf = cas.leaves_q[t, i - n_split]
            e = 0 if cas.leaf_exp is None else int(cas.leaf_exp[t, i - n_split])
            for v in range(2 * n):
                leaf_sum[v] += int(leaf[v]) << e
        for j in range(n):
            for axis in range(2):
                step = leaf_sum[2 * j + axis] << cas.leaf_shift
                cur[j][axis] = over(cur[j][axis] + step, spec.shape_bits)
    return [[wrapped(((left << s) + w * x) >> (s - o), 32),
             wrapped(((top << s) + h * y) >> (s - o), 32)] for x, y in cur]


def test_per_leaf_scales_keep_every_leaf_within_half_its_own_step():
    model = random_model(3, n_landmarks=5, n_cascades=2, n_trees=20, depth=3)
    rng = np.random.default_rng(0)
    for cas in model.cascades:  # leaves over five decades, some exactly zero
        cas.leaves *= (10.0 ** rng.uniform(-5, 0, cas.leaves.shape[:2]))[:, :, None]
        cas.leaves[0, 0] = 0
    spec = QuantSpec(leaf_bits=10, leaf_exp_bits=3)
    fixed = quantize_ert(model, spec)
    coarse = quantize_ert(model, QuantSpec(leaf_bits=10, leaf_scale="per_cascade"))
    for cas, fc, cc in zip(model.cascades, fixed.cascades, coarse.cascades):
        assert np.abs(fc.leaves_q).max() <= 511 and fc.leaf_exp.min() >= 0
        assert fc.leaf_exp.max() <= 7 and fc.leaf_exp.shape == cas.leaves.shape[:2]
        assert fc.leaf_exp.max() == 7  # the small leaves use the whole shift range
        value = fc.leaves_q.astype(float) * 2.0 ** (fc.leaf_exp[:, :, None] - fc.leaf_frac)
        step = 2.0 ** (fc.leaf_exp - fc.leaf_frac)                 # each leaf's own step
        assert (np.abs(value - cas.leaves).max(axis=2) <= step / 2 * (1 + 1e-9)).all()
        assert np.array_equal(fc.leaf_values, fc.leaves_q << fc.leaf_exp[:, :, None])
        per_cascade = cc.leaves_q * 2.0 ** -cc.leaf_frac
        assert np.abs(value - cas.leaves).mean() < np.abs(per_cascade - cas.leaves).mean() / 4


@pytest.mark.parametrize("seed", range(6))
def test_emulator_equals_the_literal_reference(seed):
    rng = np.random.default_rng(seed)
    spec = [QuantSpec(), QuantSpec(leaf_bits=8, leaf_scale="per_model"),
            QuantSpec(shape_bits=20, shape_frac=14, acc_overflow="wrap", coef_bits=16,
                      coef_frac=12, delta_bits=10, delta_frac=8, out_frac=4),
            QuantSpec(shape_bits=18, shape_frac=12, acc_overflow="saturate", coef_frac=10,
                      coef_bits=14, delta_frac=6, delta_bits=12)][seed % 4]
    model = random_model(seed, n_landmarks=int(rng.choice([1, 3, 12])), n_cascades=3,
                         n_trees=int(rng.integers(1, 12)), depths=[1, 3, int(rng.integers(2, 5))],
                         pool_size=int(rng.integers(2, 40)))
    if seed % 4 >= 2:  # leaves big enough to overflow the narrow accumulator
        for c in model.cascades:
            c.leaves *= np.float32(40)
    fixed = quantize_ert(model, spec)
    image = rng.integers(0, 256, (37, 53), dtype=np.uint8)
    boxes = np.array([(-20, -10, 30, 25), (5, 5, 6, 6), (0, 0, 0, 0), (-900, -900, 900, 900),
                      (10, 8, 40, 30), (60, 40, 90, 80)])
    ours = emulate(fixed, image, boxes)
    assert ours.tolist() == [reference_emulate(fixed, image, b) for b in boxes]
    # a face at a time gathers its leaves instead of the batch's one-hot product (GATHER_FACES)
    one = np.concatenate([emulate(fixed, image, b[None]) for b in boxes])
    assert np.array_equal(one, ours)


@pytest.mark.parametrize("trees,magnitude,form", [(50, 2**12, "float32"),
                                                  (50, 2**30, "float32 high/low"),
                                                  (3, 2**51 // 3, "float64")])
def test_emulator_leaf_sums_are_exact_in_each_float_form(trees, magnitude, form):
    """The one-hot leaf-sum product picks float32, float32 high/low halves or float64 from the
    cascade's leaf bound; each gives the exact integer sums, also at the extremes."""
    from types import SimpleNamespace

    from hwcodesign.verify import ert_emulator as emulator

    rng = np.random.default_rng(trees)
    leaves = rng.integers(-magnitude, magnitude, size=(trees, 4, 6), endpoint=True)
    leaves[:, 0], leaves[:, 1] = magnitude, -magnitude
    cas = SimpleNamespace(leaves_q=leaves, leaf_exp=None, leaf_values=leaves,
                          leaf_bound=np.abs(leaves).max(axis=1).sum(axis=0))
    matrix, k = emulator._leaf_matrix(cas)
    assert form == ("float64" if matrix.dtype == np.float64 else
                    "float32 high/low" if k is not None else "float32")
    chosen = rng.integers(0, 4, size=(64, trees))
    chosen[0], chosen[1] = 0, 1  # the largest and the smallest sum
    chosen += np.arange(trees) * 4
    got = emulator._accumulate(np.zeros((64, 6), np.int64), (matrix, k), chosen, 0, 64, "wrap")
    want = np.array([[sum(int(v) for v in leaves.reshape(-1, 6)[row, d]) for d in range(6)]
                     for row in chosen], dtype=np.int64)
    assert np.array_equal(got, want)
    assert (got[0] == trees * magnitude).all() and (got[1] == -trees * magnitude).all()


def test_emulator_batch_over_images_equals_one_at_a_time():
    fixed = quantize_ert(random_model(4, n_landmarks=5, n_trees=20), QuantSpec())
    rng = np.random.default_rng(1)
    items = [(rng.integers(0, 256, (40 + k, 60), dtype=np.uint8),
              [(k, k, 30 + k, 25 + k), (-5, 3, 20, 20)]) for k in range(3)]
    together = emulate(fixed, items)
    apart = np.concatenate([emulate(fixed, im, b) for im, b in items])
    assert np.array_equal(together, apart)


def test_counters_count_what_the_kernel_does():
    n, t, d, p = 7, 9, 3, 25
    fixed = quantize_ert(random_model(2, n_landmarks=n, n_cascades=2, n_trees=t, depth=d,
                                      pool_size=p), QuantSpec(leaf_bits=12))
    counters = Counters()
    emulate(fixed, np.zeros((50, 50), np.uint8), [(0, 0, 20, 20), (5, 5, 60, 60), (1, 1, 2, 2)],
            counters=counters)
    per_face = counters.per_face()
    assert counters.faces == 3
    assert per_face["transform_macs"] == 2 * (4 * n + 2)
    assert per_face["feature_macs"] == 2 * 6 * p
    assert per_face["comparisons"] == 2 * t * d
    assert per_face["leaf_adds"] == 2 * t * 2 * n
    assert per_face["image_reads"] == per_face["bytes_image"] == 2 * p
    assert per_face["bytes_leaves"] == 2 * t * 2 * n * 2        # 12-bit leaves: 2 bytes
    assert per_face["bytes_splits"] == 2 * t * d * (2 * 1 + 2)  # 25 pool pixels: 1-byte index
    assert per_face["output_macs"] == 2 * n


@pytest.fixture(scope="module")
def shared_68(dlib_faces, dlib_model_path):
    """dlib-68, the 43 shared faces and the float predictor's landmarks on them."""
    from hwcodesign.data import group_by_image, load_gray, load_imglab

    model = load_dat(dlib_model_path("shape_predictor_68_face_landmarks.dat"))
    items = []
    for xml in ("training_with_face_landmarks.xml", "testing_with_face_landmarks.xml"):
        for path, group in group_by_image(load_imglab(dlib_faces / xml)):
            items.append((load_gray(path), [s.box for s in group]))
    return model, items, ShapePredictor(model, backend="numpy").predict_many(items)


@pytest.mark.parametrize("kwargs,px_bound,nme_bound", [
    # measured on the 43 shared faces: mean |fixed - float| per landmark (px), and the same
    # normalised by the float shape's outer-eye distance (nme of fixed against float)
    (dict(), 0.0195, 0.000675),                                  # 0.01875 px, 0.000649
    (dict(leaf_bits=12), 0.117, 0.00387),                        # 0.11255 px, 0.003719
    (dict(leaf_bits=16, leaf_scale="per_cascade"), 0.110, 0.00378),  # 0.10589 px, 0.003635
    (dict(leaf_bits=24, leaf_scale="per_cascade"), 0.0138, 0.000638),  # 0.01322 px, 0.000613
])
def test_quantization_cost_on_the_68_point_model(shared_68, kwargs, px_bound, nme_bound):
    """The cost of quantization as what it is: fidelity of the fixed-point model to the float
    one on dlib's 68-point model.  Not accuracy: the shared XML landmarks are dlib-68's own
    rounded output, so an NME against them measures agreement with dlib; no human-labelled
    faces ship with the tests."""
    from hwcodesign.ert.metrics import nme

    model, items, float_pred = shared_68
    spec = QuantSpec(**kwargs)
    fixed_pred = to_pixels(emulate(quantize_ert(model, spec), items), spec.out_frac)
    assert np.linalg.norm(fixed_pred - float_pred, axis=2).mean() <= px_bound
    assert nme(fixed_pred, float_pred).mean() <= nme_bound
