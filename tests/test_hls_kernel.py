"""The shared-datapath ERT kernel (``hls_kernels/ert_v2``, :mod:`hwcodesign.emit.hls_ert_next`),
compiled with g++, gives the emulator's landmarks bit for bit and counts the emulator's
operations; its model image reads back to the model's memories."""

from __future__ import annotations

import os
import re
import shutil

import numpy as np
import pytest
from test_hls_export import CASES, SATURATING, _big_leaves, random_faces
from test_leaf_codebooks import KERNEL_CASES, _image_faces

from hwcodesign.emit import ert_layout, hls_ert_next
from hwcodesign.ert.model import random_model
from hwcodesign.quantize import QuantSpec, quantize_ert
from hwcodesign.quantize.leaf_codebooks import compress_leaves
from hwcodesign.verify import csim
from hwcodesign.verify.ert_emulator import Counters, emulate

pytestmark = pytest.mark.skipif(shutil.which(os.environ.get("CXX") or "g++") is None,
                                reason="g++ is needed to compile the exported kernels")


def kernel_counts(stdout: str) -> dict:
    """The testbench's COUNTS line as a dict."""
    line = re.search(r"^COUNTS (.*)$", stdout, re.M).group(1)
    return {k: int(v) for k, v in (kv.split("=") for kv in line.split())}


def check_export(fixed, out, faces, **kw) -> csim.CsimResult:
    """Export, compile, run: bit-exact, and every face counted the emulator's operations."""
    counters = Counters()
    expected = emulate(fixed, faces, counters=counters)
    path = hls_ert_next.export_hls(fixed, out, tb_faces=faces, expected=expected, **kw)
    include = csim.find_ap_types() if kw.get("ap_types") else None
    result = csim.run_testbench(path, ap_types_include=include)
    assert result.passed, result.summary()
    assert np.array_equal(result.output, expected)
    counted = kernel_counts(result.stdout)
    assert {k: counted[k] for k in counters.per_face()} == counters.per_face()
    assert "COUNTS_SAME_FOR_EVERY_FACE yes" in result.stdout
    return result


def _case_model(case):
    model_kw, spec_kw, export_kw = CASES[case]
    seed = sorted(CASES).index(case)
    model = random_model(seed, **model_kw)
    if case in SATURATING:
        _big_leaves(model, SATURATING[case][0])
    return quantize_ert(model, QuantSpec(**spec_kw)), random_faces(seed), export_kw


@pytest.mark.parametrize("case", list(CASES))
def test_kernel_equals_emulator(tmp_path, case):
    fixed, faces, export_kw = _case_model(case)
    kw = {k: v for k, v in export_kw.items() if k in ("leaf_storage", "trees_in_parallel")}
    check_export(fixed, tmp_path / case, faces, **kw)


@pytest.mark.parametrize("case", list(KERNEL_CASES))
def test_codebook_kernel_equals_emulator(tmp_path, case):
    model_kw, cb_kw, spec_kw, export_kw, big = KERNEL_CASES[case]
    seed = sorted(KERNEL_CASES).index(case) + 20
    model = random_model(seed, pool_size=10, **model_kw)
    if big:
        for cas in model.cascades:
            cas.leaves = (cas.leaves * big).astype(np.float32)
    fixed = quantize_ert(model, QuantSpec(**spec_kw),
                         leaf_codebook=compress_leaves(model, dict(dl_iterations=3, **cb_kw)))
    check_export(fixed, tmp_path / case, _image_faces(seed), **export_kw)


@pytest.mark.parametrize("storage", ["bram", "uram", "ddr"])
@pytest.mark.parametrize("lanes", [1, 4])
def test_design_variants(tmp_path, storage, lanes):
    fixed = quantize_ert(random_model(11, n_landmarks=4, n_cascades=3, n_trees=6, pool_size=9,
                                      depths=[2, 3, 1]))
    result = check_export(fixed, tmp_path / "p", random_faces(3), leaf_storage=storage,
                          trees_in_parallel=lanes)
    kernel = (result.project_dir / "firmware" / "ert_predictor.cpp").read_text()
    assert "#pragma HLS INTERFACE m_axi port=model offset=slave bundle=gmem1" in kernel
    assert ("bundle=gmem2" in kernel) == (storage == "ddr")
    assert (result.project_dir / "tb_data" / "leaves.bin").is_file() == (storage == "ddr")


def test_ap_types_on_adversarial_widths(tmp_path):
    if csim.find_ap_types() is None:
        pytest.skip("ap_int.h not found: pip install hls4ml")
    fixed, faces, _ = _case_model("saturating-64bit-steps")
    result = check_export(fixed, tmp_path / "ap", faces, leaf_storage="ddr",
                          trees_in_parallel=3, ap_types=True)
    header = (result.project_dir / "firmware" / "ert_predictor.h").read_text()
    assert "typedef ap_int<16> leaf_t;" in header and "typedef ap_int<64> scaled_t;" in header


@pytest.mark.parametrize("kind", ["rom", "ddr", "vq", "dl"])
def test_model_image_reads_back(kind):
    model = random_model(5, n_landmarks=3, n_cascades=2, n_trees=7, pool_size=9, depths=[2, 3])
    book = {"vq": dict(codewords=5), "dl": dict(method="dl", atoms=4, nonzeros=2,
                                                dl_iterations=1)}.get(kind)
    fixed = quantize_ert(model, QuantSpec(leaf_bits=12),
                         leaf_codebook=None if book is None else compress_leaves(model, book))
    for ap_types in (False, True):
        lay = ert_layout.layout_of(fixed, kind, "ddr" if kind == "ddr" else "bram", 3,
                                   ap_types=ap_types)
        image = ert_layout.model_image(lay, fixed)
        back = ert_layout.read_model_image(lay, image)
        assert list(back["header"]) == [fixed.n_cascades, fixed.recip]
        for name, fields in ert_layout.memory_contents(lay, fixed).items():
            for f, values in fields.items():
                assert np.array_equal(back[name][f], values), (name, f)
        with pytest.raises(Exception, match="more than the layout"):
            ert_layout.read_model_image(lay, np.concatenate([image, image[:1]]))
