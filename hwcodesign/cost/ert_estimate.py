"""The analytic cost model of the ERT kernel that ``hls_kernels/ert`` emits: operation counts,
cycles per face, the model-load time, memories, DSPs and rough LUT/FF, and a roofline for GPUs.
Every formula and constant is explained in ``ESTIMATOR.md`` beside this file, which also says
which constants are uncalibrated; the numbers are estimates for comparing designs, not synthesis
results.

The kernel (one datapath for every cascade, its memories loaded at run time), per cascade of T
trees of depth d with a pool of P pixels and N landmarks:

1. similarity transform from the mean shape to the current shape: 4N MACs + 2 multiplies
   (none when N == 1);
2. P feature pixels, each 4 MACs (2x2 transform times delta) + 2 multiplies (unit box to
   image) and one image read;
3. T trees, each d comparisons from the root, then one leaf vector of 2N values added to the
   cascade's leaf sums -- with leaf codebooks (``ModelDims.codebooks``): VQ, the leaf's code
   read, then its codeword added; DL, the leaf's alpha coefficients added into an L-vector, and
   once per cascade a 2N x L dictionary product rounded into the shape;

and once per face at the end 2N multiplies mapping the shape to image coordinates.
:func:`operation_counts` counts these exactly as the bit-exact emulator's counters and the
kernel's own (C simulation) counters do.  :func:`estimate` prices the kernel's structure
(:func:`hwcodesign.cost.ert_structure.kernel_structure`: the memories, ports, loops and
instances the emitted project declares, ``cost = structure``) with :mod:`.ert_kernel`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..bitwidth import byte_count, index_byte_count
from ..errors import ConfigError
from .ert_design import HLSDesign, ModelDims, Widths
from .ert_kernel import (
    CALL_US,
    LogicConstants,
    cycles_per_face,
    ddr_link,
    load_time,
    logic_counts,
    memory_costs,
    multipliers,
    resolve_storage,
    structure_for,
)
from .ert_structure import KernelStructure
from .fpga_blocks import capacity_of, fpga_target
from .targets import FPGATarget, GPUTarget, load_target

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
    """Cycles, latency, throughput, model-load time, resources and structure of one design on
    one FPGA target."""

    target: str
    part: str
    clock_mhz: float
    leaf_storage: str
    dims: ModelDims
    widths: Widths
    design: HLSDesign
    structure: KernelStructure
    cycles: dict
    per_cascade: list
    memories: list
    resources: dict
    resources_by_part: dict
    capacity: dict
    operations: dict
    load: dict
    ddr: dict | None = None
    constants: LogicConstants = field(default_factory=LogicConstants)

    @property
    def total_cycles(self) -> int:
        return self.cycles["total"]

    @property
    def kernel_ms(self) -> float:
        """The kernel's time per face (its cycles at the clock)."""
        return self.cycles["total"] / (self.clock_mhz * 1e3)

    @property
    def latency_ms(self) -> float:
        """Time per face: the kernel's cycles and the host's per-call overhead (CALL_US)."""
        return self.kernel_ms + CALL_US / 1e3

    @property
    def faces_per_second(self) -> float:
        return 1e3 / self.latency_ms

    @property
    def model_bytes(self) -> int:
        """Bytes of the model in the kernel's memories, and of its leaf rows in DDR."""
        on_chip = byte_count(sum(m["bits"] for m in self.memories if m["model"]))
        rows = 0
        if self.leaf_storage == "ddr":
            cap = self.structure.capacity
            port = cap["WORDS_PER_ROW"] * cap["VALUES_PER_WORD"] * self.structure.types[
                "ddr_leaf_t"] // 8
            rows = sum(t * (1 << d) for t, d, _ in self.dims.cascades) * port
        return on_chip + rows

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
            if need > have * max_utilization:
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
            "target": self.target, "part": self.part, "clock_mhz": float(self.clock_mhz),
            "leaf_storage": self.leaf_storage, "model": self.dims.to_dict(),
            "widths": self.widths.to_dict(), "design": self.design.to_dict(),
            "cycles": dict(self.cycles), "per_cascade": [dict(c) for c in self.per_cascade],
            "kernel_ms": float(self.kernel_ms), "call_us": float(CALL_US),
            "latency_ms": float(self.latency_ms),
            "faces_per_second": float(self.faces_per_second),
            "load": dict(self.load), "model_bytes": int(self.model_bytes),
            "resources": dict(self.resources),
            "resources_by_part": {k: dict(v) for k, v in self.resources_by_part.items()},
            "capacity": dict(self.capacity),
            "utilization": {k: (float(v) if math.isfinite(v) else None)
                            for k, v in self.utilization().items()},
            "fits": self.fits(), "violations": self.violations(),
            "memories": [dict(m) for m in self.memories],
            "operations": dict(self.operations),
            "ddr": dict(self.ddr) if self.ddr else None,
            "calibrated": bool(self.constants.calibrated),
            "structure": self.structure.to_dict(),
        }

    def format_table(self) -> str:
        """A plain-text report: cycles by stage, resources against capacity, memories."""
        d = self.dims
        shapes = sorted(set(d.cascades))
        shape = ", ".join(f"{t} trees depth {dp} pool {p}" for t, dp, p in shapes)
        cap = self.structure.capacity
        lines = [
            f"ERT kernel estimate on {self.target} ({self.part}) at {self.clock_mhz:g} MHz, "
            f"leaves in {self.leaf_storage}",
            f"model: {d.n_landmarks} landmarks, {d.n_cascades} cascades ({shape})",
            f"design: {cap['LANES']} tree lanes, {cap['VALUES_PER_WORD']} leaf values a word, "
            f"ap_types {str(self.design.ap_types).lower()}; one datapath for every cascade",
            "",
            f"{'cycles per face':<18}{'cycles':>12}{'share':>8}",
        ]
        total = self.cycles["total"]
        for key in ("init", "similarity", "features", "walk", "leaves", "update", "output",
                    "call"):
            v = self.cycles[key]
            lines.append(f"  {key:<16}{v:>12,}{v / total:>8.1%}")
        lines.append(f"  {'total':<16}{total:>12,}")
        if self.ddr:
            lines.append(f"  (of which DDR leaf rows {self.cycles['ddr_transfer']:,} cycles)")
        lines += [f"latency {self.latency_ms * 1e3:,.2f} us/face ({self.kernel_ms * 1e3:,.2f} "
                  f"kernel + {CALL_US:g} call), {self.faces_per_second:,.0f} faces/s; "
                  f"loading the model: {self.load['ms']:,.2f} ms", ""]
        util = self.utilization()
        note = "" if self.constants.calibrated else " (rough)"
        lines.append(f"{'resource':<18}{'used':>12}{'available':>12}{'util':>9}")
        labels = {"bram18": "BRAM18", "uram": "URAM", "dsps": "DSP48E2",
                  "luts": f"LUT{note}", "ffs": f"FF{note}"}
        for key, label in labels.items():
            u = util[key]
            us = f"{u:.1%}" if math.isfinite(u) else "n/a"
            lines.append(f"  {label:<16}{self.resources[key]:>12,}{self.capacity[key]:>12,}"
                         f"{us:>9}")
        lines += ["", f"{'memory':<14}{'in':<10}{'width':>6}{'depth':>10}{'banks':>6}"
                  f"{'Mbit':>9}{'BRAM18':>8}{'URAM':>6}"]
        for m in self.memories:
            lines.append(f"  {m['name']:<12}{m['storage']:<10}{m['width_bits']:>6}"
                         f"{m['depth']:>10,}{m['banks']:>6}{m['bits'] / 1e6:>9.3f}"
                         f"{m['bram18']:>8}{m['uram']:>6}")
        v = self.violations()
        lines += ["", "fits: yes" if not v else "fits: NO (" + "; ".join(v) + ")"]
        return "\n".join(lines)


def _check_design(dims: ModelDims, design: HLSDesign) -> None:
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


def choose_leaf_storage(dims, widths, design, target) -> str:
    """The storage ``leaf_storage='auto'`` picks: BRAM or URAM if every memory then fits the
    target (URAM tried first when the leaf table is at least one URAM's worth and the part
    has URAM), else DDR (leaf codebooks stay on chip).  A fixed choice is returned as it is."""
    dims, w = ModelDims.of(dims), Widths.of(widths)
    return resolve_storage(dims, w, HLSDesign.from_mapping(design), fpga_target(target))


def estimate(model_dims, widths, design, target, *, constants: LogicConstants | None = None
             ) -> Estimate:
    """Estimate the ERT kernel for ``model_dims`` (ModelDims, an ERTModel/FixedERT or a
    mapping; a FixedERT's facts set the intermediate widths), ``widths`` (Widths, a QuantSpec,
    a mapping or None), ``design`` (HLSDesign, a mapping or None) on an FPGA ``target`` (name,
    path or Target).  ``constants``: the LUT/FF/DSP constants; default the target's calibration
    file (``targets/calibration/<target>.yaml``) when there is one, else uncalibrated."""
    from .calibration import load_calibration

    dims, w = ModelDims.of(model_dims), Widths.of(widths)
    design = HLSDesign.from_mapping(design)
    t = fpga_target(target)
    _check_design(dims, design)
    k = constants or load_calibration(t.name)
    clock = float(design.clock_mhz if design.clock_mhz is not None else t.clock_mhz)
    storage = resolve_storage(dims, w, design, t)
    st = structure_for(dims, w, design, storage, clock)
    link = ddr_link(t, clock)
    cycles, per = cycles_per_face(st, dims, link, design.ddr_port_bits)
    mems = memory_costs(st, k)
    dsps = {part: int(math.ceil(v * k.dsp_scale)) for part, v in multipliers(st, w).items()}
    luts, ffs = logic_counts(st, w, mems, k)
    by_part = {"bram18": {m["name"]: m["bram18"] for m in mems},
               "uram": {m["name"]: m["uram"] for m in mems}, "dsps": dsps, "luts": luts,
               "ffs": ffs}
    resources = {key: int(sum(v.values())) for key, v in by_part.items()}
    ops = operation_counts(dims.n_landmarks, dims.cascades, w, dims.codebooks)["total"]
    ddr = None
    if storage == "ddr":
        ddr = dict(link, bytes_per_face=sum(c[0] for c in dims.cascades) * 2
                   * dims.n_landmarks * (st.types["ddr_leaf_t"] // 8),
                   port_bits=design.ddr_port_bits)
    return Estimate(target=t.name, part=t.part, clock_mhz=clock, leaf_storage=storage,
                    dims=dims, widths=w, design=design, structure=st, cycles=cycles,
                    per_cascade=per, memories=mems, resources=resources,
                    resources_by_part=by_part, capacity=capacity_of(t), operations=ops,
                    load=load_time(st, link, clock), ddr=ddr, constants=k)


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
