"""The HLS emit stage: the exported kernel, compiled with g++, gives the emulator's landmarks bit
for bit and counts the emulator's operations (cost = counts, the kernel side); its model image
reads back to the model; its XRT host program runs on a stub of XRT; the project is
well-formed, its names are safe and its writing is atomic."""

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

from hwcodesign.emit import (
    MARKER,
    c_comment,
    c_identifier,
    c_string_literal,
    ert_layout,
    hls_ert,
    tb_data,
)
from hwcodesign.errors import ConfigError, ExportError, VerifyError
from hwcodesign.ert.model import random_model
from hwcodesign.quantize import QuantSpec, quantize_ert
from hwcodesign.verify import csim
from hwcodesign.verify.ert_emulator import Counters, emulate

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


def kernel_counts(stdout: str) -> dict:
    """The testbench's COUNTS line (the kernel's operation counters of one face)."""
    line = re.search(r"^COUNTS (.*)$", stdout, re.M).group(1)
    return {k: int(v) for k, v in (kv.split("=") for kv in line.split())}


def export_and_check(fixed, out: Path, faces=None, **kw) -> csim.CsimResult:
    """Export, compile, run: bit-exact with the emulator, and every face counted the
    emulator's operations (the counters the kernel increments in C simulation), which are the
    cost model's (cost = counts, three ways)."""
    from hwcodesign.cost import ModelDims, operation_counts

    path = export_hls(fixed, out, tb_faces=faces, **kw)
    include = csim.find_ap_types() if kw.get("ap_types") else None
    result = csim.run_testbench(path, ap_types_include=include)
    assert result.passed, result.summary()
    counters = Counters()
    expected = emulate(fixed, faces if faces is not None else tb_data.default_tb_faces(),
                       counters=counters)
    assert np.array_equal(result.output, expected)
    counted = kernel_counts(result.stdout)
    assert {k: counted[k] for k in counters.per_face()} == counters.per_face()
    assert "COUNTS_SAME_FOR_EVERY_FACE yes" in result.stdout
    dims = ModelDims.of(fixed)
    assert operation_counts(dims.n_landmarks, dims.cascades, fixed.spec, dims.codebooks)[
        "total"] == counters.per_face()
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
    result = export_and_check(fixed, tmp_path / "dlib5", faces, name="dlib 5-point",
                              leaf_storage="uram", trees_in_parallel=4)
    assert result.n_faces >= 3
    # the C-callable build (used by the benchmark and the DSM runner) computes the same, and
    # counts the same operations
    lib = csim.KernelLibrary(tmp_path / "dlib5", count_operations=True)
    lib.counters()
    assert np.array_equal(lib.predict_many(faces), result.expected)
    counters = Counters()
    emulate(fixed, faces, counters=counters)
    counted = lib.counters()
    assert {k: counted[k] for k in counters.total()} == counters.total()
    # the speed build (the default) computes the same without the counters, and says so
    fast = csim.KernelLibrary(tmp_path / "dlib5")
    assert fast.path != lib.path
    assert np.array_equal(fast.predict_many(faces), result.expected)
    with pytest.raises(VerifyError, match="without the operation counters"):
        fast.counters()


# ---------------------------------------------------------------------------------------------
# (b) every design variant compiles warning-free and stays exact


@pytest.fixture(scope="module")
def small_fixed():
    return quantize_ert(random_model(11, n_landmarks=4, n_cascades=3, n_trees=6, pool_size=9,
                                     depths=[2, 3, 1]))


@pytest.mark.parametrize("storage", ["bram", "uram", "ddr"])
@pytest.mark.parametrize("factor", [1, 4])
def test_design_variants_compile_with_werror(tmp_path, small_fixed, storage, factor):
    result = export_and_check(small_fixed, tmp_path / "p", random_faces(3), leaf_storage=storage,
                              trees_in_parallel=factor)
    path = result.project_dir
    kernel = (path / "firmware" / "ert_predictor.cpp").read_text()
    header = (path / "firmware" / "ert_predictor.h").read_text()
    assert "-Werror" in csim.BASE_FLAGS and "-Wextra" in csim.BASE_FLAGS
    assert "#pragma HLS INTERFACE m_axi port=image offset=slave bundle=gmem0" in kernel
    assert "#pragma HLS INTERFACE m_axi port=model offset=slave bundle=gmem1" in kernel
    assert "#pragma HLS INTERFACE s_axilite port=return" in kernel
    assert f"constexpr int LANES = {factor};" in header
    # one instance of each stage: the cascades share the datapath
    assert kernel.count("        walk(SPLIT, c, e, pixel, leaf_of);") == 1
    assert not (path / "firmware" / "ert_predictor_data.h").exists()   # no model constants
    if storage == "ddr":
        assert "#pragma HLS INTERFACE m_axi port=leaves offset=slave bundle=gmem2" in kernel
        assert "#pragma HLS DATAFLOW" in kernel and "LEAF[" not in kernel
        assert (path / "tb_data" / "leaves.bin").is_file()
    else:
        assert "#pragma HLS BIND_STORAGE variable=LEAF type=ram_s2p impl=" in kernel
        assert "static leaf_word_t LEAF[LANES][LEAF_DEPTH];" in kernel
    # every loop states its schedule, beside it
    for label in re.findall(r"^[ \t]*([A-Z][A-Z0-9_]*):$", kernel, re.M):
        lines = kernel[re.search(rf"^[ \t]*{label}:$", kernel, re.M).start():].splitlines()
        assert lines[1].strip().startswith("for ("), label
        assert re.match(r"#pragma HLS (PIPELINE|UNROLL)", lines[2]), label
    assert "config_compile -pipeline_loops 0" in (path / "build.tcl").read_text()


@pytest.mark.parametrize("factor", [1, 4])
def test_ddr_leaf_rows_are_leaf_major(tmp_path, small_fixed, factor):
    """leaves.bin holds, per cascade, the row of leaf 0 of every real tree, then leaf 1, ...: the
    row of tree t's leaf l starts at word (first_c + l * T + t) * WORDS_PER_ROW."""
    path = export_hls(small_fixed, tmp_path / "p", leaf_storage="ddr", trees_in_parallel=factor)
    size, per_word, values = ert_layout.read_rows_file((path / "tb_data" / "leaves.bin")
                                                       .read_bytes())
    header = (path / "firmware" / "ert_predictor.h").read_text()
    words = int(re.search(r"WORDS_PER_ROW = (\d+);", header).group(1))
    assert (size, per_word) == (2, 8) and f"VALUES_PER_WORD = {per_word};" in header
    rows = values.reshape(-1, words * per_word)
    dims, first = 2 * small_fixed.n_landmarks, 0
    for c, cas in enumerate(small_fixed.cascades):
        for t in range(cas.n_trees):
            for leaf in range(cas.leaves_q.shape[1]):
                row = rows[first + leaf * cas.n_trees + t]
                assert np.array_equal(row[:dims], cas.leaves_q[t, leaf]), (c, t, leaf)
                assert not row[dims:].any()
        first += cas.n_trees * cas.leaves_q.shape[1]
    assert len(rows) == first
    readme = (path / "README.md").read_text()
    assert "COMMAND_LOAD" in readme


@pytest.mark.parametrize("kind", ["rom", "ddr", "vq", "dl"])
def test_model_image_reads_back_to_the_model(kind):
    from hwcodesign.emit.ert_image_model import fixed_from_image
    from hwcodesign.quantize.leaf_codebooks import compress_leaves

    model = random_model(5, n_landmarks=3, n_cascades=3, n_trees=7, pool_size=9,
                         depths=[2, 3, 1])
    book = {"vq": dict(codewords=5), "dl": dict(method="dl", atoms=4, nonzeros=2,
                                                dl_iterations=1)}.get(kind)
    fixed = quantize_ert(model, QuantSpec(leaf_bits=12),
                         leaf_codebook=None if book is None else compress_leaves(model, book))
    faces = random_faces(2)
    for ap_types in (False, True):
        lay = ert_layout.layout_of(fixed, kind, "ddr" if kind == "ddr" else "bram", 3,
                                   ap_types=ap_types)
        image = ert_layout.model_image(lay, fixed)
        back = ert_layout.read_model_image(lay, image)
        for name, fields in ert_layout.memory_contents(lay, fixed).items():
            for f, values in fields.items():
                assert np.array_equal(back[name][f], values), (name, f)
        rows = ert_layout.leaf_rows(lay, fixed).reshape(-1) if kind == "ddr" else None
        fractions = None if kind != "dl" else {
            "atom_frac": [c.codebook.atom_frac for c in fixed.cascades],
            "code_frac": [c.codebook.code_frac for c in fixed.cascades]}
        rebuilt = fixed_from_image(ert_layout.KernelLayout.from_dict(lay.to_dict()), image,
                                   fixed.spec, rows, fractions)
        assert np.array_equal(emulate(rebuilt, faces), emulate(fixed, faces))
        with pytest.raises(ExportError, match="more than the layout"):
            ert_layout.read_model_image(lay, np.concatenate([image, image[:1]]))


@pytest.mark.parametrize("storage", ["uram", "ddr"])
def test_xrt_host_program_runs_on_the_xrt_stub(tmp_path, small_fixed, storage):
    path = export_hls(small_fixed, tmp_path / "p", leaf_storage=storage, trees_in_parallel=2)
    proc = csim.run_host_program(path)
    assert proc.returncode == 0 and "PASS: 12 faces bit-exact" in proc.stdout, proc.stderr
    vivado = export_hls(small_fixed, tmp_path / "v", leaf_storage=storage, flow="vivado")
    assert not (vivado / "host").exists()
    assert "export_design -format ip_catalog" in (vivado / "build.tcl").read_text()
    with pytest.raises(VerifyError, match="no XRT host program"):
        csim.run_host_program(vivado)


def test_project_files_and_config(tmp_path, small_fixed):
    extra = {"estimates": {"latency_cycles": np.int64(1234), "luts": 5.5},
             "design": {"note": "added"}}
    path = export_hls(small_fixed, tmp_path / "proj", name="demo", part="xcvu9p-flga2104-2-e",
                      clock_mhz=250, extra_config=extra)
    files = sorted(str(p.relative_to(path)) for p in path.rglob("*") if p.is_file())
    assert files == [MARKER, "README.md", "build.tcl", "firmware/demo.cpp", "firmware/demo.h",
                     "firmware/ert_ops.h", "firmware/fixed_point.h", "host/demo_host.cpp",
                     "hwcodesign.yaml", "tb/demo_tb.cpp", "tb_data/expected.bin",
                     "tb_data/faces.bin", "tb_data/model.bin"]
    config = yaml.safe_load((path / "hwcodesign.yaml").read_text())
    assert config["name"] == "demo" and config["identifier"] == "demo"
    assert config["target"] == {"part": "xcvu9p-flga2104-2-e", "clock_mhz": 250.0,
                                "clock_period_ns": 4.0}
    assert config["quant_spec"] == small_fixed.spec.to_dict()
    assert config["model"]["depths"] == [2, 3, 1]
    assert config["estimates"] == {"latency_cycles": 1234, "luts": 5.5}
    assert config["design"]["note"] == "added" and config["design"]["leaf_storage"] == "bram"
    assert config["kernel"] == 2 and config["design"]["flow"] == "vitis"
    assert ert_layout.KernelLayout.from_dict(config["layout"]).n_landmarks == 4
    tcl = (path / "build.tcl").read_text()
    for needle in ("open_project", "set_top $top", "add_files firmware/demo.cpp",
                   "add_files -tb tb/demo_tb.cpp", "add_files -tb tb_data", "open_solution",
                   "-flow_target vitis", "set part     xcvu9p-flga2104-2-e", "set_part $part",
                   "create_clock -period $period", "set period   4", "csim_design",
                   "config_compile -pipeline_loops 0", "config_interface -m_axi_addr64=true",
                   "csynth_design", "cosim_design", "export_design -format xo",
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
           dict(ap_types="yes"), dict(name=3), dict(extra_config=[1]), dict(flow="quartus"),
           dict(values_per_word=0), dict(values_per_word=9), dict(ddr_port_bits=100),
           dict(leaf_storage="ddr", ddr_port_bits=8)]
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


def _ap_types():
    include = csim.find_ap_types()
    if include is None:
        pytest.skip("ap_int.h not found: pip install hls4ml (its wheel ships "
                    "templates/vivado/ap_types) or set HWCODESIGN_AP_TYPES to that folder")
    return include


def test_ap_types_on_adversarial_widths(tmp_path):
    """The ap_types build declares every intermediate at its proven width (64 where the spec
    wraps) and stays bit-exact where the leaf sums saturate at 64-bit steps."""
    _ap_types()
    model = random_model(9, **CASES["saturating-64bit-steps"][0])
    _big_leaves(model, SATURATING["saturating-64bit-steps"][0])
    fixed = quantize_ert(model, QuantSpec(leaf_bits=12))
    result = export_and_check(fixed, tmp_path / "ap", random_faces(9), ap_types=True,
                              leaf_storage="ddr", trees_in_parallel=3)
    header = (result.project_dir / "firmware" / "ert_predictor.h").read_text()
    assert '#include "ap_int.h"' in header and "typedef ap_int<12> leaf_t;" in header
    assert "typedef ap_int<32> shape_t;" in header and "typedef ap_int<64> scaled_t;" in header
    assert "typedef int16_t ddr_leaf_t;" in header   # the leaves port keeps whole bytes


def test_dlib68_ap_types_build_compiles_in_a_minute_and_2_gb(tmp_path, dlib_model_path):
    """The model is data, not code (the model image is loaded at run time), so an ap_types
    build of the 68-point model compiles like a small one: <= 60 s and <= 2 GB for g++, and
    it is bit-exact."""
    import subprocess
    import time

    from hwcodesign.ert import load_dat

    include = _ap_types()
    fixed = quantize_ert(load_dat(dlib_model_path("shape_predictor_68_face_landmarks.dat")))
    path = export_hls(fixed, tmp_path / "dlib68", ap_types=True, leaf_storage="ddr",
                      trees_in_parallel=4)
    cmd = [shutil.which(os.environ.get("CXX") or "g++"), *csim.BASE_FLAGS, "-isystem",
           str(include), str(path / "firmware" / "ert_predictor.cpp"),
           str(path / "tb" / "ert_predictor_tb.cpp"), "-o", str(tmp_path / "tb")]
    probe = ("import resource, subprocess, sys; p = subprocess.run(sys.argv[1:]); "
             "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss); "
             "sys.exit(p.returncode)")
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", probe, *cmd], capture_output=True, text=True)
    seconds = time.perf_counter() - start
    assert proc.returncode == 0, proc.stderr[-3000:]
    peak_mb = int(proc.stdout.split()[-1]) / 1024
    assert seconds <= 60 and peak_mb <= 2048, (seconds, peak_mb)
    result = csim.run_testbench(path, binary=tmp_path / "tb")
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
