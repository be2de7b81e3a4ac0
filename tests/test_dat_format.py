"""dlib .dat format: byte-identical round trips, dlib loads what we write, bad files fail
cleanly."""

import numpy as np
import pytest

from hwcodesign.errors import ModelFormatError
from hwcodesign.ert import dat_format, decode_dat, encode_dat, load_dat, random_model, save_dat

dlib = pytest.importorskip("dlib", reason="dlib-bin is the reference; install the test extra")


@pytest.mark.parametrize("name", ["shape_predictor_5_face_landmarks.dat",
                                  "shape_predictor_68_face_landmarks.dat"])
def test_dlib_models_round_trip_byte_identical(dlib_model_path, name, tmp_path):
    path = dlib_model_path(name)
    model = load_dat(path)
    assert model.n_cascades == 15
    assert all(c.n_trees == 500 and c.depth == 4 for c in model.cascades)
    out = tmp_path / "copy.dat"
    save_dat(model, out)
    assert out.read_bytes() == path.read_bytes()


def test_model_we_write_loads_in_dlib_and_predicts_identically(dlib_model_path, tmp_path):
    model = load_dat(dlib_model_path("shape_predictor_5_face_landmarks.dat"))
    # a different model than dlib's file: 3 cascades of 40 trees, leaves scaled
    model.cascades = model.cascades[:3]
    for c in model.cascades:
        c.split_idx, c.split_thresh, c.leaves = c.split_idx[:40], c.split_thresh[:40], \
            c.leaves[:40] * np.float32(3)
    path = tmp_path / "small.dat"
    save_dat(model, path)
    ours = load_dat(path)
    for a, b in zip(model.cascades, ours.cascades):
        assert np.array_equal(a.leaves, b.leaves) and np.array_equal(a.split_idx, b.split_idx)
    sp = dlib.shape_predictor(str(path))
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (200, 240), dtype=np.uint8)
    from hwcodesign.ert import ShapePredictor
    pred = np.floor(ShapePredictor(ours).predict(image, [(30, 40, 150, 160)]) + 0.5)
    det = sp(image, dlib.rectangle(30, 40, 150, 160))
    assert pred[0].tolist() == [[det.part(k).x, det.part(k).y] for k in range(det.num_parts)]


def test_c_and_python_tokenizers_agree(dlib_model_path, native_helper):
    assert dat_format._c_tokenize is native_helper.tokenize
    data = dlib_model_path("shape_predictor_5_face_landmarks.dat").read_bytes()
    c_values, c_lengths = dat_format._tokenize(data, 2)  # after the 2-byte version token
    # the Python twin is slow: compare on a prefix cut at a token boundary
    k = 100_000
    cut = 2 + int(c_lengths[:k].sum(dtype=np.int64))
    py_values, py_lengths = dat_format._py_tokenize(data[:cut], 2)
    assert np.array_equal(c_values[:k], py_values) and np.array_equal(c_lengths[:k], py_lengths)


def test_integer_encoding_matches_numpy_twin_and_decodes_back(native_helper):
    assert dat_format._c_encode is native_helper.encode  # the C encoder is the one compared
    v = np.array([0, 1, -1, 127, 128, 255, 256, -256, 65535, -65536, 2**31, 2**62, 2**63 - 1,
                  -(2**63 - 1)], dtype=np.int64)
    v = np.concatenate([v, np.random.default_rng(0).integers(-2**40, 2**40, 5000)])
    data = dat_format.encode_ints(v)
    assert data == dat_format._np_encode_ints(v)
    # dlib's token for zero is one magnitude byte; 256 takes two
    assert dat_format.encode_ints(np.array([0, 256, -1])) == bytes([1, 0, 2, 0, 1, 0x81, 1])
    assert np.array_equal(dat_format._py_tokenize(data)[0], v)


def test_float_encoding_round_trips_specials_and_subnormals():
    x = np.array([0.0, -0.5, 1.0, 3.1415927, np.finfo(np.float32).max,
                  np.finfo(np.float32).tiny, 1e-45, -1e-40, np.inf, -np.inf, np.nan], np.float32)
    pairs = dat_format.encode_floats(x)
    back = dat_format._decode_floats(pairs[:, 0], pairs[:, 1])
    assert np.array_equal(back, x, equal_nan=True)
    # dlib's canonical forms: 1.0 = 2^23 * 2^-23 with zero bytes shifted off -> (128, -7)
    assert pairs[2].tolist() == [128, -7]
    assert pairs[0].tolist() == [0, 40]  # zero: 8 shifts of the empty mantissa
    assert pairs[8, 1] == 32000 and pairs[9, 1] == 32001 and pairs[10, 1] == 32002


@pytest.mark.parametrize("landmarks,depths", [(1, [1]), (7, [2, 5, 3]), (68, [4, 4])])
def test_random_models_round_trip(landmarks, depths, tmp_path):
    model = random_model(landmarks, n_landmarks=landmarks, n_cascades=len(depths),
                         depths=depths, n_trees=6, pool_size=33)
    data = encode_dat(model)
    again = decode_dat(data)
    assert encode_dat(again) == data
    assert [c.depth for c in again.cascades] == depths


# ----------------------------------------------------------------------------- bad files

def _error(data: bytes) -> str:
    with pytest.raises(ModelFormatError) as info:
        decode_dat(data, "bad.dat")
    return str(info.value)


def test_wrong_files_are_refused_with_a_reason(dlib_model_path):
    assert "empty" in _error(b"")
    assert "not a dlib shape_predictor" in _error(b"hello, this is text\n")
    assert "version field is 2" in _error(bytes([1, 2]) + encode_dat(random_model())[2:])
    for other, tag in (("mmod_human_face_detector.dat", "loss_mmod_"),
                       ("dlib_face_recognition_resnet_model_v1.dat", "loss_metric_")):
        message = _error(dlib_model_path(other).read_bytes())
        assert "not a dlib shape_predictor" in message and tag in message


def test_absurd_lengths_and_trailing_bytes(tmp_path):
    good = encode_dat(random_model(3))
    tokens = dat_format._py_tokenize(good)[0]
    # the cascade count sits after version, (-rows, -cols) and 2N floats
    k = 3 + 2 * 10
    for absurd in (2**40, 2**62):
        bad = tokens.copy()
        bad[k] = absurd
        message = _error(dat_format.encode_ints(bad))
        assert "cascade count" in message and "rest of the file" in message
    assert "unexpected numbers after the end" in _error(good + dat_format.encode_ints(
        np.array([5])))
    with pytest.raises(ModelFormatError, match="cannot read"):
        load_dat(tmp_path / "missing.dat")


def test_fuzz_truncations_and_byte_flips():
    """Every truncation and many random byte flips give ModelFormatError or a valid model."""
    model = random_model(11, n_landmarks=4, n_cascades=2, n_trees=3, depth=2, pool_size=6)
    good = encode_dat(model)
    for cut in range(len(good)):
        with pytest.raises(ModelFormatError):
            decode_dat(good[:cut], "cut.dat")
    rng = np.random.default_rng(5)
    outcomes = {"error": 0, "model": 0}
    for _ in range(3000):
        data = bytearray(good)
        for pos in rng.integers(0, len(data), rng.integers(1, 4)):
            data[pos] = rng.integers(0, 256)
        try:
            decoded = decode_dat(bytes(data), "flip.dat")
        except ModelFormatError as exc:
            assert str(exc).startswith("flip.dat: ")
            outcomes["error"] += 1
        else:
            decoded.validate()
            outcomes["model"] += 1
    assert outcomes["error"] > 100 and outcomes["model"] > 100
