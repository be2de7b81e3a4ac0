"""cost = structure: the cost model's inventory of the kernel (capacity, types, memories, ports,
loops, datapath instances) equals the one read back from the emitted project, for every leaf
kind, storage, lane count, leaf word and type variant."""

from __future__ import annotations

import pytest

from hwcodesign.cost import estimate
from hwcodesign.emit import hls_ert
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
    est = estimate(fixed, fixed.spec, dict(design, leaf_values_per_cycle=values,
                                           ddr_port_bits=port_bits, ap_types=ap_types), "zcu104")
    path = hls_ert.export_hls(fixed, tmp_path / "p", tb_faces=_faces(),
                                   expected=emulate(fixed, _faces()), ap_types=ap_types,
                                   values_per_word=values, ddr_port_bits=port_bits,
                                   clock_mhz=est.clock_mhz, **design)
    read = read_structure(path)
    assert structure_differences(est.structure, read) == []
    # the comparison sees a change: one loop's schedule, one memory's width
    est.structure.loops[0] = type(est.structure.loops[0])("LOAD_CASCADE", 1, "off")
    assert any("LOAD_CASCADE" in d for d in structure_differences(est.structure, read))


#: every HLSDesign field with values that the kernel implements
FIELD_VALUES = {"trees_in_parallel": [1, 2, 7], "leaf_storage": ["bram", "uram", "ddr", "auto"],
                "clock_mhz": [None, 200.0], "leaf_values_per_cycle": [None, 1, 10],
                "ddr_port_bits": [32, 64, 128, 256, 512], "ap_types": [False, True]}


def test_every_design_field_and_value_is_emitted_as_estimated(tmp_path):
    """0 design values estimated but not emitted: every field of HLSDesign, each of its values
    exported through the pipeline, gives a project whose structure is the estimated one, and a
    value that changes the estimate changes the emitted files."""
    from dataclasses import fields

    from hwcodesign.cost import HLSDesign, load_target
    from hwcodesign.pipeline import export_verified

    assert set(FIELD_VALUES) == {f.name for f in fields(HLSDesign)}
    fixed = _fixed()
    target = load_target("zcu104")
    for name, values in FIELD_VALUES.items():
        seen = {}
        for value in values:
            extra = {"leaf_storage": "ddr"} if name == "ddr_port_bits" else {}
            design = HLSDesign.from_mapping({name: value, **extra})
            out = tmp_path / f"{name}-{value}"
            path, est = export_verified(fixed, out, target=target, design=design,
                                        tb_faces=_faces())
            assert structure_differences(est.structure, read_structure(path)) == [], \
                (name, value)
            emitted = "".join(p.read_text() for p in (path / "firmware").glob("*")
                              if p.suffix in (".h", ".cpp")) + (path / "build.tcl").read_text()
            key = (est.total_cycles, est.leaf_storage, str(est.structure.to_dict()))
            seen.setdefault(key, set()).add(emitted)
        # values the estimate tells apart, the kernel does too (and the other way round)
        assert all(len(texts) == 1 for texts in seen.values()), name
        emitted_all = [next(iter(t)) for t in seen.values()]
        assert len(set(emitted_all)) == len(emitted_all), name


@pytest.mark.parametrize("field", ["tree_schedule", "image_storage", "pixel_ports",
                                   "share_datapath", "transform_macs_per_cycle", "ddr_share",
                                   "ddr_overlap"])
def test_retired_design_fields_are_refused_at_every_entry(tmp_path, field):
    """A design field of earlier versions, which the kernel has no choice of, is refused with
    the same reason by HLSDesign, the explore schema and verify."""
    import yaml

    from hwcodesign.cost import RETIRED_FIELDS, HLSDesign, load_target
    from hwcodesign.errors import ConfigError
    from hwcodesign.explore.space import space_from_mapping
    from hwcodesign.pipeline import export_verified
    from hwcodesign.verify import verify_project

    value = {"tree_schedule": "pipelined", "image_storage": "onchip", "pixel_ports": 2,
             "share_datapath": False, "transform_macs_per_cycle": 8, "ddr_share": 0.5,
             "ddr_overlap": True}[field]
    reason = RETIRED_FIELDS[field][:30]
    with pytest.raises(ConfigError, match=f"{field} is not a design choice") as info:
        HLSDesign.from_mapping({field: value})
    assert reason in str(info.value)
    space = {"name": "s", "kind": "ert", "target": "zcu104", "trials": 1,
             "objectives": ["nme_fixed"], "hls": {field: [value]}}
    with pytest.raises(ConfigError, match=f"{field} is not a design choice"):
        space_from_mapping(space)
    path, _ = export_verified(_fixed(), tmp_path / "p", target=load_target("zcu104"),
                              design=HLSDesign(), tb_faces=_faces())
    config = yaml.safe_load((path / "hwcodesign.yaml").read_text())
    config["design_estimated"][field] = value
    (path / "hwcodesign.yaml").write_text(yaml.safe_dump(config))
    with pytest.raises(ConfigError, match=f"{field} is not a design choice"):
        verify_project(path)
