"""Stage-wise acceleration (Section 4.7.1) on the scikit-learn digits net."""

from __future__ import annotations

import copy
import json

import pytest
import torch
from torch import nn

from hwcodesign.cnn.digits import digits_loaders, evaluate, train_digits_net
from hwcodesign.cnn.layers import CodebookConv2d
from hwcodesign.cnn.macs import layer_table
from hwcodesign.cnn.stagewise import StageReport, StagewiseCompressor, default_stages
from hwcodesign.errors import ConfigError

STAGES = [["fire2.expand3x3"], ["fire3.expand1x1", "fire3.expand3x3"], ["fire4.expand3x3"]]


@pytest.fixture(autouse=True, scope="module")
def _one_torch_thread():
    """One intra-op thread: the digits net's small layers only slow down with more on a shared
    2-core machine (torch's threads spin while another process holds a core)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def trained():
    model, acc = train_digits_net(epochs=10, seed=0)
    train_loader, test_loader = digits_loaders(seed=0)
    return model, acc, train_loader, test_loader


def _eval(loader):
    return lambda m: evaluate(m, loader)


def test_digits_net_trains(trained):
    _, acc, _, _ = trained
    assert acc > 0.90  # measured 0.949 with 10 epochs, seed 0


def test_two_stage_vq(trained, tmp_path):
    base, acc, train_loader, test_loader = trained
    model = copy.deepcopy(base)
    before = {r.name: r.macs for r in layer_table(base, (1, 8, 8))}
    comp = StagewiseCompressor("vq", 8, finetune_epochs=1, progress=False)
    rep = comp.run(model, STAGES[:2], train_loader, _eval(test_loader))
    assert [r.stage for r in rep.rows] == [0, 1, 2]
    accelerated = {"fire2.expand3x3", "fire3.expand1x1", "fire3.expand3x3"}
    for name, mod in model.named_modules():
        if name in accelerated:
            assert isinstance(mod, CodebookConv2d)
            assert all(not p.requires_grad for p in mod.parameters())
        elif isinstance(mod, (nn.Conv2d, nn.Linear)):
            assert all(p.requires_grad for p in mod.parameters())
    assert not isinstance(model.fire4.expand3x3, CodebookConv2d)
    assert rep.original.accuracy == pytest.approx(acc)
    assert rep.final.accuracy > acc - 0.04  # measured: within 1 point
    # stride-1 'same' layers: the codebook count is the dense count / rho_vq = P*M / K_vq
    for row in rep.rows[1:]:
        for name in row.layers:
            assert row.layer_macs_before[name] == before[name]
            assert row.layer_macs_before[name] / row.layer_macs_after[name] == \
                pytest.approx(row.rho[name])
            mod = model.get_submodule(name)
            assert row.rho[name] == pytest.approx(
                mod.params.kernel_positions * mod.out_channels / mod.params.k)
    saved = sum(before[n] - rep.rows[-1].layer_macs_after.get(n, 0) for n in accelerated
                if n in rep.rows[-1].layer_macs_after) + \
        before["fire2.expand3x3"] - rep.rows[1].layer_macs_after["fire2.expand3x3"]
    assert rep.final.macs == sum(before.values()) - saved
    assert rep.final.acceleration == pytest.approx(sum(before.values()) / rep.final.macs)
    text = rep.format_table()
    assert "fire3.expand1x1, fire3.expand3x3" in text and "acceleration" in text
    rep.plot(tmp_path / "acc.png")
    assert (tmp_path / "acc.png").read_bytes()[:4] == b"\x89PNG"


def test_resume_skips_completed_stages(trained, tmp_path):
    base, _, train_loader, test_loader = trained
    ck = tmp_path / "ck"
    first = StagewiseCompressor("dl", 8, finetune_epochs=1, checkpoint_dir=ck, progress=False)
    part = first.run(copy.deepcopy(base), STAGES, train_loader, _eval(test_loader),
                     max_stages=2)
    assert len(part.rows) == 3
    assert (ck / "checkpoint.pt").exists()
    assert json.loads((ck / "report.json").read_text())["rows"][-1]["stage"] == 2
    torch.load(ck / "checkpoint.pt", weights_only=True)

    calls = []
    second = StagewiseCompressor("dl", 8, finetune_epochs=1, checkpoint_dir=ck, progress=False)
    orig = second._finetune
    second._finetune = lambda m, loader, stage: (calls.append(stage), orig(m, loader, stage))
    model = copy.deepcopy(base)
    resumed = second.run(model, STAGES, train_loader, _eval(test_loader))
    assert calls == [3] and resumed.resumed_stages == 2
    assert isinstance(model.fire2.expand3x3, CodebookConv2d)
    assert not model.fire2.expand3x3.atoms.requires_grad

    straight = StagewiseCompressor("dl", 8, finetune_epochs=1, progress=False).run(
        copy.deepcopy(base), STAGES, train_loader, _eval(test_loader))
    assert [r.macs for r in resumed.rows] == [r.macs for r in straight.rows]
    for a, b in zip(resumed.rows, straight.rows):
        assert a.accuracy == pytest.approx(b.accuracy, abs=1e-9)
    assert StageReport.from_dict(json.loads((ck / "report.json").read_text())).final.stage == 3

    other = StagewiseCompressor("vq", 8, finetune_epochs=1, checkpoint_dir=ck, progress=False)
    with pytest.raises(ConfigError, match="different configuration"):
        other.run(copy.deepcopy(base), STAGES, train_loader, _eval(test_loader))


@pytest.mark.parametrize("stages, match", [
    ([["fire9.expand1x1"]], "no layer named"),
    ([["fire2"]], "not a Conv2d"),
    ([["conv1"]], "does not divide"),
    ([["fire2.expand1x1"], ["fire2.expand1x1"]], "more than one stage"),
    ([[]], "empty"),
])
def test_invalid_stages(trained, stages, match):
    base, _, train_loader, test_loader = trained
    comp = StagewiseCompressor("vq", 8, progress=False)
    with pytest.raises(ConfigError, match=match):
        comp.run(copy.deepcopy(base), stages, train_loader, _eval(test_loader))


def test_default_stages_skip(trained):
    base, *_ = trained
    stages, skipped = default_stages(base, 8)
    assert ["conv1"] not in stages and "conv1" in skipped
    assert ["fire2.expand3x3"] in stages and ["conv10"] in stages


def test_per_layer_ratio(trained):
    base, _, train_loader, test_loader = trained
    comp = StagewiseCompressor("vq", {"*": 4, "*.expand3x3": 12}, finetune_epochs=0,
                               progress=False)
    rep = comp.run(copy.deepcopy(base), [["fire2.expand1x1", "fire2.expand3x3"]],
                   train_loader, _eval(test_loader))
    rho = rep.final.rho
    assert rho["fire2.expand1x1"] == pytest.approx(32 / 8)
    assert rho["fire2.expand3x3"] == pytest.approx(9 * 32 / 24)
    with pytest.raises(ConfigError, match="no per-layer ratio"):
        StagewiseCompressor("vq", {"fire3*": 4}, progress=False).run(
            copy.deepcopy(base), [["fire2.expand1x1"]], train_loader, _eval(test_loader))
