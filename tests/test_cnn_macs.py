"""MAC counting, the acceleration arithmetic and the model zoo (hwcodesign.cnn.macs / .zoo).

Full-size models are counted on the meta device (shapes only, no compute); real forwards use
small inputs. The thop cross-check is skipped when thop is not installed.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import pytest
import torch
from torch import nn

from hwcodesign.cli.cnn import Macs
from hwcodesign.cnn import macs as M
from hwcodesign.cnn.macs import (
    LayerCost,
    accelerated_total,
    acceleration_sweep,
    format_table,
    layer_table,
    parse_accelerate_spec,
    report_macs,
    resolve_ratios,
    select,
    share,
    summarize,
)
from hwcodesign.cnn.zoo import (
    ZOO,
    get_entry,
    load_mtcnn,
    mtcnn_onet,
    mtcnn_pnet,
    mtcnn_rnet,
    pointpillars,
    pv_rcnn_bev,
    squeezedet,
)
from hwcodesign.errors import ConfigError, ModelFormatError


def meta_table(name: str, deconv: str = "input", shape=None) -> list[LayerCost]:
    entry = ZOO[name]
    with torch.device("meta"):
        model = entry.build()
    return layer_table(model, shape or entry.input_shape, deconv=deconv)


def row(table, name) -> LayerCost:
    (r,) = [r for r in table if r.name == name]
    return r


# ----------------------------------------------------------------- hand-computed tiny nets
class Tiny(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv = nn.Conv2d(4, 6, 3, stride=2, padding=1, groups=2)  # 4x9x9 -> 6x5x5
        self.bn = nn.BatchNorm2d(6)
        self.up = nn.ConvTranspose2d(6, 4, 3, stride=2, groups=2, output_padding=1)  # -> 4x12x12
        self.dil = nn.Conv2d(4, 2, 3, dilation=2, bias=False)  # -> 2x8x8
        self.pool = nn.MaxPool2d(2)  # -> 2x4x4
        self.fc = nn.Linear(8, 5)

    def forward(self, x):
        y = self.up(torch.relu(self.bn(self.conv(x))))
        y = self.pool(self.dil(y))  # (1, 2, 4, 4)
        rows = y.flatten(2).reshape(1, 4, 8)  # 4 rows of 8 features
        return self.fc(rows) + self.fc(rows)  # fc called twice, an add in between


def test_hand_computed_macs_of_a_tiny_net():
    table = layer_table(Tiny(), (4, 9, 9))
    assert [r.name for r in table] == ["conv", "up", "dil", "fc", "fc#2"]
    conv, up, dil, fc, fc2 = table
    assert (conv.type, conv.in_shape, conv.out_shape, conv.kernel, conv.stride, conv.groups) == \
        ("conv", (4, 9, 9), (6, 5, 5), (3, 3), (2, 2), 2)
    assert conv.macs == 6 * 5 * 5 * (4 // 2) * 3 * 3 == 2700
    assert conv.params == 6 * 2 * 9 + 6
    assert (up.type, up.module, up.out_shape) == ("deconv", "ConvTranspose2d", (4, 12, 12))
    assert up.macs == 6 * 5 * 5 * (4 // 2) * 3 * 3 == 2700  # Cin Hin Win (Cout/g) kh kw
    assert up.params == 6 * 2 * 9 + 4
    assert dil.macs == 2 * 8 * 8 * 4 * 9 and dil.params == 2 * 4 * 9  # dilation: same taps
    assert (fc.type, fc.kernel, fc.in_shape, fc.out_shape) == ("linear", (), (4, 8), (4, 5))
    assert fc.macs == fc2.macs == 8 * 5 * 4
    assert (fc.params, fc2.params, fc2.call) == (8 * 5 + 5, 0, 2)  # params counted once
    s = summarize(table)
    assert s.total_macs == 2700 + 2700 + 2 * 8 * 8 * 36 + 2 * 160
    assert s.by_type == {"conv": 2700 + 4608, "deconv": 2700, "linear": 320}
    assert s.count == {"conv": 2, "deconv": 1, "linear": 2}
    assert math.isclose(sum(s.share.values()), 1.0)
    assert s.params == sum(p.numel() for n, p in Tiny().named_parameters()
                           if not n.startswith("bn"))
    # the dense-over-zero-inserted-input convention: Cout Hout Wout (Cin/g) kh kw
    out = layer_table(Tiny(), (4, 9, 9), deconv="output")
    assert row(out, "up").macs == 4 * 12 * 12 * (6 // 2) * 9
    assert [r.macs for r in out if r.name != "up"] == [r.macs for r in table if r.name != "up"]


def test_conv1d_root_module_tensor_input_and_modes():
    conv = nn.Conv1d(2, 3, 5)
    (r,) = layer_table(conv, (2, 20))
    assert (r.name, r.macs, r.out_shape) == ("<root>", 3 * 16 * 2 * 5, (3, 16))
    (r,) = layer_table(conv, torch.zeros(2, 2, 20))  # a given tensor: the whole batch
    assert r.macs == 2 * 3 * 16 * 2 * 5
    net = nn.Sequential(nn.Linear(3, 4), nn.Dropout(0.5)).train()
    layer_table(net, (3,))
    assert net.training and not net[0]._forward_hooks  # mode restored, hooks removed
    with pytest.raises(ConfigError, match="input shape"):
        layer_table(net, (3, 0))
    with pytest.raises(ConfigError, match="input shape"):
        layer_table(net, ("a",))
    with pytest.raises(ConfigError, match="deconv convention"):
        layer_table(net, (3,), deconv="dense")


def test_meta_device_and_real_forward_give_the_same_table():
    for build, shape in ((squeezedet, (3, 96, 160)), (pointpillars, (64, 48, 40)),
                         (pv_rcnn_bev, (256, 20, 16)), (mtcnn_onet, (3, 48, 48))):
        real = layer_table(build(), shape)
        with torch.device("meta"):
            model = build()
        assert layer_table(model, shape) == real


# --------------------------------------------------------------- full-size, analytically
def test_full_size_squeezedet_and_resnet_against_hand_counts():
    t = meta_table("squeezedet")
    assert row(t, "convdet").out_shape == (72, 24, 78)
    px = {1: 96 * 312, 2: 48 * 156, 3: 24 * 78}
    fires = [(64, 16, 64, 1), (128, 16, 64, 1), (128, 32, 128, 2), (256, 32, 128, 2),
             (256, 48, 192, 3), (384, 48, 192, 3), (384, 64, 256, 3), (512, 64, 256, 3),
             (512, 96, 384, 3), (768, 96, 384, 3)]
    expected = 64 * 192 * 624 * 3 * 9 + 72 * 768 * 9 * 24 * 78
    for cin, s, e, level in fires:
        expected += px[level] * (s * cin + e * s + e * s * 9)
    assert summarize(t).total_macs == expected == 5_283_053_568
    # ResNet-50 to res4f: conv1 at 188x621, 13 bottlenecks, ConvDet on 24x78
    t = meta_table("resnet50-convdet")
    assert len(select(t, ["res*"])) == 13 * 3 + 3 and row(t, "convdet").out_shape == (72, 24, 78)
    assert row(t, "conv1").macs == 64 * 188 * 621 * 3 * 49
    assert row(t, "res3a.branch2a").stride == (2, 2)  # MSRA: stride in the first 1x1
    assert row(t, "res3a.branch2a").macs == 128 * 47 * 156 * 256
    with torch.device("meta"):
        v15 = layer_table(ZOO["resnet50-convdet"].build(stride_in_1x1=False), (3, 375, 1242))
    assert row(v15, "res3a.branch2b").stride == (2, 2)
    assert summarize(v15).total_macs > summarize(t).total_macs


def _bev_expected(cin, hw, nums, strides, filters, ups, up_filters, head_in, deconv):
    h, w = hw
    convs, deconvs = 0, []
    for n, s, f, u, uf in zip(nums, strides, filters, ups, up_filters):
        h, w = (h + 2 - 3) // s + 1, (w + 2 - 3) // s + 1
        convs += h * w * f * 9 * (cin + n * f)
        d = h * w * f * uf * u * u * (u * u if deconv == "output" else 1)
        deconvs.append(d)
        cin = f
        out_hw = (h * u, w * u)
    head = out_hw[0] * out_hw[1] * head_in * (18 + 42 + 12)
    return convs, deconvs, head


@pytest.mark.parametrize("deconv", ["input", "output"])
def test_full_size_bev_detectors_against_their_configs(deconv):
    t = meta_table("pointpillars", deconv)
    convs, deconvs, head = _bev_expected(64, (496, 432), (3, 5, 5), (2, 2, 2), (64, 128, 256),
                                         (1, 2, 4), (128, 128, 128), 384, deconv)
    assert sum(r.macs for r in select(t, ["block*.conv*"])) == convs == 29_620_961_280
    assert [r.macs for r in t if r.type == "deconv"] == deconvs
    assert sum(r.macs for r in select(t, ["conv_*"])) == head == 1_481_048_064
    assert [row(t, n).out_shape for n in ("conv_cls", "conv_box", "conv_dir_cls")] == \
        [(18, 248, 216), (42, 248, 216), (12, 248, 216)]
    assert summarize(t).total_macs == (34_173_812_736 if deconv == "input" else 63_136_530_432)
    t = meta_table("pv-rcnn-bev", deconv)
    convs, deconvs, head = _bev_expected(256, (200, 176), (5, 5), (1, 2), (128, 256), (1, 2),
                                         (256, 256), 512, deconv)
    assert sum(r.macs for r in select(t, ["block*.conv*"])) == convs == 64_880_640_000
    assert [r.macs for r in t if r.type == "deconv"] == deconvs
    assert sum(r.macs for r in select(t, ["conv_*"])) == head
    assert row(t, "conv_cls").out_shape == (18, 200, 176)


def test_zoo_entries_build_and_their_patterns_match_layers():
    assert M.MODEL_NAMES == tuple(ZOO)
    for name, entry in ZOO.items():
        t = meta_table(name)
        assert select(t, entry.targeted), name
        for part, patterns in entry.parts.items():
            assert select(t, patterns), (name, part)
        assert 0 < share(t, entry.targeted) <= 1
    assert get_entry("PV_RCNN_BEV") is ZOO["pv-rcnn-bev"]
    with pytest.raises(ConfigError, match="unknown zoo model 'yolo'.*squeezedet"):
        get_entry("yolo")
    with pytest.raises(ConfigError, match="no part 'neck'"):
        ZOO["pointpillars"].patterns("neck")
    # PointPillars' parameters: the deliverable's 4.835e6 includes the pillar feature net
    # (Linear 10->64 without bias, 640, and its BatchNorm1d, 128), which we do not build
    with torch.device("meta"):
        n = sum(p.numel() for p in pointpillars().parameters())
    assert n == 4_834_120 and round((n + 768) / 1e3) == 4835
    with pytest.raises(ConfigError, match="num_classes must be a whole number >= 1"):
        ZOO["squeezedet"].build(num_classes=0)
    with pytest.raises(ConfigError, match="same"):
        from hwcodesign.cnn.zoo import BEVDetector
        BEVDetector(64, (3, 5), (2, 2, 2), (64, 128, 256), (1, 2, 4), (128, 128, 128))


# ----------------------------------------------------------------------- thop cross-check
def _thop_layers(info, prefix=""):
    out = {}
    for name, (ops, params, sub) in info.items():
        out[prefix + name] = (ops, params)
        out.update(_thop_layers(sub, prefix + name + "."))
    return out


@pytest.mark.filterwarnings("ignore:This API is being deprecated")
@pytest.mark.parametrize("name", list(ZOO))
def test_thop_agrees_layer_by_layer(name):
    """thop counts conv and linear MACs as we do. For a transposed conv it uses the conv
    formula on the output, Cout Hout Wout (Cin/g) kh kw: that is our deconv="output"; our
    default ("input") is stride_h * stride_w times less when kernel = stride. thop also counts
    BN, PReLU, softmax, which we exclude, so only the per-layer counts are compared."""
    thop = pytest.importorskip("thop")
    entry = ZOO[name]
    with torch.device("meta"):
        model = entry.build()
    x = torch.zeros((1, *entry.input_shape), device="meta")
    total, params, info = thop.profile(model, (x,), verbose=False, ret_layer_info=True)
    theirs = _thop_layers(info)
    ours = layer_table(model, entry.input_shape)
    dense = {r.name: r.macs for r in layer_table(model, entry.input_shape, deconv="output")}
    for r in ours:
        ops, p = theirs[r.name]
        assert p == r.params, r.name
        if r.type == "deconv":
            assert ops == dense[r.name] == r.macs * math.prod(r.stride), r.name
        else:
            assert ops == r.macs, r.name
    assert params == sum(p.numel() for p in model.parameters())
    assert total >= sum(dense.values())  # the rest is BN, PReLU, softmax


def test_thop_agrees_on_a_real_forward():
    thop = pytest.importorskip("thop")
    model = pointpillars()
    shape = (64, 32, 24)
    _, _, info = thop.profile(model, (torch.zeros(1, *shape),), verbose=False,
                              ret_layer_info=True)
    theirs = _thop_layers(info)
    for r in layer_table(model, shape, deconv="output"):
        assert theirs[r.name][0] == r.macs


# ------------------------------------------------------------------ acceleration arithmetic
def _rows(**macs):
    return [LayerCost(n, "conv", "Conv2d", (1,), (1,), (1, 1), (1, 1), 1, m, 0)
            for n, m in macs.items()]


def test_accelerated_total_arithmetic_patterns_and_scope():
    t = _rows(a=100, b1=300, b2=600)
    acc = accelerated_total(t, {"b*": 3, "b2": 6})  # later keys win
    assert acc.ratios == {"b1": 3, "b2": 6}
    assert acc.accelerated_macs == pytest.approx(100 + 100 + 100)
    assert acc.acceleration == pytest.approx(1000 / 300)
    assert acc.reduction == pytest.approx(0.7) and acc.targeted_share == pytest.approx(0.9)
    acc = accelerated_total(t, {"targeted": 10}, targeted=["a"], scope=["a", "b1"])
    assert (acc.original_macs, acc.accelerated_macs) == (400, pytest.approx(310))
    assert resolve_ratios(t, {"*": 2, "a": 4}) == {"a": 4, "b1": 2, "b2": 2}
    sweep = acceleration_sweep(t, ["b*"], [1, 2])
    assert sweep[1].acceleration == 1 and sweep[2].accelerated_macs == pytest.approx(550)
    with pytest.raises(ConfigError, match="'c\\*' matches no layer"):
        accelerated_total(t, {"c*": 2})
    with pytest.raises(ConfigError, match="no targeted layers"):
        accelerated_total(t, {"targeted": 2})
    with pytest.raises(ConfigError, match=">= 1"):
        accelerated_total(t, {"a": 0.5})
    with pytest.raises(ConfigError, match="no acceleration ratios"):
        accelerated_total(t, {})
    with pytest.raises(ConfigError, match="no MACs"):
        accelerated_total(_rows(a=0), {"a": 2})
    text = format_table(t, {"b1": 3})
    assert "b1" in text and "100,000" not in text and text.splitlines()[-1].split()[-1] == "800"


@pytest.mark.parametrize("spec,message", [
    ("", "empty acceleration spec"), ("   ", "empty acceleration spec"),
    ("conv*", "not KEY=RHO"), ("conv*=", "not KEY=RHO"), ("=3", "not KEY=RHO"),
    ("a=b", "'b' of 'a' is not a number"), ("a=0.5", ">= 1"), ("a=-2", ">= 1"),
    ("a=inf", "finite"), ("a=nan", "finite"), ("a=1,a=2", "twice"),
    ("a=1,,b=2", "empty entry"), ("a=1,", "empty entry"), ("a=1=2", "more than one"),
])
def test_spec_parsing_errors_are_config_errors(spec, message):
    with pytest.raises(ConfigError, match=message):
        parse_accelerate_spec(spec)


def test_spec_parsing():
    assert parse_accelerate_spec(" conv*=10, fire*.expand3x3 = 8,targeted=12.5") == \
        {"conv*": 10.0, "fire*.expand3x3": 8.0, "targeted": 12.5}


#: the deliverable's figures (Sec. 4.8.1, 4.8.2) and their rounding
POINTPILLARS_TOTAL = {10: 5.6, 20: 7.6, 30: 8.6, 40: 9.2}
POINTPILLARS_REDUCTION = {10: 0.82, 20: 0.86, 30: 0.88, 40: 0.89}
PV_RCNN_BEV = {10: 4.5, 20: 5.5, 30: 6.0, 40: 6.3}


def test_pointpillars_acceleration_reproduces_the_deliverable():
    """With transposed convs counted as the deliverable (and thop) count them, accelerating
    the 16 2D convs and the 4x4 transposed conv by rho gives its total accelerations to the
    0.05 its one decimal allows, its shares to 0.5 points and its reductions to 1 point
    (its reductions are truncated: 1 - 1/7.6 = 86.8% is printed 86%)."""
    entry = ZOO["pointpillars"]
    t = meta_table("pointpillars", deconv="output")
    assert share(t, entry.parts["features"]) == pytest.approx(0.977, abs=0.005)
    assert share(t, entry.parts["2D convs"]) == pytest.approx(0.47, abs=0.005)
    assert share(t, entry.parts["4x4 deconv"]) == pytest.approx(0.444, abs=0.005)
    assert summarize(t).total_macs == pytest.approx(63.835e9, rel=0.012)  # PFN not built
    sweep = acceleration_sweep(t, entry.targeted, POINTPILLARS_TOTAL)
    for rho, reported in POINTPILLARS_TOTAL.items():
        assert sweep[rho].acceleration == pytest.approx(reported, abs=0.05), rho
        assert sweep[rho].reduction == pytest.approx(POINTPILLARS_REDUCTION[rho], abs=0.01)
    assert len(sweep[10].ratios) == 17
    # with transposed convs counted by their input pixels the same layers are 91.8% of a
    # 34.17 G total, and the accelerations come out 3-4% higher
    t = meta_table("pointpillars")
    target = sum(r.macs for r in select(t, entry.targeted))
    total = summarize(t).total_macs
    for rho, reported in POINTPILLARS_TOTAL.items():
        acc = accelerated_total(t, {"targeted": rho}, targeted=entry.targeted)
        assert acc.acceleration == pytest.approx(total / (total - target + target / rho))
        assert 1.02 < acc.acceleration / reported < 1.04


def test_pv_rcnn_squeezedet_resnet_against_the_deliverable():
    entry = ZOO["pv-rcnn-bev"]
    t = meta_table("pv-rcnn-bev", deconv="output")
    bev = entry.parts["BEV backbone"]
    assert share(t, entry.targeted, bev) == pytest.approx(0.86, abs=0.005)
    for rho, reported in PV_RCNN_BEV.items():
        acc = accelerated_total(t, {"targeted": rho}, targeted=entry.targeted, scope=bev)
        assert acc.acceleration == pytest.approx(reported, abs=0.05), rho
    # SqueezeDet: expand layers of fire2-fire11 (Sec. 4.7.2)
    entry, t = ZOO["squeezedet"], meta_table("squeezedet")
    assert share(t, entry.parts["SqueezeNet"]) == pytest.approx(0.83, abs=0.01)
    curves = {c.part: c.values for c in entry.reported.curves}
    for part, tol in (("SqueezeNet", 0.005), (None, 0.01)):
        scope = None if part is None else entry.parts[part]
        for rho, reported in curves[part].items():
            acc = accelerated_total(t, {"targeted": rho}, targeted=entry.targeted, scope=scope)
            assert acc.reduction == pytest.approx(reported, abs=tol), (part, rho)
    # ResNet50-ConvDet: the feature-part reductions reproduce (the total ones do not, see
    # the zoo entry's note)
    entry, t = ZOO["resnet50-convdet"], meta_table("resnet50-convdet")
    curves = {c.part: c.values for c in entry.reported.curves}
    for rho, reported in curves["features"].items():
        acc = accelerated_total(t, {"targeted": rho}, targeted=entry.targeted,
                                scope=entry.parts["features"])
        assert acc.reduction == pytest.approx(reported, abs=0.01), rho


# ------------------------------------------------------------------------------- the CLI
def test_macs_report_text_json_and_arguments(capsys):
    text = report_macs("pointpillars", "targeted=10", deconv="output")
    assert "deblock3.deconv" in text and "28,085,059,584" in text
    assert "total acceleration 5.64x" in text and "rho=10: 5.6x [5.64x]" in text
    assert "share by type: conv 49.3% (19 layers), deconv 50.7% (3 layers)" in text
    assert "reproduce with --deconv" not in text
    assert "reproduce with --deconv output" in report_macs("pointpillars")
    data = json.loads(report_macs("mtcnn-onet", "conv2=4", as_json=True))
    assert data["total_macs"] == 12_909_952 and data["acceleration"]["ratios"] == {"conv2": 4}
    assert data["by_type"]["linear"]["layers"] == 4
    small = report_macs("mtcnn-pnet", input_shape="3,100,80")
    assert "conv4_1" in small and "2x45x35" in small

    parser = argparse.ArgumentParser()
    Macs.add_arguments(parser)
    args = parser.parse_args(["squeezedet", "--accelerate", "fire*.expand*=8",
                              "--input-shape", "3x96x320"])
    assert Macs.run(args) == 0
    out = capsys.readouterr().out
    assert "input 3x96x320" in out and "fire11.expand3x3" in out
    for bad, message in ((("yolo",), "unknown zoo model"),
                         (("squeezedet", "--accelerate", "fire*"), "not KEY=RHO"),
                         (("squeezedet", "--accelerate", "conv9=2"), "matches no layer"),
                         (("squeezedet", "--input-shape", "3,a"), "--input-shape"),
                         (("mtcnn-onet", "--input-shape", "3,24,24"), "cannot run on input")):
        with pytest.raises(ConfigError, match=message):
            Macs.run(parser.parse_args(list(bad)))
    with pytest.raises(ConfigError, match="--deconv"):
        report_macs("squeezedet", deconv="zero")


# ------------------------------------------------------------------------------- MTCNN
def test_mtcnn_state_dicts_load_strictly_and_shapes(shared_data, monkeypatch):
    monkeypatch.setenv("HWCODESIGN_SHARED_DATA", str(shared_data))
    pnet, rnet, onet = (load_mtcnn(w) for w in ("pnet", "rnet", "onet"))
    for net, path in ((pnet, "pnet.pt"), (rnet, "rnet.pt"), (onet, "onet.pt")):
        state = torch.load(shared_data / "mtcnn" / path, weights_only=True)
        mine = net.state_dict()
        assert list(mine) == list(state)
        assert all(torch.equal(mine[k], v) for k, v in state.items())
        assert not net.training
    with torch.no_grad():
        reg, prob = pnet(torch.zeros(2, 3, 12, 12))
        assert reg.shape == (2, 4, 1, 1) and prob.shape == (2, 2, 1, 1)
        reg, prob = pnet(torch.zeros(1, 3, 100, 80))  # conv 98x78, pool 49x39, 2 convs
        assert reg.shape == (1, 4, 45, 35) and prob.shape == (1, 2, 45, 35)
        reg, prob = rnet(torch.zeros(3, 3, 24, 24))
        assert reg.shape == (3, 4) and prob.shape == (3, 2)
        reg, landmarks, prob = onet(torch.rand(5, 3, 48, 48) * 2 - 1)
        assert (reg.shape, landmarks.shape, prob.shape) == ((5, 4), (5, 10), (5, 2))
        assert torch.allclose(prob.sum(1), torch.ones(5))
    assert load_mtcnn("mtcnn-onet", shared_data / "mtcnn" / "onet.pt").dense6_3.out_features == 10


def test_mtcnn_loading_errors(tmp_path, monkeypatch, shared_data):
    monkeypatch.setenv("HWCODESIGN_SHARED_DATA", str(tmp_path))
    with pytest.raises(ConfigError, match="MTCNN onet weights not found.*HWCODESIGN_SHARED_DATA"):
        load_mtcnn("onet")
    with pytest.raises(ConfigError, match="unknown MTCNN stage"):
        load_mtcnn("qnet")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a torch file")
    with pytest.raises(ModelFormatError, match="bad.pt"):
        load_mtcnn("pnet", bad)
    torch.save([1, 2], tmp_path / "list.pt")
    with pytest.raises(ModelFormatError, match="state dict"):
        load_mtcnn("pnet", tmp_path / "list.pt")
    with pytest.raises(ModelFormatError, match="does not match the MTCNN onet"):
        load_mtcnn("onet", shared_data / "mtcnn" / "pnet.pt")


def test_mtcnn_onet_recognises_dlibs_example_faces(dlib_faces, shared_data, monkeypatch):
    """A functional check of the architecture, not just of names and shapes (e.g. the
    Caffe-order flatten before the dense layers): on 48x48 crops around dlib's example faces
    O-Net says "face" and puts its eye and nose landmarks near dlib's."""
    from hwcodesign.data import load_imglab, load_rgb

    monkeypatch.setenv("HWCODESIGN_SHARED_DATA", str(shared_data))
    onet = load_mtcnn("onet")
    crops, backgrounds, boxes, truth = [], [], [], []
    for sample in load_imglab(dlib_faces / "testing_with_face_landmarks.xml"):
        img = load_rgb(sample.image_path)
        left, top, right, bottom = sample.box
        side = 1.25 * max(right - left, bottom - top)
        x0 = int((left + right) / 2 - side / 2)
        y0 = int((top + bottom) / 2 - 0.1 * (bottom - top) - side / 2)
        s = int(side)
        canvas = np.zeros((s, s, 3), np.uint8)
        h, w = img.shape[:2]
        sx, sy = max(x0, 0), max(y0, 0)
        ex, ey = min(x0 + s, w), min(y0 + s, h)
        canvas[sy - y0:ey - y0, sx - x0:ex - x0] = img[sy:ey, sx:ex]
        crops.append(_mtcnn_input(canvas))
        backgrounds.append(_mtcnn_input(img[:40, :40]))
        boxes.append((x0, y0, s, right - left))
        truth.append(sample.landmarks)
    with torch.no_grad():
        _, landmarks, prob = onet(torch.stack(crops))
        _, _, prob_bg = onet(torch.stack(backgrounds))
    assert (prob[:, 1] > 0.9).float().mean() >= 0.9 and prob_bg[:, 1].median() < 0.1
    errors = []
    for (x0, y0, s, width), lm, pts in zip(boxes, landmarks.numpy(), truth):
        xy = np.stack([x0 + lm[:5] * s, y0 + lm[5:] * s], 1)
        ref = [pts[36:42].mean(0), pts[42:48].mean(0), pts[30]]  # eyes (image left, right), nose
        errors.append([np.hypot(*(xy[i] - ref[i])) / width for i in range(3)])
    assert np.median(errors) < 0.06


def _mtcnn_input(rgb: np.ndarray) -> torch.Tensor:
    import cv2

    small = cv2.resize(rgb, (48, 48), interpolation=cv2.INTER_AREA)
    return (torch.from_numpy(small).permute(2, 0, 1).float() - 127.5) * 0.0078125


def test_mtcnn_builders_match_the_shared_state_dict_shapes(shared_data):
    for build, path in ((mtcnn_pnet, "pnet.pt"), (mtcnn_rnet, "rnet.pt"),
                        (mtcnn_onet, "onet.pt")):
        state = torch.load(shared_data / "mtcnn" / path, weights_only=True)
        mine = build().state_dict()
        assert {k: tuple(v.shape) for k, v in mine.items()} == \
            {k: tuple(v.shape) for k, v in state.items()}
