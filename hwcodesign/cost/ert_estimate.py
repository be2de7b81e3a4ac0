"""The analytic cost model of the ERT kernel: operation counts, cycles, memories, DSPs, LUT/FF
and a roofline for GPUs.  Every formula and constant is explained in ``ESTIMATOR.md`` beside
this file; the numbers here are estimates for comparing designs, not synthesis results.

The kernel modelled (Vitis HLS, one face per call), per cascade of T trees of depth d with a
pool of P pixels and N landmarks:

1. similarity transform from the mean shape to the current shape: 4N MACs + 2 multiplies
   (none when N == 1);
2. P feature pixels, each 4 MACs (2x2 transform times delta) + 2 multiplies (unit box to
   image) and one image read;
3. T trees, each d comparisons from the root, then one leaf vector of 2N values added to the
   shape accumulator -- with leaf codebooks (``ModelDims.codebooks``): VQ, the leaf's code
   read, then its codeword added (the lanes share the codebook ROM's two ports); DL, the
   leaf's alpha coefficients added into an L-vector, and once per cascade a 2N x L dictionary
   product (one MAC a cycle) rounded into the shape.  Their memories replace ``leaves``:
   ``leaf_codes`` (per leaf), ``codewords`` (+ ``codeword_exps``) or ``atoms``, all on chip;

and once per face at the end 2N multiplies mapping the shape to image coordinates.
:func:`operation_counts` counts these exactly as the bit-exact emulator's counters do
(``hwcodesign.verify.ert_emulator.COUNTER_KEYS`` plus ``output_macs``).  :func:`estimate`'s
default :class:`HLSDesign` follows the structure of ``hls_kernels/ert/kernel.cpp.tmpl`` (one
datapath per cascade, image read from DDR, trees walked then accumulated L at a time); the
other settings describe variants of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..bitwidth import byte_count, index_bits, index_byte_count
from ..errors import ConfigError
from .ert_design import HLSDesign, ModelDims, Widths
from .fpga_blocks import (
    ADD_LATENCY,
    BASE_FFS,
    BASE_LUTS,
    DDR_LATENCY_NS,
    DDR_OUTSTANDING,
    LOOP_OVERHEAD,
    M_AXI_FFS,
    M_AXI_LUTS,
    MUL_LATENCY,
    PORTS_PER_BANK,
    READ_LATENCY,
    URAM_BITS,
    bram18_for,
    capacity_of,
    dsp_for,
    fpga_target,
    uram_for,
)
from .targets import FPGATarget, GPUTarget, load_target

# ------------------------------------------------------------------------- ERT kernel constants

#: One tree level: read the split, read its two feature pixels, compare and pick the child.
LEVEL_LATENCY = READ_LATENCY + READ_LATENCY + ADD_LATENCY
#: Similarity fit: read, multiply, add the pair, accumulate, multiply by 1/|mean|^2, saturate.
TRANSFORM_LATENCY = READ_LATENCY + MUL_LATENCY + 2 * ADD_LATENCY + MUL_LATENCY + ADD_LATENCY
#: One feature pixel: pool read, anchor read, 2x2 multiply, add, + anchor, box multiply,
#: + left/top and round, address multiply (y * width), + x, image read, feature write.
FEATURE_LATENCY = (READ_LATENCY + READ_LATENCY + MUL_LATENCY + 2 * ADD_LATENCY + MUL_LATENCY
                   + ADD_LATENCY + MUL_LATENCY + ADD_LATENCY + READ_LATENCY + 1)
#: Mapping the shape to image pixels: read, multiply, add, write.
OUTPUT_LATENCY = READ_LATENCY + MUL_LATENCY + ADD_LATENCY + 1
#: Width of box sizes and image coordinates: the kernel's ``int`` arguments.
IMAGE_COORD_BITS = 32
#: Width of one ``leaf_of`` entry (the chosen leaf of a tree, declared ``int``).
LEAF_INDEX_BITS = 32
#: A leaf table at least this big prefers UltraRAM under ``leaf_storage='auto'``.
URAM_PREFERRED_BITS = URAM_BITS

OP_KEYS = ("transform_macs", "feature_macs", "comparisons", "leaf_adds", "image_reads",
           "bytes_image", "bytes_splits", "bytes_leaves", "bytes_leaf_exps", "bytes_pool")
#: the extra counts of models with leaf codebooks (the emulator's CODEBOOK_KEYS)
CODEBOOK_OP_KEYS = ("code_adds", "decode_macs", "bytes_codebook")
#: the memories of leaf codebooks (in place of ``leaves`` / ``leaf_exps``)
CODEBOOK_MEMORIES = ("leaf_codes", "codewords", "codeword_exps", "atoms")


# ----------------------------------------------------------------------------- counts
def operation_counts(n_landmarks: int, cascades, widths=None, codebooks=None) -> dict:
    """Operations and bytes read per face: ``{"cascades": [per-cascade dict], "total": dict}``.

    Per cascade (T trees of depth d, pool P, N landmarks; multiplies count as MACs):
    transform_macs = 4N + 2 (0 if N == 1), feature_macs = 6P, comparisons = T*d,
    leaf_adds = T*2N, image_reads = bytes_image = P, bytes_splits = T*d*(2*index_byte_count(P) +
    ceil(threshold_bits/8)), bytes_leaves = T*2N*ceil(leaf_bits/8), bytes_leaf_exps =
    T*ceil(leaf_exponent_bits/8) (the per-leaf shifts, kept on chip), bytes_pool =
    P*(index_byte_count(N) + 2*ceil(delta_bits/8)).  The total adds output_macs = 2N.

    With leaf ``codebooks`` (ModelDims.codebooks) every cascade also counts code_adds,
    decode_macs and bytes_codebook (0 for a plain cascade); a VQ cascade of K codewords reads
    bytes_leaves = T*index_byte_count(K) (the leaves' codes) and bytes_codebook =
    T*(2N*ceil(codeword_bits/8) + ceil(leaf_exponent_bits/8)) (each codeword and its shift),
    bytes_leaf_exps = 0; a DL cascade of L atoms and alpha non-zeros does code_adds = T*alpha,
    decode_macs = 2N*L, leaf_adds = 2N, and reads bytes_leaves =
    T*alpha*(index_byte_count(L) + ceil(code_bits/8)), bytes_codebook = 2N*L*ceil(atom_bits/8),
    bytes_leaf_exps = 0.
    """
    dims = ModelDims(n_landmarks, cascades, codebooks or ())
    w = Widths.of(widths)
    n = dims.n_landmarks
    per = []
    for t, d, p in dims.cascades:
        split_bytes = 2 * index_byte_count(p) + byte_count(w.threshold_bits)
        per.append({
            "transform_macs": 4 * n + 2 if n > 1 else 0,
            "feature_macs": 6 * p,
            "comparisons": t * d,
            "leaf_adds": t * 2 * n,
            "image_reads": p,
            "bytes_image": p,
            "bytes_splits": t * d * split_bytes,
            "bytes_leaves": t * 2 * n * byte_count(w.leaf_bits),
            "bytes_leaf_exps": t * byte_count(w.leaf_exponent_bits),
            "bytes_pool": p * (index_byte_count(n) + 2 * byte_count(w.delta_bits)),
        })
    keys = OP_KEYS
    if dims.codebooks:
        keys = OP_KEYS + CODEBOOK_OP_KEYS
        for c, ((t, _, _), ops) in enumerate(zip(dims.cascades, per)):
            ops.update(dict.fromkeys(CODEBOOK_OP_KEYS, 0))
            book = dims.codebook(c)
            if book is None:
                continue
            ops["bytes_leaf_exps"] = 0
            if book[0] == "vq":
                ops["bytes_leaves"] = t * index_byte_count(book[1])
                ops["bytes_codebook"] = t * (2 * n * byte_count(w.codeword_bits)
                                             + byte_count(w.leaf_exponent_bits))
            else:
                _, size, alpha = book
                ops.update(leaf_adds=2 * n, code_adds=t * alpha, decode_macs=2 * n * size,
                           bytes_leaves=t * alpha * (index_byte_count(size)
                                                     + byte_count(w.code_bits)),
                           bytes_codebook=2 * n * size * byte_count(w.atom_bits))
    total = {k: sum(c[k] for c in per) for k in keys}
    total["output_macs"] = 2 * n
    return {"cascades": per, "total": total}


# ----------------------------------------------------------------------------- estimate
@dataclass
class Estimate:
    """Cycles, latency, throughput and resources of one design on one FPGA target."""

    target: str
    part: str
    clock_mhz: float
    leaf_storage: str
    dims: ModelDims
    widths: Widths
    design: HLSDesign
    cycles: dict
    per_cascade: list
    memories: list
    resources: dict
    resources_by_part: dict
    capacity: dict
    operations: dict
    ddr: dict | None = None

    @property
    def total_cycles(self) -> int:
        return self.cycles["total"]

    @property
    def latency_ms(self) -> float:
        """Kernel time per face (one face per call, no host overhead)."""
        return self.cycles["total"] / (self.clock_mhz * 1e3)

    @property
    def faces_per_second(self) -> float:
        return self.clock_mhz * 1e6 / self.cycles["total"]

    def _capacity(self, target) -> dict:
        if target is None:
            return dict(self.capacity)
        t = load_target(target)
        if not isinstance(t, FPGATarget):
            raise ConfigError(f"target {t.name!r} is a {t.kind}; resources compare with FPGAs")
        return capacity_of(t)

    def utilization(self, target=None) -> dict:
        """Used / available for each resource (on this estimate's target by default)."""
        cap = self._capacity(target)
        return {k: (self.resources[k] / cap[k] if cap[k] else
                    (0.0 if self.resources[k] == 0 else math.inf)) for k in cap}

    def violations(self, target=None, max_utilization: float = 1.0) -> list[str]:
        """One line per resource that exceeds ``max_utilization`` of the target's capacity."""
        cap = self._capacity(target)
        name = load_target(target).name if target is not None else self.target
        out = []
        for key, have in cap.items():
            need = self.resources[key]
            limit = have * max_utilization
            if need > limit:
                if max_utilization == 1.0:
                    out.append(f"{key}: needs {need}, {name} has {have}")
                else:
                    out.append(f"{key}: needs {need}, more than {max_utilization:.0%} of "
                               f"{name}'s {have}")
        return out

    def fits(self, target=None, max_utilization: float = 1.0) -> bool:
        return not self.violations(target, max_utilization)

    def to_dict(self) -> dict:
        """Everything as plain ints, floats, strings, lists and dicts (JSON/YAML-safe)."""
        return {
            "target": self.target,
            "part": self.part,
            "clock_mhz": float(self.clock_mhz),
            "leaf_storage": self.leaf_storage,
            "model": self.dims.to_dict(),
            "widths": self.widths.to_dict(),
            "design": self.design.to_dict(),
            "cycles": dict(self.cycles),
            "per_cascade": [dict(c) for c in self.per_cascade],
            "latency_ms": float(self.latency_ms),
            "faces_per_second": float(self.faces_per_second),
            "resources": dict(self.resources),
            "resources_by_part": {k: dict(v) for k, v in self.resources_by_part.items()},
            "capacity": dict(self.capacity),
            "utilization": {k: (float(v) if math.isfinite(v) else None)
                            for k, v in self.utilization().items()},
            "fits": self.fits(),
            "violations": self.violations(),
            "memories": [dict(m) for m in self.memories],
            "operations": dict(self.operations),
            "ddr": dict(self.ddr) if self.ddr else None,
        }

    def format_table(self) -> str:
        """A plain-text report: cycles by stage, resources against capacity, memories."""
        d = self.dims
        shapes = sorted(set(d.cascades))
        shape = ", ".join(f"{t} trees depth {dp} pool {p}" for t, dp, p in shapes)
        lines = [
            f"ERT kernel estimate on {self.target} ({self.part}) at {self.clock_mhz:g} MHz, "
            f"leaves in {self.leaf_storage}",
            f"model: {d.n_landmarks} landmarks, {d.n_cascades} cascades ({shape})",
            "design: " + ", ".join(f"{k}={v}" for k, v in self.design.to_dict().items()),
            "",
            f"{'cycles per face':<18}{'cycles':>12}{'share':>8}",
        ]
        total = self.cycles["total"]
        for key in ("init", "transform", "features", "trees", "output"):
            v = self.cycles[key]
            lines.append(f"  {key:<16}{v:>12,}{v / total:>8.1%}")
        lines.append(f"  {'total':<16}{total:>12,}")
        if self.ddr:
            lines.append(f"  (DDR leaf transfer {self.cycles['ddr_transfer']:,} cycles, "
                         f"{'overlapped with' if self.ddr['overlap'] else 'after'} the walks)")
        lines += [f"latency {self.latency_ms * 1e3:,.2f} us/face, "
                  f"{self.faces_per_second:,.0f} faces/s", ""]
        util = self.utilization()
        lines.append(f"{'resource':<18}{'used':>12}{'available':>12}{'util':>9}")
        labels = {"bram18": "BRAM18", "uram": "URAM", "dsps": "DSP48E2",
                  "luts": "LUT (rough)", "ffs": "FF (rough)"}
        for key, label in labels.items():
            u = util[key]
            us = f"{u:.1%}" if math.isfinite(u) else "n/a"
            lines.append(f"  {label:<16}{self.resources[key]:>12,}{self.capacity[key]:>12,}"
                         f"{us:>9}")
        lines += ["", f"{'memory':<14}{'in':<6}{'width':>7}{'depth':>11}{'banks':>7}"
                  f"{'Mbit':>9}{'BRAM18':>8}{'URAM':>6}"]
        for m in self.memories:
            lines.append(f"  {m['name']:<12}{m['storage']:<6}{m['width_bits']:>7}"
                         f"{m['depth']:>11,}{m['banks']:>7}{m['bits'] / 1e6:>9.3f}"
                         f"{m['bram18']:>8}{m['uram']:>6}")
        v = self.violations()
        lines += ["", "fits: yes" if not v else "fits: NO (" + "; ".join(v) + ")"]
        return "\n".join(lines)


def _shape_in_registers(n: int, design: HLSDesign) -> bool:
    """The current shape needs more than a dual-port memory's two ports per cycle."""
    lm = -(-design.transform_macs_per_cycle // 4)
    return design.values_per_cycle(n) > 1 or design.pixel_ports > 1 or lm > 1


def _memories(dims: ModelDims, w: Widths, design: HLSDesign, storage: str) -> list[dict]:
    """The kernel's memories, summed over cascades: payload bits, word width, the deepest
    bank, bank count, BRAM18 and URAM.  Every cascade has its own arrays; the tree arrays are
    partitioned by the lanes and every bank is sized like the deepest one."""
    n, lanes, s = dims.n_landmarks, design.trees_in_parallel, w.shape_bits
    vpc = design.values_per_cycle(n)
    chunks = -(-2 * n // vpc)
    lm = -(-design.transform_macs_per_cycle // 4)
    pool_w = index_bits(n) + 2 * w.delta_bits
    copies = 1 if design.share_datapath else dims.n_cascades
    p_max = max(p for _, _, p in dims.cascades)

    def entry(name, where, width, parts):
        """parts: (depth, banks) of each array of this memory."""
        parts = list(parts)
        m = {"name": name, "storage": where, "width_bits": width,
             "depth": max(d for d, _ in parts), "banks": max(b for _, b in parts),
             "bits": 0, "bram18": 0, "uram": 0}
        for depth, banks in parts:
            m["bits"] += depth * banks * width
            if where == "bram":
                m["bram18"] += banks * bram18_for(depth, width)
            elif where == "uram":
                m["uram"] += banks * uram_for(depth, width)
        return m

    plain = [c for i, c in enumerate(dims.cascades) if dims.codebook(i) is None]
    leaf_mems = []
    if plain:
        leaves = entry("leaves", storage, vpc * w.leaf_bits,
                       ((-(-t // lanes) * (1 << d) * chunks, min(lanes, t)) for t, d, _ in plain))
        leaves["bits"] = sum(t * (1 << d) * 2 * n for t, d, _ in plain) * w.leaf_bits  # payload
        leaf_mems.append(leaves)
        if w.leaf_exponent_bits:
            leaf_mems.append(entry("leaf_exps", "bram", w.leaf_exponent_bits,
                                   ((-(-t // lanes) * (1 << d), min(lanes, t))
                                    for t, d, _ in plain)))
    leaf_mems += _codebook_memories(dims, w, design, storage, entry)
    split_parts = []
    for t, d, p in dims.cascades:
        split_parts.append((-(-t // lanes) * ((1 << d) - 1), min(lanes, t),
                            2 * index_bits(p) + w.threshold_bits))
    width = max(x for _, _, x in split_parts)
    splits = {"name": "splits", "storage": "bram", "width_bits": width,
              "depth": max(d for d, _, _ in split_parts),
              "banks": max(b for _, b, _ in split_parts),
              "bits": sum(t * ((1 << d) - 1) * (2 * index_bits(p) + w.threshold_bits)
                          for t, d, p in dims.cascades),
              "bram18": sum(b * bram18_for(d, x) for d, b, x in split_parts), "uram": 0}
    mems = [
        *leaf_mems[:1],
        splits,
        *leaf_mems[1:],
        entry("leaf_index", "bram", LEAF_INDEX_BITS,
              ((-(-t // lanes), min(lanes, t)) for t, _, _ in dims.cascades)),
        entry("pool", "bram", pool_w,
              ((p, -(-design.pixel_ports // PORTS_PER_BANK)) for _, _, p in dims.cascades)),
        entry("mean", "bram", 2 * s,
              [(n, -(-lm // PORTS_PER_BANK))] * (2 if n > 1 else 1)),
        entry("features", "bram", 8,
              [(p_max if design.share_datapath else p, lanes)
               for _, _, p in dims.cascades][:copies]),
    ]
    if not _shape_in_registers(n, design):
        mems.append(entry("shape", "bram", s, [(2 * n, 1)]))
    return mems


def _codebook_memories(dims: ModelDims, w: Widths, design: HLSDesign, storage: str,
                       entry) -> list[dict]:
    """The leaf-codebook cascades' memories: per leaf its code (``leaf_codes``: a codeword
    index, or alpha atom indices and coefficients), partitioned by the tree lanes like the
    splits; per cascade one ROM of codewords (a zero codeword more where trees are padded)
    and their shifts, or of dictionary atoms, read one value a cycle."""
    n, lanes = dims.n_landmarks, design.trees_in_parallel
    vq, dl = [], []
    for c, (t, d, _) in enumerate(dims.cascades):
        book = dims.codebook(c)
        if book is not None:
            (vq if book[0] == "vq" else dl).append((t, d, book))
    vpc = design.values_per_cycle(n)
    chunks = -(-2 * n // vpc)
    mems = []
    if vq:
        words = [(b[1] + (1 if t % lanes else 0), t, d) for t, d, b in vq]
        codes = entry("leaf_codes", storage, max(index_bits(k) for k, _, _ in words),
                      ((-(-t // lanes) * (1 << d), min(lanes, t)) for _, t, d in words))
        codes["bits"] = sum(t * (1 << d) * index_bits(k) for k, t, d in words)
        book = entry("codewords", storage, vpc * w.codeword_bits,
                     ((k * chunks, 1) for k, _, _ in words))
        book["bits"] = sum(b[1] for _, _, b in vq) * 2 * n * w.codeword_bits
        mems += [codes, book]
        if w.leaf_exponent_bits:
            mems.append(entry("codeword_exps", "bram", w.leaf_exponent_bits,
                              ((k, 1) for k, _, _ in words)))
    if dl:
        width = max(b[2] * (index_bits(b[1]) + w.code_bits) for _, _, b in dl)
        mems.append(entry("leaf_codes", storage, width,
                          ((-(-t // lanes) * (1 << d), min(lanes, t)) for t, d, _ in dl)))
        mems.append(entry("atoms", storage, w.atom_bits, ((2 * n * b[1], 1) for _, _, b in dl)))
    return mems


def _dsps(dims: ModelDims, w: Widths, design: HLSDesign) -> dict:
    """DSP48E2s by stage; one datapath per cascade unless ``share_datapath``."""
    s, c = w.shape_bits, IMAGE_COORD_BITS
    copies = 1 if design.share_datapath else dims.n_cascades
    transform = (design.transform_macs_per_cycle + 2) * dsp_for(s, s) \
        if dims.n_landmarks > 1 else 0
    per_port = 4 * dsp_for(w.coef_bits, w.delta_bits) + 2 * dsp_for(c, s) + dsp_for(c, c)
    out = {"transform": copies * transform, "features": copies * design.pixel_ports * per_port,
           "output": 2 * dsp_for(c, s), "trees": 0}
    dl = _dl_cascades(dims)
    if dl:   # one multiplier per DL cascade for its dictionary product
        out["decode"] = (1 if design.share_datapath else len(dl)) * dsp_for(w.atom_bits,
                                                                            w.code_acc_bits)
    return out


def _dl_cascades(dims: ModelDims) -> list[tuple]:
    """(atoms L, nonzeros alpha) of every DL cascade."""
    return [b[1:] for b in dims.codebooks if b is not None and b[0] == "dl"]


def _logic(dims: ModelDims, w: Widths, design: HLSDesign, storage: str) -> tuple[dict, dict]:
    """Rough LUT and FF counts by part (formulas in ESTIMATOR.md)."""
    n, s, lanes = dims.n_landmarks, w.shape_bits, design.trees_in_parallel
    vpc = design.values_per_cycle(n)
    d_max = max(d for _, d, _ in dims.cascades)
    copies = 1 if design.share_datapath else dims.n_cascades
    regs = _shape_in_registers(n, design)
    mux = -(-n // 4) if regs else 0        # LUT6s per bit of an N:1 mux (4:1 per LUT6)
    ports, lm = design.pixel_ports, -(-design.transform_macs_per_cycle // 4)
    ddr_leaves, ddr_image = storage == "ddr", design.image_storage == "ddr"
    t_max = max(t for t, _, _ in dims.cascades)
    sum_bits = w.leaf_bits + (1 << w.leaf_exponent_bits) - 1 + index_bits(t_max) + 1
    # per value: an adder tree of L lanes at the leaf sums' width, one saturating add to the shape
    lane_adds = vpc * (lanes * sum_bits + 2 * s)
    luts = {
        "control": BASE_LUTS + (M_AXI_LUTS if ddr_leaves else 0),
        "transform": copies * (lm * 2 * s * mux + 4 * s) if n > 1 else 0,
        "features": copies * ports * (2 * s * mux + 5 * s + 4 * IMAGE_COORD_BITS),
        "trees": copies * lanes * (3 * (w.threshold_bits + 1) + 2 * d_max + 16),
        "accumulate": copies * lane_adds
        # a barrel shifter per lane value for the per-leaf shifts
        + copies * lanes * vpc * w.leaf_bits * w.leaf_exponent_bits // 2,
        "output": 2 * s * mux + 2 * s,
    }
    ffs = {
        "control": BASE_FFS + (M_AXI_FFS if ddr_leaves else 0)
        + (M_AXI_FFS * (ports - 1) if ddr_image else 0),
        "transform": copies * (design.transform_macs_per_cycle + 2) * 2 * s if n > 1 else 0,
        "features": copies * ports * FEATURE_LATENCY * s,
        "trees": copies * lanes * d_max * LEVEL_LATENCY * (d_max + 16),
        "accumulate": (2 * n * s if regs else 0)
        + copies * lanes * vpc * w.leaf_bits * (2 if ddr_leaves else 1),
        "output": 2 * s * OUTPUT_LATENCY,
    }
    if ddr_image and ports > 1:
        luts["control"] += M_AXI_LUTS * (ports - 1)
    dl = _dl_cascades(dims)
    if dl:   # per DL cascade: alpha adders into the L-vector (registers), an L:1 read mux
        n_dl = 1 if design.share_datapath else len(dl)
        size, alpha = max(dl)
        acc = w.code_acc_bits
        luts["decode"] = n_dl * (alpha * 2 * acc + acc * -(-size // 4) + 2 * s)
        ffs["decode"] = n_dl * (size * acc + MUL_LATENCY * (w.atom_bits + acc))
    return luts, ffs


def _ddr(target: FPGATarget, design: HLSDesign, clock_mhz: float) -> dict:
    by_bandwidth = target.ddr_bandwidth_gbps * design.ddr_share * 1e3 / clock_mhz
    bpc = min(by_bandwidth, design.ddr_port_bits / 8)
    return {"bytes_per_cycle": bpc, "gbps": bpc * clock_mhz / 1e3,
            "latency_cycles": math.ceil(DDR_LATENCY_NS * clock_mhz / 1e3)}


def _cycles(dims: ModelDims, w: Widths, design: HLSDesign, storage: str, clock_mhz: float,
            target: FPGATarget) -> tuple[dict, list, dict | None]:
    n, lanes = dims.n_landmarks, design.trees_in_parallel
    vpc = design.values_per_cycle(n)
    chunks = -(-2 * n // vpc)
    mpc = design.transform_macs_per_cycle
    link = _ddr(target, design, clock_mhz)
    ddr = None
    if storage == "ddr":
        ddr = dict(link, overlap=design.ddr_overlap and design.tree_schedule == "pipelined",
                   bytes_per_face=0)
    row_bytes = 2 * n * byte_count(w.leaf_bits)
    if design.image_storage == "ddr":   # single-byte reads, DDR_OUTSTANDING in flight per port
        pixels_per_cycle = design.pixel_ports * min(1.0, DDR_OUTSTANDING
                                                    / link["latency_cycles"])
        pixel_fill = FEATURE_LATENCY + link["latency_cycles"]
    else:
        pixels_per_cycle, pixel_fill = design.pixel_ports, FEATURE_LATENCY
    per = []
    for ci, (t, d, p) in enumerate(dims.cascades):
        book = dims.codebook(ci)
        used = min(lanes, t)
        groups = -(-t // used)
        c = {
            "transform": (-(-4 * n // mpc) + TRANSFORM_LATENCY) if n > 1 else 0,
            "features": math.ceil(p / pixels_per_cycle) + pixel_fill,
            "ddr_transfer": 0,
        }
        if ddr is not None:
            ddr["bytes_per_face"] += t * row_bytes
            c["ddr_transfer"] = math.ceil(t * row_bytes / ddr["bytes_per_cycle"])
        if book is not None:
            c["trees"] = _codebook_tree_cycles(book, t, d, used, chunks, design.tree_schedule,
                                               2 * n)
        elif design.tree_schedule == "sequential":
            # walk: per group of L trees, d dependent levels; then per group, add the leaves,
            # vpc values per lane per cycle, the L lanes' leaves summed by an adder tree
            walk = groups * (d * LEVEL_LATENCY + LOOP_OVERHEAD)
            add_fill = (READ_LATENCY + ADD_LATENCY * (1 + math.ceil(math.log2(used))) + 1
                        + LOOP_OVERHEAD)
            if ddr is None:
                add = groups * (chunks + add_fill)
            else:
                burst = math.ceil(used * row_bytes / ddr["bytes_per_cycle"])
                add = groups * (max(chunks, burst) + add_fill + ddr["latency_cycles"])
            c["trees"] = walk + add
        else:
            ii = max(d, chunks)
            adder_tree = ADD_LATENCY * (1 + math.ceil(math.log2(used))) if used > 1 \
                else ADD_LATENCY
            fill = d * LEVEL_LATENCY + READ_LATENCY + adder_tree
            if ddr is None:
                c["trees"] = groups * ii + fill
            elif ddr["overlap"]:
                c["trees"] = max(groups * ii, c["ddr_transfer"]) + fill + ddr["latency_cycles"]
            else:
                burst = math.ceil(used * row_bytes / ddr["bytes_per_cycle"])
                c["trees"] = groups * (ii + ddr["latency_cycles"] + burst) + fill
        if book is None or book[0] == "vq":
            # clear the leaf sums, and add them (<< shift, saturated) to the shape: 2N values
            c["trees"] += 2 * (chunks + READ_LATENCY + ADD_LATENCY + LOOP_OVERHEAD)
        c["total"] = c["transform"] + c["features"] + c["trees"]
        per.append(c)
    cycles = {
        "init": 2 * n + READ_LATENCY,
        "transform": sum(c["transform"] for c in per),
        "features": sum(c["features"] for c in per),
        "trees": sum(c["trees"] for c in per),
        "output": n + OUTPUT_LATENCY,
        "ddr_transfer": sum(c["ddr_transfer"] for c in per),
    }
    cycles["total"] = (cycles["init"] + cycles["transform"] + cycles["features"]
                       + cycles["trees"] + cycles["output"])
    return cycles, per, ddr


def _codebook_tree_cycles(book, t: int, d: int, used: int, chunks: int, schedule: str,
                          coordinates: int) -> int:
    """Tree cycles of a leaf-codebook cascade (walks, then the leaves through their codes).

    VQ: as plain leaves, with one more read (the code, then its codeword) and the lanes
    sharing the codebook ROM's two ports.  DL: the walks, then one tree's alpha coefficients
    into the L-vector per cycle, then per coordinate an L-long pipelined dot product (one MAC a
    cycle) rounded and added to the shape."""
    groups = -(-t // used)
    if book[0] == "vq":
        per_group = chunks * -(-used // PORTS_PER_BANK)
        if schedule == "sequential":
            walk = groups * (d * LEVEL_LATENCY + LOOP_OVERHEAD)
            add_fill = (2 * READ_LATENCY + ADD_LATENCY * (1 + math.ceil(math.log2(used))) + 1
                        + LOOP_OVERHEAD)
            return walk + groups * (per_group + add_fill)
        adder_tree = ADD_LATENCY * (1 + math.ceil(math.log2(used))) if used > 1 else ADD_LATENCY
        return groups * max(d, per_group) + d * LEVEL_LATENCY + 2 * READ_LATENCY + adder_tree
    _, size, _ = book
    if schedule == "sequential":
        walk = groups * (d * LEVEL_LATENCY + LOOP_OVERHEAD)
    else:
        walk = groups * d + d * LEVEL_LATENCY
    codes = 1 + t + READ_LATENCY + ADD_LATENCY + LOOP_OVERHEAD   # clear, then a tree a cycle
    decode = coordinates * (size + READ_LATENCY + MUL_LATENCY + 2 * ADD_LATENCY + LOOP_OVERHEAD)
    return walk + codes + decode


def _memory_fits(mems: list[dict], target: FPGATarget) -> bool:
    return (sum(m["bram18"] for m in mems) <= target.bram18
            and sum(m["uram"] for m in mems) <= target.uram)


def choose_leaf_storage(dims, widths, design, target) -> str:
    """The storage ``leaf_storage='auto'`` picks: BRAM or URAM if every memory then fits the
    target (URAM tried first when the leaf table is at least one URAM's worth and the part
    has URAM), else DDR.  A fixed choice is returned as it is."""
    dims, w = ModelDims.of(dims), Widths.of(widths)
    design = HLSDesign.from_mapping(design)
    t = fpga_target(target)
    if design.leaf_storage != "auto":
        return design.leaf_storage
    order = ["bram", "uram"]
    if dims.codebooks:   # the codebook memories' payload decides
        leaf_bits = sum(m["bits"] for m in _memories(dims, w, design, "bram")
                        if m["name"] in CODEBOOK_MEMORIES)
    else:
        leaf_bits = dims.leaf_values() * w.leaf_bits
    if t.uram > 0 and leaf_bits >= URAM_PREFERRED_BITS:
        order = ["uram", "bram"]
    for storage in order:
        if storage == "uram" and t.uram == 0:
            continue
        if _memory_fits(_memories(dims, w, design, storage), t):
            return storage
    # leaf codebooks stay on chip (the kernel has no DDR form of them): the estimate then
    # reports what does not fit
    return order[0] if dims.codebooks else "ddr"


def estimate(model_dims, widths, design, target) -> Estimate:
    """Estimate the ERT kernel for ``model_dims`` (ModelDims, an ERTModel/FixedERT or a
    mapping), ``widths`` (Widths, a QuantSpec, a mapping or None), ``design`` (HLSDesign, a
    mapping or None) on an FPGA ``target`` (name, path or Target)."""
    dims, w = ModelDims.of(model_dims), Widths.of(widths)
    design = HLSDesign.from_mapping(design)
    t = fpga_target(target)
    t_max = max(tr for tr, _, _ in dims.cascades)
    if design.trees_in_parallel > t_max:
        raise ConfigError(f"HLS design: trees_in_parallel = {design.trees_in_parallel} is "
                          f"outside its allowed range [1, {t_max}] (the trees per cascade)")
    if design.leaf_values_per_cycle is not None and \
            design.leaf_values_per_cycle > 2 * dims.n_landmarks:
        raise ConfigError(f"HLS design: leaf_values_per_cycle = {design.leaf_values_per_cycle} "
                          f"is outside its allowed range [1, {2 * dims.n_landmarks}] (2N)")
    if dims.codebooks and design.leaf_storage == "ddr":
        raise ConfigError("HLS design: leaf_storage = 'ddr' is not available with leaf "
                          "codebooks (their memories are on chip); use bram, uram or auto")
    clock = float(design.clock_mhz if design.clock_mhz is not None else t.clock_mhz)
    storage = choose_leaf_storage(dims, w, design, t)
    mems = _memories(dims, w, design, storage)
    dsps = _dsps(dims, w, design)
    luts, ffs = _logic(dims, w, design, storage)
    cycles, per, ddr = _cycles(dims, w, design, storage, clock, t)
    by_part = {
        "bram18": {m["name"]: m["bram18"] for m in mems},
        "uram": {m["name"]: m["uram"] for m in mems},
        "dsps": dsps, "luts": luts, "ffs": ffs,
    }
    resources = {k: int(sum(v.values())) for k, v in by_part.items()}
    ops = operation_counts(dims.n_landmarks, dims.cascades, w, dims.codebooks)["total"]
    return Estimate(target=t.name, part=t.part, clock_mhz=clock, leaf_storage=storage,
                    dims=dims, widths=w, design=design, cycles=cycles, per_cascade=per,
                    memories=mems, resources=resources, resources_by_part=by_part,
                    capacity=capacity_of(t), operations=ops, ddr=ddr)


# ----------------------------------------------------------------------------- GPU roofline
def roofline(macs: float, bytes: float, target, precision: str = "fp16") -> dict:
    """Roofline time of a workload of ``macs`` multiply-accumulates moving ``bytes`` to and
    from DRAM on a GPU target: ``max(2 * macs / peak, bytes / bandwidth)``.

    Assumes dense peak rates (the target file's, GPU only), one MAC = 2 operations, perfect
    overlap of compute and memory traffic, and no launch overhead, caches or occupancy limits:
    a lower bound on time.  ``precision`` is ``fp16`` or ``int8``; a target without an INT8
    figure falls back to its FP16 peak (the result's ``precision_used`` says so).
    """
    t = load_target(target)
    if not isinstance(t, GPUTarget):
        raise ConfigError(f"target {t.name!r} is a {t.kind}; roofline() needs a GPU target")
    if precision not in ("fp16", "int8"):
        raise ConfigError(f"roofline: precision must be fp16 or int8, got {precision!r}")
    for name, value in (("macs", macs), ("bytes", bytes)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value) or value < 0:
            raise ConfigError(f"roofline: {name} must be a number >= 0, got {value!r}")
    assumptions = ["dense peak rate of the GPU alone (no DLA), 1 MAC = 2 ops",
                   "compute and DRAM traffic overlap perfectly; no launch overhead, caches "
                   "or occupancy limits (a lower bound on time)"]
    used = precision
    if precision == "int8" and t.int8_tops is None:
        used = "fp16"
        assumptions.append(f"{t.name} has no INT8 figure: INT8 runs at the FP16 peak")
    peak = (t.int8_tops if used == "int8" else t.fp16_tflops) * 1e12
    bandwidth = t.memory_bandwidth_gbps * 1e9
    compute_s = 2.0 * macs / peak
    memory_s = bytes / bandwidth
    time_s = max(compute_s, memory_s)
    intensity = (2.0 * macs / bytes) if bytes > 0 else None
    attainable = peak if intensity is None else min(peak, intensity * bandwidth)
    return {
        "target": t.name, "precision": precision, "precision_used": used,
        "macs": macs, "bytes": bytes,
        "peak_ops_per_s": peak, "bandwidth_bytes_per_s": bandwidth,
        "compute_s": compute_s, "memory_s": memory_s, "time_s": time_s,
        "time_ms": time_s * 1e3,
        "bound": "compute" if compute_s >= memory_s else "memory",
        "arithmetic_intensity": intensity, "ridge_point": peak / bandwidth,
        "attainable_ops_per_s": attainable,
        "assumptions": assumptions,
    }
