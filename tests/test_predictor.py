"""The float predictor gives dlib's landmarks: on the shared faces, real and random models."""

import numpy as np
import pytest

from hwcodesign.data import group_by_image, load_gray, load_imglab
from hwcodesign.ert import ShapePredictor, load_dat, random_model, save_dat, similarity_to
from hwcodesign.ert.metrics import round_like_dlib

dlib = pytest.importorskip("dlib", reason="dlib-bin is the reference; install the test extra")


def dlib_points(sp, image, box) -> list:
    det = sp(image, dlib.rectangle(*[int(v) for v in box]))
    return [[det.part(k).x, det.part(k).y] for k in range(det.num_parts)]


@pytest.fixture(scope="module")
def shared_faces(dlib_faces):
    """(gray image, boxes) per image of the train and test XML, images as dlib loads them."""
    out = []
    for xml in ("training_with_face_landmarks.xml", "testing_with_face_landmarks.xml"):
        for path, samples in group_by_image(load_imglab(dlib_faces / xml)):
            out.append((load_gray(path), [s.box for s in samples]))
    assert sum(len(b) for _, b in out) == 43
    return out


@pytest.mark.parametrize("name", ["shape_predictor_68_face_landmarks.dat",
                                  "shape_predictor_5_face_landmarks.dat"])
def test_matches_dlib_on_every_shared_face(dlib_model_path, shared_faces, name):
    path = dlib_model_path(name)
    sp = dlib.shape_predictor(str(path))
    predictor = ShapePredictor(load_dat(path))
    ours = round_like_dlib(predictor.predict_many(shared_faces))
    theirs = [dlib_points(sp, image, box) for image, boxes in shared_faces for box in boxes]
    assert ours.astype(int).tolist() == theirs


def test_numpy_backend_equals_c_backend_bit_for_bit(dlib_model_path, shared_faces,
                                                   native_helper):
    model = load_dat(dlib_model_path("shape_predictor_5_face_landmarks.dat"))
    a = ShapePredictor(model, backend="numpy").predict_many(shared_faces)
    c = ShapePredictor(model, backend="c")
    assert c.backend == "c"
    b = c.predict_many(shared_faces)
    assert np.array_equal(a, b)


def test_batch_equals_one_face_at_a_time(dlib_model_path, shared_faces):
    predictor = ShapePredictor(load_dat(dlib_model_path("shape_predictor_5_face_landmarks.dat")))
    batch = predictor.predict_many(shared_faces)
    single = np.concatenate([predictor.predict(im, [b]) for im, boxes in shared_faces
                             for b in boxes])
    assert np.array_equal(batch, single)


def test_single_face_path_equals_batch_on_the_68_point_model(dlib_model_path, shared_faces,
                                                            native_helper):
    """One face runs every cascade in one C call (cascade_one); it must give the batched path's
    landmarks (a batch of two runs that) bit for bit."""
    predictor = ShapePredictor(load_dat(dlib_model_path("shape_predictor_68_face_landmarks.dat")))
    for image, boxes in shared_faces:
        for box in boxes:
            batched = predictor.predict(image, [box, box])[:1]
            assert np.array_equal(predictor.predict(image, [box]), batched)
            assert np.array_equal(predictor.predict_many([(image, [box])]), batched)


@pytest.mark.parametrize("seed", range(6))
def test_single_face_path_equals_batch_on_random_models(seed, native_helper):
    rng = np.random.default_rng(100 + seed)
    depths = [int(d) for d in rng.integers(1, 7, rng.integers(1, 4))]
    model = random_model(seed, n_landmarks=int(rng.choice([1, 2, 5, 17, 68])),
                         n_cascades=len(depths), depths=depths,
                         n_trees=int(rng.integers(1, 25)), pool_size=int(rng.integers(2, 70)))
    predictor = ShapePredictor(model, backend="c")
    image = rng.integers(0, 256, (int(rng.integers(20, 160)), int(rng.integers(20, 160))),
                         dtype=np.uint8)
    for box in random_boxes(rng, *image.shape, 20):
        assert np.array_equal(predictor.predict(image, [box]),
                              predictor.predict(image, [box, box])[:1])


def random_boxes(rng, height, width, count):
    boxes = []
    for _ in range(count):
        left, top = rng.integers(-width // 2, width), rng.integers(-height // 2, height)
        w, h = rng.integers(0, 2 * width), rng.integers(0, 2 * height)
        boxes.append((left, top, left + w, top + h))
    # tiny, single-pixel and huge boxes, and boxes wholly outside the image
    return boxes + [(0, 0, 0, 0), (5, 5, 6, 6), (-5000, -5000, 9000, 9000),
                    (width + 10, height + 10, width + 60, height + 60), (-80, -80, -20, -20)]


@pytest.mark.parametrize("seed", range(12))
def test_random_models_match_dlib(seed, tmp_path):
    """Random landmark counts (1 included), depths 1-6, pool sizes and boxes of every kind."""
    rng = np.random.default_rng(seed)
    depths = [int(d) for d in rng.integers(1, 7, rng.integers(1, 4))]
    model = random_model(seed, n_landmarks=int(rng.choice([1, 2, 5, 17, 68])),
                         n_cascades=len(depths), depths=depths,
                         n_trees=int(rng.integers(1, 25)), pool_size=int(rng.integers(2, 70)))
    path = tmp_path / "random.dat"
    save_dat(model, path)
    sp = dlib.shape_predictor(str(path))
    image = rng.integers(0, 256, (int(rng.integers(20, 160)), int(rng.integers(20, 160))),
                         dtype=np.uint8)
    boxes = random_boxes(rng, *image.shape, 30)
    ours = round_like_dlib(ShapePredictor(model).predict(image, boxes)).astype(int).tolist()
    assert ours == [dlib_points(sp, image, b) for b in boxes]


def umeyama_svd(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Textbook Umeyama (SVD, reflection-corrected) scale*rotation, for checking the closed form."""
    ms, md = src.mean(0), dst.mean(0)
    cov = (dst - md).T @ (src - ms) / len(src)
    u, d, vt = np.linalg.svd(cov)
    s = np.eye(2)
    if np.linalg.det(cov) < 0:
        s[1, 1] = -1
    var = ((src - ms) ** 2).sum() / len(src)
    return (np.trace(np.diag(d) @ s) / var) * (u @ s @ vt)


def test_similarity_closed_form_equals_umeyama():
    rng = np.random.default_rng(3)
    ref = rng.uniform(0, 1, (68, 2)).astype(np.float32)
    cur = rng.uniform(0, 1, (200, 68, 2)).astype(np.float32)
    cur[:100] = ref @ np.array([[0.9, -0.3], [0.3, 0.9]], np.float32).T + cur[:100] * 0.05
    cur[150:] = ref * np.array([-1, 1], np.float32)  # mirrored: reflections are refused
    ours = similarity_to(ref, cur)
    for b in range(len(cur)):
        expected = umeyama_svd(ref.astype(np.float64), cur[b].astype(np.float64))
        np.testing.assert_allclose(ours[b], expected, rtol=0, atol=2e-7)
    assert similarity_to(ref[:1], cur[:3, :1]).tolist() == [np.eye(2).tolist()] * 3


def test_bad_inputs_are_refused():
    from hwcodesign.errors import ConfigError
    predictor = ShapePredictor(random_model())
    with pytest.raises(ConfigError, match="uint8 grayscale"):
        predictor.predict(np.zeros((10, 10, 3), np.uint8), [(0, 0, 5, 5)])
    with pytest.raises(ConfigError, match="boxes must be"):
        predictor.predict(np.zeros((10, 10), np.uint8), [(0, 0, 5)])
    assert predictor.predict(np.zeros((10, 10), np.uint8), np.zeros((0, 4))).shape == (0, 5, 2)
