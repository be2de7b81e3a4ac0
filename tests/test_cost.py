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
    # N=2, one cascade T=4, d=2, P=10, default widths, one lane, leaves in BRAM, 300 MHz;
    # the default design is the template's: sequential trees, V=1, image read from DDR
    e = estimate(ModelDims(2, [(4, 2, 10)]), None, HLSDesign(leaf_storage="bram"), "zcu104")
    assert e.leaf_storage == "bram" and e.clock_mhz == 300
    lat_ddr = 75                                         # 250 ns at 300 MHz
    assert e.cycles["init"] == 2 * 2 + 1
    assert e.cycles["transform"] == 8 // 4 + 12
    assert e.cycles["features"] == math.ceil(10 / (16 / lat_ddr)) + 20 + lat_ddr == 142
    walk, add = 4 * (2 * 3 + 1), 4 * (4 + (1 + 1 + 1 + 1))
    update = 2 * (4 + 1 + 1 + 1)                         # clear and add the 2N leaf sums
    assert e.cycles["trees"] == walk + add + update == 74
    assert e.cycles["output"] == 2 + 7
    assert e.total_cycles == 5 + 14 + 142 + 74 + 9 == 244
    assert math.isclose(e.latency_ms, 244 / 300e3)
    assert math.isclose(e.faces_per_second, 300e6 / 244)
    mem = {m["name"]: m for m in e.memories}
    assert (mem["leaves"]["width_bits"], mem["leaves"]["depth"], mem["leaves"]["bram18"]) \
        == (16, 4 * 4 * 4, 1)
    assert (mem["splits"]["width_bits"], mem["splits"]["depth"], mem["splits"]["bram18"]) \
        == (2 * 4 + 9, 12, 1)
    assert (mem["pool"]["width_bits"], mem["pool"]["bram18"]) == (1 + 32, 1)
    assert (mem["mean"]["width_bits"], mem["mean"]["bram18"]) == (64, 2 * 2)
    assert mem["leaf_index"]["bram18"] == mem["features"]["bram18"] == 1
    assert mem["shape"]["bram18"] == 1
    assert e.resources["bram18"] == 10 and e.resources["uram"] == 0
    assert e.resources_by_part["dsps"] == {"transform": 6 * 4, "features": 4 + 2 * 4 + 4,
                                           "output": 2 * 4, "trees": 0}
    assert e.resources["dsps"] == 48 and e.fits()

    # the pipelined variant with the image on chip: V = 2N, II = max(d, 1) per tree
    p = estimate(ModelDims(2, [(4, 2, 10)]), None,
                 HLSDesign(leaf_storage="bram", tree_schedule="pipelined",
                           image_storage="onchip"), "zcu104")
    assert p.cycles["features"] == 10 + 20
    assert p.cycles["trees"] == 4 * 2 + (2 * 3 + 1 + 1) + 2 * (1 + 1 + 1 + 1)
    assert p.total_cycles == 5 + 14 + 30 + 24 + 9
    mem = {m["name"]: m for m in p.memories}
    assert (mem["leaves"]["width_bits"], mem["leaves"]["depth"], mem["leaves"]["bram18"]) \
        == (64, 16, 2)
    assert "shape" not in mem                    # 2N values a cycle: the shape is registers


def test_banks_and_datapaths():
    dims = ModelDims(2, [(8, 2, 10)])
    one = estimate(dims, None, {"leaf_storage": "bram"}, "zcu104")
    four = estimate(dims, None, {"leaf_storage": "bram", "trees_in_parallel": 4}, "zcu104")
    m1 = {m["name"]: m for m in one.memories}
    m4 = {m["name"]: m for m in four.memories}
    assert m4["leaves"]["banks"] == 4 and m4["leaves"]["depth"] == 2 * 4 * 4  # 2 trees a bank
    assert m4["features"]["banks"] == 4 and m4["features"]["bram18"] == 4
    assert m4["leaves"]["bram18"] == 4 > m1["leaves"]["bram18"] == 1
    assert four.resources["luts"] > one.resources["luts"]
    # one datapath per cascade (the template) or one shared by all
    three = ModelDims(2, [(8, 2, 10)] * 3)
    own = estimate(three, None, {"leaf_storage": "bram"}, "zcu104")
    shared = estimate(three, None, {"leaf_storage": "bram", "share_datapath": True}, "zcu104")
    assert own.resources["dsps"] == 3 * (24 + 16) + 8 and shared.resources["dsps"] == 48
    assert own.total_cycles == shared.total_cycles


# ----------------------------------------------------------------------------- estimate
@pytest.mark.parametrize("schedule", ["sequential", "pipelined"])
def test_more_trees_in_parallel_fewer_cycles_until_the_bound(schedule):
    dims = ModelDims(5, [(64, 3, 100)] * 10)
    lanes = (1, 2, 4, 8, 16, 32, 64)
    trees = [estimate(dims, None, {"leaf_storage": "bram", "trees_in_parallel": n,
                                   "tree_schedule": schedule}, "zcu104").cycles["trees"]
             for n in lanes]
    assert all(a > b for a, b in zip(trees, trees[1:]))
    assert trees[0] > 5 * trees[-1]
    with pytest.raises(ConfigError, match=r"trees_in_parallel = 65 .*\[1, 64\]"):
        estimate(dims, None, {"trees_in_parallel": 65}, "zcu104")


def test_ddr_bandwidth_bounds_the_lanes():
    # pipelined walks with DDR leaves: once the transfer dominates, more lanes do not help
    ddr = [estimate(DLIB68, None, {"leaf_storage": "ddr", "trees_in_parallel": n,
                                   "tree_schedule": "pipelined"}, "zcu104") for n in (1, 8)]
    for e in ddr:
        assert all(c["trees"] >= c["ddr_transfer"] > 0 for c in e.per_cascade)
    assert abs(ddr[1].total_cycles - ddr[0].total_cycles) < 0.01 * ddr[0].total_cycles
    # sequential: every group waits for its rows; the transfer is a floor
    seq = [estimate(DLIB68, None, {"leaf_storage": "ddr", "trees_in_parallel": n}, "zcu104")
           for n in (1, 8, 64)]
    assert seq[0].total_cycles > seq[1].total_cycles > seq[2].total_cycles
    assert all(c["trees"] >= c["ddr_transfer"] for c in seq[2].per_cascade)


@pytest.mark.parametrize("schedule", ["sequential", "pipelined"])
def test_ddr_leaves_cost_more_cycles_than_on_chip(schedule):
    wide = {"leaf_values_per_cycle": 136, "tree_schedule": schedule}
    on_chip = estimate(DLIB68, None, dict(wide, leaf_storage="uram"), "alveo-u250")
    ddr = estimate(DLIB68, None, dict(wide, leaf_storage="ddr"), "alveo-u250")
    assert on_chip.leaf_storage == "uram" and on_chip.fits()
    assert on_chip.total_cycles < ddr.total_cycles
    assert ddr.ddr["bytes_per_face"] == operation_counts(68, DLIB68.cascades)["total"][
        "bytes_leaves"] == 15 * 500 * 136 * 2
    assert ddr.resources["uram"] == 0 and ddr.cycles["ddr_transfer"] > 0
    if schedule == "pipelined":
        serial = estimate(DLIB68, None, dict(wide, leaf_storage="ddr", ddr_overlap=False),
                          "alveo-u250")
        assert ddr.total_cycles < serial.total_cycles


def test_dlib68_leaves_do_not_fit_zcu104_bram_but_fit_u250_uram_or_go_to_ddr():
    assert DLIB68.leaf_values() * 16 == 261_120_000          # 261 Mbit at 16-bit leaves
    wide = HLSDesign(leaf_values_per_cycle=136)              # words of 2N leaf values
    bram = estimate(DLIB68, Widths(leaf_bits=16), dict(wide.to_dict(), leaf_storage="bram"),
                    "zcu104")
    assert not bram.fits()
    assert bram.resources_by_part["bram18"]["leaves"] == 15 * 968 == 14520
    assert any(v.startswith("bram18: needs") and "zcu104 has 624" in v
               for v in bram.violations())
    assert bram.violations(max_utilization=0.8)[0].endswith("more than 80% of zcu104's 624")
    assert estimate(DLIB68, None, wide, "zcu104").leaf_storage == "ddr"
    u250 = estimate(DLIB68, None, wide, "alveo-u250")
    assert u250.leaf_storage == "uram" and u250.fits()
    assert u250.resources["uram"] == 15 * 62 == 930
    # the template's 16-bit leaf words waste URAM: 3,990 would be needed, so auto goes to DDR
    template = estimate(DLIB68, None, HLSDesign(), "alveo-u250")
    assert template.leaf_storage == "ddr" and template.fits()
    assert estimate(DLIB68, None, {"leaf_storage": "uram"}, "alveo-u250").resources["uram"] \
        == 15 * 266
    assert estimate(DLIB68, None, None, "zcu104").leaf_storage == "ddr"
    # the same estimate checked against a smaller part
    assert not u250.fits("zcu104")
    assert any(v.startswith("uram: needs 930") for v in u250.violations("zcu104"))
    # small models stay in BRAM under auto
    assert estimate(ModelDims(5, [(10, 3, 20)] * 3), None, None, "zcu104").leaf_storage \
        == "bram"


def test_estimate_is_json_and_yaml_safe_and_prints_a_table():
    e = estimate(DLIB68, None, {"trees_in_parallel": 4, "pixel_ports": 2}, "kv260")
    d = e.to_dict()
    assert json.loads(json.dumps(d)) == d
    assert yaml.safe_load(yaml.safe_dump(d)) == d
    assert d["leaf_storage"] == "ddr" and d["ddr"]["overlap"] is False
    assert d["cycles"]["total"] == sum(d["cycles"][k] for k in ("init", "transform",
                                                               "features", "trees", "output"))
    assert d["fits"] == (not d["violations"])
    table = e.format_table()
    for word in ("kv260", "trees", "BRAM18", "URAM", "DSP48E2", "leaves", "fits:"):
        assert word in table
    assert isinstance(e, Estimate)


def test_clock_and_widths_and_model_inputs():
    from hwcodesign.ert import random_model

    model = random_model(0, n_landmarks=5, n_cascades=2, n_trees=6, depth=2, pool_size=30)
    onchip = {"image_storage": "onchip"}   # DDR latency in cycles depends on the clock
    a = estimate(model, None, dict(onchip, clock_mhz=150), "zcu104")
    b = estimate({"n_landmarks": 5, "cascades": [[6, 2, 30], [6, 2, 30]]}, None,
                 dict(onchip, clock_mhz=300), load_target("zcu104"))
    assert a.total_cycles == b.total_cycles and math.isclose(a.latency_ms, 2 * b.latency_ms)
    wide = estimate(model, Widths(shape_bits=48), None, "zcu104")
    assert wide.resources["dsps"] > estimate(model, None, None, "zcu104").resources["dsps"]
    ddr_image = estimate(model, None, None, "zcu104")
    assert ddr_image.cycles["features"] > b.cycles["features"]


@pytest.mark.parametrize("design, pattern", [
    ({"trees_in_parallel": 0}, r"trees_in_parallel must be an integer >= 1, got 0"),
    ({"trees_in_parallel": 2.0}, r"trees_in_parallel must be an integer >= 1, got 2.0"),
    ({"leaf_storage": "sram"}, r"leaf_storage must be one of bram, uram, ddr, auto"),
    ({"tree_schedule": "fast"}, r"tree_schedule must be one of sequential, pipelined"),
    ({"image_storage": "bram"}, r"image_storage must be one of ddr, onchip"),
    ({"pixel_ports": 3}, r"pixel_ports must be one of 1, 2, got 3"),
    ({"pixel_ports": True}, r"pixel_ports must be one of 1, 2, got True"),
    ({"clock_mhz": -5}, r"clock_mhz must be a number in \(0, 1000\]"),
    ({"clock_mhz": 1000.5}, r"clock_mhz must be a number in \(0, 1000\]"),
    ({"ddr_share": 1.5}, r"ddr_share must be a number in \(0, 1\]"),
    ({"ddr_port_bits": 100}, r"ddr_port_bits must be one of 32, 64, 128, 256, 512"),
    ({"share_datapath": "yes"}, r"share_datapath must be true or false"),
    ({"leaf_values_per_cycle": 5}, r"leaf_values_per_cycle = 5 is outside .*\[1, 4\]"),
    ({"trees": 2}, r"unknown field 'trees'"),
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
