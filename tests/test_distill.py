"""Dataset distillation: teacher labels on unlabelled images, mirror permutations, augmentation.

Tolerances were measured on dlib's example faces (see the numbers beside each assertion) and
are asserted with a margin.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from hwcodesign.data import group_by_image, load_gray, load_imglab, save_imglab
from hwcodesign.data.detect import detect_faces
from hwcodesign.errors import ConfigError, DatasetError, NoFaceError
from hwcodesign.ert import ShapePredictor, load_dat
from hwcodesign.ert.distill import (
    MARKER,
    MIRROR_5,
    MIRROR_68,
    Augmentation,
    augment,
    distill,
    mirror_permutation,
)
from hwcodesign.ert.metrics import round_like_dlib

cv2 = pytest.importorskip("cv2")
dlib = pytest.importorskip("dlib")

# small images with 2, 2, 3 and 6 faces; the last is copied with an upper-case extension
SOURCES = ["2008_001009.jpg", "2008_001322.jpg", "2008_002470.jpg", "2009_004587.jpg"]
MIRROR_IMAGES = ["2008_001009.jpg", "2008_002470.jpg", "2009_004587.jpg", "2008_004176.jpg"]
N_AUG = 2
SEED = 7


def _blank_png(path: Path, w: int = 120, h: int = 90, value: int = 128) -> None:
    assert cv2.imwrite(str(path), np.full((h, w), value, np.uint8))


def _outer_eye(points: np.ndarray) -> np.ndarray:
    return np.linalg.norm(points[:, 36] - points[:, 45], axis=-1)


@pytest.fixture(scope="module")
def teacher_path(dlib_model_path) -> Path:
    return dlib_model_path("shape_predictor_68_face_landmarks.dat")


@pytest.fixture(scope="module")
def teacher(teacher_path):
    return load_dat(teacher_path)


@pytest.fixture(scope="module")
def src(dlib_faces, tmp_path_factory) -> Path:
    """3 JPEGs, one more with an upper-case .JPG, a blank PNG (no face) and a text file."""
    folder = tmp_path_factory.mktemp("src")
    for name in SOURCES[:-1]:
        shutil.copy(dlib_faces / name, folder / name)
    shutil.copy(dlib_faces / SOURCES[-1], folder / (Path(SOURCES[-1]).stem + ".JPG"))
    _blank_png(folder / "blank.png")
    (folder / "notes.txt").write_text("not an image\n")
    return folder


@pytest.fixture(scope="module")
def distilled(teacher, src, tmp_path_factory):
    out = tmp_path_factory.mktemp("out") / "data.xml"
    report = distill(teacher, src, out, detector="hog", augment=N_AUG, aug=Augmentation(seed=SEED),
                     progress=False)
    return report


# ------------------------------------------------------------------------- mirror permutations

def _flip_predictions(predictor, image: np.ndarray):
    """dlib's own detector and predictor on an image and on its horizontal flip."""
    detector = dlib.get_frontal_face_detector()
    w = image.shape[1]
    flipped = np.ascontiguousarray(image[:, ::-1])
    orig, flip = [], []
    for r in detector(image, 1):
        rf = dlib.rectangle(w - 1 - r.right(), r.top(), w - 1 - r.left(), r.bottom())
        for img, rect, out in ((image, r, orig), (flipped, rf, flip)):
            shape = predictor(img, rect)
            out.append([(p.x, p.y) for p in shape.parts()])
    orig = np.array(orig, dtype=np.float64)
    flip = np.array(flip, dtype=np.float64)
    mirrored = orig.copy()
    mirrored[..., 0] = w - 1 - orig[..., 0]
    return mirrored, flip


def _nearest_assignment(mirrored: np.ndarray, flip: np.ndarray) -> np.ndarray:
    """For each point of the flipped faces, the mirrored original point closest on average."""
    d = np.linalg.norm(flip[:, :, None, :] - mirrored[:, None, :, :], axis=-1).mean(axis=0)
    return d.argmin(axis=1)


def _is_involution(perm) -> bool:
    p = np.asarray(perm)
    return sorted(p.tolist()) == list(range(len(p))) and np.array_equal(p[p], np.arange(len(p)))


def test_mirror_68_is_the_ibug_scheme():
    m = MIRROR_68
    assert len(m) == 68 and _is_involution(m)
    assert [m[i] for i in range(17)] == list(range(16, -1, -1))
    assert [m[i] for i in range(17, 22)] == [26, 25, 24, 23, 22]
    assert [m[i] for i in range(27, 31)] == [27, 28, 29, 30]
    assert [m[i] for i in range(31, 36)] == [35, 34, 33, 32, 31]
    assert [m[i] for i in range(36, 42)] == [45, 44, 43, 42, 47, 46]
    assert [m[i] for i in range(48, 55)] == list(range(54, 47, -1))
    assert [m[i] for i in range(55, 60)] == [59, 58, 57, 56, 55]
    assert [m[i] for i in range(60, 65)] == list(range(64, 59, -1))
    assert [m[i] for i in range(65, 68)] == [67, 66, 65]


def test_mirror_68_maps_dlib_landmarks_of_a_flipped_image(dlib_faces, teacher_path):
    predictor = dlib.shape_predictor(str(teacher_path))
    pairs = [_flip_predictions(predictor, dlib.load_grayscale_image(str(dlib_faces / name)))
             for name in MIRROR_IMAGES]
    mirrored = np.concatenate([m for m, _ in pairs])
    flip = np.concatenate([f for _, f in pairs])
    assert len(flip) == 17
    # over all faces, every point of a flipped face is nearest (on average) to the mirrored
    # original point the permutation names, with a clear margin (runner-up measured >= 2.54x
    # as far; on single faces dlib's inner-lip points are not always that stable)
    assert _nearest_assignment(mirrored, flip).tolist() == list(MIRROR_68)
    d = np.sort(np.linalg.norm(flip[:, :, None] - mirrored[:, None], axis=-1).mean(0), axis=1)
    assert (d[:, 1] / d[:, 0]).min() > 1.8
    iod = _outer_eye(mirrored)
    nmes = np.linalg.norm(flip - mirrored[:, list(MIRROR_68)], axis=-1).mean(1) / iod
    unpermuted = np.linalg.norm(flip - mirrored, axis=-1).mean(1) / iod
    assert unpermuted.min() > 0.3  # measured 0.62..0.79: without renumbering it is wrong
    # measured on these 4 images (17 faces): mean 0.017, max 0.032 (dlib's model is close to,
    # not exactly, mirror-symmetric)
    assert nmes.mean() < 0.035 and nmes.max() < 0.08


def test_mirror_5_found_by_flipping_dlib_5_point_predictions(dlib_faces, dlib_model_path):
    predictor = dlib.shape_predictor(str(dlib_model_path("shape_predictor_5_face_landmarks.dat")))
    assert len(MIRROR_5) == 5 and _is_involution(MIRROR_5)
    pairs = [_flip_predictions(predictor, dlib.load_grayscale_image(str(dlib_faces / name)))
             for name in MIRROR_IMAGES]
    mirrored = np.concatenate([m for m, _ in pairs])
    flip = np.concatenate([f for _, f in pairs])
    # points 0, 1 (one eye's corners) swap with 2, 3 (the other eye's); 4 (nose) stays
    assert _nearest_assignment(mirrored, flip).tolist() == list(MIRROR_5)
    scale = np.linalg.norm(mirrored[:, 0] - mirrored[:, 2], axis=-1)  # outer eye corners
    err = np.linalg.norm(flip - mirrored[:, list(MIRROR_5)], axis=-1).mean(1) / scale
    assert err.max() < 0.08  # measured: mean 0.012, max 0.038


def test_mirror_permutation_for_known_counts_only():
    assert mirror_permutation(68).tolist() == list(MIRROR_68)
    assert mirror_permutation(5).tolist() == list(MIRROR_5)
    with pytest.raises(ConfigError, match="7 landmarks"):
        mirror_permutation(7)


# -------------------------------------------------------------------------------- augment()

def _dots_image(points: np.ndarray, w: int = 200, h: int = 160) -> np.ndarray:
    img = np.zeros((h, w), np.float64)
    yy, xx = np.mgrid[0:h, 0:w]
    for x, y in points:
        img += 250 * np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * 1.5 ** 2))
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def _centroid(img: np.ndarray, x: float, y: float, r: int = 6) -> np.ndarray:
    x0, y0 = int(round(x)), int(round(y))
    win = img[y0 - r:y0 + r + 1, x0 - r:x0 + r + 1].astype(np.float64)
    yy, xx = np.mgrid[y0 - r:y0 + r + 1, x0 - r:x0 + r + 1]
    return np.array([(win * xx).sum() / win.sum(), (win * yy).sum() / win.sum()])


@pytest.mark.parametrize("flip_prob", [0.0, 1.0])
def test_augment_moves_landmarks_with_the_pixels(flip_prob):
    points = np.array([[60.0, 50], [90, 48], [130, 52], [150, 55], [100, 100]])
    gray = _dots_image(points)
    box = np.array([[50, 30, 159, 119]])
    aug = Augmentation(flip_prob=flip_prob, max_rotation=25, scale_range=(0.85, 1.15),
                       brightness_range=(0, 0), border="constant")
    rng = np.random.default_rng(3)
    for _ in range(5):
        g2, b2, p2 = augment(gray, box, points[None], aug, rng)
        assert g2.shape == gray.shape and g2.dtype == np.uint8
        for x, y in p2[0]:
            # the dot drawn at each original point is found where its label went
            assert np.linalg.norm(_centroid(g2, x, y) - (x, y)) < 0.25
        # the box keeps its centre on the landmarks' centre and scales with them
        centre_shift = ((b2[0, 0] + b2[0, 2]) / 2 - p2[0, :, 0].mean(),
                        (b2[0, 1] + b2[0, 3]) / 2 - p2[0, :, 1].mean())
        orig_shift = np.array(((box[0, 0] + box[0, 2]) / 2 - points[:, 0].mean(),
                               (box[0, 1] + box[0, 3]) / 2 - points[:, 1].mean()))
        spread = np.linalg.norm(p2[0] - p2[0].mean(0), axis=1).mean() / np.linalg.norm(
            points - points.mean(0), axis=1).mean()
        assert np.linalg.norm(centre_shift) < np.linalg.norm(orig_shift) * spread + 1.0
        assert b2[0, 2] - b2[0, 0] + 1 == pytest.approx(110 * spread, abs=1)


def test_augment_flip_is_exact_and_renumbers():
    rng = np.random.default_rng(0)
    gray = rng.integers(0, 256, (40, 31), dtype=np.uint8)
    lm = rng.uniform(0, 30, (2, 5, 2))
    lm[1, 3] = np.nan
    boxes = np.array([[2, 3, 20, 25], [0, 0, 30, 39]])
    flip_only = Augmentation(flip_prob=1, max_rotation=0, scale_range=(1, 1),
                             brightness_range=(0, 0))
    g2, b2, p2 = augment(gray, boxes, lm, flip_only, rng)
    assert np.array_equal(g2, gray[:, ::-1])
    assert b2.tolist() == [[30 - 20, 3, 30 - 2, 25], [0, 0, 30, 39]]
    for i, j in enumerate(MIRROR_5):
        expected = np.array([30 - lm[:, j, 0], lm[:, j, 1]]).T
        np.testing.assert_array_equal(p2[:, i], expected)
    # a second flip restores everything
    g3, b3, p3 = augment(g2, b2, p2, flip_only, rng)
    assert np.array_equal(g3, gray) and np.array_equal(b3, boxes)
    np.testing.assert_allclose(p3, lm)
    identity = Augmentation(flip_prob=0, max_rotation=0, scale_range=(1, 1),
                            brightness_range=(0, 0))
    g4, b4, p4 = augment(gray, boxes, lm, identity, rng)
    assert np.array_equal(g4, gray) and np.array_equal(b4, boxes)
    np.testing.assert_array_equal(p4, lm)


def test_augment_brightness_is_clipped():
    gray = np.array([[0, 100, 250, 255]], np.uint8).repeat(4, axis=0)
    still = dict(flip_prob=0, max_rotation=0, scale_range=(1, 1))
    empty = (np.zeros((0, 4), np.int64), np.zeros((0, 7, 2)))
    up, _, _ = augment(gray, *empty, Augmentation(brightness_range=(20, 20), **still),
                       np.random.default_rng(0))
    down, _, _ = augment(gray, *empty, Augmentation(brightness_range=(-120, -120), **still),
                         np.random.default_rng(0))
    assert up[0].tolist() == [20, 120, 255, 255]
    assert down[0].tolist() == [0, 0, 130, 135]


def test_augment_needs_a_mirror_only_when_flipping():
    gray = np.zeros((20, 20), np.uint8)
    boxes, lm = np.array([[2, 2, 15, 15]]), np.full((1, 7, 2), 5.0)
    with pytest.raises(ConfigError, match="7 landmarks"):
        augment(gray, boxes, lm, Augmentation(), np.random.default_rng(0))
    augment(gray, boxes, lm, Augmentation(flip_prob=0), np.random.default_rng(0))


@pytest.mark.parametrize("field, value", [
    ("flip_prob", 1.5), ("flip_prob", -0.1), ("flip_prob", "half"), ("flip_prob", float("nan")),
    ("max_rotation", -1), ("max_rotation", 200), ("scale_range", (1.2, 1.1)),
    ("scale_range", (0, 1)), ("scale_range", 1.0), ("scale_range", (1, 2, 3)),
    ("brightness_range", (10, -10)), ("brightness_range", (-300, 0)),
    ("brightness_range", (0.5, 2)), ("border", "wrap"), ("seed", -1), ("seed", 1.5),
    ("seed", True),
])
def test_bad_augmentation_values_name_the_field(field, value):
    with pytest.raises(ConfigError, match=f"^augmentation: {field} must be .*, got "):
        Augmentation(**{field: value})


# --------------------------------------------------------------------------------- distill()

def test_report_counts(distilled, src):
    r = distilled
    assert r.n_images == 5  # four JPEGs (one .JPG) and the blank PNG; notes.txt is skipped
    assert r.n_without_faces == ["blank.png"] and r.skipped == ["notes.txt"]
    assert r.n_faces == 2 + 3 + 6 + 2
    assert 0 < r.n_augmented <= 4 * N_AUG
    assert r.n_augmented_faces + r.n_dropped_faces <= r.n_faces * N_AUG
    assert r.augmented_dir == r.out_xml.parent / "data_images"
    assert str(r).endswith(str(r.out_xml)) and "13 face(s)" in str(r)


def test_original_labels_are_the_teachers_rounded_predictions(distilled, teacher, teacher_path,
                                                              src, tmp_path):
    with pytest.raises(DatasetError, match="allow_outside"):  # the images are not under the XML
        load_imglab(distilled.out_xml)
    samples = load_imglab(distilled.out_xml, allow_outside=True, expected_parts=68)
    assert len(samples) == distilled.n_faces + distilled.n_augmented_faces
    originals = [s for s in samples if s.image_path.parent == src]
    assert len(originals) == distilled.n_faces
    predictor = ShapePredictor(teacher)
    for path, group in group_by_image(originals):
        gray = load_gray(path)
        boxes = detect_faces(gray, "hog")
        assert [s.box for s in group] == [tuple(b) for b in boxes.tolist()]
        labels = np.stack([s.landmarks for s in group])
        assert np.array_equal(labels, round_like_dlib(predictor.predict(gray, boxes)))

    # dlib reads the dataset (absolute image paths) and its own predictions match the labels.
    # They can differ only where dlib decodes a JPEG differently from OpenCV: measured 0.000 px
    # on these images, 0.346 px over all 12 example images (chroma-subsampled JPEGs)
    assert dlib.test_shape_predictor(str(distilled.out_xml), str(teacher_path)) > 0
    only_originals = save_imglab(originals, tmp_path / "originals.xml")
    err = dlib.test_shape_predictor(str(only_originals), str(teacher_path))
    assert 0 <= err < 0.6


def test_augmented_labels_agree_with_the_teacher(distilled, teacher):
    samples = load_imglab(distilled.out_xml, allow_outside=True)
    augmented = [s for s in samples if s.image_path.parent == distilled.augmented_dir]
    assert len(augmented) == distilled.n_augmented_faces > 0
    files = sorted(p.name for p in distilled.augmented_dir.iterdir() if p.name != MARKER)
    assert (distilled.augmented_dir / MARKER).is_file()
    assert files == sorted({s.image_path.name for s in augmented})
    assert all(f.endswith(".png") and "_aug" in f for f in files)
    predictor = ShapePredictor(teacher)
    pred, truth = [], []
    for path, group in group_by_image(augmented):
        gray = load_gray(path)
        source = next(p for p in distilled.source_dir.iterdir()
                      if p.stem == path.stem.rsplit("_aug", 1)[0])
        assert gray.shape == load_gray(source).shape
        pred.append(predictor.predict(gray, [s.box for s in group]))
        truth += [s.landmarks for s in group]
    pred, truth = np.concatenate(pred), np.stack(truth)
    nme = np.linalg.norm(pred - truth, axis=-1).mean(1) / _outer_eye(truth)
    # measured (seed 7, these 26 faces): mean 0.019, max 0.040 (0.66 px); over all 12 example
    # images with 10 variants each (650 faces): mean 0.021, 95th percentile 0.044, max 0.078
    assert nme.mean() < 0.04 and nme.max() < 0.1


def test_same_seed_same_bytes_other_seed_other_images(teacher, src, tmp_path):
    def run(folder, seed):
        r = distill(teacher, src, tmp_path / folder / "data.xml", detector="hog", augment=N_AUG,
                    aug=Augmentation(seed=seed), progress=False)
        images = {p.name: p.read_bytes() for p in sorted(r.augmented_dir.iterdir())}
        return r.out_xml.read_bytes(), images

    xml_a, img_a = run("a", 11)
    xml_b, img_b = run("b", 11)
    assert xml_a == xml_b and img_a == img_b and img_a
    xml_c, img_c = run("c", 12)
    assert xml_c != xml_a and [img_c.get(k) for k in img_a] != list(img_a.values())
    # running again over the same output replaces the images folder as a whole
    xml_a2, img_a2 = run("a", 11)
    assert xml_a2 == xml_a and img_a2 == img_a
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["data.xml", "data_images"]


def test_images_under_the_xml_folder_are_relative(teacher, dlib_faces, tmp_path):
    (tmp_path / "imgs").mkdir()
    shutil.copy(dlib_faces / SOURCES[0], tmp_path / "imgs" / SOURCES[0])
    r = distill(teacher, tmp_path / "imgs", tmp_path / "set.xml", detector="hog", augment=1,
                progress=False)
    text = r.out_xml.read_text()
    assert f"file='imgs/{SOURCES[0]}'" in text and str(tmp_path) not in text
    assert len(load_imglab(r.out_xml)) == r.n_faces + r.n_augmented_faces


def test_no_face_anywhere_is_an_error_and_writes_nothing(teacher, tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    _blank_png(src / "a.png")
    _blank_png(src / "b.PNG", value=0)
    out = tmp_path / "out"
    with pytest.raises(NoFaceError, match="no face in any of the 2 image"):
        distill(teacher, src, out / "data.xml", detector="hog", augment=2, progress=False)
    assert not out.exists() or list(out.iterdir()) == []
    r = distill(teacher, src, out / "data.xml", detector="hog", augment=2, allow_empty=True,
                progress=False)
    assert (r.n_images, r.n_faces, r.n_augmented) == (2, 0, 0)
    assert r.n_without_faces == ["a.png", "b.PNG"]
    assert load_imglab(r.out_xml) == [] and not (out / "data_images").exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DatasetError, match="no image files"):
        distill(teacher, empty, out / "other.xml", progress=False)
    with pytest.raises(DatasetError, match="not found"):
        distill(teacher, tmp_path / "missing", out / "other.xml", progress=False)


def test_a_failure_midway_leaves_the_previous_dataset(teacher, dlib_faces, tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    shutil.copy(dlib_faces / SOURCES[0], src / SOURCES[0])
    out = tmp_path / "out" / "data.xml"
    distill(teacher, src, out, detector="hog", augment=2, progress=False)
    before = out.read_bytes(), sorted(p.name for p in (out.parent / "data_images").iterdir())
    (src / "zz_broken.jpg").write_bytes(b"\xff\xd8 this is not a JPEG")
    with pytest.raises(DatasetError, match="zz_broken.jpg"):
        distill(teacher, src, out, detector="hog", augment=3, aug=Augmentation(seed=5),
                progress=False)
    after = out.read_bytes(), sorted(p.name for p in (out.parent / "data_images").iterdir())
    assert after == before
    assert sorted(p.name for p in out.parent.iterdir()) == ["data.xml", "data_images"]


def test_a_folder_not_written_by_distill_is_never_deleted(teacher, src, tmp_path):
    keep = tmp_path / "data_images" / "mine.png"
    keep.parent.mkdir()
    _blank_png(keep)
    mine = keep.read_bytes()
    with pytest.raises(ConfigError, match="data_images"):
        distill(teacher, src, tmp_path / "data.xml", detector="hog", augment=1, progress=False)
    assert keep.read_bytes() == mine and not (tmp_path / "data.xml").exists()
    distill(teacher, src, tmp_path / "data.xml", detector="hog", augment=0, progress=False)
    assert sorted(p.name for p in keep.parent.iterdir()) == ["mine.png"]
    with pytest.raises(ConfigError, match="choose another"):
        distill(teacher, tmp_path / "data_images", tmp_path / "data.xml", progress=False)


def test_a_run_without_variants_removes_the_earlier_variants(teacher, src, tmp_path):
    out = tmp_path / "data.xml"
    r = distill(teacher, src, out, detector="hog", augment=1, progress=False)
    assert r.n_augmented > 0 and r.augmented_dir.is_dir()
    r = distill(teacher, src, out, detector="hog", augment=0, progress=False)
    assert r.augmented_dir is None and sorted(p.name for p in tmp_path.iterdir()) == ["data.xml"]
    assert len(load_imglab(out, allow_outside=True)) == r.n_faces


def test_bad_options(teacher, src, tmp_path):
    with pytest.raises(ConfigError, match="detector"):
        distill(teacher, src, tmp_path / "d.xml", detector="cnn", progress=False)
    with pytest.raises(ConfigError, match="augment"):
        distill(teacher, src, tmp_path / "d.xml", augment=-1, progress=False)
    with pytest.raises(ConfigError, match="not found"):
        distill(tmp_path / "nope.dat", src, tmp_path / "d.xml", progress=False)
    assert list(tmp_path.iterdir()) == []


def test_command_line_entry(teacher_path, src, tmp_path, capsys):
    from hwcodesign.cli import build_parser

    out = tmp_path / "cli.xml"
    args = build_parser().parse_args(["data", "distill", "--teacher", str(teacher_path),
                                      "--images", str(src), "--out", str(out), "--detector",
                                      "hog", "--augment", "1", "--seed", "3"])
    assert args.func(args) == 0
    printed = capsys.readouterr()
    assert str(out) in printed.out and "blank.png" in printed.out
    assert "allow-outside" in printed.out and "[5/5]" in printed.err
    assert len(load_imglab(out, allow_outside=True)) > 13
    with pytest.raises(SystemExit):
        build_parser().parse_args(["data", "distill", "--teacher", "t", "--images", "i",
                                   "--out", "o", "--augment", "-2"])
    capsys.readouterr()


def test_augmented_file_names_are_sanitised_and_distinct(teacher, dlib_faces, tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for name in ("my face (1).jpg", "my face (1).PNG"):
        shutil.copy(dlib_faces / SOURCES[3], src / name)
    r = distill(teacher, src, tmp_path / "out" / "d.xml", detector="hog", augment=1,
                aug=Augmentation(flip_prob=0, max_rotation=0, scale_range=(1, 1)),
                progress=False)
    names = sorted(p.name for p in r.augmented_dir.iterdir() if p.name != MARKER)
    assert len(names) == 2 and r.n_augmented == 2
    assert all(re.fullmatch(r"my_face_1[A-Za-z0-9_]*_aug\d+\.png", n) for n in names)
    samples = load_imglab(r.out_xml, allow_outside=True)
    assert {s.image_path.name for s in samples} == {"my face (1).jpg", "my face (1).PNG", *names}
