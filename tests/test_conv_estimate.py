"""The codebook-convolution kernel's latency/resource estimate and its verify checks."""

from __future__ import annotations

import pytest
from test_hls_conv import needs_gxx, random_layer

from hwcodesign.cost import bram18_for
from hwcodesign.cost.conv_estimate import ADD_FILL, MAC_FILL, ConvDims, estimate_conv
from hwcodesign.pipeline import export_verified_conv
from hwcodesign.quantize.fixed_conv import ConvQuantSpec, quantize_conv
from hwcodesign.verify import verify_project


def test_cycles_and_memories_by_hand():
    spec = ConvQuantSpec()
    # VQ: 8 in, 5 out, 3x3, N'=4 (S=2), K=6, no padding, 6x7 input -> 4x5 output
    vq = quantize_conv(random_layer("vq", n=8, m=5, sub=4, k=6), spec)
    d = ConvDims.of(vq, (6, 7))
    assert d.output_size == (4, 5) and d.subspaces == 2
    e = estimate_conv(d, spec, "zcu104")
    p, q = 42, 20
    assert e.cycles["responses"] == 2 * 6 * (p + 4 * (p + MAC_FILL) + p)
    assert e.cycles["taps"] == 9 * 2 * 5 * 4 * (5 + ADD_FILL)   # every tap inside the image
    assert e.cycles["bias"] == e.cycles["store"] == 5 * q
    assert e.latency_ms == pytest.approx(e.total_cycles / 300e3)
    mem = {m["name"]: m for m in e.memories}
    assert mem["responses"]["bits"] == 2 * 6 * p * spec.response_bits
    assert mem["codebook"]["bits"] == 2 * 4 * 6 * spec.weight_bits
    assert e.resources["bram18"] == sum(bram18_for(m["depth"], m["width_bits"])
                                        for m in e.memories)
    assert e.resources["dsps"] == 1

    # DL with padding 1 and stride 2: L=3 atoms, alpha=2; the taps in the padding are skipped
    dl = quantize_conv(random_layer("dl", n=8, m=5, sub=4, k=6, dict_size=3, alpha=2,
                                    padding=1, stride=2), spec)
    d = ConvDims.of(dl, (6, 7))
    assert d.output_size == (3, 4)
    e = estimate_conv(d, spec, "zcu104")
    assert e.cycles["responses"] == (2 * 3 * (p + 4 * (p + MAC_FILL) + p)
                                     + 2 * 6 * (p + 2 * (p + MAC_FILL) + p))
    # rows per tap row u (offset u - 1): 2, 3, 3 of 3; columns per tap column: 3, 4, 3 of 4
    assert e.cycles["taps"] == sum(2 * 5 * r * (c + ADD_FILL)
                                   for r in (2, 3, 3) for c in (3, 4, 3))
    assert e.resources["dsps"] == 2 and "atom_responses" in {m["name"] for m in e.memories}
    # the recorded layer entry gives the same estimate as the FixedConv
    from hwcodesign.emit.hls_conv import layer_config

    again = estimate_conv(ConvDims.from_layer(layer_config(dl, (6, 7))), spec, "zcu104")
    assert again.cycles == e.cycles and again.resources == e.resources


@needs_gxx
def test_verify_checks_conv_latency_and_resources(tmp_path):
    fixed = quantize_conv(random_layer("vq", n=8, m=4, sub=4, k=5), ConvQuantSpec())
    project = export_verified_conv(fixed, tmp_path / "p", input_size=(6, 6), name="vq",
                                   extra_config={"target": {"name": "zcu104"}})
    est = estimate_conv(ConvDims.of(fixed, (6, 6)), fixed.spec, "zcu104")
    ok = verify_project(project, latency_budget_ms=est.latency_ms * 1.01)
    rows = {c.name: c for c in ok.checks}
    assert ok.passed and rows["latency"].passed and rows["resources on zcu104"].passed
    assert f"{est.total_cycles:,} cycles" in rows["latency"].detail
    tight = verify_project(project, latency_budget_ms=est.latency_ms * 0.99)
    assert not tight.passed and not {c.name: c for c in tight.checks}["latency"].passed
    # --target overrides the recorded one: the check follows that board's capacity
    other = verify_project(project, target="ultra96v2")
    row = {c.name: c for c in other.checks}["resources on ultra96v2"]
    small = estimate_conv(ConvDims.of(fixed, (6, 6)), fixed.spec, "ultra96v2")
    assert row.passed == (not small.violations())
    assert f"bram18 {100 * small.utilization()['bram18']:.1f}%" in row.detail
