"""The C++ files of an ERT HLS project, each filled from the templates of
``hls_kernels/ert/`` for one export (:class:`~.hls_ert_parts.ErtExport`): the kernel header and
source and the testbench."""

from __future__ import annotations

from .ert_layout import KernelLayout, Memory, leaf_rows
from .hls_ert_parts import (
    IMAGE_OUTSTANDING,
    LEAF_T_DOC,
    ROW_OUTSTANDING,
    TYPE_DOC,
    ErtExport,
    T,
    count_bytes,
    datapath_ctype,
    datapath_types,
    storage_ctype,
)
from .hls_project import fill, typedefs

#: element type, unpack expression and comment of every memory (ert_layout's names)
_ELEMENTS = {
    "CASCADE": ("cascade_entry_t", "unpack_cascade(w)", "each cascade's sizes and shift"),
    "MEAN": ("mean_t", "unpack_mean(w)", "the mean shape"),
    "FQ": ("fq_pair_t", "unpack_fq(w)", "the centred mean shape"),
    "POOL": ("pool_t", "unpack_pool(w)", "each cascade's feature pool"),
    "SPLIT": ("split_t", "unpack_split(w)", "lane u: the splits of trees g * LANES + u"),
    "LEAF": ("leaf_word_t", "unpack_leaf_word(w)", "lane u: its trees' leaf rows, W words each"),
    "LEAF_EXP": ("leaf_exp_t", "hwc::first_u<leaf_exp_t>(w, LEAF_EXP_T_BITS)",
                 "lane u: the shift of each of its trees' leaves"),
    "CODE": ("codeword_idx_t", "hwc::first_u<codeword_idx_t>(w, CODEWORD_IDX_T_BITS)",
             "lane u: each of its trees' leaves' codeword"),
    "CODEBOOK": ("leaf_word_t", "unpack_leaf_word(w)",
                 "each cascade's codewords, W words each; a copy per two lanes"),
    "CODEWORD_EXP": ("leaf_exp_t", "hwc::first_u<leaf_exp_t>(w, LEAF_EXP_T_BITS)",
                     "each codeword's shift; a copy per two lanes"),
    "DL_CODE": ("dl_code_t", "unpack_dl_code(w)", "lane u: each of its trees' leaves' codes"),
    "DICTIONARY": ("atom_t", "hwc::first_s<atom_t>(w, ATOM_T_BITS)",
                   "each cascade's dictionary, coordinate-major"),
    "cur_x": ("shape_t", None, "the current shape, Q SHAPE_FRAC: x"),
    "cur_y": ("shape_t", None, "y"),
    "pixel": ("uint8_t", None, "each lane's copy of the feature pixels"),
    "leaf_of": ("leaf_idx_t", None, "the leaf each tree reached"),
    "sum": ("sum_t", None, "the cascade's leaf sums"),
}
#: the element types that are structs (one word of their fields: AGGREGATE compact=bit)
_STRUCTS = ("cascade_entry_t", "mean_t", "fq_pair_t", "pool_t", "split_t", "leaf_word_t",
            "dl_code_t")
#: the dimensions the working memories are declared with (the kernel's own constants)
_WORK_DIMS = {"cur_x": "[N_LANDMARKS]", "cur_y": "[N_LANDMARKS]",
              "pixel": "[LANES][MAX_POOL]", "leaf_of": "[LANES][MAX_GROUPS]",
              "sum": "[SUM_SLOTS]"}


def _dims(m: Memory) -> str:
    if not m.model:
        return _WORK_DIMS[m.name]
    bank = "[LANES]" if m.per_lane else "[CODEBOOK_COPIES]" if m.replicated else ""
    return f"{bank}[{m.name}_DEPTH]"


def _declaration(m: Memory, qualifier: str) -> str:
    ctype, _, doc = _ELEMENTS[m.name]
    if m.storage == "registers":
        return fill(f"{T}/registers.tmpl", {"ctype": ctype, "name": m.name, "dims": _dims(m),
                                            "doc": doc})
    return fill(f"{T}/memory.tmpl", {
        "qualifier": qualifier, "ctype": ctype, "name": m.name, "dims": _dims(m), "doc": doc,
        "port": m.port, "impl": m.storage,
        "partition": (fill(f"{T}/partition.inc.tmpl", {"name": m.name})
                      if m.per_lane or m.replicated else ""),
        "aggregate": (fill(f"{T}/aggregate.inc.tmpl", {"name": m.name})
                      if ctype in _STRUCTS else "")})


def _load_loop(lay: KernelLayout, m: Memory) -> str:
    ctype, unpack, _ = _ELEMENTS[m.name]
    values = {"name": m.name, "words": lay.image_words(m), "unpack": unpack, "ctype": ctype,
              "banks": m.banks, "copies": m.copies}
    which = "banked" if m.per_lane else "copies" if m.replicated else "single"
    return fill(f"{T}/load_{which}.tmpl", values)


def _params(lay: KernelLayout, const: bool, indent: int) -> str:
    pad = " " * indent
    return "".join(f",\n{pad}{'const ' if const else ''}{_ELEMENTS[m.name][0]} {m.name}{_dims(m)}"
                   for m in lay.model_memories)


def _typedef_lines(e: ErtExport) -> tuple[str, str]:
    lay, spec = e.layout, e.spec
    docs = dict(TYPE_DOC, **({"leaf_t": LEAF_T_DOC[e.kind]} if e.kind in LEAF_T_DOC else {}))
    storage = [(n, storage_ctype(lay, n), f"{lay.types[n][0]} bits: {docs[n]}")
               for n in lay.types if n not in ("sum_t", "lam_t")]
    datapath = [(n, datapath_ctype(n, b, s, lay.ap_types), f"{b} bits: {doc}")
                for n, b, s, doc in datapath_types(lay, spec)]
    return typedefs(storage, 32), typedefs(datapath, 32)


def _kind_values(e: ErtExport) -> dict:
    """The header's kind-specific constants and structs."""
    lay = e.layout
    constants, structs = [], ""
    if e.kind == "vq":
        constants += [("MAX_CODEWORDS", lay.codewords, "the largest codebook + its zero codeword"),
                      ("CODEBOOK_COPIES", lay.codebook_copies, "a codebook copy per two lanes")]
    if e.kind == "dl":
        constants += [("MAX_ATOMS", lay.atoms, "the largest dictionary"),
                      ("MAX_NONZEROS", lay.nonzeros, "coefficient slots of a leaf"),
                      ("DL_PRESHIFT", lay.dl_preshift,
                       "left shift of a dictionary product before its cascade's shift")]
        structs = fill(f"{T}/leaves/dl/struct.inc.tmpl")
    if e.kind in ("rom", "vq"):
        structs = fill(f"{T}/leaves/word.inc.tmpl")
    if e.kind == "ddr":
        rows = leaf_rows(lay, e.fixed)
        constants += [("LEAF_ROWS", len(rows), "leaf rows of the model (tb_data/leaves.bin)"),
                      ("LEAF_PORT_WORDS", len(rows) * lay.words_per_row,
                       "their words on the leaves port")]
        structs = fill(f"{T}/leaves/ddr/struct.inc.tmpl")
    if e.kind != "dl":
        constants.append(("SUM_SLOTS", lay.words_per_row * lay.values_per_word,
                          "leaf sums: W words of V values"))
    constants += [(k, v, "byte size in the operation counters")
                  for k, v in count_bytes(e.fixed, e.kind).items()]
    text = "".join(f"\nconstexpr int{'64_t' if k.startswith('LEAF_') else ''} {k} = {v};  // {d}"
                   for k, v, d in constants)
    return {"kind_constants": text, "kind_structs": structs}


def header(e: ErtExport) -> str:
    """``firmware/<name>.h``."""
    lay, spec = e.layout, e.spec
    storage, datapath = _typedef_lines(e)
    bits = "\n".join(f"constexpr int {n.upper()}_BITS = {lay.bits(n)};"
                     for n in lay.types if n not in ("sum_t", "lam_t"))
    depths = "\n".join(f"constexpr int {m.name}_DEPTH = {m.depth};" for m in lay.model_memories)
    return fill(f"{T}/kernel.h.tmpl", {
        **e.common(), **_kind_values(e),
        "banner": e.banner("//", f"{e.ident}.h: top-level signature"),
        "includes": fill(f"{T}/includes_{'ap_int' if lay.ap_types else 'cstdint'}.inc.tmpl"),
        "type_note": ("ap_int/ap_uint at the spec's widths" if lay.ap_types
                      else "the narrowest <cstdint> types that hold the spec's widths"),
        "typedefs": storage, "datapath_typedefs": datapath, "type_bits": bits,
        "memory_depths": depths,
        "n_landmarks": e.fixed.n_landmarks, "shape_bits": spec.shape_bits,
        "shape_frac": spec.shape_frac, "mean_frac": spec.mean_frac,
        "coef_bits": spec.coef_bits, "coef_frac": spec.coef_frac,
        "recip_frac": spec.recip_frac, "delta_bits": spec.delta_bits,
        "delta_frac": spec.delta_frac, "leaf_bits": spec.leaf_bits,
        "threshold_bits": spec.threshold_bits, "out_frac": spec.out_frac,
        "acc_saturate": "true" if spec.acc_overflow == "saturate" else "false",
        "recip_bits": e.fixed.recip_bits, "n_cascades": lay.n_cascades, "lanes": lay.lanes,
        "groups": lay.groups, "depth": lay.depth, "pool": lay.pool,
        "values_per_word": lay.values_per_word, "words_per_row": lay.words_per_row,
        "layout_id": lay.layout_id, "model_words": lay.model_words,
        "leaves_doc": fill(f"{T}/leaves_port/doc.inc.tmpl") if e.ddr else "",
    })


def _leaf_values(e: ErtExport) -> dict:
    """The kind's leaf stage (``leaves/<kind>/leaf_sums.tmpl``) and its call."""
    lay, kind = e.layout, e.kind
    exps = lay.per_leaf and kind != "dl"
    bank = "CODEWORD_EXP" if kind == "vq" else "LEAF_EXP"
    lanes = "CODEBOOK_COPIES" if kind == "vq" else "LANES"
    values = {"accumulate_trips": lay.groups * lay.words_per_row,
              "exp_param": (f",\n                      const leaf_exp_t {bank}[{lanes}]"
                            f"[{bank}_DEPTH]" if exps else ""),
              "exp_arg": f", {bank}" if exps else "", "exp_decl": "", "exp_read": "",
              "words_per_row": lay.words_per_row, "stream_depth": 2 * lay.words_per_row,
              "trees": lay.groups * lay.lanes, "add_trips": lay.groups * lay.lanes
              * lay.words_per_row, "atoms": lay.atoms}
    word = "b.word" if kind == "ddr" else "word[u]"
    shift = "b.exp" if kind == "ddr" else "exps[u]"
    values["leaf_term"] = (f"at<sum_t>::shl({word}.v[v], {shift})" if exps
                           else f"sum_t({word}.v[v])")
    if exps and kind != "ddr":
        values["exp_decl"] = "\n        int exps[LANES];"
        index = "u / 2][code" if kind == "vq" else "u][row"
        values["exp_read"] = f"\n            exps[u] = static_cast<int>({bank}[{index}]);"
    values["exp_value"] = ("static_cast<int>(LEAF_EXP[u][(c * MAX_GROUPS + g) * MAX_LEAVES + "
                           "leaf])" if exps else "0")
    stage = fill(f"{T}/leaves/{kind}/leaf_sums.tmpl", values)
    if kind != "dl":
        stage += fill(f"{T}/update.tmpl")
    return {"leaf_sums": stage, "leaf_call": fill(f"{T}/leaves/{kind}/call.tmpl", values)}


def _interface(e: ErtExport) -> str:
    lay = e.layout
    lat = e.latency_cycles
    lines = [f"#pragma HLS INTERFACE m_axi port=model offset=slave bundle=gmem1 "
             f"depth={lay.model_words} max_read_burst_length=64",
             f"#pragma HLS INTERFACE m_axi port=image offset=slave bundle=gmem0 "
             f"depth={max(1, max(im.size for im, _ in e.faces))} max_read_burst_length=2 "
             f"num_read_outstanding={IMAGE_OUTSTANDING} latency={lat}",
             f"#pragma HLS INTERFACE m_axi port=landmarks offset=slave bundle=gmem0 "
             f"depth={lay.n_values}"]
    if e.ddr:
        burst = min(256, 1 << max(1, (lay.words_per_row - 1).bit_length()))
        words = len(leaf_rows(lay, e.fixed)) * lay.words_per_row
        lines.append(f"#pragma HLS INTERFACE m_axi port=leaves offset=slave bundle=gmem2 "
                     f"depth={words} max_read_burst_length={burst} "
                     f"num_read_outstanding={ROW_OUTSTANDING} latency={lat}")
    for port in ("command", "width", "height", "left", "top", "right", "bottom", "return"):
        lines.append(f"#pragma HLS INTERFACE s_axilite port={port}")
    return "\n".join(lines)


def kernel(e: ErtExport) -> str:
    """``firmware/<name>.cpp``."""
    lay = e.layout
    unpack = {"rom": f"{T}/leaves/unpack_word.inc.tmpl", "vq": f"{T}/leaves/unpack_word.inc.tmpl",
              "dl": f"{T}/leaves/dl/unpack.inc.tmpl"}.get(e.kind)
    work = [m for m in lay.memories if not m.model and m.name in _WORK_DIMS]
    return fill(f"{T}/kernel.cpp.tmpl", {
        **e.common(), **_leaf_values(e),
        "banner": e.banner("//", f"{e.ident}.cpp: the kernel"),
        "unpack_kind": fill(unpack) if unpack else "",
        "load_params": _params(lay, False, 23),
        "load_loops": "".join(_load_loop(lay, m) for m in lay.model_memories),
        "predict_params": _params(lay, True, 20),
        "memory_args": "".join(f", {m.name}" for m in lay.model_memories),
        "memory_decls": "".join(_declaration(m, "static ") for m in lay.model_memories),
        "work_decls": "".join(_declaration(m, "") for m in work),
        "interface_pragmas": _interface(e),
        "walk_ii": lay.depth, "pool": lay.pool, "groups": lay.groups,
        "n_cascades": lay.n_cascades,
    })


def testbench(e: ErtExport) -> str:
    """``tb/<name>_tb.cpp``."""
    port = f"{T}/leaves_port"
    return fill(f"{T}/tb.cpp.tmpl", {
        **e.common(), "banner": e.banner("//", f"{e.ident}_tb.cpp: testbench"),
        "leaves_layout": fill(f"{port}/tb_layout.inc.tmpl") if e.ddr else "",
        "leaves_load": fill(f"{port}/tb_load.tmpl") if e.ddr else "",
        "leaves_arg": fill(f"{port}/tb_arg.inc.tmpl") if e.ddr else "",
    })




def host_program(e: ErtExport) -> str:
    """``host/<name>_host.cpp``: the XRT host program of the vitis flow."""
    port = f"{T}/leaves_port"
    return fill(f"{T}/host.cpp.tmpl", {
        **e.common(), "banner": e.banner("//", f"{e.ident}_host.cpp: XRT host program"),
        "n_values": e.layout.n_values, "layout_id": e.layout.layout_id,
        "leaves_note": fill(f"{port}/host_note.inc.tmpl") if e.ddr else "",
        "leaves_load": fill(f"{port}/host_load.tmpl") if e.ddr else "",
        "leaves_arg": fill(f"{port}/host_arg.inc.tmpl") if e.ddr else ""})
