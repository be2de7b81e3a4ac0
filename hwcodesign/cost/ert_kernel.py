"""How :func:`hwcodesign.cost.estimate` prices the ERT kernel's structure
(:mod:`.ert_structure`): cycles per face from its loops' trip counts and schedules, the
model-load time, memories from their declared banks, DSPs from its multipliers at their
operands' widths, rough LUT/FF counts.  ``ESTIMATOR.md`` has every formula and says which
constants are uncalibrated; a target's calibration file (:mod:`.calibration`) replaces the
LUT/FF/DSP ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .ert_design import HLSDesign, ModelDims
from .ert_structure import IMAGE_OUTSTANDING, ROW_OUTSTANDING, KernelStructure, kernel_structure
from .fpga_blocks import (
    ADD_LATENCY,
    CALL_OVERHEAD,
    LOOP_OVERHEAD,
    MUL_LATENCY,
    READ_LATENCY,
    URAM_BITS,
    bram18_for_port,
    dsp_for,
    uram_for,
)

#: first-word latency of a device-memory read from the PL, ns
DDR_LATENCY_NS = 250.0
#: fraction of the target's peak DDR bandwidth the kernel's reads get (DRAM efficiency on
#: short bursts, the CPU and other masters): uncalibrated
DDR_SHARE = 0.5
#: host time per kernel call: argument writes and the start/done handshake over AXI-Lite, us
#: (uncalibrated)
CALL_US = 2.0
#: one tree level: split read, pixel read, compare
LEVEL_LATENCY = READ_LATENCY + READ_LATENCY + ADD_LATENCY


@dataclass(frozen=True)
class LogicConstants:
    """The rough LUT/FF model's constants (ESTIMATOR.md); every one uncalibrated until a
    target's calibration file fits them (:mod:`.calibration`)."""

    control_luts: float = 2500.0     # FSM, AXI-Lite
    m_axi_luts: float = 1500.0       # per m_axi bundle
    adder_luts: float = 1.0          # per adder/comparator bit
    mux_luts: float = 0.25           # per selected bit of a register array
    lutram_luts: float = 1.5         # per LUTRAM bit per 64 words (two for two read ports)
    shifter_luts: float = 3.0        # per bit of a variable shift
    control_ffs: float = 3000.0
    m_axi_ffs: float = 2000.0
    pipeline_ffs: float = 1.0        # per adder/comparator bit (its pipeline register)
    register_ffs: float = 1.0        # per bit of a register array
    dsp_scale: float = 1.0           # DSPs per counted DSP48E2 tile
    calibrated: bool = False


def _fill(trips: int, ii: int, depth: int) -> int:
    """Cycles of a pipelined loop: (trips - 1) II + its iteration latency + entry/exit."""
    return (trips - 1) * ii + depth + LOOP_OVERHEAD if trips > 0 else LOOP_OVERHEAD


def ddr_link(target, clock_mhz: float) -> dict:
    """The DDR read link: bytes per cycle the kernel gets, first-word latency in cycles."""
    return {"bytes_per_cycle": target.ddr_bandwidth_gbps * DDR_SHARE * 1e3 / clock_mhz,
            "latency_cycles": math.ceil(DDR_LATENCY_NS * clock_mhz / 1e3)}


def _cascade_cycles(st: KernelStructure, cas, book, n: int, link: dict, port_bits: int) -> dict:
    """Cycles of one cascade through the stages (trees t, depth d, pool p)."""
    t, _, p = cas
    cap, kind = st.capacity, st.kind
    lanes, w, d_max = cap["LANES"], cap["WORDS_PER_ROW"], cap["MAX_DEPTH"]
    lat = link["latency_cycles"]
    groups = -(-t // lanes)
    sim_depth = READ_LATENCY + MUL_LATENCY + 2 * ADD_LATENCY
    sim_tail = 2 * ADD_LATENCY + MUL_LATENCY
    pixel_depth = 2 * READ_LATENCY + 3 * MUL_LATENCY + 6 * ADD_LATENCY + 1 + lat
    per_pixel = max(1.0, lat / IMAGE_OUTSTANDING)
    c = {"similarity": _fill(n, 1, sim_depth) + sim_tail if n > 1 else 1,
         "features": math.ceil(p * per_pixel) + pixel_depth + LOOP_OVERHEAD,
         "walk": _fill(groups, d_max, d_max * LEVEL_LATENCY + 1), "ddr_transfer": 0}
    tree_adds = ADD_LATENCY * max(1, math.ceil(math.log2(lanes + 1)))
    exps = 1 if "leaf_exp_t" in st.types else 0
    if kind in ("rom", "vq"):
        depth = 2 * READ_LATENCY + (READ_LATENCY if kind == "vq" else 0) + exps + tree_adds + 1
        c["leaves"] = 1 + _fill(groups * w, 1, depth)
    elif kind == "ddr":
        port_bytes = port_bits // 8
        per_row = max(w, math.ceil((lat + w) / ROW_OUTSTANDING),
                      math.ceil(w * port_bytes / link["bytes_per_cycle"]))
        c["ddr_transfer"] = t * per_row
        c["leaves"] = c["ddr_transfer"] + lat + 2 * READ_LATENCY + 2 * ADD_LATENCY + 3
    else:
        atoms = book[1]
        codes = _fill(t, 1, 2 * READ_LATENCY + ADD_LATENCY + 1)
        dot = _fill(atoms, 1, READ_LATENCY + MUL_LATENCY + ADD_LATENCY)
        c["leaves"] = 1 + codes + 2 * n * (dot + 3 * ADD_LATENCY + 1)
    c["update"] = _fill(n, 1, READ_LATENCY + 3 * ADD_LATENCY) if kind != "dl" else 0
    calls = 5 if kind != "dl" else 4
    c["total"] = (READ_LATENCY + calls * CALL_OVERHEAD + c["similarity"] + c["features"]
                  + c["walk"] + c["leaves"] + c["update"])
    return c


def cycles_per_face(st: KernelStructure, dims: ModelDims, link: dict, port_bits: int):
    """(cycles by stage and ``total``, per-cascade cycles) of one face (COMMAND_PREDICT)."""
    n = dims.n_landmarks
    per = [_cascade_cycles(st, cas, dims.codebook(i), n, link, port_bits)
           for i, cas in enumerate(dims.cascades)]
    out_depth = READ_LATENCY + MUL_LATENCY + 2 * ADD_LATENCY + 1
    cycles = {"init": _fill(n, 1, 2 * READ_LATENCY),
              **{k: sum(c[k] for c in per) for k in ("similarity", "features", "walk",
                                                    "leaves", "update", "ddr_transfer")},
              "cascades": sum(c["total"] for c in per),
              "output": _fill(n, 1, out_depth) + link["latency_cycles"],
              "call": CALL_OVERHEAD}
    cycles["total"] = cycles["init"] + cycles["cascades"] + cycles["output"] + cycles["call"]
    return cycles, per


def load_time(st: KernelStructure, link: dict, clock_mhz: float) -> dict:
    """COMMAND_LOAD: one model-image word a cycle (each memory's loop a burst), bounded by the
    DDR link; cycles and ms."""
    words = 2 + sum(m.banks * m.depth * -(-m.bits // 64) if m.name not in ("CODEBOOK",
                                                                          "CODEWORD_EXP")
                    else m.depth * -(-m.bits // 64) for m in st.memories if m.model)
    loops = sum(1 for m in st.memories if m.model)
    cycles = (max(words, math.ceil(8 * words / link["bytes_per_cycle"]))
              + loops * (link["latency_cycles"] + LOOP_OVERHEAD))
    return {"words": words, "bytes": 8 * words, "cycles": cycles,
            "ms": cycles / (clock_mhz * 1e3)}


def memory_costs(st: KernelStructure, k: LogicConstants) -> list[dict]:
    """Every memory with its BRAM18, URAM, LUT (LUTRAM, register muxes) and FF counts."""
    out = []
    for m in st.memories:
        row = {"name": m.name, "storage": m.storage, "width_bits": m.bits, "depth": m.depth,
               "banks": m.banks, "bits": m.bits * m.depth * m.banks, "bram18": 0, "uram": 0,
               "luts": 0, "ffs": 0, "model": m.model}
        if m.storage == "bram":
            row["bram18"] = m.banks * bram18_for_port(m.depth, m.bits, m.port)
        elif m.storage == "uram":
            row["uram"] = m.banks * uram_for(m.depth, m.bits)
        elif m.storage == "lutram":
            ports = 2 if m.port == "ram_2p" else 1
            row["luts"] = math.ceil(m.banks * m.bits * -(-m.depth // 64) * k.lutram_luts * ports)
        else:
            row["ffs"] = row["bits"]
            row["luts"] = math.ceil(row["bits"] * k.mux_luts)
        out.append(row)
    return out


def multipliers(st: KernelStructure, spec) -> dict:
    """DSP48E2 tiles by stage: every multiplier of the datapath at its operands' widths."""
    w, shape = st.widths, spec.shape_bits
    fq, recip = w.sim_product - shape, w.sim_scaled - w.sim_room   # the operands' widths
    out = {"similarity": 4 * dsp_for(fq, shape) + 2 * dsp_for(w.sim_room, recip),
           "features": 4 * dsp_for(spec.coef_bits, spec.delta_bits)
           + 2 * dsp_for(33, w.unit) + dsp_for(32, 32),
           "output": 2 * dsp_for(33, shape)}
    if st.kind == "dl":
        out["decode"] = dsp_for(spec.atom_bits, w.lam)
    return out


def logic_counts(st: KernelStructure, spec, mems: list, k: LogicConstants) -> tuple[dict, dict]:
    """Rough LUTs and FFs by part (ESTIMATOR.md): control and AXI masters, the datapath's
    adders and comparators, the lanes' walks and adder trees, memories' LUTs and FFs."""
    w, cap = st.widths, st.capacity
    lanes, v, d = cap["LANES"], cap["VALUES_PER_WORD"], cap["MAX_DEPTH"]
    bundles = len({p.bundle for p in st.ports if p.interface == "m_axi"})
    sum_bits = st.types.get("sum_t", st.types.get("lam_t"))
    adders = {
        "similarity": 4 * w.sim_dot + 2 * w.sim_room + 2 * spec.coef_bits,
        "features": 2 * w.rot + 2 * w.unit + 4 * w.scaled + 4 * w.pixel + 63,
        "walk": lanes * d * (9 + spec.threshold_bits + d + 2),
        "leaves": lanes * v * sum_bits if st.kind != "dl" else
        cap["MAX_NONZEROS"] * cap["MAX_ATOMS"] * sum_bits + w.dl_dot + w.dl_round,
        "update": 2 * (w.step + w.update + spec.shape_bits),
        "output": 2 * (w.out_sum + 32),
    }
    shifters = (lanes * v * sum_bits if "leaf_exp_t" in st.types else 0) + 2 * w.step
    luts = {"control": k.control_luts + k.m_axi_luts * bundles,
            **{part: bits * k.adder_luts for part, bits in adders.items()},
            "shifters": shifters * k.shifter_luts,
            "memories": sum(m["luts"] for m in mems)}
    ffs = {"control": k.control_ffs + k.m_axi_ffs * bundles,
           **{part: bits * k.pipeline_ffs for part, bits in adders.items()},
           "memories": sum(m["ffs"] for m in mems) * k.register_ffs}
    return ({p: int(math.ceil(v)) for p, v in luts.items()},
            {p: int(math.ceil(v)) for p, v in ffs.items()})


def resolve_storage(dims: ModelDims, widths, design: HLSDesign, target) -> str:
    """``leaf_storage='auto'``: BRAM or URAM when every memory then fits the target (URAM first
    when the leaf table is at least one URAM's worth and the part has URAM), else DDR (leaf
    codebooks stay on chip).  A fixed choice is returned as it is."""
    if design.leaf_storage != "auto":
        return design.leaf_storage
    bits = dims.leaf_values() * widths.leaf_bits
    order = ["uram", "bram"] if target.uram and bits >= URAM_BITS else ["bram", "uram"]
    for storage in order:
        if storage == "uram" and not target.uram:
            continue
        mems = memory_costs(structure_for(dims, widths, design, storage, target.clock_mhz),
                            LogicConstants())
        if sum(m["bram18"] for m in mems) <= target.bram18 and \
                sum(m["uram"] for m in mems) <= target.uram:
            return storage
    return order[0] if dims.codebooks else "ddr"


def structure_for(dims: ModelDims, widths, design: HLSDesign, storage: str,
                  clock_mhz: float) -> KernelStructure:
    """The kernel structure of ``design`` with its leaves in ``storage``."""
    return kernel_structure(dims, widths, leaf_storage=storage,
                            lanes=design.trees_in_parallel, ap_types=design.ap_types,
                            values=design.leaf_values_per_cycle if storage != "ddr" else None,
                            port_bits=design.ddr_port_bits, clock_mhz=clock_mhz)
