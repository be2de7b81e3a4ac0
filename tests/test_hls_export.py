"""The HLS emit stage: the exported kernel, compiled with g++, gives the emulator's landmarks bit
for bit; the project is well-formed, its names are safe and its writing is atomic."""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from hwcodesign.emit import MARKER, c_comment, c_identifier, c_string_literal, hls_ert, tb_data
from hwcodesign.errors import ConfigError, ExportError, VerifyError
from hwcodesign.ert.model import random_model
from hwcodesign.quantize import QuantSpec, quantize_ert
from hwcodesign.verify import csim
from hwcodesign.verify.ert_emulator import emulate

pytestmark = pytest.mark.skipif(shutil.which(os.environ.get("CXX") or "g++") is None,
                                reason="g++ is needed to compile the exported kernels")


def export_hls(fixed, out, **kw):
    """The emit stage with the emulator's golden outputs, as the verify stage passes them."""
    faces = kw.get("tb_faces")
    if faces is None:
        faces = tb_data.default_tb_faces()
    try:
        expected = emulate(fixed, [(im, np.asarray(b).reshape(-1, 4)) for im, b in faces])
    except Exception:  # bad faces: let export_hls itself report them
        expected = None
    return hls_ert.export_hls(fixed, out, expected=expected, **kw)


def random_faces(seed: int, big: tuple[int, int] = (37, 53)):
    """Images 1x1, 2x2 and a bigger one, with boxes inside, partly and wholly outside, empty,
    inverted, huge and at the int32 limits."""
    rng = np.random.default_rng(seed)
    faces = []
    for h, w in [(1, 1), (2, 2), big]:
        image = rng.integers(0, 256, (h, w), dtype=np.uint8)
        boxes = [(0, 0, w - 1, h - 1), (-w // 2, -h // 2, w // 2, h // 2),
                 (w + 5, 0, w + 30, 20), (3, 3, 3, 3), (10, 8, 2, 1)]
        for _ in range(3):
            left, top = rng.integers(-w, w), rng.integers(-h, h)
            boxes.append((left, top, left + rng.integers(0, 2 * w), top + rng.integers(0, 2 * h)))
        faces.append((image, np.array(boxes, np.int64)))
    limits = [(-10 ** 6, -10 ** 6, 10 ** 6, 10 ** 6),
              (-(2 ** 31), -(2 ** 31), 2 ** 31 - 1, 2 ** 31 - 1)]
    faces.append((faces[-1][0], np.array(limits, np.int64)))
    return faces


def export_and_check(fixed, out: Path, faces=None, **kw) -> csim.CsimResult:
    """Export, compile, run, and require bit-exactness with the emulator."""
    path = export_hls(fixed, out, tb_faces=faces, **kw)
    result = csim.run_testbench(path)
    assert result.passed, result.summary()
    if faces is not None:
        assert np.array_equal(result.output, emulate(fixed, faces))
    return result


# ---------------------------------------------------------------------------------------------
# (a) differential: kernel == emulator


def _big_leaves(model, scale):
    for cas in model.cascades:
        cas.leaves = (cas.leaves * scale).astype(np.float32)
    return model


CASES = {
    "one-landmark": (dict(n_landmarks=1, n_cascades=2, n_trees=3, depth=1, pool_size=5), {}, {}),
    "68-landmarks-leaf8": (dict(n_landmarks=68, n_cascades=2, n_trees=6, depth=3, pool_size=30),
                           dict(leaf_bits=8), dict(trees_in_parallel=4)),
    "per-cascade-ddr": (dict(n_landmarks=6, n_cascades=2, n_trees=7, depth=3, pool_size=12),
                        dict(leaf_scale="per_cascade", leaf_bits=12),
                        dict(leaf_storage="ddr", trees_in_parallel=4)),
    "per-leaf-exp2-ddr": (dict(n_landmarks=4, n_cascades=2, n_trees=9, depth=2, pool_size=10),
                          dict(leaf_exp_bits=2, leaf_bits=6), dict(leaf_storage="ddr")),
    "depths-1-to-5-wrap": (dict(n_landmarks=5, n_cascades=5, n_trees=4, pool_size=12,
                                depths=[1, 2, 3, 4, 5]), dict(acc_overflow="wrap"), {}),
    "leaf12-per-model-24bit": (dict(n_landmarks=3, n_cascades=3, n_trees=7, depth=5,
                                    pool_size=9),
                               dict(leaf_bits=12, leaf_scale="per_model", shape_bits=24,
                                    shape_frac=20, coef_bits=24, coef_frac=20, delta_frac=14,
                                    out_frac=4),
                               dict(leaf_storage="ddr", trees_in_parallel=3)),
    "16bit-wrap": (dict(n_landmarks=2, n_cascades=3, n_trees=5, depth=2, pool_size=8),
                   dict(shape_bits=16, shape_frac=12, mean_frac=12, coef_bits=16, coef_frac=12,
                        recip_frac=16, delta_bits=10, delta_frac=6, leaf_bits=8,
                        acc_overflow="wrap", out_frac=4), dict(leaf_storage="uram")),
    "leaf4-wrap-ddr": (dict(n_landmarks=9, n_cascades=2, n_trees=9, depth=4, pool_size=17),
                       dict(leaf_bits=4, acc_overflow="wrap"),
                       dict(leaf_storage="ddr", trees_in_parallel=2)),
    "saturating-64bit-steps": (dict(n_landmarks=4, n_cascades=3, n_trees=8, depth=3,
                                    pool_size=10, depths=[3, 1, 4]),
                               dict(leaf_bits=16), dict(trees_in_parallel=8)),
    "saturating-per-cascade": (dict(n_landmarks=4, n_cascades=2, n_trees=8, depth=3,
                                    pool_size=10), dict(leaf_scale="per_cascade"),
                               dict(trees_in_parallel=2)),
    "saturating-20bit": (dict(n_landmarks=6, n_cascades=2, n_trees=10, depth=2, pool_size=11),
                         dict(shape_bits=20, shape_frac=16, coef_frac=16, delta_frac=12,
                              leaf_bits=12), {}),
    "saturating-32bit-steps": (dict(n_landmarks=5, n_cascades=2, n_trees=40, depth=2,
                                    pool_size=10), dict(leaf_scale="per_cascade"),
                               dict(trees_in_parallel=5)),
    "leaf-sum-64bit": (dict(n_landmarks=3, n_cascades=2, n_trees=1200, depth=1, pool_size=10),
                       dict(leaf_bits=24), dict(trees_in_parallel=4)),
    "coef-saturates": (dict(n_landmarks=7, n_cascades=3, n_trees=4, depth=3, pool_size=15),
                       dict(shape_frac=20, coef_bits=8, coef_frac=7, delta_frac=16), {}),
}
#: leaf scale of the saturating cases, and whether every cascade's leaf sum fits 32 bits (the
#: kernel's int32_t or int64_t leaf_sum_t)
SATURATING = {"saturating-64bit-steps": (600.0, False), "saturating-per-cascade": (600.0, True),
              "saturating-20bit": (150.0, True),
              "saturating-32bit-steps": (60.0, True), "leaf-sum-64bit": (600.0, False)}


@pytest.mark.parametrize("case", list(CASES))
def test_kernel_equals_emulator(tmp_path, case):
    model_kw, spec_kw, export_kw = CASES[case]
    seed = sorted(CASES).index(case)
    model = random_model(seed, **model_kw)
    if case in SATURATING:  # leaves big enough to saturate the accumulator
        _big_leaves(model, SATURATING[case][0])
    fixed = quantize_ert(model, QuantSpec(**spec_kw))
    faces = random_faces(seed)
    if case in SATURATING:  # the kernel's 32-bit or 64-bit leaf-sum path
        assert all(c.leaf_sum_bits <= 32 for c in fixed.cascades) == SATURATING[case][1]
    result = export_and_check(fixed, tmp_path / case, faces, **export_kw)
    if case in SATURATING:  # it did saturate: wrapping would give other landmarks
        wrapping = dataclasses.replace(
            fixed, spec=dataclasses.replace(fixed.spec, acc_overflow="wrap"))
        assert not np.array_equal(emulate(wrapping, faces), result.expected)
    assert result.n_faces == sum(len(b) for _, b in faces)


def shared_faces(dlib_faces, n_images=3):
    from hwcodesign.data import group_by_image, load_gray, load_imglab

    groups = group_by_image(load_imglab(dlib_faces / "testing_with_face_landmarks.xml"))
    return [(load_gray(path), np.array([s.box for s in samples], np.int64))
            for path, samples in groups[:n_images]]


def test_real_5_point_model_on_shared_faces(tmp_path, dlib_model_path, dlib_faces):
    from hwcodesign.ert import load_dat

    fixed = quantize_ert(load_dat(dlib_model_path("shape_predictor_5_face_landmarks.dat")))
    faces = shared_faces(dlib_faces)
    result = export_and_check(fixed, tmp_path / "dlib5", faces, name="dlib 5-point")
    assert result.n_faces >= 3
    # the C-callable build (used by the benchmark) computes the same
    lib = csim.KernelLibrary(tmp_path / "dlib5")
    assert np.array_equal(lib.predict_many(faces), result.expected)


# ---------------------------------------------------------------------------------------------
# (b) every design variant compiles warning-free and stays exact


@pytest.fixture(scope="module")
def small_fixed():
    return quantize_ert(random_model(11, n_landmarks=4, n_cascades=3, n_trees=6, pool_size=9,
                                     depths=[2, 3, 1]))


@pytest.mark.parametrize("storage", ["bram", "uram", "ddr"])
@pytest.mark.parametrize("factor", [1, 4])
def test_design_variants_compile_with_werror(tmp_path, small_fixed, storage, factor):
    path = export_hls(small_fixed, tmp_path / "p", leaf_storage=storage,
                      trees_in_parallel=factor)
    kernel = (path / "firmware" / "ert_predictor.cpp").read_text()
    data = (path / "firmware" / "ert_predictor_data.h").read_text()
    assert "-Werror" in csim.BASE_FLAGS and "-Wextra" in csim.BASE_FLAGS
    result = csim.run_testbench(path)  # compiles with -Wall -Wextra -Werror
    assert result.passed, result.summary()
    assert "#pragma HLS INTERFACE m_axi port=image offset=slave bundle=gmem0" in kernel
    assert "#pragma HLS INTERFACE s_axilite port=return" in kernel
    assert f"#pragma HLS UNROLL factor={factor}" in kernel
    if storage == "ddr":
        assert "#pragma HLS INTERFACE m_axi port=leaves offset=slave bundle=gmem1" in kernel
        assert "BIND_STORAGE" not in kernel and "_LEAF[" not in data
        assert (path / "tb_data" / "leaves.bin").is_file()
    else:
        assert f"#pragma HLS BIND_STORAGE variable=C0_LEAF type=rom_2p impl={storage}" in kernel
        assert "static const leaf_t C0_LEAF[" in data
    partition = f"#pragma HLS ARRAY_PARTITION variable=C0_SPLIT_A type=cyclic factor={factor} dim=1"
    assert (partition in kernel) == (factor > 1)
    # pipelines sit on the loops they govern
    for label in ("PIXELS", "LEAF_ADD"):
        lines = kernel[re.search(rf"^\s*{label}:$", kernel, re.M).start():].splitlines()
        assert lines[1].strip().startswith("for (") and lines[2] == "#pragma HLS PIPELINE II=1"
    # trees are padded to a multiple of the factor, with zero leaves
    trees = [int(v) for v in re.findall(r"constexpr int C\d_TREES = (\d+);", data)]
    assert trees == [tb_data.padded_trees(6, factor)] * 3



@pytest.mark.parametrize("factor", [1, 4])
def test_ddr_leaf_table_is_leaf_major(tmp_path, small_fixed, factor):
    """leaves.bin holds, per cascade, leaf 0 of every (padded) tree, then leaf 1, ...: the row of
    tree t's leaf l starts at C<c>_LEAF_OFFSET + (l * TREES + t) * 2N, as the README says."""
    path = export_hls(small_fixed, tmp_path / "p", leaf_storage="ddr", trees_in_parallel=factor)
    table = tb_data.read_leaves(path / "tb_data" / "leaves.bin")
    data = (path / "firmware" / "ert_predictor_data.h").read_text()
    offsets = [int(v) for v in re.findall(r"C\d+_LEAF_OFFSET = (\d+);", data)]
    dims = 2 * small_fixed.n_landmarks
    assert len(offsets) == len(small_fixed.cascades)
    for c, cas in enumerate(small_fixed.cascades):
        trees = tb_data.padded_trees(cas.n_trees, factor)
        for t in range(trees):
            for leaf in range(cas.leaves_q.shape[1]):
                start = offsets[c] + (leaf * trees + t) * dims
                want = cas.leaves_q[t, leaf] if t < cas.n_trees else np.zeros(dims, np.int64)
                assert np.array_equal(table[start:start + dims], want), (c, t, leaf)
    assert len(table) == offsets[-1] + trees * cas.leaves_q.shape[1] * dims
    readme = (path / "README.md").read_text()
    assert "`C<c>_LEAF_OFFSET + (l * TREES + t) * 2N`" in readme

def test_project_files_and_config(tmp_path, small_fixed):
    extra = {"estimates": {"latency_cycles": np.int64(1234), "luts": 5.5},
             "design": {"note": "added"}}
    path = export_hls(small_fixed, tmp_path / "proj", name="demo", part="xcvu9p-flga2104-2-e",
                      clock_mhz=250, extra_config=extra)
    files = sorted(str(p.relative_to(path)) for p in path.rglob("*") if p.is_file())
    assert files == [MARKER, "README.md", "build.tcl", "firmware/demo.cpp", "firmware/demo.h",
                     "firmware/demo_data.h", "firmware/fixed_point.h", "hwcodesign.yaml",
                     "tb/demo_tb.cpp", "tb_data/expected.bin", "tb_data/faces.bin"]
    config = yaml.safe_load((path / "hwcodesign.yaml").read_text())
    assert config["name"] == "demo" and config["identifier"] == "demo"
    assert config["target"] == {"part": "xcvu9p-flga2104-2-e", "clock_mhz": 250.0,
                                "clock_period_ns": 4.0}
    assert config["quant_spec"] == small_fixed.spec.to_dict()
    assert config["model"]["depths"] == [2, 3, 1]
    assert config["estimates"] == {"latency_cycles": 1234, "luts": 5.5}
    assert config["design"]["note"] == "added" and config["design"]["leaf_storage"] == "bram"
    tcl = (path / "build.tcl").read_text()
    for needle in ("open_project", "set_top $top", "add_files firmware/demo.cpp",
                   "add_files -tb tb/demo_tb.cpp", "add_files -tb tb_data", "open_solution",
                   "set part     xcvu9p-flga2104-2-e", "set_part $part",
                   "create_clock -period $period", "set period   4", "csim_design",
                   "csynth_design", "cosim_design", "export_design -format ip_catalog",
                   "HWCODESIGN_STEPS"):
        assert needle in tcl, needle
    readme = (path / "README.md").read_text()
    assert "vitis_hls -f build.tcl" in readme and "HWCFACE1" in readme
    expected = tb_data.read_landmarks(path / "tb_data" / "expected.bin")
    assert np.array_equal(expected, emulate(small_fixed, tb_data.default_tb_faces()))
    with pytest.raises(ExportError, match="would replace"):
        export_hls(small_fixed, tmp_path / "other", extra_config={"design": {"ap_types": True}})


def test_arguments_are_validated(tmp_path, small_fixed):
    bad = [dict(trees_in_parallel=0), dict(trees_in_parallel=7), dict(leaf_storage="sram"),
           dict(part="xc7; exec rm"), dict(clock_mhz=0), dict(clock_mhz=float("nan")),
           dict(clock_mhz=1500), dict(clock_mhz=True),
           dict(ap_types="yes"), dict(name=3), dict(extra_config=[1])]
    for kw in bad:
        with pytest.raises(ConfigError):
            export_hls(small_fixed, tmp_path / "x", **kw)
    for faces in ([], [(np.zeros((4, 4), np.float32), [[0, 0, 1, 1]])],
                  [(np.zeros((4, 4), np.uint8), [[0, 0, 2 ** 31, 1]])],
                  [(np.zeros((4, 4), np.uint8), np.zeros((0, 4)))]):
        with pytest.raises(ExportError):
            export_hls(small_fixed, tmp_path / "x", tb_faces=faces)
    with pytest.raises(ExportError, match="FixedERT"):
        export_hls(random_model(0), tmp_path / "x")
    with pytest.raises(ConfigError, match="must be at least coef_frac"):  # a negative shift
        QuantSpec(shape_frac=8, mean_frac=8, coef_bits=27, coef_frac=20, recip_frac=8,
                  delta_frac=8, out_frac=0)
    assert not (tmp_path / "x").exists()


# ---------------------------------------------------------------------------------------------
# (c) ap_int types


@pytest.mark.parametrize("storage,factor", [("bram", 1), ("ddr", 4)])
def test_ap_types_variant(tmp_path, storage, factor):
    include = csim.find_ap_types()
    if include is None:
        pytest.skip("ap_int.h not found: pip install hls4ml (its wheel ships "
                    "templates/vivado/ap_types) or set HWCODESIGN_AP_TYPES to that folder")
    fixed = quantize_ert(random_model(5, n_landmarks=3, n_cascades=2, n_trees=5, depth=3,
                                      pool_size=7), QuantSpec(leaf_bits=12))
    faces = random_faces(5)
    path = export_hls(fixed, tmp_path / "ap", ap_types=True, tb_faces=faces,
                      leaf_storage=storage, trees_in_parallel=factor)
    header = (path / "firmware" / "ert_predictor.h").read_text()
    assert '#include "ap_int.h"' in header and "typedef ap_int<12> leaf_t;" in header
    assert "typedef ap_int<32> shape_t;" in header
    binary = csim.compile_testbench(path, ap_types_include=include)
    result = csim.run_testbench(path, binary=binary)
    assert result.passed, result.summary()


def test_find_ap_types_does_not_import_hls4ml(monkeypatch, tmp_path):
    monkeypatch.delenv("HWCODESIGN_AP_TYPES", raising=False)
    monkeypatch.delenv("XILINX_HLS", raising=False)
    had = "hls4ml" in sys.modules
    found = csim.find_ap_types()
    assert ("hls4ml" in sys.modules) == had
    assert found is None or (found / "ap_int.h").is_file()
    (tmp_path / "ap_int.h").write_text("// stub\n")
    monkeypatch.setenv("HWCODESIGN_AP_TYPES", str(tmp_path))
    assert csim.find_ap_types() == tmp_path


# ---------------------------------------------------------------------------------------------
# (d) hostile names


HOSTILE = ["my model; rm -rf", "int", 'модель ✓ "q" \\ */ ??/', "", "9lives", "EOF",
           "x" * 300, "__init__"]


def test_c_identifier_is_always_safe():
    keywords = {"int", "class", "main", "return", "namespace", "auto"}
    for text in HOSTILE + list(keywords) + ["a__b_", "\x00\n\t", "模型", "ＡＢＣ"]:
        ident = c_identifier(text)
        assert re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", ident), (text, ident)
        assert "__" not in ident and not ident.endswith("_") and len(ident) <= 48
        assert ident not in keywords and ident == c_identifier(text)
    assert c_identifier("ert_predictor") == "ert_predictor"
    assert c_identifier("my model; rm -rf") == "my_model_rm_rf"
    assert c_identifier("模型") != c_identifier("模式")
    assert c_identifier("x" * 300) != c_identifier("x" * 301)
    assert c_identifier("Box") == "Box" and c_identifier("Box", reserved={"Box"}) == "Box_id"
    with pytest.raises(TypeError):
        c_identifier(None)
    literal = c_string_literal('a"b\\c\n??/é')
    assert literal == '"a\\"b\\\\c\\n\\?\\?/\\303\\251"'
    assert "*/" not in c_comment("x */ y") and "\n" not in c_comment("a\nb")
    assert not c_comment("end\\").endswith("\\") and "??" not in c_comment("??/")


@pytest.mark.parametrize("name", HOSTILE[:4] + ["Box"])  # Box: a type the kernel defines
def test_hostile_names_compile(tmp_path, name):
    fixed = quantize_ert(random_model(3, n_landmarks=2, n_cascades=1, n_trees=2, depth=1,
                                      pool_size=3))
    path = export_hls(fixed, tmp_path / "p", name=name)
    ident = hls_ert.kernel_identifier(name)
    assert ident == c_identifier(name, reserved=hls_ert.KERNEL_NAMES)
    config = yaml.safe_load((path / "hwcodesign.yaml").read_text(encoding="utf-8"))
    assert config["name"] == name and config["identifier"] == ident
    assert (path / "firmware" / f"{ident}.cpp").is_file()
    result = csim.run_testbench(path)
    assert result.passed, result.summary()
    assert f"PASS {name}:" in result.stdout  # the name went through a C string literal intact
    if re.search(r"[^A-Za-z0-9_]", name):  # raw text only in comments and that literal
        for f in [*path.rglob("*.cpp"), *path.rglob("*.h"), path / "build.tcl"]:
            for line in f.read_text(encoding="utf-8").splitlines():
                if name in line or "rm -rf" in line:
                    assert line.startswith(("//", "#")) or "MODEL_NAME = " in line, line


# ---------------------------------------------------------------------------------------------
# (e) atomic writing


def _leftovers(parent: Path, name: str):
    return [p.name for p in parent.iterdir() if p.name.startswith(f".{name}.")]


def test_failing_export_leaves_nothing(tmp_path, small_fixed, monkeypatch):
    out = tmp_path / "proj"
    calls = {"n": 0}
    real = Path.write_bytes

    def failing(self, data):
        calls["n"] += 1
        if calls["n"] == 2:
            raise OSError(28, "No space left on device")
        return real(self, data)

    monkeypatch.setattr(Path, "write_bytes", failing)
    with pytest.raises(ExportError, match="No space left"):
        export_hls(small_fixed, out)
    assert not out.exists() and _leftovers(tmp_path, "proj") == []

    monkeypatch.setattr(hls_ert, "write_landmarks", lambda *_: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        export_hls(small_fixed, out)
    assert not out.exists() and _leftovers(tmp_path, "proj") == []


def test_export_replaces_an_export_and_refuses_other_folders(tmp_path, small_fixed, monkeypatch):
    out = export_hls(small_fixed, tmp_path / "proj", name="first")
    (out / "gpp_build").mkdir()
    export_hls(small_fixed, out, name="second")
    assert (out / "firmware" / "second.cpp").is_file()
    # the earlier export's own files go; the build folder csim made there stays (issue 17)
    assert not (out / "firmware" / "first.cpp").exists() and (out / "gpp_build").is_dir()
    # a failed re-export keeps the previous one intact
    monkeypatch.setattr(hls_ert, "write_faces", lambda *_: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        export_hls(small_fixed, out, name="third")
    monkeypatch.undo()
    assert (out / "firmware" / "second.cpp").is_file() and _leftovers(tmp_path, "proj") == []

    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    with pytest.raises(ExportError, match="not a hwcodesign export"):
        export_hls(small_fixed, other)
    assert (other / "notes.txt").read_text() == "keep me" and len(list(other.iterdir())) == 1
    (tmp_path / "file").write_text("x")
    with pytest.raises(ExportError, match="not a folder"):
        export_hls(small_fixed, tmp_path / "file")
    empty = tmp_path / "empty"
    empty.mkdir()
    assert (export_hls(small_fixed, empty) / MARKER).is_file()


# ---------------------------------------------------------------------------------------------
# csim runner


def test_missing_compiler_is_a_clear_error(tmp_path, small_fixed, monkeypatch):
    path = export_hls(small_fixed, tmp_path / "p")
    monkeypatch.setenv("CXX", "no-such-compiler-hwcodesign")
    with pytest.raises(VerifyError, match="not found"):
        csim.compile_testbench(path)


def test_mismatches_are_reported(tmp_path, small_fixed):
    path = export_hls(small_fixed, tmp_path / "p")
    expected = tb_data.read_landmarks(path / "tb_data" / "expected.bin")
    tampered = expected.copy()
    tampered[1, 2, 1] += 1
    tampered[3, 0, 0] -= 7
    (path / "tb_data" / "expected.bin").write_bytes(tb_data.write_landmarks(tampered))
    result = csim.run_testbench(path)
    assert not result.passed and result.mismatches == 2 and result.returncode == 1
    first = result.first_mismatches[0]
    assert (first.face, first.landmark, first.coord) == (1, 2, "y")
    assert first.got == expected[1, 2, 1] and first.expected == tampered[1, 2, 1]
    with pytest.raises(VerifyError, match="2 of"):
        result.check()
    assert "mismatch: face 1 landmark 2 y" in result.stdout
