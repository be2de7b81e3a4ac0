"""Tests of hwcodesign.ert.metrics, including parity with dlib.test_shape_predictor."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from hwcodesign.data import FaceSample, load_gray, load_imglab, save_imglab
from hwcodesign.errors import ConfigError
from hwcodesign.ert.metrics import (
    LandmarkMetrics,
    ced,
    ced_auc,
    dlib_mean_error,
    evaluate_landmarks,
    failure_rate,
    nme,
    plot_ced,
    round_like_dlib,
)


def test_round_like_dlib_is_floor_of_x_plus_half():
    v = np.array([0.5, 1.49, -0.5, -0.51, 2.5, -2.5, np.nan, 3.0])
    r = round_like_dlib(v)
    assert r[:6].tolist() == [1.0, 1.0, 0.0, -1.0, 3.0, -2.0]
    assert math.isnan(r[6]) and r[7] == 3.0


def test_dlib_mean_error_hand_computed():
    truth = np.array([[[0.0, 0.0], [10.0, 0.0]]])
    pred = np.array([[[3.4, 4.2], [10.2, -0.4]]])  # rounds to (3, 4) and (10, 0)
    assert dlib_mean_error(pred, truth) == 2.5  # distances 5 and 0
    assert dlib_mean_error(pred, truth, scales=[5.0]) == 0.5
    assert dlib_mean_error(pred[0], truth[0]) == 2.5  # one face as (N, 2)
    # the mean is over (face, part) pairs, not over faces; NaN truth parts are skipped
    truth2 = np.array(
        [[[0.0, 0.0], [np.nan, np.nan], [1.0, 1.0]], [[0.0, 0.0], [5.0, 5.0], [1.0, 1.0]]]
    )
    pred2 = np.array([[[6.0, 0.0], [99.0, 99.0], [1.0, 1.0]], [[0.0, 0.0], [5.0, 5.0], [1.0, 1.0]]])
    assert dlib_mean_error(pred2, truth2) == pytest.approx(6.0 / 5)
    pred2[0, 1] = np.nan  # a prediction may be NaN where the truth is missing
    assert dlib_mean_error(pred2, truth2) == pytest.approx(6.0 / 5)
    assert math.isnan(dlib_mean_error(pred2[:1, 1:2], truth2[:1, 1:2]))
    with pytest.raises(ConfigError, match="differ in shape"):
        dlib_mean_error(pred2, truth2[:, :2])
    with pytest.raises(ConfigError, match="2 scales for 1 faces"):
        dlib_mean_error(pred, truth, scales=[1.0, 2.0])
    with pytest.raises(ConfigError, match="positive"):
        dlib_mean_error(pred, truth, scales=[0.0])
    with pytest.raises(ConfigError, match="prediction is NaN"):
        dlib_mean_error(np.full_like(pred, np.nan), truth)


def _face68() -> np.ndarray:
    """68 points: right-eye contour x = 0,8,16,24,16,8 (centroid 12), left-eye contour
    x = 76,84,92,100,92,84 (centroid 88), at y = 0; the other points are at y = 50."""
    t = np.zeros((68, 2))
    t[:, 0] = np.arange(68)
    t[:, 1] = 50.0
    t[36:42] = [[0, 0], [8, 0], [16, 0], [24, 0], [16, 0], [8, 0]]
    t[42:48] = [[76, 0], [84, 0], [92, 0], [100, 0], [92, 0], [84, 0]]
    return t  # outer corners 36 = (0, 0) and 45 = (100, 0): distance 100; pupils 76 apart


def test_nme_hand_computed():
    truth = _face68()[None]
    pred = truth + [3.0, 4.0]  # every point off by 5 px
    assert nme(pred, truth).tolist() == [0.05]
    assert nme(pred, truth, "pupil")[0] == pytest.approx(5 / 76, rel=1e-15)
    # two faces, the second scaled by 2 with one landmark 20 px off
    t2 = np.stack([truth[0], 2 * truth[0]])
    p2 = t2.copy()
    p2[0] += [3.0, 4.0]
    p2[1, 10] += [12.0, 16.0]
    assert nme(p2, t2) == pytest.approx([0.05, 20 / 68 / 200], rel=1e-14)


def test_nme_nan_handling():
    truth = _face68()[None].copy()
    pred = truth + [3.0, 4.0]
    truth[0, 0:30] = np.nan  # missing parts: not averaged; their predictions are ignored
    pred[0, 0:30] = 1e6
    assert nme(pred, truth)[0] == pytest.approx(0.05, rel=1e-15)
    truth[0, 45] = np.nan  # the normaliser cannot be computed: NaN for this face
    assert math.isnan(nme(pred, truth)[0])
    assert math.isnan(nme(pred, truth, "pupil")[0])


def test_nme_needs_68_points_unless_eye_indices_given():
    truth = np.array([[[0.0, 0.0], [10.0, 0.0], [5.0, 5.0], [5.0, 9.0], [2.0, 2.0]]])
    pred = truth + [0.0, 1.0]
    with pytest.raises(ConfigError, match="68-point scheme, got 5 points; pass eye_indices"):
        nme(pred, truth)
    with pytest.raises(ConfigError, match="inter-pupil"):
        nme(pred, truth, "pupil")
    assert nme(pred, truth, eye_indices=(0, 1)).tolist() == [0.1]
    with pytest.raises(ConfigError, match="eye_indices must be two landmark indices"):
        nme(pred, truth, eye_indices=(0, 5))
    with pytest.raises(ConfigError, match="unknown NME normalisation 'iod'"):
        nme(pred, truth, "iod")


def test_failure_rate_and_ced_on_known_values():
    v = np.array([0.01, 0.05, 0.08, 0.09, 0.2, np.nan])
    assert failure_rate(v, 0.08) == 2 / 5  # 0.08 itself is not a failure; NaN left out
    assert failure_rate(v, 0.10) == 1 / 5
    x, y = ced([0.0, 0.02, 0.02, 0.05], max_error=0.1, steps=11)
    assert x.tolist() == pytest.approx([k / 100 for k in range(11)])
    assert y.tolist() == [0.25, 0.25, 0.75, 0.75, 0.75, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    with pytest.raises(ConfigError, match="at least one defined"):
        ced([np.nan])
    with pytest.raises(ConfigError, match="positive"):
        failure_rate(v, 0)


def test_ced_auc_on_known_distributions():
    assert ced_auc([0.0, 0.05, 0.1, 0.2], 0.1) == pytest.approx((1 + 0.5 + 0 + 0) / 4)
    k = 10000
    uniform = (np.arange(k) + 0.5) / k * 0.1  # uniform on [0, 0.1]
    assert ced_auc(uniform, 0.1) == pytest.approx(0.5, abs=1e-12)
    assert ced_auc(uniform, 0.05) == pytest.approx(0.25, abs=1e-12)  # half below, triangle
    assert ced_auc(uniform * 0, 0.08) == 1.0
    # the closed form is the limit of the trapezoid rule on the CED
    rng = np.random.default_rng(0)
    v = rng.gamma(2.0, 0.02, 500)
    x, y = ced(v, 0.08, steps=80001)
    trapezoid = getattr(np, "trapezoid", None) or np.trapz  # numpy 2 renamed it
    assert ced_auc(v, 0.08) == pytest.approx(trapezoid(y, x) / 0.08, abs=2e-5)


def test_evaluate_landmarks_and_reporting():
    truth = np.stack([_face68(), 2 * _face68()])
    pred = truth + [3.0, 4.0]
    pred[1] += [3.0, 4.0]  # face 2: 10 px off, outer-eye distance 200 -> 0.05
    m = evaluate_landmarks(pred, truth)
    assert isinstance(m, LandmarkMetrics)
    assert (m.n_faces, m.n_landmarks) == (2, 68)
    assert m.mean_pixel_error == pytest.approx(7.5)
    assert m.nme_outer_eye == pytest.approx(
        0.05
    ) and m.per_face_nme_outer_eye.tolist() == pytest.approx([0.05, 0.05])
    assert m.nme_pupil == pytest.approx(5 / 76)
    assert (m.failure_rate_008, m.failure_rate_010) == (0.0, 0.0)
    assert m.auc_008 == pytest.approx(1 - 0.05 / 0.08) and m.auc_010 == pytest.approx(0.5)
    d = json.loads(json.dumps(m.to_dict(), allow_nan=False))
    assert d["n_faces"] == 2 and d["per_face_nme_pupil"] == pytest.approx([5 / 76] * 2)
    table = m.format_table()
    assert "NME outer-eye" in table and "5.00 %" in table and "7.5000" in table
    five = evaluate_landmarks(pred[:, :5], truth[:, :5])
    assert five.nme_outer_eye is None and five.auc_010 is None and five.per_face_nme_pupil is None
    assert json.loads(json.dumps(five.to_dict()))["nme_pupil"] is None
    assert "n/a" in five.format_table()
    nan_face = truth.copy()
    nan_face[0, 36] = np.nan  # face 0's NME is undefined: means over the defined faces
    m2 = evaluate_landmarks(pred, nan_face)
    assert math.isnan(m2.per_face_nme_outer_eye[0]) and m2.nme_outer_eye == pytest.approx(0.05)
    assert m2.to_dict()["per_face_nme_outer_eye"][0] is None
    with pytest.raises(ConfigError, match="no faces"):
        evaluate_landmarks(np.zeros((0, 68, 2)), np.zeros((0, 68, 2)))


def test_plot_ced_writes_files_atomically(tmp_path):
    cv2 = pytest.importorskip("cv2")
    curves = {"model A": np.array([0.01, 0.03, 0.05]), "model B": np.array([0.02, 0.2])}
    png = plot_ced(curves, tmp_path / "plots" / "ced.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = cv2.imread(str(png))
    assert img is not None and img.shape[0] > 100 and img.shape[1] > 100
    svg = plot_ced(curves, tmp_path / "ced.svg", max_error=0.08)
    text = svg.read_text()
    assert "Cumulative error distribution" in text and "Fraction of faces" in text
    assert f"AUC@0.08 = {ced_auc(curves['model A'], 0.08):.3f}" in text
    assert sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == ["ced.png", "ced.svg"]
    with pytest.raises(ConfigError, match="at least one curve"):
        plot_ced({}, tmp_path / "x.png")
    with pytest.raises(ConfigError, match="cannot save a plot"):
        plot_ced(curves, tmp_path / "x.unknownformat")
    assert not (tmp_path / "x.unknownformat").exists()


# ----------------------------------------------------------------------------- dlib parity


@pytest.fixture(scope="module")
def dlib_predictions(dlib_faces, dlib_model_path):
    """dlib's 68-point predictions on every face of testing_with_face_landmarks.xml."""
    dlib = pytest.importorskip("dlib")
    model = dlib_model_path("shape_predictor_68_face_landmarks.dat")
    xml = dlib_faces / "testing_with_face_landmarks.xml"
    samples = load_imglab(xml, expected_parts=68)
    sp = dlib.shape_predictor(str(model))
    preds = {"gray": [], "rgb": []}
    images = {}
    for s in samples:
        if s.image_path not in images:
            images[s.image_path] = {
                "gray": dlib.load_grayscale_image(str(s.image_path)),
                "rgb": dlib.load_rgb_image(str(s.image_path)),
            }
        rect = dlib.rectangle(*s.box)
        for kind in preds:
            det = sp(images[s.image_path][kind], rect)
            preds[kind].append([(p.x, p.y) for p in det.parts()])
    truth = np.stack([s.landmarks for s in samples])
    return SimpleNamespace(
        dlib=dlib,
        model=model,
        xml=xml,
        samples=samples,
        truth=truth,
        sp=sp,
        images=images,
        preds={k: np.array(v, float) for k, v in preds.items()},
    )


def test_dlib_mean_error_equals_dlib_test_shape_predictor(dlib_predictions):
    d = dlib_predictions
    dlib, model, xml, truth, preds = d.dlib, d.model, d.xml, d.truth, d.preds
    reference = dlib.test_shape_predictor(str(xml), str(model))
    # the predictor sees the same grey pixels either way: RGB and grey give identical points
    assert np.array_equal(preds["gray"], preds["rgb"])
    ours = dlib_mean_error(preds["gray"], truth)
    assert abs(ours - reference) <= 1e-12
    assert ours == reference  # same summation order: bit-for-bit equal


def test_dlib_mean_error_with_scales_and_missing_parts_matches_dlib(dlib_predictions, tmp_path):
    d = dlib_predictions
    dlib, model, samples, truth, preds, images = (
        d.dlib,
        d.model,
        d.samples,
        d.truth,
        d.preds,
        d.images,
    )
    # (1) per-face scales, through dlib's in-memory overload
    scales = np.linalg.norm(truth[:, 36:42].mean(1) - truth[:, 42:48].mean(1), axis=1)
    order = list(dict.fromkeys(s.image_path for s in samples))
    imgs, dets, sc = [], [], []
    for path in order:
        idx = [i for i, s in enumerate(samples) if s.image_path == path]
        imgs.append(images[path]["gray"])
        dets.append(
            [
                dlib.full_object_detection(
                    dlib.rectangle(*samples[i].box),
                    [dlib.point(int(x), int(y)) for x, y in truth[i]],
                )
                for i in idx
            ]
        )
        sc.append([float(scales[i]) for i in idx])
    reference = dlib.test_shape_predictor(imgs, dets, sc, d.sp)
    assert abs(dlib_mean_error(preds["gray"], truth, scales=scales) - reference) <= 1e-12
    # (2) parts missing from the truth, via save_imglab -> dlib's own XML loader
    lm = truth.copy()
    lm[0, 30] = np.nan
    lm[3, 0:5] = np.nan
    lm[7, 67] = np.nan
    edited = [FaceSample(s.image_path, s.box, lm[i]) for i, s in enumerate(samples)]
    xml = save_imglab(edited, tmp_path / "missing_parts.xml")
    reference = dlib.test_shape_predictor(str(xml), str(model))
    assert reference != dlib.test_shape_predictor(str(d.xml), str(model))
    assert abs(dlib_mean_error(preds["gray"], lm) - reference) <= 1e-12


def test_part_index_mapping_matches_dlib_for_unpadded_names(dlib_predictions, tmp_path):
    """With names '0'..'67' dlib numbers parts in string order ('0', '1', '10', ...); so do we."""
    d = dlib_predictions
    dlib, model, xml, preds = d.dlib, d.model, d.xml, d.preds
    text = xml.read_text(encoding="latin-1")
    text = text.replace("file='", f"file='{xml.parent}/")
    for i in range(10):
        text = text.replace(f"name='0{i}'", f"name='{i}'")
    unpadded = tmp_path / "unpadded.xml"
    unpadded.write_text(text, encoding="latin-1")
    truth = np.stack([s.landmarks for s in load_imglab(unpadded, allow_outside=True)])
    reference = dlib.test_shape_predictor(str(unpadded), str(model))
    assert reference > 1.0  # the permuted truth no longer matches the predictor's order
    assert abs(dlib_mean_error(preds["gray"], truth) - reference) <= 1e-12


def test_our_gray_images_give_dlib_identical_predictions_here(dlib_predictions):
    """The test images are 4:4:4 JPEGs, where our decode equals dlib's: same predictions."""
    d = dlib_predictions
    dlib, samples, sp, preds = d.dlib, d.samples, d.sp, d.preds
    ours = np.array(
        [
            [(p.x, p.y) for p in sp(load_gray(s.image_path), dlib.rectangle(*s.box)).parts()]
            for s in samples
        ],
        float,
    )
    assert np.array_equal(ours, preds["gray"])
