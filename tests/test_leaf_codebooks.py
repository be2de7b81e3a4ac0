"""Leaf codebooks for the ERT (VQ and DL leaves): the spec's validation, the fits, the decoded
float model, fine-tuning, and the integer path through quantize -> emulator -> HLS kernel ->
verify, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from hwcodesign.errors import ConfigError, DatasetError
from hwcodesign.ert import ShapePredictor
from hwcodesign.ert.model import random_model
from hwcodesign.quantize.leaf_codebooks import (
    CompressedLeaves,
    LeafCodebookSpec,
    compress_leaves,
    leaf_assignments,
)


def structured_model(seed: int, *, distinct: int = 0, atoms: int = 0, n_landmarks: int = 6,
                     n_cascades: int = 2, n_trees: int = 40, depth: int = 3):
    """A random model whose leaves take only ``distinct`` vectors per cascade (exact for VQ with
    that many codewords) or are each a multiple of one of ``atoms`` directions (spanned by a
    dictionary of that many atoms)."""
    model = random_model(seed, n_landmarks=n_landmarks, n_cascades=n_cascades, n_trees=n_trees,
                         depth=depth, pool_size=12)
    rng = np.random.default_rng(seed + 100)
    for cas in model.cascades:
        shape = cas.leaves.shape[:2]
        if distinct:
            table = rng.normal(0, 0.01, (distinct, 2 * n_landmarks))
            cas.leaves = table[rng.integers(0, distinct, shape)].astype(np.float32)
        else:
            dirs = rng.normal(size=(atoms, 2 * n_landmarks))
            dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
            coef = rng.uniform(0.5, 2.0, shape) * rng.choice([-1.0, 1.0], shape) * 0.01
            cas.leaves = (coef[..., None] * dirs[rng.integers(0, atoms, shape)]) \
                .astype(np.float32)
    return model


def random_faces(seed: int, count: int = 6):
    rng = np.random.default_rng(seed)
    image = rng.integers(0, 256, (48, 64), dtype=np.uint8)
    boxes = [(rng.integers(0, 20), rng.integers(0, 14), rng.integers(30, 60),
              rng.integers(25, 45)) for _ in range(count)]
    return [(image, np.array(boxes, np.int64))]


# ---------------------------------------------------------------------------------------------
# the spec


@pytest.mark.parametrize("values, words", [
    (dict(method="pq"), ["method", "vq, dl"]),
    (dict(codewords=1), ["codewords", "[2, 65536]"]),
    (dict(codewords=2.5), ["codewords", "integer"]),
    (dict(method="dl", atoms=0), ["atoms", "[1, 4096]"]),
    (dict(method="dl", atoms=4, nonzeros=5), ["nonzeros", "atoms = 4"]),
    (dict(finetune_ridge=0.0), ["finetune_ridge", "> 0"]),
    (dict(finetune_target="labels"), ["finetune_target", "residual, teacher, trajectory"]),
    (dict(finetune_codes=1), ["finetune_codes", "true or false"]),
    (dict(method="vq", finetune_codes=True), ["finetune_codes", "method 'dl'"]),
    (dict(finetune_jitter=-1), ["finetune_jitter", "[0, 1000]"]),
    (dict(dl_iterations=True), ["dl_iterations"]),
])
def test_spec_refuses_bad_values_naming_key_and_range(values, words):
    with pytest.raises(ConfigError) as err:
        LeafCodebookSpec.from_mapping(values, "cb.yaml")
    assert "cb.yaml" in str(err.value)
    for word in words:
        assert word in str(err.value)


def test_spec_from_mapping_refuses_unknown_keys_and_round_trips():
    with pytest.raises(ConfigError, match="unknown field 'K'.*codewords"):
        LeafCodebookSpec.from_mapping({"K": 3})
    spec = LeafCodebookSpec(method="dl", atoms=32, nonzeros=3, seed=5)
    assert LeafCodebookSpec.from_mapping(spec.to_dict()) == spec
    assert LeafCodebookSpec.from_mapping(None) == LeafCodebookSpec()
    assert spec.label() == "dl L=32 alpha=3"


def test_more_codewords_than_leaves_is_a_config_error():
    model = random_model(0, n_trees=3, depth=2)  # 12 leaves per cascade
    with pytest.raises(ConfigError, match=r"codewords = 13 .*\[2, 12\] for cascade 0"):
        compress_leaves(model, LeafCodebookSpec(codewords=13))
    with pytest.raises(ConfigError, match="ERTModel"):
        compress_leaves("model.dat", LeafCodebookSpec())


# ---------------------------------------------------------------------------------------------
# fitting and the float model


def test_vq_with_as_many_codewords_as_distinct_leaves_predicts_exactly():
    model = structured_model(1, distinct=6)
    cb = compress_leaves(model, {"method": "vq", "codewords": 6})
    assert isinstance(cb, CompressedLeaves) and cb.method == "vq" and not cb.finetuned
    for c, cas in enumerate(model.cascades):
        code = cb.cascades[c]
        assert code.codebook.shape == (6, 12) and code.index.shape == (40, 8)
        assert np.array_equal(cb.decoded_leaves(c), cas.leaves)
    faces = random_faces(2)
    assert np.array_equal(ShapePredictor(cb.float_model()).predict_many(faces),
                          ShapePredictor(model).predict_many(faces))


def test_vq_assigns_every_leaf_to_its_nearest_codeword():
    model = random_model(4, n_landmarks=5, n_cascades=2, n_trees=30, depth=3)
    cb = compress_leaves(model, LeafCodebookSpec(codewords=16))
    for cas, code in zip(model.cascades, cb.cascades):
        x = cas.leaves.reshape(-1, 10).astype(np.float64)
        d2 = ((x[:, None, :] - code.codebook[None].astype(np.float64)) ** 2).sum(axis=2)
        assert np.array_equal(code.index.reshape(-1), d2.argmin(axis=1))
    errors = cb.relative_errors()
    assert all(0 < e < 1 for e in errors)


def test_dl_recovers_leaves_that_its_atoms_span():
    model = structured_model(3, atoms=5)
    cb = compress_leaves(model, LeafCodebookSpec(method="dl", atoms=5, nonzeros=2))
    assert max(cb.relative_errors()) < 1e-10
    code = cb.cascades[0]
    assert code.atoms.shape == (12, 5) and code.atom_idx.shape == (40, 8, 2)
    assert np.allclose(np.linalg.norm(code.atoms, axis=0), 1.0, atol=1e-6)
    # decode is sum_k coef_k * atom[idx_k], with every slot's index in range
    assert code.atom_idx.min() >= 0 and code.atom_idx.max() < 5
    manual = np.einsum("tla,tlan->tln", code.coefs.astype(np.float64),
                       code.atoms.T.astype(np.float64)[code.atom_idx])
    assert np.allclose(code.decode(), manual, rtol=1e-6, atol=1e-9)


def test_dl_codes_have_at_most_alpha_nonzeros_and_beat_fewer_nonzeros():
    model = random_model(5, n_landmarks=5, n_cascades=1, n_trees=60, depth=3)
    errors = {}
    for alpha in (1, 3):
        cb = compress_leaves(model, LeafCodebookSpec(method="dl", atoms=12, nonzeros=alpha,
                                                     dl_iterations=3))
        code = cb.cascades[0]
        assert code.coefs.shape[2] == alpha
        # a slot without a coefficient points at atom 0
        assert np.all(code.atom_idx[code.coefs == 0] == 0)
        errors[alpha] = cb.relative_errors()[0]
    assert errors[3] < errors[1] < 1


def test_vectorised_omp_equals_scikit_learns():
    import warnings

    from sklearn.linear_model import orthogonal_mp

    from hwcodesign.quantize.leaf_codebooks import _dense, _omp

    rng = np.random.default_rng(11)
    atoms = rng.normal(size=(20, 15))
    atoms /= np.linalg.norm(atoms, axis=0)
    x = rng.normal(size=(300, 20))
    x[:3] = 0                                   # zero leaves code to zero
    for alpha in (1, 2, 4):
        index, value = _omp(atoms, x, alpha)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ref = orthogonal_mp(atoms, x.T, n_nonzero_coefs=alpha)
        assert np.allclose(_dense(index, value, 15), ref, atol=1e-9)
        assert np.all(value[:3] == 0)


def test_float_model_keeps_pool_and_splits_and_the_source_model():
    model = random_model(6, n_trees=8, depth=2)
    before = [c.leaves.copy() for c in model.cascades]
    cb = compress_leaves(model, LeafCodebookSpec(codewords=4))
    fm = cb.float_model()
    for src, dec, old in zip(model.cascades, fm.cascades, before):
        assert np.array_equal(src.leaves, old)            # the source is not changed
        assert dec.split_idx is src.split_idx and dec.deltas is src.deltas
        assert dec.leaves.dtype == np.float32 and dec.leaves.shape == src.leaves.shape
    summary = cb.summary()
    assert summary["codebook_values"] == 3 * 4 * 10 and summary["leaf_slots"] == 3 * 8 * 4


def test_leaf_assignments_match_the_float_predictor():
    model = random_model(7, n_landmarks=4, n_cascades=1, n_trees=12, depth=3)
    faces = random_faces(8)
    from hwcodesign.ert.predictor import FaceBatch

    batch = FaceBatch.from_items(faces)
    cur = np.broadcast_to(model.mean_shape, (batch.n_faces, 4, 2)).copy()
    cas = model.cascades[0]
    leaf_of = leaf_assignments(batch.features(model.mean_shape, cur, cas.anchor_idx,
                                              cas.deltas), cas)
    # a one-hot leaf marks the reached leaf: the prediction's increment picks exactly it
    for t in range(cas.n_trees):
        probe = model.cascades[0].leaves * 0
        probe[t, :, 0] = np.arange(8, dtype=np.float32)
        one = random_model(7, n_landmarks=4, n_cascades=1, n_trees=12, depth=3)
        one.cascades[0].leaves = probe
        unit = batch.to_unit(ShapePredictor(one).predict_batch(batch))
        assert np.allclose(unit[:, 0, 0] - model.mean_shape[0, 0], leaf_of[:, t], atol=1e-4)


# ---------------------------------------------------------------------------------------------
# fine-tuning (dlib's 5-point model on the shared training faces)


@pytest.fixture(scope="module")
def dlib5_head(dlib_model_path):
    from hwcodesign.ert import load_dat
    from hwcodesign.ert.model import ERTModel

    model = load_dat(dlib_model_path("shape_predictor_5_face_landmarks.dat"))
    return ERTModel(model.mean_shape, model.cascades[:2])   # the first two cascades suffice


def _train_batch(xml, jitter: int = 0):
    from hwcodesign.quantize.leaf_codebooks import _training_faces

    return _training_faces(xml, jitter, 0, False, need_landmarks=False)[0]


def _cascade0_leaves(model, batch):
    cas = model.cascades[0]
    cur = np.broadcast_to(model.mean_shape, (batch.n_faces,) + model.mean_shape.shape).copy()
    return leaf_assignments(batch.features(model.mean_shape, cur, cas.anchor_idx, cas.deltas),
                            cas)


def _cascade0_gap(model, cb, xml):
    """Mean squared distance, over the training faces, between cascade 0's increment under the
    source leaves (the teacher) and under the coded ones."""
    cas = model.cascades[0]
    leaf_of = _cascade0_leaves(model, _train_batch(xml))
    t = np.arange(cas.n_trees)
    teacher = cas.leaves.astype(np.float64)[t, leaf_of].sum(axis=1)
    coded = cb.decoded_leaves(0).astype(np.float64)[t, leaf_of].sum(axis=1)
    return float(((teacher - coded) ** 2).mean())


def test_teacher_finetune_brings_the_first_cascade_closer_to_the_source(dlib5_head,
                                                                       dlib_faces):
    xml = dlib_faces / "training_with_face_landmarks.xml"
    spec = LeafCodebookSpec(codewords=16, finetune_target="teacher", finetune_ridge=0.01)
    plain = compress_leaves(dlib5_head, spec)
    tuned = compress_leaves(dlib5_head, spec, samples=xml)
    assert tuned.finetuned and tuned.finetune_seconds >= 0
    # same assignments, other codewords
    assert np.array_equal(tuned.cascades[0].index, plain.cascades[0].index)
    assert _cascade0_gap(dlib5_head, tuned, xml) < 0.5 * _cascade0_gap(dlib5_head, plain, xml)


def test_residual_finetune_lowers_the_training_residual_of_each_refit(dlib_faces):
    """Ridge least squares from the fitted codebook can only lower the squared residual of the
    cascade it refits (checked on cascade 0, whose input shapes do not depend on the fit)."""
    from hwcodesign.quantize.leaf_codebooks import _training_faces

    xml = dlib_faces / "training_with_face_landmarks.xml"
    model = random_model(10, n_landmarks=68, n_cascades=2, n_trees=20, depth=3, pool_size=40)
    for spec in (LeafCodebookSpec(codewords=8, finetune_jitter=2),
                 LeafCodebookSpec(method="dl", atoms=6, nonzeros=2, dl_iterations=2,
                                  finetune_jitter=2)):
        plain = compress_leaves(model, spec)
        tuned = compress_leaves(model, spec, samples=xml)
        batch, points = _training_faces(xml, 2, spec.seed, False)
        cas = model.cascades[0]
        cur = np.broadcast_to(model.mean_shape, (batch.n_faces, 68, 2))
        leaf_of = _cascade0_leaves(model, batch)
        resid = (batch.to_unit(points) - cur).reshape(batch.n_faces, -1).astype(np.float64)
        t = np.arange(cas.n_trees)
        err = {name: ((resid - cb.decoded_leaves(0).astype(np.float64)[t, leaf_of]
                       .sum(axis=1)) ** 2).sum() for name, cb in (("plain", plain),
                                                                 ("tuned", tuned))}
        assert err["tuned"] < err["plain"], spec.method


def test_finetune_refuses_samples_of_another_landmark_count(dlib_faces):
    model = random_model(9, n_landmarks=5, n_trees=8, depth=2)
    with pytest.raises(DatasetError, match="68 landmarks, the model 5"):
        compress_leaves(model, LeafCodebookSpec(codewords=4),
                        samples=dlib_faces / "training_with_face_landmarks.xml")
    with pytest.raises(DatasetError, match="XML path or FaceSamples"):
        compress_leaves(model, LeafCodebookSpec(codewords=4), samples=[1, 2])


@pytest.mark.parametrize("per_solve", [2048, 24])
def test_code_refit_is_the_ridge_least_squares_of_the_leaf_coefficients(dlib_faces, monkeypatch,
                                                                        per_solve):
    """With one solve, the refitted coefficients are the ridge solution written out here as a
    dense design (faces x coordinates rows, one column per coefficient slot); in groups of
    trees (Gauss-Seidel, ``per_solve`` slots) the squared error to the goal still only falls."""
    from hwcodesign.quantize import leaf_codebooks as lc

    monkeypatch.setattr(lc, "_MAX_SLOTS_PER_SOLVE", per_solve)
    model = random_model(12, n_landmarks=68, n_cascades=1, n_trees=12, depth=3, pool_size=40)
    code = compress_leaves(model, LeafCodebookSpec(method="dl", atoms=6, nonzeros=2,
                                                   dl_iterations=2)).cascades[0]
    batch = _train_batch(dlib_faces / "training_with_face_landmarks.xml", jitter=3)
    leaf_of = _cascade0_leaves(model, batch)
    goal = np.random.default_rng(0).normal(0, 0.01, (batch.n_faces, 136))
    ridge = 0.05
    new = lc._refit_codes(code, leaf_of, goal, ridge)
    assert np.array_equal(new.atom_idx, code.atom_idx) and new.atoms is code.atoms

    def error(c):
        return float(((c.design(leaf_of) @ c.basis.astype(np.float64) - goal) ** 2).sum())

    assert error(new) < error(code)
    if per_solve < 12 * 8 * 2:
        return
    trees, leaves, alpha = code.atom_idx.shape
    design = np.zeros((batch.n_faces, 136, trees * leaves * alpha))
    atoms = code.atoms.astype(np.float64)
    for f in range(batch.n_faces):
        for t in range(trees):
            for k in range(alpha):
                slot = (t * leaves + leaf_of[f, t]) * alpha + k
                design[f, :, slot] += atoms[:, code.atom_idx[t, leaf_of[f, t], k]]
    x = design.reshape(-1, design.shape[2])
    normal = x.T @ x
    diag = np.diag(normal)
    mu = ridge * diag[diag > 0].mean()
    old = code.coefs.reshape(-1).astype(np.float64)
    want = np.linalg.solve(normal + mu * np.eye(len(normal)), x.T @ goal.reshape(-1) + mu * old)
    assert np.allclose(new.coefs.reshape(-1), want, rtol=1e-4, atol=1e-7)


def test_unit_atoms_keep_the_leaves():
    from hwcodesign.quantize.leaf_codebooks import DLLeaves

    model = structured_model(4, atoms=4)
    code = compress_leaves(model, LeafCodebookSpec(method="dl", atoms=4, nonzeros=2)).cascades[0]
    scale = np.array([3.0, 0.5, 1.0, 7.0], np.float32)
    grown = DLLeaves(code.atoms * scale, code.atom_idx, code.coefs / scale[code.atom_idx])
    unit = grown.unit_atoms()
    assert np.allclose(np.linalg.norm(unit.atoms, axis=0), 1.0, atol=1e-6)
    assert np.allclose(unit.decode(), grown.decode(), rtol=1e-5, atol=1e-9)
    assert np.allclose(unit.decode(), code.decode(), rtol=1e-5, atol=1e-9)


def test_trajectory_finetune_of_an_exact_codebook_keeps_the_model(dlib5_head, dlib_faces):
    """The trajectory goal of an exact codebook is what the codebook already gives, cascade
    after cascade: fine-tuning changes nothing (a goal off by one cascade would)."""
    leaves = [np.unique(c.leaves.reshape(-1, c.leaves.shape[2]), axis=0) for c in
              dlib5_head.cascades]
    k = min(len(u) for u in leaves)
    from hwcodesign.ert.model import ERTModel

    model = ERTModel(dlib5_head.mean_shape, [c for c in dlib5_head.cascades])
    for cas, table in zip(model.cascades, leaves):   # k distinct leaves per cascade
        flat = cas.leaves.reshape(-1, cas.leaves.shape[2])
        keep = {row.tobytes(): i % k for i, row in enumerate(table)}
        cas.leaves = table[:k][[keep[row.tobytes()] for row in flat]].reshape(cas.leaves.shape)
    xml = dlib_faces / "training_with_face_landmarks.xml"
    spec = LeafCodebookSpec(codewords=k, finetune_target="trajectory", finetune_ridge=0.01)
    tuned = compress_leaves(model, spec, samples=xml)
    for c, cas in enumerate(model.cascades):
        assert np.allclose(tuned.decoded_leaves(c), cas.leaves, atol=1e-6)


def test_trajectory_finetune_tracks_the_source_better_than_the_teacher_goal(dlib5_head,
                                                                            dlib_faces):
    """Over both cascades of the 5-point head, the trajectory goal (which takes back what the
    first coded cascade missed) leaves the training faces' final shapes nearer the source
    model's than the teacher goal, for VQ and for DL with its codes refitted."""
    xml = dlib_faces / "training_with_face_landmarks.xml"
    from hwcodesign.data import group_by_image, load_gray, load_imglab

    items = [(load_gray(path), np.array([s.box for s in group], np.int64))
             for path, group in group_by_image([s for s in load_imglab(xml) if not s.ignore])]
    source = np.asarray(ShapePredictor(dlib5_head).predict_many(items))
    for base in (dict(codewords=8), dict(method="dl", atoms=4, nonzeros=1, finetune_codes=True)):
        err = {}
        for goal in ("teacher", "trajectory"):
            spec = LeafCodebookSpec(**base, finetune_target=goal, finetune_ridge=0.01,
                                    finetune_jitter=2)
            pred = ShapePredictor(compress_leaves(dlib5_head, spec, samples=xml).float_model())
            err[goal] = float(((np.asarray(pred.predict_many(items)) - source) ** 2).mean())
        assert err["trajectory"] < err["teacher"], (base, err)


# ---------------------------------------------------------------------------------------------
# the integer path: quantize -> emulator -> HLS kernel -> verify


def _image_faces(seed: int):
    """An image with boxes inside, partly and wholly outside it, and a degenerate one."""
    rng = np.random.default_rng(seed)
    image = rng.integers(0, 256, (37, 53), dtype=np.uint8)
    boxes = np.array([(0, 0, 52, 36), (-20, -10, 30, 20), (60, 0, 90, 20), (3, 3, 3, 3),
                      (5, 4, 40, 33), (-(2 ** 31), -(2 ** 31), 2 ** 31 - 1, 2 ** 31 - 1)])
    return [(image, boxes), (rng.integers(0, 256, (2, 2), dtype=np.uint8),
                             np.array([(0, 0, 1, 1)]))]


@pytest.mark.parametrize("scale", ["per_leaf", "per_cascade", "per_model"])
def test_vq_fixed_point_is_the_plain_path_on_the_decoded_leaves(scale):
    """A VQ cascade adds its codewords exactly as a plain cascade adds leaves: its landmarks
    equal those of the plain fixed-point model of the decoded leaves, bit for bit."""
    from hwcodesign.quantize import QuantSpec, quantize_ert
    from hwcodesign.verify import emulate

    model = random_model(12, n_landmarks=6, n_cascades=3, n_trees=30, depth=3, pool_size=12)
    cb = compress_leaves(model, LeafCodebookSpec(codewords=12))
    spec = QuantSpec(leaf_scale=scale, codeword_bits=12, leaf_bits=12)
    faces = _image_faces(13)
    coded = emulate(quantize_ert(model, spec, leaf_codebook=cb), faces)
    assert np.array_equal(coded, emulate(quantize_ert(cb.float_model(), spec), faces))


def test_dl_fixed_point_tracks_its_float_model():
    from hwcodesign.quantize import QuantSpec, quantize_ert
    from hwcodesign.verify import emulate, to_pixels

    model = random_model(14, n_landmarks=6, n_cascades=3, n_trees=30, depth=3, pool_size=12)
    cb = compress_leaves(model, LeafCodebookSpec(method="dl", atoms=8, nonzeros=2))
    faces = [_image_faces(15)[0][0], np.array([(0, 0, 52, 36), (5, 4, 40, 33)])]
    fixed = quantize_ert(model, QuantSpec(), leaf_codebook=cb)
    got = to_pixels(emulate(fixed, *faces), 8)
    want = ShapePredictor(cb.float_model()).predict(*faces)
    # measured 0.004 px on this model (rounding of atoms, codes and the decode shift)
    assert np.abs(got - want).max() < 0.02
    code = fixed.cascades[0].codebook
    assert code.decode_shift == code.atom_frac + code.code_frac - 28 >= 0
    assert code.code_sum_bits <= 32 and fixed.cascades[0].leaves_q.shape == (30, 8, 0)


@pytest.mark.parametrize("method", ["vq", "dl"])
def test_cost_model_counts_equal_the_emulator_counters(method):
    from hwcodesign.cost import HLSDesign, ModelDims, Widths, estimate, operation_counts
    from hwcodesign.quantize import quantize_ert
    from hwcodesign.verify import Counters, emulate

    model = random_model(16, n_landmarks=5, n_cascades=2, n_trees=20, depth=3, pool_size=40)
    spec = LeafCodebookSpec(method=method, codewords=10, atoms=6, nonzeros=3)
    fixed = quantize_ert(model, leaf_codebook=compress_leaves(model, spec))
    counters = Counters()
    emulate(fixed, _image_faces(17), counters=counters)
    dims = ModelDims.of(fixed)
    assert dims.codebooks == ((("vq", 10),) * 2 if method == "vq" else (("dl", 6, 3),) * 2)
    assert ModelDims.of(dims.to_dict()) == dims
    oc = operation_counts(dims.n_landmarks, dims.cascades, fixed.spec, dims.codebooks)
    assert counters.per_face() == oc["total"]
    assert [{k: v // counters.faces for k, v in c.items()} for c in counters.per_cascade] \
        == oc["cascades"]
    # by hand, per face: 2 cascades of T=20 trees, N=5
    t = oc["total"]
    if method == "vq":   # 1-byte codes, 2-byte codewords + 1-byte shift
        assert (t["leaf_adds"], t["bytes_leaves"], t["bytes_codebook"]) == \
            (2 * 20 * 10, 2 * 20, 2 * 20 * (10 * 2 + 1))
        assert t["decode_macs"] == t["code_adds"] == 0
    else:                # 3 coefficients a leaf into 6 atoms, one dictionary product
        assert (t["code_adds"], t["decode_macs"], t["leaf_adds"]) == (2 * 60, 2 * 60, 2 * 10)
        assert t["bytes_leaves"] == 2 * 60 * (1 + 2) and t["bytes_codebook"] == 2 * 60 * 2
    est = estimate(dims, Widths.of(fixed.spec), HLSDesign(), "zcu104")
    names = {m["name"] for m in est.memories}
    assert "LEAF" not in names
    assert ("CODE" in names and "CODEBOOK" in names) == (method == "vq")
    assert ("DL_CODE" in names and "DICTIONARY" in names) == (method == "dl")
    assert ("decode" in est.resources_by_part["dsps"]) == (method == "dl")


def test_codebooks_shrink_the_leaf_memory_and_dl_the_tree_cycles():
    from hwcodesign.cost import HLSDesign, ModelDims, Widths, estimate

    model = random_model(18, n_landmarks=20, n_cascades=2, n_trees=200, depth=4, pool_size=50)
    est = {}
    for name, spec in (("none", None), ("vq", LeafCodebookSpec(codewords=64)),
                       ("dl", LeafCodebookSpec(method="dl", atoms=16, nonzeros=2,
                                               dl_iterations=2))):
        from hwcodesign.quantize import quantize_ert

        cb = None if spec is None else compress_leaves(model, spec)
        fixed = quantize_ert(model, leaf_codebook=cb)
        est[name] = estimate(ModelDims.of(fixed), Widths.of(fixed.spec),
                             HLSDesign(leaf_storage="bram"), "zcu104")
    bits = {k: sum(m["bits"] for m in e.memories
                   if m["name"] in ("LEAF", "LEAF_EXP", "CODE", "CODEBOOK", "CODEWORD_EXP",
                                    "DL_CODE", "DICTIONARY")) for k, e in est.items()}
    assert bits["vq"] < bits["none"] / 5 and bits["dl"] < bits["none"] / 5
    # plain and VQ add T * 2N leaf values a cascade, V = 4 a cycle (16-bit values in a 72-bit
    # word); DL adds T trees' alpha codes a tree a cycle and then a 2N x L product
    assert est["dl"].cycles["leaves"] < 0.7 * est["none"].cycles["leaves"]
    assert est["vq"].cycles["leaves"] >= est["none"].cycles["leaves"]


def _export_and_csim(fixed, out, faces, **kw):
    """Export, compile, run: bit-exact with the emulator, and the kernel's counters (its C
    simulation's COUNTS line) equal the emulator's."""
    from test_hls_export import kernel_counts

    from hwcodesign.emit import hls_ert
    from hwcodesign.verify import Counters, csim, emulate

    counters = Counters()
    expected = emulate(fixed, faces, counters=counters)
    path = hls_ert.export_hls(fixed, out, tb_faces=faces, expected=expected, **kw)
    include = csim.find_ap_types() if kw.get("ap_types") else None
    result = csim.run_testbench(path, ap_types_include=include)
    assert result.passed, result.summary()
    assert np.array_equal(result.output, expected)
    counted = kernel_counts(result.stdout)
    assert {k: counted[k] for k in counters.per_face()} == counters.per_face()
    from hwcodesign.cost import ModelDims, operation_counts

    dims = ModelDims.of(fixed)
    assert operation_counts(dims.n_landmarks, dims.cascades, fixed.spec, dims.codebooks)[
        "total"] == counters.per_face()
    return result


#: (model, leaf codebook, quant spec, export options, leaf scale that saturates or None)
KERNEL_CASES = {
    "vq-per-leaf": (dict(n_landmarks=5, n_cascades=2, n_trees=9, depth=3),
                    dict(codewords=12), {}, {}, None),
    "vq-lanes-per-cascade-ap": (dict(n_landmarks=4, n_cascades=2, n_trees=10, depth=2),
                                dict(codewords=9), dict(leaf_scale="per_cascade",
                                                        codeword_bits=10),
                                dict(trees_in_parallel=3, ap_types=True), None),
    "vq-saturating-uram": (dict(n_landmarks=3, n_cascades=2, n_trees=8, depth=3),
                           dict(codewords=6), dict(leaf_scale="per_model"),
                           dict(leaf_storage="uram"), 600.0),
    "dl": (dict(n_landmarks=5, n_cascades=3, n_trees=9, depth=3, depths=[3, 1, 4]),
           dict(method="dl", atoms=7, nonzeros=2), {}, {}, None),
    "dl-lanes-wrap-ap": (dict(n_landmarks=6, n_cascades=2, n_trees=10, depth=3),
                         dict(method="dl", atoms=5, nonzeros=3),
                         dict(acc_overflow="wrap", atom_bits=14, code_bits=14,
                              code_acc_bits=24), dict(trees_in_parallel=4, ap_types=True),
                         None),
    "dl-saturating-16bit": (dict(n_landmarks=2, n_cascades=2, n_trees=6, depth=2),
                            dict(method="dl", atoms=3, nonzeros=1),
                            dict(shape_bits=16, shape_frac=12, mean_frac=12, coef_bits=16,
                                 coef_frac=12, recip_frac=16, delta_bits=10, delta_frac=6,
                                 out_frac=4), {}, 150.0),
}


@pytest.mark.parametrize("case", list(KERNEL_CASES))
def test_codebook_kernel_equals_emulator(tmp_path, case):
    """The differential test of test_hls_export, for codebook leaves: the compiled kernel
    reproduces the emulator bit for bit (and, where the leaves are made big, the shape did
    saturate: wrapping would give other landmarks)."""
    import dataclasses

    from hwcodesign.quantize import QuantSpec, quantize_ert
    from hwcodesign.verify import emulate

    model_kw, cb_kw, spec_kw, export_kw, big = KERNEL_CASES[case]
    seed = sorted(KERNEL_CASES).index(case) + 20
    model = random_model(seed, pool_size=10, **model_kw)
    if big:
        for cas in model.cascades:
            cas.leaves = (cas.leaves * big).astype(np.float32)
    fixed = quantize_ert(model, QuantSpec(**spec_kw),
                         leaf_codebook=compress_leaves(model, dict(dl_iterations=3, **cb_kw)))
    faces = _image_faces(seed)
    result = _export_and_csim(fixed, tmp_path / case, faces, **export_kw)
    if big:
        wrapping = dataclasses.replace(
            fixed, spec=dataclasses.replace(fixed.spec, acc_overflow="wrap"))
        assert not np.array_equal(emulate(wrapping, faces), result.expected)


@pytest.mark.parametrize("ap_types", [False, True])
def test_narrow_dl_codes_shift_left_in_the_kernel_as_in_the_emulator(tmp_path, ap_types):
    """8-bit atoms and codes, cascades whose leaves shrink 1000x each: the first cascade's
    atoms x codes are coarser than the shape (a left shift), the next exactly as fine (no
    shift), the last finer (a rounding right shift).  The kernel shifts every product left by
    the model's preshift, then right by its cascade's shift: the emulator's integers, bit for
    bit, and the float model's landmarks within the codes' rounding."""
    from hwcodesign.quantize import QuantSpec, quantize_ert
    from hwcodesign.quantize.leaf_codebooks import dl_preshift

    model = random_model(31, pool_size=10, n_landmarks=5, n_cascades=3, n_trees=9, depth=3)
    for cas, scale in zip(model.cascades, (1.0, 1e-3, 1e-5)):
        cas.leaves = (cas.leaves * scale).astype(np.float32)
    cb = compress_leaves(model, dict(method="dl", atoms=6, nonzeros=2, dl_iterations=3))
    fixed = quantize_ert(model, QuantSpec(atom_bits=8, code_bits=8), leaf_codebook=cb)
    books = [c.codebook for c in fixed.cascades]
    shifts = [b.decode_shift for b in books]
    assert shifts[0] < 0 and shifts[1] == 0 and shifts[2] > 0, shifts
    assert dl_preshift(books) == -shifts[0]
    faces = _image_faces(31)
    result = _export_and_csim(fixed, tmp_path / "narrow", faces, ap_types=ap_types)
    from hwcodesign.verify import to_pixels

    got = to_pixels(result.expected, fixed.spec.out_frac)
    want = np.concatenate([np.asarray(ShapePredictor(cb.float_model()).predict(img, boxes))
                           for img, boxes in faces])
    sane = [0, 1, 2, 3, 4, 6]   # not the box of +-2^31 pixels, where both wrap differently
    assert np.abs(got[sane] - want[sane]).max() < 0.1


@pytest.mark.parametrize("method", ["vq", "dl"])
def test_exported_codebook_project_verifies(tmp_path, method):
    import yaml

    from hwcodesign.cost import HLSDesign, load_target
    from hwcodesign.pipeline import export_verified
    from hwcodesign.quantize import quantize_ert
    from hwcodesign.verify import verify_project

    model = random_model(30, n_landmarks=5, n_cascades=2, n_trees=12, depth=3, pool_size=10)
    spec = LeafCodebookSpec(method=method, codewords=10, atoms=6, nonzeros=2, dl_iterations=2)
    fixed = quantize_ert(model, leaf_codebook=compress_leaves(model, spec))
    path, est = export_verified(fixed, tmp_path / method, target=load_target("zcu104"),
                                design=HLSDesign(trees_in_parallel=2))
    assert est.leaf_storage in ("bram", "uram")
    report = verify_project(path, mac_budget=10 ** 6)
    assert report.passed, report.format_table()
    config = yaml.safe_load((path / "hwcodesign.yaml").read_text())
    assert config["model"]["codebooks"][0][:2] == [method, 10 if method == "vq" else 6]
    if method == "dl":   # the dictionary products count as MACs
        assert config["emulator_counts_per_face"]["decode_macs"] == 2 * 10 * 6


def test_codebook_errors_name_what_and_where(tmp_path):
    from hwcodesign.cost import HLSDesign, ModelDims, estimate
    from hwcodesign.emit import hls_ert, tb_data
    from hwcodesign.errors import ExportError
    from hwcodesign.quantize import QuantSpec, quantize_ert
    from hwcodesign.verify import emulate

    model = random_model(31, n_trees=8, depth=2)
    other = random_model(32, n_trees=9, depth=2)
    cb = compress_leaves(model, LeafCodebookSpec(method="dl", atoms=4, nonzeros=2,
                                                 dl_iterations=1))
    with pytest.raises(ConfigError, match="fitted to another model"):
        quantize_ert(other, leaf_codebook=cb)
    with pytest.raises(ConfigError, match="CompressedLeaves"):
        quantize_ert(model, leaf_codebook="codes.yaml")
    with pytest.raises(ConfigError, match=r"atom_bits \+ code_acc_bits \+ log2\(atoms\)"):
        quantize_ert(model, QuantSpec(atom_bits=24, code_acc_bits=40), leaf_codebook=cb)
    with pytest.raises(ConfigError, match="code_acc_bits"):
        QuantSpec(code_acc_bits=41)
    # 4-bit codes leave the products far below the shape's Q28: shifted left, they pass 64 bits
    with pytest.raises(ConfigError, match=r"cascade \d: atom_bits = 20 and code_bits = 4 .*"
                                          r"bits below shape_frac = 28.*passes 64 bits"):
        quantize_ert(model, QuantSpec(atom_bits=20, code_bits=4, code_acc_bits=40),
                     leaf_codebook=cb)
    fixed = quantize_ert(model, leaf_codebook=cb)
    faces = tb_data.default_tb_faces()
    with pytest.raises(ExportError, match="on chip.*'ddr'"):
        hls_ert.export_hls(fixed, tmp_path / "x", leaf_storage="ddr",
                           expected=emulate(fixed, faces))
    assert not (tmp_path / "x").exists()
    with pytest.raises(ConfigError, match="leaf_storage = 'ddr'"):
        estimate(ModelDims.of(fixed), fixed.spec, HLSDesign(leaf_storage="ddr"), "zcu104")
    with pytest.raises(ConfigError, match=r"\['vq', K\]"):
        ModelDims(5, [(8, 2, 20)] * 3, [("pq", 4)] * 3)


# ---------------------------------------------------------------------------------------------
# the eye weight (68-point models)


def _coordinate_errors(model, cb):
    """Squared leaf error over every cascade: (eye coordinates, the other coordinates)."""
    eye = np.zeros((68, 2), bool)
    eye[36:48] = True
    eye = eye.reshape(-1)
    err = sum(((cb.decoded_leaves(i).astype(np.float64) - c.leaves) ** 2).sum(axis=(0, 1))
              for i, c in enumerate(model.cascades))
    return float(err[eye].sum()), float(err[~eye].sum())


@pytest.mark.parametrize("spec", [dict(method="vq", codewords=64),
                                  dict(method="dl", atoms=16, nonzeros=2)])
def test_eye_weight_trades_other_coordinates_for_the_eyes(spec):
    # random leaves share little structure, so the trade is modest: measured eye error 0.73x
    # (VQ) and 0.65x (DL) of the unweighted fit's, the rest 1.12x and 1.15x
    model = random_model(3, n_landmarks=68, n_cascades=2, n_trees=30, depth=3, pool_size=12)
    plain = compress_leaves(model, LeafCodebookSpec(**spec))
    weighted = compress_leaves(model, LeafCodebookSpec(**spec, eye_weight=20.0))
    eye_plain, rest_plain = _coordinate_errors(model, plain)
    eye_weighted, rest_weighted = _coordinate_errors(model, weighted)
    assert eye_weighted < 0.8 * eye_plain
    assert rest_weighted > 1.05 * rest_plain


def test_eye_weight_is_a_fit_of_the_scaled_leaves_scaled_back():
    model = random_model(4, n_landmarks=68, n_cascades=1, n_trees=20, depth=2, pool_size=12)
    weights = np.ones((68, 2))
    weights[36:48] = 5.0
    weights = weights.reshape(-1)
    scaled = random_model(4, n_landmarks=68, n_cascades=1, n_trees=20, depth=2, pool_size=12)
    scaled.cascades[0].leaves = model.cascades[0].leaves.astype(np.float64) * weights
    spec = dict(method="dl", atoms=5, nonzeros=2)
    got = compress_leaves(model, LeafCodebookSpec(**spec, eye_weight=5.0)).cascades[0]
    ref = compress_leaves(scaled, LeafCodebookSpec(**spec)).cascades[0]
    assert np.array_equal(got.atom_idx, ref.atom_idx)
    np.testing.assert_allclose(got.coefs, ref.coefs, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(got.atoms * weights[:, None], ref.atoms, rtol=1e-5, atol=1e-9)


def test_eye_weight_needs_a_68_point_model_and_a_positive_value():
    assert LeafCodebookSpec(method="dl", atoms=96, eye_weight=40.0).label() \
        == "dl L=96 alpha=2 eyes x40"
    with pytest.raises(ConfigError, match=r"eye_weight = 3.0 needs a 68-point model.*got 5 "
                                          r"landmarks"):
        compress_leaves(random_model(0, n_trees=3, depth=2), LeafCodebookSpec(eye_weight=3.0))
    with pytest.raises(ConfigError, match=r"eye_weight.*\(0, 1000\]"):
        LeafCodebookSpec(eye_weight=0)
