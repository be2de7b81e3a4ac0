"""Tests of hwcodesign.data: samples, image loading parity with dlib, imglab / pts / ljson."""

from __future__ import annotations

import json
import shutil
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from hwcodesign.data import (
    FaceSample,
    box_around_points,
    box_from_xywh,
    box_to_xywh,
    group_by_image,
    load_gray,
    load_imglab,
    load_ljson,
    load_pts,
    load_pts_dir,
    load_rgb,
    save_imglab,
    to_gray,
    to_rgb,
)
from hwcodesign.errors import DatasetError

cv2 = pytest.importorskip("cv2")

JPEGS = [
    "2007_007763.jpg",
    "2008_001009.jpg",
    "2008_001322.jpg",
    "2008_002079.jpg",
    "2008_002470.jpg",
    "2008_002506.jpg",
    "2008_004176.jpg",
    "2008_007676.jpg",
    "2009_004587.jpg",
    "Tom_Cruise_avp_2014_4.jpg",
    "bald_guys.jpg",
    "dogs.jpg",
]

# Grey-level difference between OpenCV's and dlib's JPEG decoding, measured with
# opencv-python-headless 5.1 and dlib-bin 20.0: (max |diff|, mean |diff|, pixels differing).
# 4:4:4 JPEGs: identical or a few pixels off by 1 (colour-conversion rounding).  4:2:0 JPEGs
# (2007_007763, Tom_Cruise, bald_guys): the decoders upsample chroma differently.
JPEG_GRAY_DIFF = {
    "2007_007763.jpg": (6, 0.1875, 33277),
    "2008_001322.jpg": (1, 0.00001, 1),
    "Tom_Cruise_avp_2014_4.jpg": (4, 0.1163, 52088),
    "bald_guys.jpg": (9, 0.1321, 393463),
    "dogs.jpg": (1, 0.00001, 5),
}  # every other shared JPEG decodes identically


def _write_png(path: Path, pixels: np.ndarray, color_type: int, bit_depth: int = 8) -> None:
    """A minimal PNG writer (OpenCV cannot write grey+alpha PNGs)."""
    h, w = pixels.shape[:2]
    dtype = ">u2" if bit_depth == 16 else np.uint8
    rows = pixels.astype(dtype).reshape(h, -1)
    raw = b"".join(b"\x00" + rows[y].tobytes() for y in range(h))

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))

    ihdr = struct.pack(">IIBBBBB", w, h, bit_depth, color_type, 0, 0, 0)
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(raw))
        + chunk(b"IEND", b"")
    )


# ----------------------------------------------------------------------------- samples


def test_box_conversions_use_dlibs_inclusive_convention():
    assert box_from_xywh(194, 90, 37, 37) == (194, 90, 230, 126)
    assert box_to_xywh((194, 90, 230, 126)) == (194, 90, 37, 37)
    assert box_to_xywh(box_from_xywh(-3, 5, 1, 2)) == (-3, 5, 1, 2)
    with pytest.raises(ValueError):
        box_from_xywh(1.5, 0, 3, 3)


def test_box_around_points_rounds_outward_and_skips_nan():
    pts = np.array([[1.2, 7.9], [np.nan, np.nan], [4.0, 2.1], [-0.5, 3.0]])
    assert box_around_points(pts) == (-1, 2, 4, 8)
    with pytest.raises(ValueError):
        box_around_points(np.full((3, 2), np.nan))


def test_face_sample_normalises_and_is_immutable(tmp_path):
    lm = [[1, 2], [np.nan, 5.0], [3, 4]]
    s = FaceSample(str(tmp_path / "a.jpg"), (1, 2, 3, 4), lm)
    assert isinstance(s.image_path, Path)
    assert s.landmarks.dtype == np.float64 and s.landmarks.shape == (3, 2)
    assert np.isnan(s.landmarks[1]).all()  # a half-NaN row becomes a fully missing part
    assert s.present.tolist() == [True, False, True]
    assert s.num_parts == 3
    with pytest.raises(ValueError):
        s.landmarks[0, 0] = 9.0
    with pytest.raises(AttributeError):
        s.box = (0, 0, 1, 1)
    same = FaceSample(tmp_path / "a.jpg", (1, 2, 3, 4), np.array(lm, float))
    assert s == same  # NaN rows compare equal
    assert s != FaceSample(tmp_path / "a.jpg", (1, 2, 3, 4), [[1, 2], [0, 5], [3, 4]])
    assert s != FaceSample(tmp_path / "a.jpg", (1, 2, 3, 4), None)
    with pytest.raises(ValueError, match="shape"):
        FaceSample(tmp_path / "a.jpg", (1, 2, 3, 4), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="4 values"):
        FaceSample(tmp_path / "a.jpg", (1, 2, 3), None)


def test_group_by_image_keeps_first_seen_order():
    a, b, c = Path("a.jpg"), Path("b.jpg"), Path("c.jpg")
    samples = [FaceSample(p, (0, 0, k, k)) for k, p in enumerate([b, a, b, c, a])]
    groups = group_by_image(samples)
    assert [p for p, _ in groups] == [b, a, c]
    assert [[s.box[2] for s in g] for _, g in groups] == [[0, 2], [1, 4], [3]]


# ----------------------------------------------------------------------------- images


@pytest.fixture(scope="module")
def dlib_images(dlib_faces):
    dlib = pytest.importorskip("dlib")
    return {
        name: (
            dlib.load_grayscale_image(str(dlib_faces / name)),
            dlib.load_rgb_image(str(dlib_faces / name)),
        )
        for name in JPEGS
    }


def test_to_gray_is_the_integer_channel_mean():
    px = np.array([[[1, 1, 2], [255, 255, 254], [0, 0, 2], [10, 200, 30]]], dtype=np.uint8)
    assert to_gray(px).tolist() == [[1, 254, 0, 80]]  # luma would give 1, 255, 0, 126
    assert np.array_equal(to_gray(px[:, :, ::-1]), to_gray(px))  # RGB and BGR agree
    rgba = np.array([[[90, 90, 90, 255], [90, 90, 90, 128], [90, 90, 90, 0]]], dtype=np.uint8)
    assert to_gray(rgba).tolist() == [[90, 45, 0]]  # 90 * 128 // 255 = 45
    assert to_rgb(rgba)[0, :, 0].tolist() == [90, 45, 0]  # (90 * 128) >> 8 = 45
    g = np.arange(6, dtype=np.uint8).reshape(2, 3)
    assert np.array_equal(to_gray(g), g) and to_gray(g) is not g
    assert np.array_equal(to_rgb(g)[:, :, 2], g)
    with pytest.raises(DatasetError, match="uint8"):
        to_gray(np.zeros((2, 2, 3), np.float32))
    with pytest.raises(DatasetError, match="shape"):
        to_gray(np.zeros((2, 2, 2), np.uint8))


def test_dlib_gray_rule_is_exactly_the_integer_mean(dlib_images):
    """dlib's grey image is (r + g + b) // 3 of its own RGB decode, on every shared JPEG."""
    for name, (gray, rgb) in dlib_images.items():
        assert np.array_equal(to_gray(rgb), gray), name


def test_load_gray_matches_dlib_within_measured_jpeg_decoder_difference(dlib_faces, dlib_images):
    exact = 0
    for name, (dlib_gray, _) in dlib_images.items():
        ours = load_gray(dlib_faces / name)
        assert ours.dtype == np.uint8 and ours.shape == dlib_gray.shape, name
        diff = np.abs(ours.astype(np.int16) - dlib_gray.astype(np.int16))
        if name not in JPEG_GRAY_DIFF:
            assert diff.max() == 0, name
            exact += 1
            continue
        max_diff, mean_diff, n_diff = JPEG_GRAY_DIFF[name]
        assert diff.max() <= max_diff, (name, diff.max())
        assert diff.mean() <= mean_diff * 1.05 + 1e-5, (name, diff.mean())
        assert np.count_nonzero(diff) <= n_diff * 1.05, (name, np.count_nonzero(diff))
    assert exact == 7


def test_load_rgb_matches_dlib_on_444_jpegs(dlib_faces, dlib_images):
    for name in [
        "2008_001009.jpg",
        "2008_002079.jpg",
        "2008_002470.jpg",
        "2008_004176.jpg",
        "2009_004587.jpg",
    ]:
        assert np.array_equal(load_rgb(dlib_faces / name), dlib_images[name][1]), name
    ours = load_rgb(dlib_faces / "2008_002506.jpg").astype(int)
    assert np.abs(ours - dlib_images["2008_002506.jpg"][1]).max() == 1


def test_png_variants_match_dlib_exactly(tmp_path):
    """Alpha, grey, grey+alpha and 16-bit PNGs: OpenCV decodes PNG like dlib, our rules match."""
    dlib = pytest.importorskip("dlib")
    rng = np.random.default_rng(7)
    cases = {}
    bgra = rng.integers(0, 256, (23, 31, 4), dtype=np.uint8)
    bgra[0, :, 3], bgra[1, :, 3] = 255, 0
    cv2.imwrite(str(tmp_path / "rgba.png"), bgra)
    cv2.imwrite(str(tmp_path / "gray.png"), rng.integers(0, 256, (23, 31), dtype=np.uint8))
    cv2.imwrite(str(tmp_path / "gray16.png"), rng.integers(0, 700, (23, 31), dtype=np.uint16))
    cv2.imwrite(str(tmp_path / "rgb16.png"), rng.integers(0, 65536, (23, 31, 3), dtype=np.uint16))
    bgra16 = rng.integers(0, 65536, (23, 31, 4), dtype=np.uint16)
    bgra16[::3, :, 3] = 255
    cv2.imwrite(str(tmp_path / "rgba16.png"), bgra16)
    _write_png(tmp_path / "ga.png", rng.integers(0, 256, (23, 31, 2)), color_type=4)
    _write_png(tmp_path / "ga16.png", rng.integers(0, 600, (23, 31, 2)), color_type=4, bit_depth=16)
    for name in [
        "rgba.png",
        "gray.png",
        "gray16.png",
        "rgb16.png",
        "rgba16.png",
        "ga.png",
        "ga16.png",
    ]:
        p = str(tmp_path / name)
        cases[name] = (
            np.array_equal(load_gray(p), dlib.load_grayscale_image(p)),
            np.array_equal(load_rgb(p), dlib.load_rgb_image(p)),
        )
    assert cases == {k: (True, True) for k in cases}


def test_image_errors_name_the_file(tmp_path):
    with pytest.raises(DatasetError, match=r"not found: .*nope\.jpg"):
        load_gray(tmp_path / "nope.jpg")
    (tmp_path / "empty.png").write_bytes(b"")
    with pytest.raises(DatasetError, match=r"empty: .*empty\.png"):
        load_rgb(tmp_path / "empty.png")
    (tmp_path / "junk.jpg").write_bytes(b"this is not a jpeg" * 10)
    with pytest.raises(DatasetError, match=r"cannot decode image .*junk\.jpg"):
        load_gray(tmp_path / "junk.jpg")
    with pytest.raises(DatasetError, match="cannot read image"):
        load_gray(tmp_path)  # a folder


# ----------------------------------------------------------------------------- imglab


def test_load_imglab_shared_files(dlib_faces):
    train = load_imglab(dlib_faces / "training_with_face_landmarks.xml", expected_parts=68)
    test = load_imglab(dlib_faces / "testing_with_face_landmarks.xml", expected_parts=68)
    assert (len(train), len(test)) == (18, 25)
    first = train[0]
    assert first.image_path == dlib_faces / "2007_007763.jpg"
    assert first.box == (194, 90, 230, 126)  # top=90 left=194 width=37 height=37
    assert first.landmarks.shape == (68, 2) and not first.ignore
    assert first.landmarks[0].tolist() == [201, 107] and first.landmarks[1].tolist() == [201, 110]
    assert all(s.present.all() for s in train + test)
    boxes_only = load_imglab(dlib_faces / "training.xml")
    assert len(boxes_only) == 18 and all(s.landmarks is None for s in boxes_only)
    assert boxes_only[0].box == (194, 90, 230, 126)


def test_load_imglab_agrees_with_dlib_metadata_loader(dlib_faces):
    dlib = pytest.importorskip("dlib")
    xml = dlib_faces / "testing_with_face_landmarks.xml"
    ours = load_imglab(xml)
    meta = dlib.image_dataset_metadata.load_image_dataset_metadata(str(xml))
    theirs = [(im.filename, b) for im in meta.images for b in im.boxes]
    assert len(theirs) == len(ours)
    for s, (fname, b) in zip(ours, theirs):
        assert s.image_path.name == fname
        r = b.rect
        assert s.box == (r.left(), r.top(), r.right(), r.bottom())
        pts = {k: (b.parts[k].x, b.parts[k].y) for k in b.parts}
        assert [tuple(s.landmarks[int(k)]) for k in sorted(pts)] == [pts[k] for k in sorted(pts)]


def _make_dataset(tmp_path: Path, body: str, images=("a.jpg",)) -> Path:
    for name in images:
        p = tmp_path / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"\xff\xd8placeholder")
    xml = tmp_path / "set.xml"
    xml.write_text(f"<?xml version='1.0'?>\n<dataset>\n<images>\n{body}\n</images>\n</dataset>\n")
    return xml


def test_part_names_are_sorted_as_strings_and_missing_parts_are_nan(tmp_path):
    xml = _make_dataset(
        tmp_path,
        """
  <image file='a.jpg'>
    <box top='0' left='0' width='10' height='10'>
      <part name='9' x='9' y='90'/><part name='10' x='10' y='100'/><part name='b' x='2' y='20'/>
    </box>
    <box top='5' left='6' width='7' height='8' ignore='1'>
      <part name='a' x='1' y='10'/>
    </box>
    <box top='1' left='1' width='3' height='3'/>
  </image>""",
    )
    s = load_imglab(xml)
    # names sorted lexicographically: '10' < '9' < 'a' < 'b'
    assert s[0].landmarks[:, 0].tolist()[:2] == [10, 9]
    assert np.isnan(s[0].landmarks[2]).all() and s[0].landmarks[3].tolist() == [2, 20]
    assert (
        s[1].ignore
        and s[1].box == (6, 5, 12, 12)
        and s[1].present.tolist() == [False, False, True, False]
    )
    assert not s[2].present.any() and s[2].landmarks.shape == (4, 2)
    assert [x.image_path for x in s] == [tmp_path / "a.jpg"] * 3
    with pytest.raises(DatasetError, match="4 distinct part names, expected 3"):
        load_imglab(xml, expected_parts=3)
    with pytest.raises(
        DatasetError, match=r"set\.xml:6: box 0 of image 'a\.jpg': has 3 parts, expected 4"
    ):
        load_imglab(xml, expected_parts=4)


@pytest.mark.parametrize(
    "body, message",
    [
        (
            "<image file='a.jpg'><box top='0' left='0' width='5' height='5'></image>",
            r"set\.xml:4: malformed XML \(mismatched tag",
        ),
        (
            "<image file='a.jpg'><box top='1.5' left='0' width='5' height='5'/></image>",
            r"set\.xml:4: box 0 of image 'a\.jpg': attribute top='1\.5' is not an integer",
        ),
        (
            "<image file='a.jpg'><box top='0' left='0' width='5'/></image>",
            r"box 0 of image 'a\.jpg': missing attribute 'height'",
        ),
        (
            "<image file='a.jpg'><box top='0' left='0' width='5' height='-5'/></image>",
            "negative width or height",
        ),
        (
            "<image file='a.jpg'><box top='0' left='0' width='5' height='5' ignore='yes'/></image>",
            "ignore='yes' must be 0 or 1",
        ),
        (
            "<image file='a.jpg'><box top='0' left='0' width='5' height='5'>"
            "<part name='00' x='1' y='q'/></box></image>",
            r"part '00' of box 0 of image 'a\.jpg': attribute y='q' is not an integer",
        ),
        (
            "<image file='a.jpg'><box top='0' left='0' width='5' height='5'>"
            "<part name='00' x='1' y='1'/><part name='00' x='2' y='2'/></box></image>",
            "duplicate part name",
        ),
        (
            "<image file='missing.jpg'><box top='0' left='0' width='5' height='5'/></image>",
            r"image 'missing\.jpg': image file not found: .*missing\.jpg",
        ),
        (
            "<image file='../a.jpg'><box top='0' left='0' width='5' height='5'/></image>",
            r"image path '\.\./a\.jpg' leaves the dataset folder",
        ),
        (
            "<image file='/etc/passwd'><box top='0' left='0' width='5' height='5'/></image>",
            "leaves the dataset folder",
        ),
        ("<image><box top='0' left='0' width='5' height='5'/></image>", "missing attribute 'file'"),
    ],
)
def test_bad_imglab_files_are_reported(tmp_path, body, message):
    xml = _make_dataset(tmp_path, body)
    with pytest.raises(DatasetError, match=message):
        load_imglab(xml)


def test_imglab_refuses_doctype_and_entities(tmp_path):
    (tmp_path / "a.jpg").write_bytes(b"x")
    xml = tmp_path / "bomb.xml"
    xml.write_text(
        "<?xml version='1.0'?>\n<!DOCTYPE dataset [<!ENTITY lol 'lol'>]>\n"
        "<dataset><name>&lol;</name><images/></dataset>\n"
    )
    with pytest.raises(DatasetError, match=r"bomb\.xml:2: DOCTYPE declarations are not allowed"):
        load_imglab(xml)
    xml.write_text("<dataset><name>&lol;</name></dataset>")
    with pytest.raises(DatasetError, match="malformed XML .undefined entity"):
        load_imglab(xml)
    xml.write_text("<images/>")
    with pytest.raises(DatasetError, match="root element is <images>"):
        load_imglab(xml)
    with pytest.raises(DatasetError, match="dataset file not found"):
        load_imglab(tmp_path / "none.xml")


def test_allow_outside_accepts_escaping_paths(tmp_path):
    (tmp_path / "outside.jpg").write_bytes(b"x")
    sub = tmp_path / "sub"
    sub.mkdir()
    xml = _make_dataset(
        sub, "<image file='../outside.jpg'><box top='0' left='0' width='5' height='5'/></image>", ()
    )
    with pytest.raises(DatasetError, match="leaves the dataset folder"):
        load_imglab(xml)
    s = load_imglab(xml, allow_outside=True)
    assert s[0].image_path == tmp_path / "outside.jpg"
    inside = _make_dataset(
        sub,
        "<image file='x/../b.jpg'><box top='0' left='0' width='5' height='5'/></image>",
        ("b.jpg",),
    )
    assert load_imglab(inside)[0].image_path == sub / "b.jpg"  # '..' that stays inside is fine


def test_save_imglab_round_trips_and_dlib_reads_it(tmp_path, dlib_faces):
    dlib = pytest.importorskip("dlib")
    (tmp_path / "imgs").mkdir()
    for name in ["2008_002470.jpg", "2008_002506.jpg"]:
        shutil.copy(dlib_faces / name, tmp_path / "imgs" / name)
    a, b = tmp_path / "imgs" / "2008_002470.jpg", tmp_path / "imgs" / "2008_002506.jpg"
    lm = np.arange(136, dtype=float).reshape(68, 2)
    lm2 = lm.copy()
    lm2[5] = np.nan
    lm2[6] = (1.5, -0.5)  # rounds like dlib: floor(v + 0.5)
    samples = [
        FaceSample(a, (10, 20, 59, 79), lm),
        FaceSample(b, (0, 0, 9, 9), None, ignore=True),
        FaceSample(a, (-5, 3, 4, 12), lm2),
    ]
    xml = save_imglab(samples, tmp_path / "out.xml", name="My <faces>")
    text = xml.read_text()
    assert "file='imgs/2008_002470.jpg'" in text and text.count("<image ") == 2
    assert "<part name='00' x='0' y='1'/>" in text and text.count("<part name='05'") == 1
    assert "<name>My &lt;faces&gt;</name>" in text and "ignore='1'" in text
    back = load_imglab(xml, expected_parts=None)
    assert [s.image_path for s in back] == [a, a, b]  # grouped by image
    assert back[0] == samples[0] and back[1].box == samples[2].box
    assert back[1].landmarks[6].tolist() == [2.0, 0.0] and np.isnan(back[1].landmarks[5]).all()
    assert back[2].ignore and not back[2].present.any() and back[2].box == samples[1].box
    meta = dlib.image_dataset_metadata.load_image_dataset_metadata(str(xml))
    assert [im.filename for im in meta.images] == ["imgs/2008_002470.jpg", "imgs/2008_002506.jpg"]
    box = meta.images[0].boxes[1]
    assert (box.rect.left(), box.rect.top(), box.rect.right(), box.rect.bottom()) == (-5, 3, 4, 12)
    assert len(box.parts) == 67 and (box.parts["06"].x, box.parts["06"].y) == (2, 0)
    assert meta.images[1].boxes[0].ignore
    # images outside the XML's folder are written as absolute paths
    out2 = save_imglab(samples[:1], tmp_path / "deeper" / "o.xml")
    assert f"file='{a}'" in out2.read_text()
    assert load_imglab(out2, allow_outside=True) == samples[:1]
    assert not [p for p in tmp_path.rglob("*.tmp")]


# ----------------------------------------------------------------------------- pts


def _pts(path: Path, points, n=None, tail="}\n") -> Path:
    n = len(points) if n is None else n
    body = "".join(f"{x} {y}\n" for x, y in points)
    path.write_text(f"version: 1\nn_points:  {n}\n{{\n{body}{tail}")
    return path


def test_load_pts_one_based_and_box(tmp_path):
    (tmp_path / "face.png").write_bytes(b"x")
    p = _pts(tmp_path / "face.pts", [(1.0, 1.0), (10.5, 20.25), (4, 30.0)])
    s = load_pts(p)
    assert s.image_path == tmp_path / "face.png"
    assert s.landmarks.tolist() == [[0.0, 0.0], [9.5, 19.25], [3.0, 29.0]]
    assert s.box == (0, 0, 10, 29)  # bounding box rounded outward
    s0 = load_pts(p, one_based=False, image_path=tmp_path / "face.png")
    assert s0.landmarks.tolist() == [[1.0, 1.0], [10.5, 20.25], [4.0, 30.0]] and s0.box == (
        1,
        1,
        11,
        30,
    )
    (tmp_path / "face.jpg").write_bytes(b"x")
    assert load_pts(p).image_path == tmp_path / "face.jpg"  # .jpg is tried first


def test_load_pts_dir(tmp_path):
    for name in ["b", "a", "c"]:
        (tmp_path / f"{name}.jpg").write_bytes(b"x")
        _pts(tmp_path / f"{name}.pts", [(1, 2), (3, 4)])
    (tmp_path / "notes.txt").write_text("x")
    assert [s.image_path.name for s in load_pts_dir(tmp_path)] == ["a.jpg", "b.jpg", "c.jpg"]
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DatasetError, match="no .pts files"):
        load_pts_dir(empty)
    with pytest.raises(DatasetError, match="not a folder"):
        load_pts_dir(tmp_path / "nothing")


@pytest.mark.parametrize(
    "content, message",
    [
        ("version: 1\nn_points: 3\n{\n1 2\n3 4\n}\n", "n_points: 3 but 2 points are listed"),
        ("version: 1\nn_points: 2\n{\n1 2\n3 4\n", r"missing '\}'"),
        (
            "version: 1\nn_points: 2\n{\n1 2\n3 x\n}\n",
            r"x\.pts:5: coordinates '3 x' are not numbers",
        ),
        ("version: 1\nn_points: 2\n{\n1 2\n3 4 5\n}\n", r"x\.pts:5: expected 'x y'"),
        ("version: 1\nn_points: 2\n{\n1 2\nnan 4\n}\n", "not finite"),
        ("version: 1\nn_points: 2\n1 2\n3 4\n}\n", r"x\.pts:3: expected a 'key: value' header"),
        ("version: 1\n{\n1 2\n}\n", "no 'n_points'"),
        ("version: 2\nn_points: 1\n{\n1 2\n}\n", "unsupported pts version '2'"),
        ("version: 1\nn_points: two\n{\n1 2\n}\n", "n_points 'two' is not an integer"),
        ("version: 1\nn_points: 1\n{\n1 2\n}\nextra\n", r"x\.pts:6: unexpected text after"),
        ("version: 1\nn_points: 1\n", "no '{' line"),
    ],
)
def test_corrupt_pts_files_are_reported(tmp_path, content, message):
    (tmp_path / "x.jpg").write_bytes(b"x")
    (tmp_path / "x.pts").write_text(content)
    with pytest.raises(DatasetError, match=message):
        load_pts(tmp_path / "x.pts")


def test_pts_missing_files(tmp_path):
    p = _pts(tmp_path / "lonely.pts", [(1, 2)])
    with pytest.raises(DatasetError, match=r"no image found beside .*lonely\.jpg"):
        load_pts(p)
    with pytest.raises(DatasetError, match="image file not found"):
        load_pts(p, image_path=tmp_path / "x.jpg")
    with pytest.raises(DatasetError, match="landmark file not found"):
        load_pts(tmp_path / "none.pts")
    (tmp_path / "bin.pts").write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(DatasetError, match="invalid UTF-8"):
        load_pts(tmp_path / "bin.pts")


# ----------------------------------------------------------------------------- ljson


def test_load_ljson_versions_swap_y_x(tmp_path):
    (tmp_path / "f.jpg").write_bytes(b"x")
    pts_yx = [[20.0, 10.0], [None, None], [40.5, 30.0]]
    v2 = {"version": 2, "labels": [], "landmarks": {"points": pts_yx, "connectivity": []}}
    (tmp_path / "f.ljson").write_text(json.dumps(v2))
    s = load_ljson(tmp_path / "f.ljson")
    assert s.image_path == tmp_path / "f.jpg"
    assert s.landmarks[0].tolist() == [10.0, 20.0] and s.landmarks[2].tolist() == [30.0, 40.5]
    assert np.isnan(s.landmarks[1]).all() and s.box == (10, 20, 30, 41)
    v3 = {"version": 3, "groups": {"LJSON": {"landmarks": {"points": pts_yx}, "labels": []}}}
    (tmp_path / "g.ljson").write_text(json.dumps(v3))
    assert load_ljson(tmp_path / "g.ljson", image_path=tmp_path / "f.jpg") == s
    v3["groups"]["other"] = {"landmarks": {"points": [[1, 2]]}}
    (tmp_path / "g.ljson").write_text(json.dumps(v3))
    with pytest.raises(DatasetError, match=r"has groups \['LJSON', 'other'\]; pass group="):
        load_ljson(tmp_path / "g.ljson", image_path=tmp_path / "f.jpg")
    t = load_ljson(tmp_path / "g.ljson", image_path=tmp_path / "f.jpg", group="other")
    assert t.landmarks.tolist() == [[2.0, 1.0]]
    v1 = {
        "version": 1,
        "groups": [
            {"label": "a", "landmarks": [{"point": [20, 10]}]},
            {"label": "b", "landmarks": [{"point": [None, None]}, {"point": [40.5, 30]}]},
        ],
    }
    (tmp_path / "f.ljson").write_text(json.dumps(v1))
    assert load_ljson(tmp_path / "f.ljson") == s


@pytest.mark.parametrize(
    "content, message",
    [
        ('{"version": 2, "landmarks": {"points": [[1, 2]]', r"bad\.ljson:1: invalid JSON"),
        ('{"version": 2, "landmarks": {}}', "missing key 'points' in 'landmarks'"),
        ('{"landmarks": {"points": [[1, 2]]}}', "missing key 'version'"),
        (
            '{"version": 2, "landmarks": {"points": [[1, 2, 3]]}}',
            r"point 0 of landmarks\.points must be a \[y, x\] pair, got 3 values",
        ),
        ('{"version": 2, "landmarks": {"points": []}}', "must be a non-empty list"),
        ('{"version": 2, "landmarks": {"points": [[1, "a"]]}}', "non-numeric coordinates"),
        ('{"version": 2, "landmarks": {"points": [[null, null]]}}', "every landmark is missing"),
        ('{"version": 7}', "unsupported ljson version 7"),
        (
            '{"version": 3, "groups": {"g": {"landmarks": {"pts": []}}}}',
            r"missing key 'points' in groups\.g\.landmarks",
        ),
        ("[1, 2]", "the top-level object is not a JSON object"),
    ],
)
def test_corrupt_ljson_files_are_reported(tmp_path, content, message):
    (tmp_path / "bad.jpg").write_bytes(b"x")
    (tmp_path / "bad.ljson").write_text(content)
    with pytest.raises(DatasetError, match=message):
        load_ljson(tmp_path / "bad.ljson")
