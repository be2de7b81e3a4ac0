"""Fixed-point codebook convolution kernels: the compiled HLS kernel equals the numpy emulator
bit for bit (VQ and DL, strides, padding, dilation, non-square kernels, saturating and
wrapping accumulators); the multiplications equal T_vq / T_dl and the layer's count; the fixed
point stays within an analytic error bound of the float layer; hostile names compile; a
tampered golden vector fails verify; ``export hls CHECKPOINT.pt --layer`` -> ``verify``."""

from __future__ import annotations

import os
import re
import shutil

import numpy as np
import pytest
import torch
import yaml
from torch import nn

from hwcodesign.cli import main
from hwcodesign.cnn.codebooks import Codebook, select_parameters
from hwcodesign.cnn.layers import CodebookConv2d
from hwcodesign.emit.hls_conv import export_conv_hls, kernel_identifier, read_tensors, write_tensors
from hwcodesign.errors import ConfigError, ExportError, VerifyError
from hwcodesign.pipeline import export_verified_conv
from hwcodesign.quantize.fixed_conv import ConvQuantSpec, quantize_conv
from hwcodesign.verify import verify_project
from hwcodesign.verify.conv_emulator import ConvCounters, emulate_conv, emulate_dense
from hwcodesign.verify.conv_project import run_conv_testbench

needs_gxx = pytest.mark.skipif(shutil.which(os.environ.get("CXX") or "g++") is None,
                               reason="g++ is needed to compile the exported kernels")


def random_layer(method, *, n=8, m=5, kernel=(3, 3), sub=4, k=6, dict_size=3, alpha=2,
                 stride=1, padding=0, dilation=1, bias=True, seed=0, scale=1.0):
    """A CodebookConv2d (float64) with a random codebook: assignments, codewords or atoms and
    Lambda (distinct atom rows per representative) drawn from ``seed``."""
    rng = np.random.default_rng(seed)
    extra = {"dict_size": dict_size, "alpha": alpha} if method == "dl" else {}
    params = select_parameters(m, n, kernel, method, k=k, subspace_dim=sub, **extra)
    s, positions = params.n_subspaces, params.kernel_positions
    assign = rng.integers(0, k, (s, positions * m))
    if method == "vq":
        book = Codebook(params, assign, codewords=rng.uniform(-scale, scale, (s, k, sub)))
    else:
        index = np.stack([np.stack([rng.permutation(dict_size)[:alpha] for _ in range(k)])
                          for _ in range(s)])
        book = Codebook(params, assign, atoms=rng.uniform(-scale, scale, (s, dict_size, sub)),
                        lam_index=index, lam_value=rng.uniform(-1.5, 1.5, (s, k, alpha)))
    b = torch.as_tensor(rng.uniform(-0.5, 0.5, m)) if bias else None
    return CodebookConv2d(book, b, stride=stride, padding=padding, dilation=dilation,
                          dtype=torch.float64)


def random_inputs(spec, shape, count=3, seed=1):
    lo, hi = -(1 << (spec.input_bits - 1)), (1 << (spec.input_bits - 1)) - 1
    rng = np.random.default_rng(seed)
    return rng.integers(lo, hi + 1, (count, *shape))


CASES = {
    "vq-3x3-pad1": dict(method="vq", layer=dict(padding=1), size=(6, 7)),
    "vq-2x3-stride-dilation": dict(method="vq", layer=dict(n=6, sub=3, kernel=(2, 3),
                                                           stride=(2, 1), padding=(0, 2),
                                                           dilation=(1, 2), bias=False),
                                   size=(7, 8)),
    "dl-3x1-stride2-dil2": dict(method="dl", layer=dict(kernel=(3, 1), k=7, stride=2,
                                                        padding=1, dilation=2), size=(9, 6)),
    "dl-1x1": dict(method="dl", layer=dict(n=4, sub=2, kernel=(1, 1), k=3, dict_size=2),
                   size=(4, 5)),
    # accumulators too narrow for the products: saturate / wrap on nearly every input
    "vq-saturate": dict(method="vq", layer=dict(kernel=(2, 2), padding=1, scale=2.0),
                        size=(5, 5), spec=dict(acc_bits=11, response_bits=10, out_bits=8)),
    "dl-wrap": dict(method="dl", layer=dict(kernel=(3, 2), padding=(1, 0), scale=2.0),
                    size=(5, 6), spec=dict(acc_bits=10, acc_overflow="wrap", lam_bits=6,
                                           out_bits=8)),
}


@needs_gxx
@pytest.mark.parametrize("case", list(CASES))
def test_kernel_equals_emulator(tmp_path, case):
    c = CASES[case]
    spec = ConvQuantSpec(**c.get("spec", {}))
    layer = random_layer(c["method"], seed=len(case), **c["layer"])
    fixed = quantize_conv(layer, spec)
    x = random_inputs(spec, (layer.in_channels, *c["size"]))
    x[1] = (1 << (spec.input_bits - 1)) - 1  # every value at its largest
    project = export_verified_conv(fixed, tmp_path / case, input_size=c["size"],
                                   tb_inputs=x, name=case)
    run = run_conv_testbench(project)
    assert run["passed"] and run["mismatches"] == 0, run["first"]
    # the kernel's output is the emulator's, which the testbench read from expected.bin
    np.testing.assert_array_equal(run["output"], emulate_conv(fixed, x))
    h, w = c["size"]
    assert run["macs_per_input"] == fixed.macs(h, w)
    exact = yaml.safe_load((project / "hwcodesign.yaml").read_text())["design"]["exact_loops"]
    # wide accumulators: every loop is proved overflow-free (plain adds); narrow: the rule runs
    assert all(exact.values()) if "spec" not in c else not any(exact.values())
    if "spec" in c:  # the overflow rule really acted: a 32-bit accumulator gives other outputs
        wide = ConvQuantSpec(**{**c["spec"], "acc_bits": 32})
        assert not np.array_equal(emulate_conv(quantize_conv(layer, wide), x), run["output"])
    report = verify_project(project)
    assert report.passed, report.format_table()


@pytest.mark.parametrize("method", ["vq", "dl"])
def test_macs_equal_formula_and_layer_count(method):
    layer = random_layer(method, n=12, m=7, kernel=(3, 2), sub=4, k=5, dict_size=4, alpha=3,
                         stride=(2, 1), padding=(1, 0))
    fixed = quantize_conv(layer, ConvQuantSpec())
    b, h, w = 2, 9, 5
    counters = ConvCounters()
    emulate_conv(fixed, random_inputs(fixed.spec, (12, h, w), count=b), counters)
    m2, n, s = h * w, 12, 3
    # the reference's formulas, eqs. (10) and (12), with m^2 the input positions
    formula = m2 * n * 5 if method == "vq" else m2 * (n * 4 + 3 * s * 5)
    assert counters.per_input()["macs"] == formula
    assert counters.macs == b * formula == layer.count_multiplications((b, n, h, w))
    if method == "dl":
        assert counters.counts["lambda_macs"] == b * m2 * 3 * s * 5


@pytest.mark.parametrize("method", ["vq", "dl"])
def test_fixed_point_within_analytic_bound_of_float(method):
    """|Z_fixed - Z_float| is at most the sum of the rounding and floor errors of each step
    (computed here from the spec, the input range and the layer's values)."""
    layer = random_layer(method, n=8, m=6, kernel=(3, 3), sub=4, k=6, padding=1, seed=7)
    spec = ConvQuantSpec()
    fixed = quantize_conv(layer, spec)
    x = random_inputs(spec, (8, 8, 8), count=4, seed=3)
    got = emulate_conv(fixed, x) / 2.0 ** spec.out_frac
    xf = x / 2.0 ** spec.input_frac
    want = layer(torch.as_tensor(xf)).detach().numpy()
    x_max, sub = np.abs(xf).max(), 4
    f_err = 2.0 ** -(fixed.weight_frac + 1)                  # rounding of a codeword / atom
    resp = sub * x_max * f_err + 2.0 ** -spec.response_frac  # + the floor of step 1
    if method == "dl":
        lam = np.abs(layer.codebook.lam_value).max() + 2.0 ** -(fixed.lam_frac + 1)
        y_max = sub * x_max * np.abs(layer.codebook.atoms).max()
        resp = fixed.alpha * (lam * resp + y_max * 2.0 ** -(fixed.lam_frac + 1)) + \
            2.0 ** -spec.response_frac
    taps = 9 * fixed.n_subspaces
    bound = taps * resp + 2.0 ** -(spec.response_frac + 1) + 2.0 ** -spec.out_frac
    err = np.abs(got - want).max()
    assert err <= bound, (err, bound)
    assert bound < 0.2 * np.abs(want).max()  # the bound is tight enough to mean something
    # the dense twin (the direct kernel's arithmetic) approximates the same float layer
    dense = emulate_dense(fixed, x) / 2.0 ** spec.out_frac
    assert np.abs(dense - want).max() <= bound


@needs_gxx
def test_direct_kernel_equals_dense_reference(tmp_path):
    layer = random_layer("dl", n=8, m=4, kernel=(2, 3), stride=(1, 2), padding=(1, 1), seed=5)
    fixed = quantize_conv(layer, ConvQuantSpec(acc_bits=14))
    x = random_inputs(fixed.spec, (8, 6, 7))
    project = export_verified_conv(fixed, tmp_path / "direct", input_size=(6, 7),
                                   structure="direct", tb_inputs=x)
    run = run_conv_testbench(project)
    assert run["passed"], run["first"]
    np.testing.assert_array_equal(run["output"], emulate_dense(fixed, x))
    assert run["macs_per_input"] == fixed.dense_macs(6, 7) == 7 * 4 * 6 * 4 * 8  # HO WO P M N
    assert verify_project(project).passed


HOSTILE = ["responses", '*/ #error "x" \\\n??/ $(rm -rf ~); `id`', "模型 ü", ""]


@needs_gxx
def test_hostile_names_compile(tmp_path):
    layer = random_layer("vq", n=4, m=3, kernel=(1, 2), sub=2, k=3)
    fixed = quantize_conv(layer, ConvQuantSpec())
    for i, name in enumerate(HOSTILE):
        ident = kernel_identifier(name)
        assert re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", ident) and ident not in ("int", "responses")
        project = export_verified_conv(fixed, tmp_path / f"p{i}", input_size=(3, 3), name=name)
        assert (project / "firmware" / f"{ident}.cpp").is_file()
        config = yaml.safe_load((project / "hwcodesign.yaml").read_text())
        assert config["name"] == name and config["identifier"] == ident
        for path in [*(project / "firmware").iterdir(), *(project / "tb").iterdir()]:
            text = path.read_text()
            # the name never closes a comment: "*/" only inside its escaped string literal
            assert all(line.startswith("const char *const LAYER_NAME = ")
                       for line in text.splitlines() if "*/" in line)
            assert not any(line.lstrip().startswith("#error") for line in text.splitlines())
        assert run_conv_testbench(project)["passed"], name


@needs_gxx
def test_tampered_projects_fail_verify(tmp_path, capsys):
    layer = random_layer("dl", n=4, m=3, kernel=(2, 2), sub=2, k=4, padding=1)
    fixed = quantize_conv(layer, ConvQuantSpec())
    project = export_verified_conv(fixed, tmp_path / "p", input_size=(4, 4))
    assert main(["verify", str(project)]) == 0
    assert "result: all checks passed" in capsys.readouterr().out
    golden = project / "tb_data" / "expected.bin"
    good = golden.read_bytes()
    values = read_tensors(golden)
    values[1, 2, 0, 3] += 1  # one value of one golden vector
    golden.write_bytes(write_tensors(values))
    assert main(["verify", str(project)]) == 1
    text = capsys.readouterr().out
    assert "FAIL  csim vs emulator" in text and "1 of" in text and "input 1" in text
    golden.write_bytes(good)
    config_path = project / "hwcodesign.yaml"
    config = yaml.safe_load(config_path.read_text())
    config["emulator_counts_per_input"]["macs"] += 1  # a count that is not the formula's
    config_path.write_text(yaml.safe_dump(config))
    report = verify_project(project, mac_budget=10)
    failed = {c.name for c in report.checks if not c.passed}
    assert failed == {"MACs = formula", "MACs"}
    # a truncated golden file is an error, not a pass
    golden.write_bytes(good[:-4])
    with pytest.raises(VerifyError):
        verify_project(project)


@needs_gxx
def test_resources_and_mac_checks_fail(tmp_path, capsys):
    """A layer whose response planes fill 572 BRAM18 fits the ZCU104 (624) but not the
    Ultra96-V2 (432); a MAC budget one below T_vq fails, T_vq itself passes: exit 1 and the
    FAIL rows, with csim and the formula still passing."""
    layer = random_layer("vq", n=8, m=32, kernel=(3, 3), sub=4, k=256)
    fixed = quantize_conv(layer, ConvQuantSpec())
    project = export_verified_conv(fixed, tmp_path / "p", input_size=(32, 32),
                                   tb_inputs=random_inputs(ConvQuantSpec(), (8, 32, 32), 1),
                                   extra_config={"target": {"name": "zcu104"}})
    macs = fixed.macs(32, 32)
    assert main(["verify", str(project), "--mac-budget", str(macs)]) == 0
    text = capsys.readouterr().out
    assert "PASS  resources on zcu104" in text and "PASS  MACs = formula" in text, text
    assert main(["verify", str(project), "--target", "ultra96v2", "--mac-budget",
                 str(macs - 1)]) == 1
    text = capsys.readouterr().out
    assert re.search(r"FAIL  MACs +[\d,]+ per input, budget", text), text
    assert re.search(r"FAIL  resources on ultra96v2 +bram18: needs \d+, ultra96v2 has 432",
                     text), text
    assert "PASS  csim vs emulator" in text and "PASS  MACs = formula" in text
    assert "result: FAILED" in text


def test_spec_yaml_and_validation(tmp_path):
    spec = ConvQuantSpec(acc_bits=20, acc_overflow="wrap", out_frac=4)
    spec.save(tmp_path / "q.yaml")
    assert ConvQuantSpec.load(tmp_path / "q.yaml") == spec
    for bad, match in [({"acc_bits": 40}, "acc_bits"), ({"acc_overflow": "clip"}, "acc_overflow"),
                       ({"input_bits": 16, "weight_bits": 16}, "at most 31"),
                       ({"out_frac": 12}, "out_frac"), ({"bogus": 1}, "unknown field"),
                       ({"input_frac": 1.5}, "integer")]:
        with pytest.raises(ConfigError, match=match):
            ConvQuantSpec.from_mapping(bad)
    # a layer whose weights the spec cannot hold is refused with the field's name
    big = random_layer("vq", n=4, m=2, kernel=(1, 1), sub=2, k=2, scale=500.0)
    with pytest.raises(ConfigError, match="weight_bits"):
        quantize_conv(big, ConvQuantSpec(weight_bits=4))
    with pytest.raises(ConfigError, match="response_frac"):
        quantize_conv(random_layer("vq", n=4, m=2, kernel=(1, 1), sub=2, k=2, scale=100.0),
                      ConvQuantSpec(input_frac=0, response_frac=15))


def test_export_refuses_bad_arguments_and_leaves_nothing(tmp_path):
    layer = random_layer("vq", n=4, m=2, kernel=(3, 3), sub=2, k=2)
    fixed = quantize_conv(layer, ConvQuantSpec())
    out = tmp_path / "p"
    with pytest.raises(ExportError, match="expected="):
        export_conv_hls(fixed, out, input_size=(4, 4))
    with pytest.raises(ConfigError, match="smaller than"):
        export_conv_hls(fixed, out, input_size=(2, 2))
    with pytest.raises(ConfigError, match="structure"):
        export_conv_hls(fixed, out, input_size=(4, 4), structure="winograd")
    with pytest.raises(VerifyError, match="input_bits"):
        emulate_conv(fixed, np.full((1, 4, 4, 4), 1000))
    assert not out.exists() and not list(tmp_path.iterdir())
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "keep.txt").write_text("user data")
    with pytest.raises(ExportError, match="not a hwcodesign export"):
        export_verified_conv(fixed, tmp_path / "mine", input_size=(4, 4))
    assert (tmp_path / "mine" / "keep.txt").read_text() == "user data"


class _Net(nn.Module):
    def __init__(self):
        super().__init__()
        self.features = nn.Sequential(nn.Conv2d(8, 6, (3, 2), padding=(1, 0)), nn.ReLU())
        self.head = nn.Linear(6 * 5 * 4, 2)

    def forward(self, x):
        return self.head(self.features(x).flatten(1))


@needs_gxx
def test_cli_exports_a_checkpoint_layer_and_verifies(tmp_path, capsys):
    from hwcodesign.cnn.stagewise import StagewiseCompressor

    torch.manual_seed(0)
    net = _Net()
    loader = [(torch.randn(4, 8, 5, 5), torch.randint(0, 2, (4,)))]
    ck = tmp_path / "ck"
    StagewiseCompressor("dl", 4, subspace_dim=8, finetune_epochs=0, checkpoint_dir=ck,
                        progress=False, n_init=1, max_iter=3).run(
        net, [["features.0"]], loader, lambda model: 0.5)
    quant = tmp_path / "q.yaml"
    ConvQuantSpec(acc_overflow="wrap").save(quant)
    out = tmp_path / "proj"
    args = ["export", "hls", str(ck / "checkpoint.pt"), "--layer", "features.0", "--quant",
            str(quant), "--target", "zcu104", "--out", str(out), "--input-size", "5,5"]
    assert main(args) == 0
    assert "HLS project ->" in capsys.readouterr().out
    assert main(["verify", str(out), "--mac-budget", "1e6"]) == 0
    assert "result: all checks passed" in capsys.readouterr().out
    config = yaml.safe_load((out / "hwcodesign.yaml").read_text())
    assert config["kind"] == "conv_hls" and config["quant_spec"]["acc_overflow"] == "wrap"
    # the exported layer is the checkpoint's: its float forward matches the fixed point
    layer = net.features[0]
    fixed = quantize_conv(layer, ConvQuantSpec(acc_overflow="wrap"))
    assert config["macs_per_input"] == fixed.macs(5, 5) == layer.count_multiplications(
        (1, 8, 5, 5))
    np.testing.assert_array_equal(read_tensors(out / "tb_data" / "expected.bin"),
                                  emulate_conv(fixed, read_tensors(out / "tb_data" /
                                                                   "inputs.bin")))
    bad = args[:4] + ["nope"] + args[5:]
    assert main(bad) == 2
    assert "no codebook layer 'nope'" in capsys.readouterr().err
