"""A fixed corpus of generated artifacts (HLS projects of every ERT and conv variant, ERT ONNX
files) and the SHA-256 of each of their files.

``test_export_identity.py`` guards against unintended changes of the generated files: it checks
that the exporters still write, byte for byte, what the golden hashes in
``data/export_hashes.json`` record.  Those were last written on purpose by the issue-14 commit
that lets narrow DL atoms and codes shift their products left (the DL kernel's
``DL_PRESHIFT``, the model facts' ``dl_preshift`` in every ERT project's hwcodesign.yaml, the
arithmetic notes of every README; nothing else changed, checked by diffing the exported
corpus before and after).  Before that, commit ``224e1f3`` gave the ERT kernel's C++ build
its speed back (operation counters only with
``-DHWC_OPERATION_COUNTERS``, the ddr fetcher's leaf-row prefetch and a cheaper stream
stand-in, all under ``#ifndef __SYNTHESIS__``), by running this module::

    python tests/export_corpus.py --write tests/data/export_hashes.json

Before that, commit ``d41cdfd`` wrote them for the shared-datapath ERT kernel of issue 13
(run-time-loaded model memories, one datapath for every cascade, DDR leaf rows in bursts, the
XRT host program), and before it they held what the exporters wrote at commit ``4c0c886``
(the issue-12 restructuring changed no generated file).  Any other deliberate change of the
generated files rewrites them the same way, once, in the commit that makes the change, saying
so here.

The int8 CNN ONNX file is hashed with its calibrated activation scales rounded
(:func:`_calibrated_bytes`): their last bits differ between CPUs, which made the exact hash
fail on a fresh clone on some machines; only that case's hash was rewritten for it.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

#: ERT variants: (random_model kwargs, QuantSpec kwargs, design kwargs, leaf codebook kwargs)
ERT_CASES = {
    "plain-bram-1": (dict(n_landmarks=5, n_cascades=2, n_trees=6, depth=3, pool_size=12), {},
                     dict(leaf_storage="bram"), None),
    "uram-4-lanes": (dict(n_landmarks=4, n_cascades=3, n_trees=7, depth=2, pool_size=9),
                     dict(leaf_scale="per_cascade", leaf_bits=12),
                     dict(leaf_storage="uram", trees_in_parallel=4), None),
    "ddr-3-lanes-per-model": (dict(n_landmarks=3, n_cascades=2, n_trees=7, depth=4,
                                   pool_size=9),
                              dict(leaf_scale="per_model", shape_bits=24, shape_frac=20,
                                   coef_bits=24, coef_frac=20, delta_frac=14, out_frac=4),
                              dict(leaf_storage="ddr", trees_in_parallel=3), None),
    "ddr-per-leaf-mixed-depths": (dict(n_landmarks=6, n_cascades=3, n_trees=5, pool_size=10,
                                       depths=[1, 3, 5]), dict(leaf_exp_bits=2, leaf_bits=6,
                                                               acc_overflow="wrap"),
                                  dict(leaf_storage="ddr"), None),
    "ap-types-2-lanes": (dict(n_landmarks=3, n_cascades=2, n_trees=5, depth=3, pool_size=8),
                         {}, dict(leaf_storage="bram", trees_in_parallel=2, ap_types=True),
                         None),
    "vq-leaves": (dict(n_landmarks=4, n_cascades=2, n_trees=8, depth=3, pool_size=10), {},
                  dict(leaf_storage="bram", trees_in_parallel=3),
                  dict(method="vq", codewords=6)),
    "dl-leaves": (dict(n_landmarks=4, n_cascades=2, n_trees=8, depth=3, pool_size=10),
                  dict(leaf_scale="per_cascade"), dict(leaf_storage="uram"),
                  dict(method="dl", atoms=5, nonzeros=2)),
}

#: conv variants: (layer kwargs of random_layer, input size, ConvQuantSpec kwargs, structure)
CONV_CASES = {
    "conv-vq": (dict(method="vq", padding=1), (6, 7), {}, "codebook"),
    "conv-dl-stride": (dict(method="dl", kernel=(3, 1), k=7, stride=2, padding=1,
                            dilation=2), (9, 6), {}, "codebook"),
    "conv-vq-direct": (dict(method="vq", kernel=(2, 2), padding=1), (5, 5),
                       dict(acc_overflow="wrap"), "direct"),
}


def _faces():
    rng = np.random.default_rng(7)
    faces = []
    for h, w in [(2, 3), (31, 40)]:
        image = rng.integers(0, 256, (h, w), dtype=np.uint8)
        faces.append((image, np.array([(0, 0, w - 1, h - 1), (-3, 2, w // 2, h + 4)],
                                      np.int64)))
    return faces


def _random_layer(method, *, n=8, m=5, kernel=(3, 3), sub=4, k=6, dict_size=3, alpha=2,
                  stride=1, padding=0, dilation=1, seed=0):
    import torch

    from hwcodesign.cnn.codebooks import Codebook, select_parameters
    from hwcodesign.cnn.layers import CodebookConv2d

    rng = np.random.default_rng(seed)
    extra = {"dict_size": dict_size, "alpha": alpha} if method == "dl" else {}
    params = select_parameters(m, n, kernel, method, k=k, subspace_dim=sub, **extra)
    s, positions = params.n_subspaces, params.kernel_positions
    assign = rng.integers(0, k, (s, positions * m))
    if method == "vq":
        book = Codebook(params, assign, codewords=rng.uniform(-1, 1, (s, k, sub)))
    else:
        index = np.stack([np.stack([rng.permutation(dict_size)[:alpha] for _ in range(k)])
                          for _ in range(s)])
        book = Codebook(params, assign, atoms=rng.uniform(-1, 1, (s, dict_size, sub)),
                        lam_index=index, lam_value=rng.uniform(-1.5, 1.5, (s, k, alpha)))
    bias = torch.as_tensor(rng.uniform(-0.5, 0.5, m))
    return CodebookConv2d(book, bias, stride=stride, padding=padding, dilation=dilation,
                          dtype=torch.float64)


#: significant digits an int8 model's calibrated activation scales are compared to (below)
SCALE_DIGITS = 3


def _calibrated_bytes(path: Path) -> bytes:
    """An int8 ONNX file with every per-tensor (scalar) float scale rounded to
    :data:`SCALE_DIGITS` significant digits.  Those are the activation scales of MinMax
    calibration, max |x| / 127 over onnxruntime's float results, whose last bits follow the
    CPU's vector kernels (AVX2 and AVX-512 builds of MLAS sum in different orders), so the
    exact bytes differ between machines; the graph, the weights, their per-channel scales and
    the zero points are compared exactly."""
    import onnx
    from onnx import numpy_helper

    model = onnx.load(str(path))
    for init in model.graph.initializer:
        if init.data_type == onnx.TensorProto.FLOAT and len(init.dims) == 0 \
                and init.name.endswith("_scale"):
            value = float(numpy_helper.to_array(init))
            init.CopyFrom(numpy_helper.from_array(
                np.array(float(f"{value:.{SCALE_DIGITS}g}"), np.float32), init.name))
    return model.SerializeToString(deterministic=True)


def _hash_tree(root: Path, int8: bool = False) -> dict[str, str]:
    def content(p: Path) -> bytes:
        return _calibrated_bytes(p) if int8 and p.suffix == ".onnx" else p.read_bytes()

    return {str(p.relative_to(root)): hashlib.sha256(content(p)).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _export_ert(case: str, out: Path) -> None:
    from hwcodesign.cost import HLSDesign, load_target
    from hwcodesign.ert.model import random_model
    from hwcodesign.pipeline import export_verified
    from hwcodesign.quantize import QuantSpec, quantize_ert

    model_kw, spec_kw, design_kw, book_kw = ERT_CASES[case]
    seed = sorted(ERT_CASES).index(case)
    model = random_model(seed, **model_kw)
    book = None
    if book_kw is not None:
        from hwcodesign.quantize.leaf_codebooks import LeafCodebookSpec, compress_leaves

        book = compress_leaves(model, LeafCodebookSpec(**book_kw))
    fixed = quantize_ert(model, QuantSpec(**spec_kw), leaf_codebook=book)
    design_kw = dict(design_kw)
    ap_types = design_kw.pop("ap_types", False)
    export_verified(fixed, out, target=load_target("zcu104"), design=HLSDesign(**design_kw),
                    name=case, ap_types=ap_types, tb_faces=_faces(),
                    budgets={"latency_ms": 1.5})


def _export_conv(case: str, out: Path) -> None:
    from hwcodesign.pipeline import export_verified_conv
    from hwcodesign.quantize.fixed_conv import ConvQuantSpec, quantize_conv

    layer_kw, size, spec_kw, structure = CONV_CASES[case]
    layer = _random_layer(seed=sorted(CONV_CASES).index(case), **layer_kw)
    fixed = quantize_conv(layer, ConvQuantSpec(**spec_kw))
    export_verified_conv(fixed, out, input_size=size, structure=structure, name=case,
                            extra_config={"target": {"name": "zcu104"}})


def _export_onnx(fixed_point: bool, out: Path) -> None:
    from hwcodesign.emit.onnx_ert import export_ert_onnx
    from hwcodesign.ert.model import random_model
    from hwcodesign.quantize import QuantSpec, quantize_ert

    model = random_model(3, n_landmarks=4, n_cascades=2, n_trees=5, depth=2, pool_size=8)
    if fixed_point:
        model = quantize_ert(model, QuantSpec(leaf_bits=12))
    out.mkdir(parents=True)
    export_ert_onnx(model, out / "model.onnx")


def _export_cnn_onnx(int8: bool, out: Path) -> None:
    from hwcodesign.cnn.assembly import ModelRecipe
    from hwcodesign.pipeline import export_onnx_verified

    out.mkdir(parents=True)
    calib = None
    if int8:
        calib = out.parent / "calib.npy"
        rng = np.random.default_rng(0)
        np.save(calib, (2 * rng.random((4, 3, 24, 24)) - 1).astype(np.float32))
    recipe = ModelRecipe("mtcnn-pnet", pretrained=False, accelerate="conv3=2",
                         input_shape=[3, 24, 24])
    export_onnx_verified(recipe, out / "model.onnx", target="jetson-orin-nano", int8=int8,
                         calib=None if calib is None else "calib.npy")


def corpus_hashes() -> dict[str, dict[str, str]]:
    """Case name -> {relative file path: SHA-256} of every artifact of the corpus."""
    result = {}
    with tempfile.TemporaryDirectory(prefix="hwcodesign-corpus-") as tmp:
        root = Path(tmp)
        for case in ERT_CASES:
            _export_ert(case, root / case)
            result[case] = _hash_tree(root / case)
        for case in CONV_CASES:
            _export_conv(case, root / case)
            result[case] = _hash_tree(root / case)
        for case, fixed_point in (("onnx-ert-float", False), ("onnx-ert-fixed", True)):
            _export_onnx(fixed_point, root / case)
            result[case] = _hash_tree(root / case)
        cwd = Path.cwd()
        os.chdir(root)  # the int8 export records its calibration file's name as given
        try:
            for case, int8 in (("onnx-cnn-float", False), ("onnx-cnn-int8", True)):
                _export_cnn_onnx(int8, root / case)
                result[case] = _hash_tree(root / case, int8)
        finally:
            os.chdir(cwd)
    return result


if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] != "--write":
        sys.exit("usage: python tests/export_corpus.py --write FILE")
    Path(sys.argv[2]).parent.mkdir(parents=True, exist_ok=True)
    Path(sys.argv[2]).write_text(json.dumps(corpus_hashes(), indent=1, sort_keys=True) + "\n")
