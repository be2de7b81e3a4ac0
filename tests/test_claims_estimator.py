"""Claims of ``hwcodesign/cost/ESTIMATOR.md`` that no other test states exactly (issue 18):
the constants table against the code that uses them (estimator and emitter alike), dlib-68's
DDR roofline figures and DSP count, the model-load time against the emitted model image, the
leaf word, the ``auto`` storage's URAM threshold and the fit check's wording and default."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
import yaml

from hwcodesign.cost import ModelDims, Widths, estimate, list_targets, load_target
from hwcodesign.cost.ert_kernel import LogicConstants
from hwcodesign.resources import bundled

ESTIMATOR = Path(__file__).resolve().parent.parent / "hwcodesign" / "cost" / "ESTIMATOR.md"
#: dlib's 68-point model shape: 15 cascades of 500 trees of depth 4, pool 400
DLIB68 = ModelDims(68, [(500, 4, 400)] * 15)


def _constants_table() -> dict[str, float]:
    """Name -> value of every row of the document's table of constants (section "The
    constants"): a row names one or more constants and gives as many values."""
    text = ESTIMATOR.read_text(encoding="utf-8")
    section = text[text.index("The constants, and which are calibrated"):]
    out = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 4 or not cells[0] or cells[0] in ("constant", "---") \
                or cells[0].startswith("-"):
            continue
        names = [n.strip() for n in cells[0].split(",")]
        values = [float(re.match(r"[\d,]*\.?\d+", v.strip()).group(0).replace(",", ""))
                  for v in cells[1].split(", ")]
        assert len(names) == len(values), line
        out.update(zip(names, values))
    return out


def _code_values() -> dict[str, list[float]]:
    """Name -> every value the code gives that constant (a constant the estimator and the
    emitter each define must be the same in both)."""
    from hwcodesign.cost import ert_kernel, ert_structure, fpga_blocks
    from hwcodesign.emit import ert_layout, hls_ert_parts

    k = LogicConstants()
    values = {name: [getattr(fpga_blocks, name)] for name in
              ("READ_LATENCY", "MUL_LATENCY", "ADD_LATENCY", "LOOP_OVERHEAD", "CALL_OVERHEAD")}
    values.update({
        "DDR_LATENCY_NS": [fpga_blocks.DDR_LATENCY_NS, ert_kernel.DDR_LATENCY_NS,
                           ert_structure.DDR_LATENCY_NS],
        "IMAGE_OUTSTANDING": [ert_structure.IMAGE_OUTSTANDING, hls_ert_parts.IMAGE_OUTSTANDING],
        "ROW_OUTSTANDING": [ert_structure.ROW_OUTSTANDING, hls_ert_parts.ROW_OUTSTANDING,
                            fpga_blocks.DDR_OUTSTANDING],
        "DDR_SHARE": [ert_kernel.DDR_SHARE], "CALL_US": [ert_kernel.CALL_US],
        "LUTRAM_MAX_BITS": [ert_structure.LUTRAM_MAX_BITS, ert_layout.LUTRAM_MAX_BITS]})
    for name in ("control_luts", "m_axi_luts", "adder_luts", "mux_luts", "lutram_luts",
                 "shifter_luts", "control_ffs", "m_axi_ffs", "pipeline_ffs", "register_ffs",
                 "dsp_scale"):
        values[name] = [getattr(k, name)]
    return values


def test_the_constants_table_is_the_code():
    documented, code = _constants_table(), _code_values()
    assert sorted(documented) == sorted(code)
    for name, value in documented.items():
        assert all(v == value for v in code[name]), (name, value, code[name])


def test_no_target_is_calibrated(monkeypatch):
    """"No target has a calibration file yet": every bundled FPGA's estimate says so."""
    from hwcodesign.cost.calibration import calibration_path

    monkeypatch.delenv("HWCODESIGN_CALIBRATION_DIR", raising=False)
    for name in list_targets("fpga"):
        assert not calibration_path(name).exists(), name
        e = estimate(ModelDims(2, [(4, 2, 10)]), None, None, name)
        assert e.to_dict()["calibrated"] is False and e.constants == LogicConstants()


def test_dlib68_ddr_rows_are_the_roofline_of_section_3():
    """7,500 rows of 136 16-bit values, 17 words of 128 bits each, 127,500 port words, 0.425 ms
    at 300 MHz; r = 17 (16 rows in flight cover the 75-cycle latency, and B = 32 bytes a cycle
    on a ZCU104 exceeds the port's 16)."""
    e = estimate(DLIB68, Widths(leaf_bits=16), {"leaf_storage": "ddr"}, "zcu104")
    assert e.clock_mhz == 300 and e.ddr["port_bits"] == 128
    assert e.structure.capacity["WORDS_PER_ROW"] == math.ceil(136 * 16 / 128) == 17
    assert e.cycles["ddr_transfer"] == 7_500 * 17 == 127_500
    assert 127_500 / (e.clock_mhz * 1e3) == pytest.approx(0.425)
    lat, b = e.ddr["latency_cycles"], e.ddr["bytes_per_cycle"]
    assert lat == 75 and b == 19.2 * 0.5 * 1000 / 300 == 32.0
    r = max(17, math.ceil((lat + 17) / 16), math.ceil(17 * 16 / b))
    assert r == 17 == e.structure.loop("FETCH").ii
    assert e.ddr["bytes_per_face"] == 7_500 * 136 * 2


@pytest.fixture(scope="module")
def dlib68_fixed(dlib_model_path):
    from hwcodesign.ert import load_dat
    from hwcodesign.quantize import quantize_ert

    return quantize_ert(load_dat(dlib_model_path("shape_predictor_68_face_landmarks.dat")))


def test_dlib68_shared_datapath_counts_38_dsps(dlib68_fixed):
    """Section 5: "dlib-68's shared datapath counts 38 DSP48E2", whatever the leaves' storage
    or the lanes (every cascade shares one datapath)."""
    for design in (None, {"leaf_storage": "bram"}, {"leaf_storage": "ddr",
                                                    "trees_in_parallel": 4}):
        e = estimate(dlib68_fixed, dlib68_fixed.spec, design, "zcu104")
        assert e.resources["dsps"] == 38, design


def test_a_violation_reads_as_documented(dlib68_fixed, tmp_path):
    """Section 7's example is dlib-68's leaves in BRAM at the default spec; the check compares
    with the whole capacity by default (``max_utilization`` 1.0)."""
    e = estimate(dlib68_fixed, dlib68_fixed.spec, {"leaf_storage": "bram"}, "zcu104")
    assert e.violations() == ["bram18: needs 16361, zcu104 has 624"]
    assert "`bram18: needs 16361, zcu104 has 624`" in ESTIMATOR.read_text(encoding="utf-8")
    small = estimate(ModelDims(5, [(100, 4, 300)] * 3), None,
                     {"leaf_storage": "bram", "trees_in_parallel": 4}, "zcu104")
    need = small.resources["bram18"]
    assert need > 0
    board = yaml.safe_load((bundled("targets") / "zcu104.yaml").read_text())
    for capacity, fits in ((need, True), (need - 1, False)):
        board["bram18"] = capacity
        path = tmp_path / f"b{capacity}.yaml"
        path.write_text(yaml.safe_dump(board))
        assert small.fits(path) is fits
        assert small.violations(path) == ([] if fits else
                                          [f"bram18: needs {need}, b{capacity} has {capacity}"])


@pytest.mark.parametrize("n", [1, 2, 5, 68])
@pytest.mark.parametrize("leaf_bits", [4, 8, 12, 16, 24])
@pytest.mark.parametrize("ap_types", [False, True])
def test_the_leaf_word_holds_72_bits_of_leaves_at_most_2n(n, leaf_bits, ap_types):
    """``leaf_values_per_cycle`` null: floor(72 / leaf storage bits), at most 2N; the storage
    bits are the leaves' width with ap_types, else their ``<cstdint>`` container's."""
    container = {4: 8, 8: 8, 12: 16, 16: 16, 24: 32}[leaf_bits]
    bits = leaf_bits if ap_types else container
    e = estimate(ModelDims(n, [(4, 2, 10)]), Widths(leaf_bits=leaf_bits),
                 {"leaf_storage": "bram", "ap_types": ap_types}, "zcu104")
    assert e.structure.capacity["VALUES_PER_WORD"] == min(72 // bits, 2 * n)


def test_auto_tries_uram_first_from_one_urams_worth_of_leaves():
    """Section 4: URAM first when the leaf table Σ T·2^d·2N·leaf_bits is at least one URAM,
    294,912 bits, and the part has URAM; else BRAM first."""
    def auto(trees, target):
        dims = ModelDims(9, [(trees, 4, 20)])
        assert dims.leaf_values() * 16 == trees * 16 * 18 * 16
        return estimate(dims, Widths(leaf_bits=16), None, target).leaf_storage

    assert 64 * 16 * 18 * 16 == 294_912
    assert (auto(63, "zcu104"), auto(64, "zcu104")) == ("bram", "uram")
    assert auto(64, "ultra96v2") == "bram"            # no URAM on the part


def _project(tmp_path, design, **spec):
    from hwcodesign.cost import HLSDesign
    from hwcodesign.ert.model import random_model
    from hwcodesign.pipeline import export_verified
    from hwcodesign.quantize import QuantSpec, quantize_ert

    fixed = quantize_ert(random_model(4, n_landmarks=5, n_cascades=2, n_trees=9, depth=3,
                                      pool_size=12), QuantSpec(**spec))
    return export_verified(fixed, tmp_path, target=load_target("zcu104"),
                           design=HLSDesign(**design))


@pytest.mark.parametrize("design,spec", [
    ({"leaf_storage": "bram"}, {}),
    ({"leaf_storage": "ddr", "trees_in_parallel": 3}, {}),
    ({"leaf_storage": "uram", "trees_in_parallel": 2}, {"leaf_scale": "per_cascade"}),
], ids=["bram", "ddr-3-lanes", "uram-2-lanes"])
def test_model_load_time_counts_the_emitted_model_image(tmp_path, design, spec):
    """Section 3: max(words, ceil(8 · words / B)) + (lat + LOOP_OVERHEAD) per memory loop,
    words = the model image's 64-bit words: the words of the ``model.bin`` the project holds."""
    from hwcodesign.emit.ert_layout import KernelLayout, read_model_file

    path, est = _project(tmp_path / "proj", design, **spec)
    config = yaml.safe_load((path / "hwcodesign.yaml").read_text())
    _, words = read_model_file((path / "tb_data" / "model.bin").read_bytes())
    loops = len(KernelLayout.from_dict(config["layout"]).model_memories)
    b, lat = 19.2 * 0.5 * 1000 / 300, 75
    assert est.load["words"] == len(words) and est.load["bytes"] == 8 * len(words)
    assert est.load["cycles"] == max(len(words), math.ceil(8 * len(words) / b)) + \
        loops * (lat + 1)


@pytest.mark.parametrize("dims,port_bits,words", [
    (DLIB68, 128, 17), (ModelDims(5, [(10, 3, 20)]), 64, 3)], ids=["dlib68-128", "small-64"])
def test_the_ports_are_section_2s(dims, port_bits, words):
    """``image`` (gmem0, 8 bits, 32 reads outstanding), ``landmarks`` (gmem0, 32 bits),
    ``model`` (gmem1, 64 bits, bursts of 64), ``leaves`` (gmem2, ``ddr_port_bits``, bursts of
    next-pow2(W), 16 rows in flight), the scalars on s_axilite."""
    e = estimate(dims, None, {"leaf_storage": "ddr", "ddr_port_bits": port_bits}, "zcu104")
    assert e.structure.capacity["WORDS_PER_ROW"] == words
    ports = {p.name: p for p in e.structure.ports}
    m_axi = {n: (p.bundle, p.bits, p.burst, p.outstanding) for n, p in ports.items()
             if p.interface == "m_axi"}
    assert m_axi == {"image": ("gmem0", 8, 2, 32), "landmarks": ("gmem0", 32, None, None),
                     "model": ("gmem1", 64, 64, None),
                     "leaves": ("gmem2", port_bits, 1 << (words - 1).bit_length(), 16)}
    assert all(p.interface == "s_axilite" and p.bundle == "control"
               for n, p in ports.items() if n not in m_axi)


@pytest.mark.parametrize("dims,port_bits,trees,words", [
    (DLIB68, 128, 500, 17), (ModelDims(5, [(10, 3, 20)]), 64, 10, 3)],
    ids=["dlib68-128", "small-64"])
def test_ddr_leaves_take_section_3s_cycles(dims, port_bits, trees, words):
    """leaves, ddr: T·r + lat + 2·READ + 2·ADD + 3, r = max(W, ceil((lat + W) / 16),
    ceil(W · port bytes / B)); a small model's rows are latency-bound (r = 5 > W = 3)."""
    e = estimate(dims, None, {"leaf_storage": "ddr", "ddr_port_bits": port_bits}, "zcu104")
    lat, b = 75, 32.0
    r = max(words, math.ceil((lat + words) / 16), math.ceil(words * port_bits / 8 / b))
    for cascade in e.per_cascade:
        assert cascade["ddr_transfer"] == trees * r
        assert cascade["leaves"] == trees * r + lat + 2 * 1 + 2 * 1 + 3
    assert e.structure.loop("FETCH").ii == words    # "FETCH at II W"; r adds the row limit
