"""ONNX export of CNNs with codebook layers (emit.onnx_cnn, emit.onnx_int8), the per-layer
GPU roofline (cost.gpu_roofline) and ``verify`` of .onnx files (verify.onnx_check)."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
onnx = pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")

from torch import nn  # noqa: E402

from hwcodesign.cli import main  # noqa: E402
from hwcodesign.cnn.assembly import (  # noqa: E402
    ModelRecipe,
    accelerate_layers,
    build_cnn_model,
)
from hwcodesign.cnn.codebooks import Codebook, select_parameters  # noqa: E402
from hwcodesign.cnn.layers import CodebookConv2d, CodebookConvTranspose2d, CodebookLinear  # noqa: E402
from hwcodesign.cnn.stagewise import model_macs  # noqa: E402
from hwcodesign.cnn.zoo import get_entry  # noqa: E402
from hwcodesign.cost.gpu_roofline import graph_layers, graph_macs, roofline_onnx  # noqa: E402
from hwcodesign.emit.onnx_cnn import export_cnn_onnx, read_metadata  # noqa: E402
from hwcodesign.errors import ConfigError, DatasetError, ExportError, ModelFormatError  # noqa: E402
from hwcodesign.verify.onnx_check import (  # noqa: E402
    compare_with_torch,
    cpu_int8_support,
    relative_error,
    run_onnxruntime,
    verify_onnx,
)


@pytest.fixture(autouse=True, scope="module")
def _one_torch_thread():
    """One intra-op thread: these small forward passes only slow down with more on a shared
    machine (measured 0.08 s vs 3.4 s for ResNet-50's MAC count under load)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


#: zoo model -> (small input, layers to accelerate, method): every layer kind is covered --
#: 3x3 / 1x1 convs, strided 1x1 (res3a.branch2a), a strided unpadded conv after ZeroPad
#: (block2.conv1), transposed convs with kernel = stride 4 and 2, Linear layers.
ZOO_CASES = {
    "squeezedet": ((3, 32, 48), "fire2.expand3x3=8,fire3.expand1x1=8", "vq"),
    "resnet50-convdet": ((3, 32, 32), "res2a.branch2b=16,res3a.branch2a=16", "dl"),
    "pointpillars": ((64, 16, 16), "block1.conv2=16,deblock3.deconv=16", "vq"),
    "pv-rcnn-bev": ((256, 8, 8), "block2.conv1=16,deblock2.deconv=16", "dl"),
    "mtcnn-pnet": ((3, 12, 12), "conv3=2", "vq"),
    "mtcnn-rnet": ((3, 24, 24), "conv3=2,dense4=4", "dl"),
    "mtcnn-onet": ((3, 48, 48), "conv4=2,dense5=4", "vq"),
}


def _random_codebook_layer(dense, method, ratio, seed):
    """A codebook layer with the geometry of ``dense`` and random (not fitted) codebook
    arrays: the export must reproduce whatever the layer computes, and fitting real codebooks
    to the zoo's large layers would take minutes."""
    m, n = (dense.out_features, dense.in_features) if isinstance(dense, nn.Linear) else \
        (dense.out_channels, dense.in_channels)
    kernel = (1, 1) if isinstance(dense, nn.Linear) else tuple(dense.kernel_size)
    p = select_parameters(m, n, kernel, method, ratio=ratio, subspace_dim=8)
    rng = np.random.default_rng(seed)
    s, k, sub = p.n_subspaces, p.k, p.subspace_dim
    book = {"assignments": rng.integers(0, k, (s, p.kernel_positions * m))}
    if method == "vq":
        book["codewords"] = rng.standard_normal((s, k, sub)) / np.sqrt(n * p.kernel_positions)
    else:
        book["atoms"] = rng.standard_normal((s, p.dict_size, sub)) / np.sqrt(sub)
        book["lam_index"] = np.stack([rng.permutation(p.dict_size)[:p.alpha]
                                      for _ in range(s * k)]).reshape(s, k, p.alpha)
        book["lam_value"] = rng.standard_normal((s, k, p.alpha)) / np.sqrt(
            n * p.kernel_positions)
    book = Codebook(params=p, **book)
    bias = None if dense.bias is None else dense.bias.detach()
    if isinstance(dense, nn.Linear):
        return CodebookLinear(book, bias)
    geometry = dict(stride=dense.stride, padding=dense.padding, dilation=dense.dilation)
    if isinstance(dense, nn.ConvTranspose2d):
        return CodebookConvTranspose2d(book, bias, output_padding=dense.output_padding,
                                       **geometry)
    return CodebookConv2d(book, bias, **geometry)


def _accelerated_zoo_model(name, spec, method, seed=1):
    torch.manual_seed(seed)
    model = get_entry(name).build().eval()
    layers = []
    for i, item in enumerate(spec.split(",")):
        layer, rho = item.split("=")
        parent, _, leaf = layer.rpartition(".")
        owner = model.get_submodule(parent) if parent else model
        setattr(owner, leaf, _random_codebook_layer(getattr(owner, leaf), method, float(rho),
                                                    seed + i))
        layers.append(layer)
    return model.eval(), layers


def _scope(proto, layer):
    prefix = "/" + layer.replace(".", "/") + "/"
    return [n for n in proto.graph.node if n.name.startswith(prefix)]


def _inits(proto):
    return {i.name: tuple(i.dims) for i in proto.graph.initializer}


def _assert_structured(proto, model, layer_name):
    """The layer is one subspace 1x1 Conv, Gathers by Gamma and a Sum over positions and
    subspaces (a lone Gather for a 1x1 layer with S = 1); no dense weight of its size."""
    layer = model.get_submodule(layer_name)
    nodes = _scope(proto, layer_name)
    ops = [n.op_type for n in nodes]
    p = layer.params
    assert ops.count("Conv") == 1 and "Gather" in ops
    assert "Sum" in ops or (p.n_subspaces == 1 and p.kernel_positions == 1)
    assert not {"ConvTranspose", "Gemm", "MatMul"} & set(ops)
    conv = next(n for n in nodes if n.op_type == "Conv")
    inits = _inits(proto)
    rows = p.n_subspaces * (p.k if p.method == "vq" else p.dict_size)
    assert inits[conv.input[1]] == (rows, p.subspace_dim, 1, 1)
    # no node of the layer reads a dense weight (Conv, ConvTranspose or Linear layout)
    full = {(p.out_channels, p.in_channels, *p.kernel_size),
            (p.in_channels, p.out_channels, *p.kernel_size), (p.out_channels, p.in_channels)}
    assert not full & {inits[i] for n in nodes for i in n.input if i in inits}


@pytest.mark.parametrize("name", list(ZOO_CASES))
def test_zoo_model_exports_structured_and_matches_torch(name):
    shape, spec, method = ZOO_CASES[name]
    model, accelerated = _accelerated_zoo_model(name, spec, method)
    proto = export_cnn_onnx(model, shape)
    onnx.checker.check_model(proto, full_check=True)
    assert max(o.version for o in proto.opset_import if not o.domain) >= 17
    order = [n for n, _ in model.named_modules()]
    assert read_metadata(proto)["accelerated_layers"] == sorted(accelerated, key=order.index)
    for layer in accelerated:
        _assert_structured(proto, model, layer)
    # MACs counted from the graph's nodes equal the PyTorch count, layer by layer
    _, per_layer = model_macs(model, shape)
    assert graph_macs(proto) == {k: v for k, v in per_layer.items() if v}
    x = np.random.default_rng(0).standard_normal((1, *shape), dtype=np.float32)
    assert compare_with_torch(proto, model, x) <= 1e-4


def test_zoo_builder_accelerates_and_skips_what_it_cannot():
    """``--accelerate`` fits real codebooks (small layers here) and leaves layers whose
    in_channels N' does not divide dense."""
    model, _ = build_cnn_model(ModelRecipe("mtcnn-pnet", accelerate="conv2=2,conv3=2",
                                           input_shape=[3, 12, 12]))
    assert isinstance(model.conv3, CodebookConv2d)
    assert isinstance(model.conv2, nn.Conv2d)  # 10 input channels, N' = 8
    skipped = {}
    torch.manual_seed(0)
    onet = get_entry("mtcnn-onet").build()
    done = accelerate_layers(onet, "dense6_1=10,dense6_3=2", (3, 48, 48), method="dl",
                             skipped=skipped)
    assert list(done) == ["dense6_3"] and isinstance(onet.dense6_3, CodebookLinear)
    assert list(skipped) == ["dense6_1"]  # 2 outputs leave no room for a DL dictionary
    assert "dictionary size" in skipped["dense6_1"]


def test_codebook_geometries_export_exactly_as_the_layers_compute():
    """Dilation, stride, output padding and 3-D Linear input, which the zoo does not cover."""

    class Net(nn.Module):
        def __init__(self):
            super().__init__()
            self.conv = nn.Conv2d(16, 16, 3, stride=2, padding=2, dilation=2)
            self.up = nn.ConvTranspose2d(16, 8, 3, stride=2, padding=1, output_padding=1)
            self.fc = nn.Linear(8, 24)

        def forward(self, x):
            y = self.up(self.conv(x))
            return self.fc(y.flatten(2).transpose(1, 2))

    torch.manual_seed(0)
    net = Net().eval()
    net.conv = CodebookConv2d.from_dense(net.conv, "vq", ratio=3, n_init=1)
    net.up = CodebookConvTranspose2d.from_dense(net.up, "dl", ratio=3, n_init=1)
    net.fc = CodebookLinear.from_dense(net.fc, "dl", ratio=2, n_init=1)
    proto = export_cnn_onnx(net, (16, 9, 7), batch=2)
    x = np.random.default_rng(1).standard_normal((4, 16, 9, 7), dtype=np.float32)
    with torch.no_grad():
        want = net(torch.from_numpy(x)).numpy()
    got = run_onnxruntime(proto, x)[0]
    assert got.shape == want.shape
    assert relative_error([got], [want]) <= 1e-4
    _, per_layer = model_macs(net, (16, 9, 7))
    assert graph_macs(proto) == {k: 2 * v for k, v in per_layer.items()}
    for layer in ("conv", "up", "fc"):
        _assert_structured(proto, net, layer)


def test_layer_called_twice_is_refused():
    class Twice(nn.Module):
        def __init__(self):
            super().__init__()
            self.conv = CodebookConv2d.from_dense(nn.Conv2d(8, 8, 1), "vq", ratio=2, n_init=1)

        def forward(self, x):
            return self.conv(self.conv(x))

    with pytest.raises(ExportError, match="more than once"):
        export_cnn_onnx(Twice(), (8, 4, 4))


def test_roofline_rows_sum_and_accelerated_layer_shows_gather_traffic():
    torch.manual_seed(0)
    from hwcodesign.cnn.digits import digits_net

    dense = digits_net(0).eval()
    fast = digits_net(0).eval()
    fast.fire4.expand3x3 = CodebookConv2d.from_dense(fast.fire4.expand3x3, "vq", ratio=8,
                                                     n_init=1)
    p_dense, p_fast = export_cnn_onnx(dense, (1, 8, 8)), export_cnn_onnx(fast, (1, 8, 8))
    r_dense = roofline_onnx(p_dense, "jetson-orin-nano")
    r_fast = roofline_onnx(p_fast, "jetson-orin-nano")
    assert r_dense.time_ms == pytest.approx(sum(r.time_ms for r in r_dense.rows))
    row_d = next(r for r in r_dense.rows if r.layer == "fire4.expand3x3")
    row_f = next(r for r in r_fast.rows if r.layer == "fire4.expand3x3")
    assert row_f.macs * 8 == row_d.macs  # VQ at rho = 8 on a stride-1 'same' conv, eq. (13)
    # dense conv layer: input (96 x 4 x 4 halves), weight + bias, output, at fp16
    assert row_d.bytes == 2 * (24 * 16 + 48 * 24 * 9 + 48 + 48 * 16)
    assert row_d.compute_ms == pytest.approx(2 * row_d.macs / 10e12 * 1e3)
    assert row_f.bytes > row_d.bytes  # the gathers and slices move more than they save
    fused = {w.name: w for w in graph_layers(p_fast, fusion="layer")}
    assert fused["fire4.expand3x3"].bytes < row_f.bytes
    text = r_fast.format_table()
    assert "assumptions:" in text and "no fusion" in text


def test_int8_qdq_is_symmetric_per_channel_and_close(tmp_path):
    from hwcodesign.emit.onnx_int8 import check_tensorrt_qdq, load_calibration, quantize_int8

    torch.manual_seed(0)
    from hwcodesign.cnn.digits import digits_net

    model = digits_net(0).eval()
    model.fire3.expand3x3 = CodebookConv2d.from_dense(model.fire3.expand3x3, "dl", ratio=4,
                                                      n_init=1)
    proto = export_cnn_onnx(model, (1, 8, 8))
    calib = load_calibration("digits", (1, 8, 8), limit=32)
    q = quantize_int8(proto, calib)
    counts = check_tensorrt_qdq(q)
    n_conv = sum(n.op_type == "Conv" for n in q.graph.node)
    assert counts["per_channel_weights"] == n_conv == 11
    inits = {i.name: i for i in q.graph.initializer}
    for node in q.graph.node:
        if node.op_type in ("QuantizeLinear", "DequantizeLinear"):
            zp = onnx.numpy_helper.to_array(inits[node.input[2]])
            assert zp.dtype == np.int8 and not zp.any()
    assert read_metadata(q)["accelerated_layers"] == ["fire3.expand3x3"]
    # The claim is about the QDQ semantics TensorRT implements: onnxruntime without graph
    # optimizations runs each Q/DQ operator as the ONNX spec defines it, which the spec's own
    # reference implementation confirms; int8 steps then cost 0.69 % of the output range here.
    qdq = run_onnxruntime(q, calib, optimize=False)
    from onnx import version_converter
    from onnx.reference import ReferenceEvaluator

    spec_model = ReferenceEvaluator(version_converter.convert_version(q, 21))  # DQ needs 19+
    spec_out = np.concatenate([spec_model.run(None, {"input": calib[i:i + 1]})[0]
                               for i in range(len(calib))])
    assert relative_error(qdq, [spec_out]) <= 1e-5  # measured 1.0e-7
    err = compare_with_torch(q, model, calib, optimize=False)
    assert 0 < err <= 0.015  # measured 0.0069
    # onnxruntime's fused int8 CPU kernels are reported, not bounded: on x86 without VNNI
    # their 16-bit pair sums saturate (0.166 measured on such a CPU)
    assert np.isfinite(compare_with_torch(q, model, calib))

    # an asymmetric model is not in TensorRT's form and is rejected
    from onnxruntime.quantization import QuantFormat, QuantType, quantize_static

    from hwcodesign.emit.onnx_int8 import _reader

    src, dst = tmp_path / "f.onnx", tmp_path / "q.onnx"
    onnx.save(proto, src)
    quantize_static(str(src), str(dst), _reader("input", calib, 1),
                    quant_format=QuantFormat.QDQ, activation_type=QuantType.QUInt8,
                    weight_type=QuantType.QInt8, per_channel=True)
    with pytest.raises(ExportError, match="zero point"):
        check_tensorrt_qdq(onnx.load(dst))


def test_calibration_data_is_checked(tmp_path):
    from hwcodesign.emit.onnx_int8 import load_calibration

    np.save(tmp_path / "x.npy", np.zeros((4, 3, 8, 8), np.float32))
    assert load_calibration(str(tmp_path / "x.npy"), (3, 8, 8)).shape == (4, 3, 8, 8)
    with pytest.raises(DatasetError, match="shape"):
        load_calibration(str(tmp_path / "x.npy"), (1, 8, 8))
    np.save(tmp_path / "o.npy", np.array([{"a": 1}], dtype=object))
    with pytest.raises(DatasetError):
        load_calibration(str(tmp_path / "o.npy"), (1,))
    with pytest.raises(DatasetError, match="no file"):
        load_calibration(str(tmp_path / "missing.npy"), (1,))


def test_compressed_checkpoint_exports_its_codebook_layers(tmp_path):
    from hwcodesign.cnn.digits import digits_loaders, digits_net, evaluate
    from hwcodesign.cnn.stagewise import StagewiseCompressor

    model = digits_net(3)
    train, test = digits_loaders(seed=3)
    comp = StagewiseCompressor("vq", 4.0, finetune_epochs=0, checkpoint_dir=tmp_path,
                               progress=False, n_init=1, max_iter=10)
    comp.run(model, [["fire2.expand3x3"]], train, lambda m: evaluate(m, test))
    rebuilt, shape = build_cnn_model(ModelRecipe("digits", seed=3, compressed=str(tmp_path)))
    assert isinstance(rebuilt.fire2.expand3x3, CodebookConv2d)
    x = torch.rand(3, *shape)
    with torch.no_grad():
        assert torch.equal(rebuilt(x), model.eval()(x))
    proto = export_cnn_onnx(rebuilt, shape)
    _assert_structured(proto, rebuilt, "fire2.expand3x3")
    assert compare_with_torch(proto, model, x.numpy()) <= 1e-4


def test_cli_export_and_verify_onnx(tmp_path, capsys):
    out = tmp_path / "pnet.onnx"
    assert main(["export", "onnx", "mtcnn-pnet", "--target", "jetson-orin-nano", "--out",
                 str(out), "--accelerate", "conv3=2", "--input-shape", "3,24,24"]) == 0
    text = capsys.readouterr().out
    assert "roofline on jetson-orin-nano" in text and "relative error" in text
    assert main(["verify", str(out)]) == 0
    text = capsys.readouterr().out
    for check in ("onnx checker", "cost = counts", "onnxruntime vs PyTorch", "latency"):
        assert f"PASS  {check}" in text
    assert main(["verify", str(out), "--mac-budget", "1000"]) == 1
    assert "FAIL  MACs" in capsys.readouterr().out
    assert main(["verify", str(out), "--target", "zcu104"]) == 2  # not a GPU
    assert "gpu" in capsys.readouterr().err.lower()


def test_cli_int8_export_and_verify(tmp_path, capsys):
    calib = tmp_path / "calib.npy"
    rng = np.random.default_rng(0)
    np.save(calib, (2 * rng.random((8, 3, 24, 24)) - 1).astype(np.float32))
    out = tmp_path / "pnet8.onnx"
    assert main(["export", "onnx", "mtcnn-pnet", "--target", "jetson-orin-nano", "--out",
                 str(out), "--accelerate", "conv3=2", "--input-shape", "3,24,24", "--int8",
                 "--calib", str(calib)]) == 0
    text = capsys.readouterr().out
    assert "int8 (QDQ semantics, as TensorRT runs it) vs PyTorch float" in text
    assert "onnxruntime's fused int8 CPU kernels vs PyTorch float" in text
    assert main(["verify", str(out)]) == 0
    text = capsys.readouterr().out
    assert "PASS  onnxruntime vs PyTorch (int8)" in text and "QDQ semantics" in text
    assert "onnxruntime fused int8 kernels" in text and cpu_int8_support() in text
    assert "PASS  cost = counts" in text


def test_cli_errors_are_one_line(tmp_path, capsys):
    out = tmp_path / "m.onnx"
    assert main(["export", "onnx", "mtcnn-pnet", "--target", "zcu104", "--out", str(out)]) == 2
    assert "GPU target" in capsys.readouterr().err
    assert main(["export", "onnx", "mtcnn-pnet", "--target", "jetson-orin-nano", "--out",
                 str(out), "--int8"]) == 2
    assert "--calib" in capsys.readouterr().err
    assert not out.exists()
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a protobuf at all \x00\xff")
    with pytest.raises((ModelFormatError, ConfigError)):
        verify_onnx(bad, target="jetson-orin-nano")
    assert main(["verify", str(bad), "--target", "jetson-orin-nano"]) == 2
