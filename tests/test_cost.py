"""Cost stage: target files and their schema, operation counts, the HLS estimate, roofline."""

import importlib
import json
import math

import pytest
import yaml

from hwcodesign.cost import (
    Estimate,
    FPGATarget,
    GPUTarget,
    HLSDesign,
    ModelDims,
    Widths,
    bram18_for,
    dsp_for,
    estimate,
    index_byte_count,
    list_targets,
    load_target,
    operation_counts,
    roofline,
    uram_for,
)
from hwcodesign.errors import ConfigError
from hwcodesign.resources import bundled

FPGAS = ["alveo-u250", "kv260", "ultra96v2", "zcu102", "zcu104"]
GPUS = ["jetson-agx-orin", "jetson-orin-nano", "jetson-tx2", "jetson-xavier-nx"]
#: dlib's 68-point model shape: 15 cascades of 500 trees of depth 4, pool 400
DLIB68 = ModelDims(68, [(500, 4, 400)] * 15)
#: the module (``hwcodesign.cost.ert_estimate`` as an attribute is the function)
est_mod = importlib.import_module("hwcodesign.cost.ert_estimate")


# ----------------------------------------------------------------------------- targets
def test_every_bundled_target_loads_with_a_source_for_every_figure():
    assert list_targets() == sorted(FPGAS + GPUS)
    assert list_targets("fpga") == FPGAS and list_targets("gpu") == GPUS
    for name in FPGAS:
        t = load_target(name)
        assert isinstance(t, FPGATarget) and t.name == name and t.kind == "fpga"
        assert t.part.startswith("xc") and t.clock_mhz > 0 and t.ddr_bandwidth_gbps > 0
        assert min(t.luts, t.ffs, t.dsps, t.bram18) > 0 and t.uram >= 0
        assert t.bram18 % 2 == 0  # two BRAM18 per BRAM36
        assert set(t.sources) == {"part", "clock_mhz", "luts", "ffs", "dsps", "bram18", "uram",
                                  "ddr_bandwidth_gbps"}
        assert all(len(doc) > 10 for doc in t.sources.values())
    for name in GPUS:
        t = load_target(name)
        assert isinstance(t, GPUTarget) and t.fp16_tflops > 0 and t.memory_gb > 0
        assert t.int8_tops is None or t.int8_tops >= t.fp16_tflops
        assert set(t.sources) == {"fp16_tflops", "int8_tops", "memory_bandwidth_gbps",
                                  "memory_gb"}
    # a few datasheet figures, as a guard against typos
    assert (load_target("zcu104").bram18, load_target("zcu104").uram) == (624, 96)
    assert load_target("kv260").luts == 117120 and load_target("zcu102").dsps == 2520
    assert load_target("alveo-u250").uram == 1280 and load_target("jetson-tx2").int8_tops is None
    json.dumps(load_target("zcu104").to_dict())


def test_load_target_by_path_and_errors_for_unknown_names(tmp_path):
    src = bundled("targets") / "zcu104.yaml"
    copy = tmp_path / "myboard.yaml"
    copy.write_text(src.read_text())
    t = load_target(copy)
    assert t.name == "myboard" and t.bram18 == 624
    assert load_target(str(copy)).name == "myboard"
    assert load_target(t) is t
    with pytest.raises(ConfigError, match="unknown target 'zcu999'.*zcu104"):
        load_target("zcu999")
    with pytest.raises(ConfigError, match="not found"):
        load_target(tmp_path / "nope.yaml")


def _write(tmp_path, data, name="board.yaml"):
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return path


def _fpga_dict():
    return yaml.safe_load((bundled("targets") / "zcu104.yaml").read_text())


@pytest.mark.parametrize("change, pattern", [
    (lambda d: d.update(lut=5), r"unknown field 'lut'; known fields: kind, part, clock_mhz"),
    (lambda d: d.pop("dsps"), r"missing field 'dsps' \(an integer > 0\)"),
    (lambda d: d.update(luts=-5), r"luts must be an integer > 0, got -5"),
    (lambda d: d.update(bram18=0), r"bram18 must be an integer > 0, got 0"),
    (lambda d: d.update(uram=-1), r"uram must be an integer >= 0, got -1"),
    (lambda d: d.update(ddr_bandwidth_gbps=0.0), r"ddr_bandwidth_gbps must be a number > 0, got"),
    (lambda d: d.update(luts="many"), r"luts must be an integer > 0, got 'many'"),
    (lambda d: d.update(luts=1.5), r"luts must be an integer > 0, got 1.5"),
    (lambda d: d.update(luts=230400.0), r"luts must be an integer > 0, got 230400.0"),
    (lambda d: d.update(dsps=True), r"dsps must be an integer > 0, got True"),
    (lambda d: d.update(clock_mhz=float("nan")), r"clock_mhz must be a number > 0, got nan"),
    (lambda d: d.update(part="xc zu7"), r"part must be one word without spaces, got 'xc zu7'"),
    (lambda d: d.update(kind="tpu"), r"kind must be one of fpga, gpu, got 'tpu'"),
    (lambda d: d.pop("kind"), r"missing field 'kind' \(one of fpga, gpu\)"),
    (lambda d: d["sources"].pop("uram"), r"sources: missing field 'uram'"),
    (lambda d: d["sources"].update(lutz="x"),
     r"sources: unknown field 'lutz'; known fields: part, clock_mhz, luts"),
    (lambda d: d["sources"].update(luts=" "), r"sources: luts must be a non-empty string"),
    (lambda d: d.update(sources="DS891"), r"sources must be a mapping of figure: source"),
    (lambda d: d.update(notes=3), r"notes must be a string, got 3"),
    (lambda d: d.update(fp16_tflops=3.0),
     r"unknown field 'fp16_tflops'; known fields: kind, part, clock_mhz, luts, ffs, dsps, "
     r"bram18, uram, ddr_bandwidth_gbps, sources, description, notes$"),
])
def test_schema_errors_name_the_file_and_the_key(tmp_path, change, pattern):
    data = _fpga_dict()
    change(data)
    path = _write(tmp_path, data)
    with pytest.raises(ConfigError, match=pattern) as info:
        load_target(path)
    assert str(path) in str(info.value)


def test_gpu_schema(tmp_path):
    data = yaml.safe_load((bundled("targets") / "jetson-tx2.yaml").read_text())
    assert load_target(_write(tmp_path, data)).int8_tops is None
    data["int8_tops"] = 0
    with pytest.raises(ConfigError, match=r"int8_tops must be a number > 0 or null, got 0"):
        load_target(_write(tmp_path, data))
    data.pop("int8_tops")
    with pytest.raises(ConfigError, match="missing field 'int8_tops'"):
        load_target(_write(tmp_path, data))


@pytest.mark.parametrize("text, pattern", [
    ("kind: [fpga\nluts: 3\n", "not valid YAML"),
    ("kind: fpga\n  luts: : 3\n", "not valid YAML"),
    ("", "expected a mapping of field: value, got nothing"),
    ("- 1\n- 2\n", "expected a mapping of field: value, got a list"),
    ("!!python/object:os.system {}\n", "not valid YAML"),
])
def test_broken_yaml_is_a_config_error(tmp_path, text, pattern):
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError, match=pattern) as info:
        load_target(path)
    assert str(path) in str(info.value)


def test_binary_file_is_a_config_error(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_bytes(b"\xff\xfe\x00kind")
    with pytest.raises(ConfigError, match="bad.yaml"):
        load_target(path)


# ----------------------------------------------------------------------------- counts
def test_operation_counts_by_hand():
    # N = 3; cascade 0: T=2, d=2, P=5; cascade 1: T=4, d=3, P=300 (2-byte pool indices)
    oc = operation_counts(3, [(2, 2, 5), (4, 3, 300)], Widths())
    c0, c1 = oc["cascades"]
    assert c0 == {"transform_macs": 14, "feature_macs": 30, "comparisons": 4, "leaf_adds": 12,
                  "image_reads": 5, "bytes_image": 5, "bytes_splits": 4 * (2 * 1 + 2),
                  "bytes_leaves": 2 * 6 * 2, "bytes_leaf_exps": 0, "bytes_pool": 5 * (1 + 2 * 2)}
    assert c1 == {"transform_macs": 14, "feature_macs": 1800, "comparisons": 12,
                  "leaf_adds": 24, "image_reads": 300, "bytes_image": 300,
                  "bytes_splits": 12 * (2 * 2 + 2), "bytes_leaves": 4 * 6 * 2,
                  "bytes_leaf_exps": 0, "bytes_pool": 300 * (1 + 2 * 2)}
    assert oc["total"] == {"transform_macs": 28, "feature_macs": 1830, "comparisons": 16,
                           "leaf_adds": 36, "image_reads": 305, "bytes_image": 305,
                           "bytes_splits": 88, "bytes_leaves": 72, "bytes_leaf_exps": 0,
                           "bytes_pool": 1525, "output_macs": 6}
    assert set(oc["total"]) == set(est_mod.OP_KEYS) | {"output_macs"}
    # per-leaf shifts of 4 bits: one byte per tree
    with_exps = operation_counts(3, [(2, 2, 5), (4, 3, 300)], Widths(leaf_exponent_bits=4))
    assert [c["bytes_leaf_exps"] for c in with_exps["cascades"]] == [2, 4]


def test_operation_counts_widths_and_single_landmark():
    oc = operation_counts(1, [(3, 2, 4)], {"leaf_bits": 8, "threshold_bits": 17,
                                           "delta_bits": 9})
    t = oc["total"]
    assert t["transform_macs"] == 0 and t["output_macs"] == 2
    assert t["bytes_leaves"] == 3 * 2 * 1 and t["bytes_splits"] == 3 * 2 * (2 * 1 + 3)
    assert t["bytes_pool"] == 4 * (1 + 2 * 2)
    assert (index_byte_count(1), index_byte_count(256), index_byte_count(257),
            index_byte_count(65537)) == (1, 1, 2, 3)
    with pytest.raises(ConfigError, match="unknown field 'leafbits'"):
        operation_counts(1, [(3, 2, 4)], {"leafbits": 8})
    with pytest.raises(ConfigError, match="depth"):
        operation_counts(5, [(3, 0, 4)])
    with pytest.raises(ConfigError, match="n_landmarks"):
        operation_counts(0, [(3, 2, 4)])


def test_operation_counts_equal_the_emulator_counters():
    np = pytest.importorskip("numpy")
    pytest.importorskip("hwcodesign.verify.ert_emulator")
    from hwcodesign.ert import random_model
    from hwcodesign.quantize import quantize_ert
    from hwcodesign.verify import Counters, emulate

    model = random_model(1, n_landmarks=5, n_cascades=3, n_trees=7, depth=3, pool_size=300)
    fixed = quantize_ert(model)
    counters = Counters()
    image = np.random.default_rng(0).integers(0, 256, (120, 100), dtype=np.uint8)
    emulate(fixed, image, [(10, 10, 80, 90), (5, 5, 60, 60)], counters=counters)
    dims = ModelDims.of(model)
    assert ModelDims.of(fixed) == dims
    oc = operation_counts(dims.n_landmarks, dims.cascades, fixed.spec)
    assert counters.per_face() == oc["total"]
    assert [{k: v // 2 for k, v in c.items()} for c in counters.per_cascade] == oc["cascades"]


# ----------------------------------------------------------------------------- resources
def test_memory_and_dsp_formulas_by_hand():
    from hwcodesign.cost.fpga_blocks import bram18_for_port

    # one read and one write port: up to 36 bits a BRAM18; two read ports: up to 18
    assert bram18_for_port(512, 36, "ram_s2p") == 1 and bram18_for_port(512, 36, "ram_2p") == 2
    assert bram18_for_port(1024, 18, "ram_2p") == 1
    assert bram18_for(512, 36) == 1 and bram18_for(513, 36) == 2
    assert bram18_for(1024, 18) == 1 and bram18_for(2048, 9) == 1
    assert bram18_for(2049, 8) == 2 and bram18_for(16384, 1) == 1
    assert bram18_for(100, 2176) == 61          # 61 x 36 bits wide, 512 deep
    assert bram18_for(120000, 2176) == 14278    # 121 x 18 wide, 118 x 1024 deep
    assert bram18_for(0, 8) == 0
    assert uram_for(4096, 72) == 1 and uram_for(4097, 72) == 2 and uram_for(1, 73) == 2
    assert uram_for(8000, 2176) == 62
    assert dsp_for(27, 18) == dsp_for(18, 27) == dsp_for(16, 16) == dsp_for(18, 16) == 1
    assert dsp_for(28, 18) == 2 and dsp_for(32, 18) == 2 and dsp_for(32, 32) == 4


def test_small_estimate_by_hand():
    # N=2, one cascade T=4, d=2, P=10, default widths (16-bit leaves: V = 4 values a 72-bit
    # word, W = 1 word a row), one lane, leaves in BRAM, 300 MHz: DDR latency 75 cycles, the
    # image port 32 reads in flight (75 / 32 cycles a pixel); pipelined loops take
    # (trips - 1) II + depth + 1 cycles
    e = estimate(ModelDims(2, [(4, 2, 10)]), None, HLSDesign(leaf_storage="bram"), "zcu104")
    assert e.leaf_storage == "bram" and e.clock_mhz == 300
    assert e.cycles["init"] == (2 - 1) + 2 + 1
    assert e.cycles["similarity"] == ((2 - 1) + 7 + 1) + 6      # + dp, p: shift, multiply
    assert e.cycles["features"] == math.ceil(10 * 75 / 32) + (2 + 12 + 6 + 1 + 75) + 1 == 121
    assert e.cycles["walk"] == (4 - 1) * 2 + (2 * 3 + 1) + 1 == 14   # II = depth
    assert e.cycles["leaves"] == 1 + ((4 - 1) + 4 + 1) == 9     # clear, then a word a cycle
    assert e.cycles["update"] == (2 - 1) + 4 + 1
    assert e.cycles["cascades"] == 1 + 5 * 2 + 15 + 121 + 14 + 9 + 6 == 176
    assert e.cycles["output"] == (2 - 1) + 8 + 1 + 75
    assert e.total_cycles == 4 + 176 + 85 + 2 == 267
    assert math.isclose(e.kernel_ms, 267 / 300e3)
    assert math.isclose(e.latency_ms, 267 / 300e3 + est_mod.CALL_US / 1e3)
    mem = {m["name"]: m for m in e.memories}
    assert (mem["LEAF"]["width_bits"], mem["LEAF"]["depth"]) == (4 * 16, 1 * 4 * 4 * 1)
    assert (mem["SPLIT"]["width_bits"], mem["SPLIT"]["depth"]) == (2 * 8 + 16, 1 * 4 * 3)
    assert all(m["storage"] in ("lutram", "registers") for m in e.memories)   # all small
    assert e.resources["bram18"] == 0 and e.resources["uram"] == 0
    # a bigger model: BRAM and URAM banks, priced by their port types
    big = estimate(ModelDims(5, [(100, 4, 300)] * 3), None,
                   {"leaf_storage": "uram", "trees_in_parallel": 4}, "zcu104")
    mem = {m["name"]: m for m in big.memories}
    rows = 3 * 25 * 16 * 3                               # C G 2^D W words a lane
    assert (mem["LEAF"]["depth"], mem["LEAF"]["banks"], mem["LEAF"]["uram"]) == \
        (rows, 4, 4 * uram_for(rows, 64))
    assert mem["SPLIT"]["bram18"] == 4 * bram18_for(3 * 25 * 15, 2 * 16 + 16)
    assert mem["pixel"]["storage"] == "lutram" and mem["sum"]["storage"] == "registers"
    assert big.fits()


def test_lanes_and_one_shared_datapath():
    dims = ModelDims(2, [(8, 2, 10)])
    one = estimate(dims, None, {"leaf_storage": "bram"}, "zcu104")
    four = estimate(dims, None, {"leaf_storage": "bram", "trees_in_parallel": 4}, "zcu104")
    m4 = {m["name"]: m for m in four.memories}
    assert m4["LEAF"]["banks"] == 4 and m4["LEAF"]["depth"] == 2 * 4 * 1   # 2 trees a bank
    assert m4["pixel"]["banks"] == 4 and four.structure.loop("WALK").trips == 2
    assert four.cycles["walk"] < one.cycles["walk"] and four.cycles["leaves"] < \
        one.cycles["leaves"]
    assert four.resources["luts"] > one.resources["luts"]
    # every cascade runs through the one datapath: DSPs do not grow with the cascades
    three = ModelDims(2, [(8, 2, 10)] * 3)
    shared = estimate(three, None, {"leaf_storage": "bram"}, "zcu104")
    assert shared.resources["dsps"] == one.resources["dsps"]
    assert shared.structure.instances["walk"] == 1
    assert shared.total_cycles > 2.5 * (one.total_cycles - one.cycles["output"])


def test_more_trees_in_parallel_fewer_cycles_until_the_bound():
    dims = ModelDims(5, [(64, 3, 100)] * 10)
    lanes = (1, 2, 4, 8, 16, 32, 64)
    cycles = [estimate(dims, None, {"leaf_storage": "bram", "trees_in_parallel": n},
                       "zcu104").cycles for n in lanes]
    walk = [c["walk"] + c["leaves"] for c in cycles]
    assert all(a > b for a, b in zip(walk, walk[1:]))
    assert walk[0] > 5 * walk[-1]
    with pytest.raises(ConfigError, match=r"trees_in_parallel = 65 .*\[1, 64\]"):
        estimate(dims, None, {"trees_in_parallel": 65}, "zcu104")


def test_ddr_leaves_are_port_bound_and_lanes_do_not_help_them():
    # the leaves port brings one port word a cycle: a dlib-68 row of 136 16-bit values is
    # 17 words of 128 bits, 7500 rows a face
    ddr = [estimate(DLIB68, None, {"leaf_storage": "ddr", "trees_in_parallel": n}, "zcu104")
           for n in (1, 8)]
    for e in ddr:
        assert e.cycles["ddr_transfer"] == 15 * 500 * 17
        assert all(c["leaves"] >= c["ddr_transfer"] > 0 for c in e.per_cascade)
        assert e.structure.loop("FETCH").ii == 17
    assert ddr[0].cycles["leaves"] == ddr[1].cycles["leaves"]
    assert ddr[1].cycles["walk"] < ddr[0].cycles["walk"]
    # a wider port halves the words a row
    wide = estimate(DLIB68, None, {"leaf_storage": "ddr", "ddr_port_bits": 256}, "alveo-u250")
    assert wide.structure.capacity["WORDS_PER_ROW"] == 9
    assert wide.cycles["ddr_transfer"] == 15 * 500 * 9


def test_goals_dlib68_ddr_on_a_zcu104_and_dlib5_on_chip():
    """Issue 13's goals, from the estimated structure of the emitted kernel."""
    e = estimate(DLIB68, None, {"leaf_storage": "ddr", "trees_in_parallel": 4}, "zcu104")
    assert e.latency_ms <= 1.5 and e.fits()                       # >= 650 faces/s
    assert e.resources["dsps"] <= 608 / 10                        # one shared datapath
    dlib5 = ModelDims(5, [(500, 4, 800)] * 15)
    on_chip = estimate(dlib5, None, {"trees_in_parallel": 4}, "zcu104")
    assert on_chip.leaf_storage == "uram" and on_chip.fits()
    assert on_chip.load["ms"] > 0 and on_chip.structure.memory("LEAF").storage == "uram"


def test_ddr_leaves_cost_more_cycles_than_on_chip():
    # four lanes read four words a cycle on chip; the leaves port brings one word a cycle
    # whatever the lanes
    on_chip = estimate(DLIB68, None, {"leaf_storage": "uram", "trees_in_parallel": 4},
                       "alveo-u250")
    ddr = estimate(DLIB68, None, {"leaf_storage": "ddr", "trees_in_parallel": 4}, "alveo-u250")
    assert on_chip.leaf_storage == "uram" and on_chip.fits()
    assert on_chip.total_cycles < ddr.total_cycles
    assert ddr.ddr["bytes_per_face"] == operation_counts(68, DLIB68.cascades)["total"][
        "bytes_leaves"] == 15 * 500 * 136 * 2
    assert ddr.resources["uram"] == 0 and ddr.cycles["ddr_transfer"] > 0


def test_dlib68_leaves_do_not_fit_zcu104_bram_but_fit_u250_uram_or_go_to_ddr():
    assert DLIB68.leaf_values() * 16 == 261_120_000          # 261 Mbit at 16-bit leaves
    words = 15 * 500 * 16 * 34                               # four 16-bit values a word
    bram = estimate(DLIB68, Widths(leaf_bits=16), {"leaf_storage": "bram"}, "zcu104")
    assert not bram.fits()
    assert bram.resources_by_part["bram18"]["LEAF"] == bram18_for(words, 64)
    assert any(v.startswith("bram18: needs") and "zcu104 has 624" in v
               for v in bram.violations())
    assert bram.violations(max_utilization=0.8)[0].endswith("more than 80% of zcu104's 624")
    assert estimate(DLIB68, None, None, "zcu104").leaf_storage == "ddr"
    u250 = estimate(DLIB68, None, None, "alveo-u250")
    assert u250.leaf_storage == "uram" and u250.fits()
    assert u250.resources["uram"] == uram_for(words, 64) == 997
    # the same estimate checked against a smaller part
    assert not u250.fits("zcu104")
    assert any(v.startswith("uram: needs 997") for v in u250.violations("zcu104"))
    # small models stay in BRAM under auto
    assert estimate(ModelDims(5, [(10, 3, 20)] * 3), None, None, "zcu104").leaf_storage \
        == "bram"


def test_estimate_is_json_and_yaml_safe_and_prints_a_table():
    e = estimate(DLIB68, None, {"trees_in_parallel": 4}, "kv260")
    d = e.to_dict()
    assert json.loads(json.dumps(d)) == d
    assert yaml.safe_load(yaml.safe_dump(d)) == d
    assert d["leaf_storage"] == "ddr" and d["ddr"]["port_bits"] == 128
    assert d["cycles"]["total"] == sum(d["cycles"][k] for k in ("init", "cascades", "output",
                                                               "call"))
    assert d["fits"] == (not d["violations"]) and d["calibrated"] is False
    assert d["structure"]["instances"]["leaf_sums"] == 1
    table = e.format_table()
    for word in ("kv260", "leaves", "BRAM18", "URAM", "DSP48E2", "SPLIT", "fits:",
                 "loading the model"):
        assert word in table
    assert isinstance(e, Estimate)


def test_clock_and_widths_and_model_inputs():
    from hwcodesign.ert import random_model

    model = random_model(0, n_landmarks=5, n_cascades=2, n_trees=6, depth=2, pool_size=30)
    a = estimate(model, None, dict(clock_mhz=150), "zcu104")
    b = estimate({"n_landmarks": 5, "cascades": [[6, 2, 30], [6, 2, 30]]}, None,
                 dict(clock_mhz=300), load_target("zcu104"))
    # the DDR latency in cycles follows the clock; the rest does not
    lat_a, lat_b = (e.structure.ports[1].latency for e in (a, b))
    assert (lat_a, lat_b) == (38, 75)   # 250 ns
    assert a.total_cycles < b.total_cycles and a.latency_ms > b.latency_ms
    wide = estimate(model, Widths(coef_bits=32), None, "zcu104")   # p * dx: 2 DSPs, not 1
    assert wide.resources["dsps"] > estimate(model, None, None, "zcu104").resources["dsps"]
    ap = estimate(model, None, {"ap_types": True, "leaf_storage": "bram"}, "zcu104")
    c = estimate(model, None, {"leaf_storage": "bram"}, "zcu104")
    assert ap.structure.memory("SPLIT").bits < c.structure.memory("SPLIT").bits   # exact widths


@pytest.mark.parametrize("design, pattern", [
    ({"trees_in_parallel": 0}, r"trees_in_parallel must be an integer >= 1, got 0"),
    ({"trees_in_parallel": 2.0}, r"trees_in_parallel must be an integer >= 1, got 2.0"),
    ({"leaf_storage": "sram"}, r"leaf_storage must be one of bram, uram, ddr, auto"),
    ({"clock_mhz": -5}, r"clock_mhz must be a number in \(0, 1000\]"),
    ({"clock_mhz": 1000.5}, r"clock_mhz must be a number in \(0, 1000\]"),
    ({"ddr_port_bits": 100}, r"ddr_port_bits must be one of 32, 64, 128, 256, 512"),
    ({"ap_types": "yes"}, r"ap_types must be true or false"),
    ({"leaf_values_per_cycle": 5}, r"leaf_values_per_cycle = 5 is outside .*\[1, 4\]"),
    ({"leaf_values_per_cycle": 2, "leaf_storage": "ddr"}, r"set by the leaves port"),
    ({"trees": 2}, r"unknown field 'trees'"),
    ({"tree_schedule": "pipelined"}, r"tree_schedule is not a design choice of the emitted "
                                     r"kernel \(the kernel has one schedule"),
    ({"share_datapath": False}, r"share_datapath is not a design choice.*one shared datapath"),
    ({"pixel_ports": 2}, r"pixel_ports is not a design choice"),
    ({"image_storage": "onchip"}, r"image_storage is not a design choice"),
    ({"transform_macs_per_cycle": 8}, r"transform_macs_per_cycle is not a design choice"),
    ({"ddr_share": 0.5}, r"ddr_share is not a design choice.*DDR_SHARE"),
    ({"ddr_overlap": True}, r"ddr_overlap is not a design choice"),
])
def test_design_errors(design, pattern):
    with pytest.raises(ConfigError, match=pattern):
        estimate(ModelDims(2, [(4, 2, 10)]), None, design, "zcu104")


def test_estimate_needs_an_fpga_and_a_known_target():
    with pytest.raises(ConfigError, match="jetson-tx2.*is a gpu"):
        estimate(ModelDims(2, [(4, 2, 10)]), None, None, "jetson-tx2")
    with pytest.raises(ConfigError, match="unknown target"):
        estimate(ModelDims(2, [(4, 2, 10)]), None, None, "zcu000")


# ----------------------------------------------------------------------------- roofline
def test_roofline():
    r = roofline(1e9, 1e6, "jetson-orin-nano")           # 10 TFLOPS fp16, 68 GB/s
    assert r["bound"] == "compute" and math.isclose(r["time_s"], 2e9 / 10e12)
    assert math.isclose(r["memory_s"], 1e6 / 68e9)
    assert math.isclose(r["arithmetic_intensity"], 2000.0)
    assert math.isclose(r["ridge_point"], 10e12 / 68e9)
    r = roofline(1e6, 1e9, "jetson-orin-nano", "int8")
    assert r["bound"] == "memory" and math.isclose(r["time_s"], 1e9 / 68e9)
    assert r["precision_used"] == "int8" and r["peak_ops_per_s"] == 20e12
    tx2 = roofline(1e9, 0, "jetson-tx2", "int8")
    assert tx2["precision_used"] == "fp16" and tx2["arithmetic_intensity"] is None
    json.dumps(tx2)
    with pytest.raises(ConfigError, match="needs a GPU"):
        roofline(1, 1, "zcu104")
    with pytest.raises(ConfigError, match="bytes must be a number >= 0"):
        roofline(1, -1, "jetson-tx2")
    with pytest.raises(ConfigError, match="precision"):
        roofline(1, 1, "jetson-tx2", "fp8")
