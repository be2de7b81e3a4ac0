"""cost = structure: the cost model's inventory of the kernel (capacity, types, memories, ports,
loops, datapath instances) equals the one read back from the emitted project, for every leaf
kind, storage, lane count, leaf word and type variant."""

from __future__ import annotations

import pytest

from hwcodesign.cost.ert_kernel import estimate_kernel
from hwcodesign.emit import hls_ert_next
from hwcodesign.ert.model import random_model
from hwcodesign.quantize import QuantSpec, quantize_ert
from hwcodesign.quantize.leaf_codebooks import compress_leaves
from hwcodesign.verify.ert_emulator import emulate
from hwcodesign.verify.ert_structure_check import read_structure, structure_differences

FACES = None


def _faces():
    global FACES
    if FACES is None:
        from hwcodesign.emit.tb_data import default_tb_faces

        FACES = default_tb_faces()[1:]   # the synthetic ones: quick
    return FACES


def _fixed(book=None, **spec):
    model = random_model(7, n_landmarks=5, n_cascades=3, n_trees=7, pool_size=11,
                         depths=[2, 4, 3])
    codes = None if book is None else compress_leaves(model, dict(dl_iterations=1, **book))
    return quantize_ert(model, QuantSpec(**spec), leaf_codebook=codes)


VARIANTS = [
    (None, {}, dict(leaf_storage=s, trees_in_parallel=lanes, ap_types=ap))
    for s in ("bram", "uram", "ddr") for lanes in (1, 3, 7) for ap in (False, True)
] + [
    (None, dict(leaf_scale="per_cascade", leaf_bits=12), dict(leaf_storage="bram",
                                                              trees_in_parallel=2)),
    (None, {}, dict(leaf_storage="uram", values_per_word=1)),
    (None, {}, dict(leaf_storage="bram", values_per_word=10, trees_in_parallel=4)),
    (None, dict(leaf_bits=24), dict(leaf_storage="ddr", ddr_port_bits=256, ap_types=True)),
    (None, dict(leaf_bits=8), dict(leaf_storage="ddr", ddr_port_bits=64)),
] + [
    (book, {}, dict(leaf_storage=s, trees_in_parallel=lanes, ap_types=ap))
    for book in (dict(codewords=6), dict(method="dl", atoms=5, nonzeros=2))
    for s in ("bram", "uram") for lanes in (1, 4) for ap in (False, True)
]


@pytest.mark.parametrize("book, spec, design", VARIANTS,
                         ids=[f"{'plain' if b is None else b.get('method', 'vq')}-"
                              + "-".join(f"{k}={v}" for k, v in {**s, **d}.items())
                              for b, s, d in VARIANTS])
def test_estimated_structure_is_the_emitted_one(tmp_path, book, spec, design):
    fixed = _fixed(book, **spec)
    design = dict(design)
    ap_types = design.pop("ap_types", False)
    values = design.pop("values_per_word", None)
    port_bits = design.pop("ddr_port_bits", 128)
    est = estimate_kernel(fixed, fixed.spec, dict(design, leaf_values_per_cycle=values,
                                                  ddr_port_bits=port_bits), "zcu104",
                          ap_types=ap_types)
    path = hls_ert_next.export_hls(fixed, tmp_path / "p", tb_faces=_faces(),
                                   expected=emulate(fixed, _faces()), ap_types=ap_types,
                                   values_per_word=values, ddr_port_bits=port_bits,
                                   clock_mhz=est.clock_mhz, **design)
    read = read_structure(path)
    assert structure_differences(est.structure, read) == []
    # the comparison sees a change: one loop's schedule, one memory's width
    est.structure.loops[0] = type(est.structure.loops[0])("LOAD_CASCADE", 1, "off")
    assert any("LOAD_CASCADE" in d for d in structure_differences(est.structure, read))
