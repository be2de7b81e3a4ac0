"""The structure of the ERT kernel that ``hls_kernels/ert`` emits for a model and design, as
the cost model prices it: its capacity, memories (element width, depth, banks, storage), ports
(width, bundle, burst, outstanding reads), loops (trip count, schedule), datapath instances and
the widths of its intermediates.

This is the estimator's own derivation from the model's sizes (:class:`ModelDims`), the widths
and the design -- not a reading of the emitted files.  ``cost = structure`` holds when it equals
what :mod:`hwcodesign.verify.ert_structure_check` reads back from an exported project's
declarations and pragmas; ``tests/test_cost_structure.py`` checks that on every storage, lane,
leaf-kind and type variant.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from types import SimpleNamespace

from ..bitwidth import container_bits, index_bits
from ..quantize.ert_widths import BOX_BITS, COORD_BITS, ModelFacts, datapath_widths

#: the kernel's ports: image reads in flight, leaf-row reads in flight, model-image burst
IMAGE_OUTSTANDING, ROW_OUTSTANDING, MODEL_BURST = 32, 16, 64
#: first-word latency of a device-memory read (the ports' INTERFACE latency option)
DDR_LATENCY_NS = 250.0
#: a model memory of at most this many bits per bank is bound to LUTRAM
LUTRAM_MAX_BITS = 4096
#: the widest leaf word one URAM/BRAM row holds (a 72-bit URAM word)
LEAF_WORD_BITS = 72
#: the spec's fractional bits where the widths give none (a cost Widths): QuantSpec's defaults
_FRACS = {"shape_frac": 28, "mean_frac": 24, "coef_frac": 16, "delta_frac": 22,
          "recip_frac": 24, "out_frac": 8}


@dataclass(frozen=True)
class MemorySpec:
    """One memory: ``banks`` banks (lanes or copies) of ``depth`` elements of ``bits`` bits."""

    name: str
    bits: int
    depth: int
    banks: int
    storage: str          # bram, uram, lutram, registers
    port: str             # ram_s2p, ram_2p (none for registers)
    model: bool           # filled by COMMAND_LOAD (else working memory)


@dataclass(frozen=True)
class PortSpec:
    """One top-level port."""

    name: str
    interface: str        # m_axi, s_axilite
    bits: int
    bundle: str
    burst: int | None = None
    outstanding: int | None = None
    latency: int | None = None


@dataclass(frozen=True)
class LoopSpec:
    """One loop: its label, largest trip count and schedule (``pipeline`` at ``ii``,
    ``unroll`` or ``off``)."""

    label: str
    trips: int
    schedule: str
    ii: int | None = None


@dataclass
class KernelStructure:
    """Everything the estimator prices, as the emitted kernel declares it."""

    kind: str
    capacity: dict
    types: dict                     # storage type -> declared bits
    datapath: dict                  # intermediate type -> declared bits
    memories: list = field(default_factory=list)
    ports: list = field(default_factory=list)
    loops: list = field(default_factory=list)
    instances: dict = field(default_factory=dict)
    widths: object = None           # DatapathWidths (the proven widths)

    def memory(self, name: str) -> MemorySpec:
        return next(m for m in self.memories if m.name == name)

    def loop(self, label: str) -> LoopSpec:
        return next(lp for lp in self.loops if lp.label == label)

    def to_dict(self) -> dict:
        return {"kind": self.kind, "capacity": dict(self.capacity), "types": dict(self.types),
                "datapath": dict(self.datapath),
                "memories": [asdict(m) for m in self.memories],
                "ports": [asdict(p) for p in self.ports],
                "loops": [asdict(lp) for lp in self.loops], "instances": dict(self.instances)}

    def format_table(self) -> str:
        """The cost-structure table: memories, ports, loops and instances."""
        lines = [f"{'memory':<14}{'bits':>6}{'depth':>9}{'banks':>6}  {'storage':<10}{'port':<9}"]
        for m in self.memories:
            lines.append(f"  {m.name:<12}{m.bits:>6}{m.depth:>9}{m.banks:>6}  {m.storage:<10}"
                         f"{m.port:<9}")
        lines += ["", f"{'port':<12}{'interface':<11}{'bits':>5}  {'bundle':<8}{'burst':>6}"
                      f"{'reads in flight':>16}"]
        for p in self.ports:
            lines.append(f"  {p.name:<10}{p.interface:<11}{p.bits:>5}  {p.bundle:<8}"
                         f"{p.burst or '':>6}{p.outstanding or '':>16}")
        lines += ["", f"{'loop':<24}{'trips':>7}  schedule"]
        for lp in self.loops:
            how = f"pipeline II={lp.ii}" if lp.schedule == "pipeline" else lp.schedule
            lines.append(f"  {lp.label:<22}{lp.trips:>7}  {how}")
        lines += ["", "instances: " + ", ".join(f"{k} x{v}" for k, v in self.instances.items())]
        return "\n".join(lines)


def spec_of(widths) -> SimpleNamespace:
    """The widths and fractions the structure needs, from a QuantSpec or a cost Widths (whose
    missing fractions are QuantSpec's defaults)."""
    names = ("shape_bits", "coef_bits", "delta_bits", "leaf_bits", "leaf_exponent_bits",
             "threshold_bits", "codeword_bits", "atom_bits", "code_bits", "code_acc_bits",
             *_FRACS)
    return SimpleNamespace(**{n: getattr(widths, n, _FRACS.get(n)) for n in names})


def leaf_kind(dims, leaf_storage: str) -> str:
    """rom, ddr, vq or dl: how the kernel reads the leaves of ``dims``."""
    books = {b[0] for b in dims.codebooks if b is not None}
    return books.pop() if books else ("ddr" if leaf_storage == "ddr" else "rom")


def values_per_word(n_landmarks: int, leaf_storage: str, bits: int, port_bits: int,
                    chosen: int | None) -> int:
    """V: leaf values of a leaf word (``chosen``, else as many of ``bits`` bits as a 72-bit
    word holds, at most 2N; on the leaves port the port word's)."""
    if leaf_storage == "ddr":
        return port_bits // container_bits(bits)
    return chosen or max(1, min(2 * n_landmarks, LEAF_WORD_BITS // bits))


def kernel_structure(dims, widths, *, leaf_storage: str, lanes: int, ap_types: bool = False,
                     values: int | None = None, port_bits: int = 128,
                     clock_mhz: float = 300.0) -> KernelStructure:
    """The :class:`KernelStructure` of a model of sizes ``dims`` (ModelDims, with its
    ``facts``) and ``widths`` (QuantSpec or Widths) for a resolved design: ``leaf_storage``
    bram, uram or ddr, ``lanes`` trees in parallel, ``values`` leaf values per word (None:
    :func:`values_per_word`), the leaves port's ``port_bits``, ``ap_types``."""
    spec = spec_of(widths)
    facts = getattr(dims, "facts", None) or ModelFacts()
    kind = leaf_kind(dims, leaf_storage)
    n = dims.n_landmarks
    groups = max(-(-t // lanes) for t, _, _ in dims.cascades)
    depth = max(d for _, d, _ in dims.cascades)
    pool = max(p for _, _, p in dims.cascades)
    books = [b for b in dims.codebooks if b is not None]
    cap = {"N_CASCADES": dims.n_cascades, "LANES": lanes, "MAX_GROUPS": groups,
           "MAX_DEPTH": depth, "MAX_POOL": pool}
    types = _types(spec, facts, n, kind, depth, pool, books, ap_types)
    leaf_type = "ddr_leaf_t" if kind == "ddr" else "leaf_t"
    v = values_per_word(n, leaf_storage, types[leaf_type], port_bits, values)
    cap.update(VALUES_PER_WORD=v, WORDS_PER_ROW=-(-2 * n // v))
    if kind == "vq":
        cap.update(MAX_CODEWORDS=max(b[1] for b in books) + 1, CODEBOOK_COPIES=-(-lanes // 2))
    if kind == "dl":
        cap.update(MAX_ATOMS=max(b[1] for b in books), MAX_NONZEROS=max(b[2] for b in books))
    w = datapath_widths(spec, n, facts)
    st = KernelStructure(kind, cap, types, _declared(w, spec, facts, kind, ap_types), widths=w)
    st.memories = _memories(st, spec, n, leaf_storage)
    latency = -(-int(DDR_LATENCY_NS * clock_mhz) // 1000)
    st.ports = _ports(st, n, port_bits, latency)
    st.loops = _loops(st, n)
    st.instances = {f: 1 for f in ("load_model", "predict", "similarity", "features", "walk",
                                   "leaf_sums")}
    if kind != "dl":
        st.instances["update"] = 1
    if kind == "ddr":
        st.instances.update(fetch_rows=1, add_rows=1)
    return st


def _types(spec, facts, n, kind, depth, pool, books, ap_types) -> dict:
    """Storage type -> declared bits (the spec's widths, or their <cstdint> containers)."""
    leaf = {"vq": spec.codeword_bits, "dl": spec.code_bits}.get(kind, spec.leaf_bits)
    spec_bits = {"shape_t": spec.shape_bits, "fq_t": facts.fq_bits, "delta_t": spec.delta_bits,
                 "leaf_t": leaf, "thresh_t": spec.threshold_bits,
                 "pool_idx_t": index_bits(pool), "landmark_idx_t": index_bits(n),
                 "leaf_idx_t": max(1, depth), "count_t": 32}
    if kind != "dl" and spec.leaf_exponent_bits:
        spec_bits["leaf_exp_t"] = spec.leaf_exponent_bits
    if kind == "vq":
        spec_bits["codeword_idx_t"] = index_bits(max(b[1] for b in books) + 1)
    if kind == "dl":
        spec_bits["atom_t"] = spec.atom_bits
        spec_bits["atom_idx_t"] = index_bits(max(b[1] for b in books))
    out = {k: (b if ap_types else container_bits(b)) for k, b in spec_bits.items()}
    if kind == "ddr":
        out["ddr_leaf_t"] = container_bits(spec.leaf_bits)
    if kind == "dl":
        out["lam_t"] = facts.code_sum_bits if ap_types else container_bits(facts.code_sum_bits)
    else:
        out["sum_t"] = facts.leaf_sum_bits if ap_types else container_bits(facts.leaf_sum_bits)
    out["uint8_t"] = 8
    return out


def _declared(w, spec, facts, kind, ap_types) -> dict:
    """Intermediate type -> declared bits: the proven widths with ap_types, else int64_t (the
    leaf sums and L-vector entries in their int32_t/int64_t container)."""
    proven = {"coord_t": COORD_BITS, "box_t": BOX_BITS, "coef_t": spec.coef_bits,
              "recip_t": facts.recip_bits + 1, "sim_product_t": w.sim_product,
              "sim_dot_t": w.sim_dot, "sim_room_t": w.sim_room, "sim_scaled_t": w.sim_scaled,
              "rot_product_t": w.rot_product, "rot_t": w.rot, "unit_t": w.unit,
              "box_product_t": w.box_product, "scaled_t": w.scaled, "pixel_coord_t": w.pixel,
              "pixel_index_t": 31, "address_t": 63}
    proven["lam_t" if kind == "dl" else "sum_t"] = w.lam if kind == "dl" else w.leaf_sum
    proven.update(step_t=w.step, update_t=w.update)
    if kind == "dl":
        proven.update(dl_product_t=w.dl_product, dl_dot_t=w.dl_dot, dl_round_t=w.dl_round)
    proven.update(out_product_t=w.out_product, out_sum_t=w.out_sum, out_t=32)
    if ap_types:
        return proven
    return {k: (container_bits(b) if k in ("sum_t", "lam_t") else 64) for k, b in proven.items()}


def _memory(st, name, bits, depth, banks=1, storage="bram", port="ram_s2p", model=True):
    """A MemorySpec, bound to LUTRAM when a bank holds at most LUTRAM_MAX_BITS bits."""
    if storage != "registers" and depth * bits <= LUTRAM_MAX_BITS:
        storage = "lutram"
    return MemorySpec(name, bits, depth, banks, storage, port if storage != "registers"
                      else "none", model)


def _memories(st: KernelStructure, spec, n: int, leaf_storage: str) -> list[MemorySpec]:
    t, cap, kind = st.types, st.capacity, st.kind
    c, lanes, g = cap["N_CASCADES"], cap["LANES"], cap["MAX_GROUPS"]
    leaves, v, w = 1 << cap["MAX_DEPTH"], cap["VALUES_PER_WORD"], cap["WORDS_PER_ROW"]
    rows = c * g * leaves
    impl = leaf_storage if leaf_storage in ("bram", "uram") else "bram"
    word = v * t["leaf_t"]
    mems = [_memory(st, "CASCADE", 7 * t["count_t"], c),
            _memory(st, "MEAN", 2 * t["shape_t"], n), _memory(st, "FQ", 2 * t["fq_t"], n),
            _memory(st, "POOL", t["landmark_idx_t"] + 2 * t["delta_t"], c * cap["MAX_POOL"]),
            _memory(st, "SPLIT", 2 * t["pool_idx_t"] + t["thresh_t"],
                    c * g * (leaves - 1), lanes)]
    exps = "leaf_exp_t" in t
    if kind == "rom":
        mems.append(_memory(st, "LEAF", word, rows * w, lanes, impl))
    if kind in ("rom", "ddr") and exps:
        mems.append(_memory(st, "LEAF_EXP", t["leaf_exp_t"], rows, lanes))
    if kind == "vq":
        k, copies = cap["MAX_CODEWORDS"], cap["CODEBOOK_COPIES"]
        mems += [_memory(st, "CODE", t["codeword_idx_t"], rows, lanes, impl),
                 _memory(st, "CODEBOOK", word, c * k * w, copies, impl, "ram_2p")]
        if exps:
            mems.append(_memory(st, "CODEWORD_EXP", t["leaf_exp_t"], c * k, copies,
                                port="ram_2p"))
    if kind == "dl":
        a = cap["MAX_NONZEROS"]
        mems += [_memory(st, "DL_CODE", a * (t["leaf_t"] + t["atom_idx_t"]), rows, lanes, impl),
                 _memory(st, "DICTIONARY", t["atom_t"], c * 2 * n * cap["MAX_ATOMS"], 1, impl)]
    mems += [_memory(st, "cur_x", t["shape_t"], n, model=False),
             _memory(st, "cur_y", t["shape_t"], n, model=False),
             _memory(st, "pixel", 8, cap["MAX_POOL"], lanes, port="ram_2p", model=False),
             _memory(st, "leaf_of", t["leaf_idx_t"], g, lanes, model=False)]
    if kind == "dl":
        mems.append(_memory(st, "lam", t["lam_t"], cap["MAX_ATOMS"], storage="registers",
                            model=False))
    else:
        mems.append(_memory(st, "sum", t["sum_t"], w * v, storage="registers", model=False))
        if kind == "ddr":
            mems.append(_memory(st, "acc", t["sum_t"], w * v, storage="registers", model=False))
    return mems


def _ports(st: KernelStructure, n: int, port_bits: int, latency: int) -> list[PortSpec]:
    ports = [PortSpec("model", "m_axi", 64, "gmem1", burst=MODEL_BURST),
             PortSpec("image", "m_axi", 8, "gmem0", burst=2, outstanding=IMAGE_OUTSTANDING,
                      latency=latency),
             PortSpec("landmarks", "m_axi", 32, "gmem0")]
    if st.kind == "ddr":
        w = st.capacity["WORDS_PER_ROW"]
        burst = min(256, 1 << max(1, (w - 1).bit_length()))
        ports.append(PortSpec("leaves", "m_axi", port_bits, "gmem2", burst=burst,
                              outstanding=ROW_OUTSTANDING, latency=latency))
    ports += [PortSpec(p, "s_axilite", 32, "control")
              for p in ("command", "width", "height", "left", "top", "right", "bottom",
                        "return")]
    return ports


def image_words(bits: int) -> int:
    """Model-image words of one element of ``bits`` bits."""
    return -(-bits // 64)


def _loops(st: KernelStructure, n: int) -> list[LoopSpec]:
    cap, kind = st.capacity, st.kind
    lanes, g, d = cap["LANES"], cap["MAX_GROUPS"], cap["MAX_DEPTH"]
    v, w = cap["VALUES_PER_WORD"], cap["WORDS_PER_ROW"]
    loops = []
    for m in (m for m in st.memories if m.model):
        words = image_words(m.bits)
        if m.name in ("SPLIT", "LEAF", "LEAF_EXP", "CODE", "DL_CODE"):
            loops.append(LoopSpec(f"LOAD_{m.name}_BANKS", m.banks, "off"))
        loops.append(LoopSpec(f"LOAD_{m.name}", m.depth, "pipeline", words))
        loops.append(LoopSpec(f"LOAD_{m.name}_WORDS", words, "unroll"))
        if m.name in ("CODEBOOK", "CODEWORD_EXP"):
            loops.append(LoopSpec(f"LOAD_{m.name}_COPIES", m.banks, "unroll"))
    pipe = lambda label, trips, ii=1: LoopSpec(label, trips, "pipeline", ii)  # noqa: E731
    unroll = lambda label, trips: LoopSpec(label, trips, "unroll")  # noqa: E731
    loops += [pipe("SIMILARITY", n), pipe("PIXELS", cap["MAX_POOL"]), unroll("COPIES", lanes),
              pipe("WALK", g, d), unroll("LANE", lanes), unroll("LEVEL", d)]
    if kind in ("rom", "vq"):
        loops += [unroll("CLEAR", w * v), pipe("ACCUMULATE", g * w), unroll("READ", lanes),
                  unroll("VALUES", v), unroll("LANE_SUM", lanes)]
    if kind == "ddr":
        loops += [pipe("FETCH", g * lanes, w), unroll("BEATS", w), unroll("CLEAR", w * v),
                  pipe("ADD", g * lanes * w), unroll("VALUES", v), unroll("SUMS_OUT", w * v)]
    if kind == "dl":
        loops += [unroll("LAM_CLEAR", cap["MAX_ATOMS"]), pipe("CODES", g * lanes),
                  unroll("SLOTS", cap["MAX_NONZEROS"]), LoopSpec("DECODE", 2 * n, "off"),
                  pipe("DOT", cap["MAX_ATOMS"])]
    else:
        loops.append(pipe("UPDATE", n))
    loops += [pipe("INIT", n), LoopSpec("CASCADES", cap["N_CASCADES"], "off"),
              pipe("OUTPUT", n)]
    return loops
