"""The text files of an ERT HLS project beside its C++: ``build.tcl`` (both flows), the
project's ``README.md`` and ``hwcodesign.yaml`` (what the export was, for ``verify`` and a
human)."""

from __future__ import annotations

import re

import yaml

from .. import __version__
from ..bitwidth import container_bytes
from .hls_ert_parts import DEFAULT_STEPS, ErtExport, T, codebook_method
from .hls_project import (
    YamlDumper,
    clock_period_ns,
    clock_period_text,
    fill,
    merge,
    yaml_safe,
)
from .identifiers import c_comment

#: what each flow builds: (note, export format, what export writes)
FLOW_TEXT = {
    "vitis": ("an XRT kernel for Vitis platforms", "xo", "a Vitis kernel .xo"),
    "vivado": ("an IP core for a Vivado block design", "ip_catalog", "an IP catalog core"),
}


def build_tcl(e: ErtExport) -> str:
    """``build.tcl``: vitis_hls csim / csynth / cosim / export of the export's flow."""
    note, fmt, what = FLOW_TEXT[e.flow]
    return fill(f"{T}/build_flows.tcl.tmpl", {
        **e.common(), "banner": e.banner("#", "build.tcl: Vitis HLS build"),
        "part": e.part, "clock_period_ns": clock_period_text(e.clock_mhz),
        "clock_mhz": f"{e.clock_mhz:g}", "default_steps": " ".join(DEFAULT_STEPS),
        "flow": e.flow, "flow_note": note, "export_format": fmt, "export_note": what,
    })


_STORAGE_NOTES = {
    "bram": "leaves in on-chip RAMs (`BIND_STORAGE impl=bram`), loaded at run time",
    "uram": "leaves in on-chip UltraRAM (`BIND_STORAGE impl=uram`), loaded at run time: "
            "UltraRAM has no initial contents, COMMAND_LOAD fills it",
    "ddr": "leaves in device memory behind the m_axi port `leaves` (bundle gmem2); the host "
           "copies `tb_data/leaves.bin` there",
}


def _file_rows(e: ErtExport) -> str:
    ident = e.ident
    rows = [(f"firmware/{ident}.cpp", f"the kernel (top function {ident})"),
            (f"firmware/{ident}.h", "its signature, types, capacity and memory elements"),
            ("firmware/ert_ops.h", "arithmetic at a declared width, model-image fields"),
            ("firmware/fixed_point.h", "integer helpers (arithmetic shift, sat, wrap, 64-bit ops)"),
            (f"tb/{ident}_tb.cpp", "testbench: loads the model, runs tb_data/, compares")]
    if e.flow == "vitis":
        rows.append((f"host/{ident}_host.cpp", "XRT host program (the board's side)"))
    rows += [("tb_data/", "the model image, testbench faces, the emulator's landmarks"
              + (", leaf rows" if e.ddr else "")),
             ("build.tcl", f"vitis_hls script ({e.flow} flow): csim, csynth, cosim, export"),
             ("hwcodesign.yaml", "model, quantization spec, design, layout, estimate, target")]
    width = max(len(r[0]) for r in rows) + 2
    return "\n".join(f"{path:<{width}}{what}" for path, what in rows)


def _leaves_values(e: ErtExport) -> dict:
    lay, port = e.layout, f"{T}/leaves_port"
    if not e.ddr:
        return {"leaves_signature": "", "leaves_interface": "", "leaves_layout": ""}
    return {"leaves_signature": fill(f"{port}/readme_signature.inc.tmpl", {"ns": e.ns}),
            "leaves_interface": fill(f"{port}/readme_interface.tmpl", {
                "port_bits": lay.port_bits, "words_per_row": lay.words_per_row,
                "values_per_word": lay.values_per_word, "value_bits": lay.bits("ddr_leaf_t")}),
            "leaves_layout": fill(f"{port}/readme_layout.tmpl", {
                "mantissas_note": fill(f"{port}/readme_mantissas.inc.tmpl")
                if lay.per_leaf else ""})}


def readme(e: ErtExport) -> str:
    """The project's ``README.md``."""
    from ..quantize import fixed_ert

    spec, fixed, lay = e.spec, e.fixed, e.layout
    name = re.sub(r"([\\`*_{}\[\]()#+\-.!<>|~])", r"\\\1", c_comment(e.name))
    cascade_rows = "\n".join(
        f"| cascade {i} | {c.n_trees} trees, depth {c.depth}, pool {c.feature_pool_size}, "
        + (f"leaves Q{c.leaf_frac}" if c.codebook is None else
           f"VQ leaves: {c.codebook.size} codewords Q{c.leaf_frac}" if c.codebook.method == "vq"
           else f"DL leaves: {c.codebook.nonzeros} coefficients Q{c.codebook.code_frac} over "
                f"{c.codebook.size} atoms Q{c.codebook.atom_frac}")
        + " |" for i, c in enumerate(fixed.cascades))
    memory_rows = "\n".join(
        f"| `{m.name}` | {m.banks * m.copies} x {m.depth} | {lay.element_bits(m)} | "
        f"{m.storage} | {'the model (image)' if m.model else 'working data'} |"
        for m in lay.memories)
    text = fixed_ert.__doc__ or ""
    note, _, what = FLOW_TEXT[e.flow]
    return fill(f"{T}/README.md.tmpl", {
        **e.common(), **_leaves_values(e), "version": __version__,
        "model_text": f"the model \"{name}\"" if e.name else "an unnamed model",
        "n_landmarks": fixed.n_landmarks, "n_cascades": fixed.n_cascades,
        "flow": e.flow, "flow_note": note, "export_note": what, "file_rows": _file_rows(e),
        "host_text": fill(f"{T}/readme_host.tmpl", {"name": e.ident}) if e.flow == "vitis"
        else "",
        "default_steps": " ".join(DEFAULT_STEPS), "part": e.part,
        "clock_mhz": f"{e.clock_mhz:g}", "clock_period_ns": clock_period_text(e.clock_mhz),
        "leaf_storage": lay.leaf_storage, "leaf_storage_note": _STORAGE_NOTES[lay.leaf_storage],
        "lanes": lay.lanes, "depth": lay.depth,
        "values_per_word": lay.values_per_word, "words_per_row": lay.words_per_row,
        "ap_types": str(lay.ap_types).lower(),
        "type_note": ("ap_int/ap_uint at their widths" if lay.ap_types
                      else "the narrowest <cstdint> types that hold the widths"),
        "cascade_rows": cascade_rows, "memory_rows": memory_rows,
        "spec_rows": "\n".join(f"| {k} | {v} |" for k, v in spec.to_dict().items()),
        "recip": fixed.recip, "recip_frac": spec.recip_frac, "recip_bits": fixed.recip_bits,
        "sim_shift": spec.shape_frac + spec.recip_frac - spec.coef_frac,
        "feature_shift": spec.coef_frac + spec.delta_frac - spec.shape_frac,
        "out_shift": spec.shape_frac - spec.out_frac,
        "leaf_fracs": ", ".join(str(c.leaf_frac) for c in fixed.cascades),
        "arithmetic": text[text.find("Notation:"):].strip() if "Notation:" in text else text,
        "tb_images": len(e.faces), "tb_faces": int(e.expected.shape[0]),
        "ap_include_flag": ("-isystem <hls4ml>/templates/vivado/ap_types " if lay.ap_types
                            else ""),
        "out_frac": spec.out_frac, "out_scale": f"2^{spec.out_frac} = {1 << spec.out_frac}",
    })


def config_yaml(e: ErtExport, extra_config: dict | None) -> str:
    """``hwcodesign.yaml``: the model, spec, design, layout and target of the export."""
    spec, fixed, ident, lay = e.spec, e.fixed, e.ident, e.layout
    config = {
        "hwcodesign_export": 1, "kind": "ert_hls", "kernel": 2, "name": e.name,
        "identifier": ident, "generator": f"hwcodesign {__version__}",
        "files": {"kernel": f"firmware/{ident}.cpp", "header": f"firmware/{ident}.h",
                  "testbench": f"tb/{ident}_tb.cpp", "tb_data": "tb_data", "build": "build.tcl",
                  "model_image": "tb_data/model.bin",
                  **({"leaf_rows": "tb_data/leaves.bin"} if e.ddr else {})},
        "model": {
            "landmarks": fixed.n_landmarks, "cascades": fixed.n_cascades,
            "trees": [c.n_trees for c in fixed.cascades],
            "depths": [c.depth for c in fixed.cascades],
            "feature_pool_sizes": [c.feature_pool_size for c in fixed.cascades],
            "leaf_frac": [c.leaf_frac for c in fixed.cascades],
            "leaf_shift": [c.leaf_shift for c in fixed.cascades],
            "leaf_sum_bits": [c.leaf_sum_bits for c in fixed.cascades],
            **_codebook_config(fixed),
            "recip": int(fixed.recip), "recip_bits": fixed.recip_bits,
            "splits": int(sum(c.thresh_q.size for c in fixed.cascades)),
        },
        "quant_spec": spec.to_dict(),
        "design": {
            "trees_in_parallel": lay.lanes, "leaf_storage": lay.leaf_storage,
            "values_per_word": lay.values_per_word, "ddr_port_bits": lay.port_bits,
            "ap_types": lay.ap_types, "flow": e.flow,
            "leaf_value_bytes": container_bytes(spec.leaf_bits) if e.ddr else None,
        },
        "layout": lay.to_dict(),
        "target": {"part": e.part, "clock_mhz": e.clock_mhz,
                   "clock_period_ns": round(clock_period_ns(e.clock_mhz), 6)},
        "testbench": {"images": len(e.faces), "faces": int(e.expected.shape[0]),
                      "steps_default": list(DEFAULT_STEPS)},
    }
    if extra_config:
        config = merge(config, yaml_safe(extra_config, ""))
    return yaml.dump(config, Dumper=YamlDumper, sort_keys=False, allow_unicode=True, width=100)


def _codebook_config(fixed) -> dict:
    """hwcodesign.yaml's record of leaf codebooks (ModelDims.codebooks and the fractions)."""
    method = codebook_method(fixed)
    if method is None:
        return {}
    books = [c.codebook for c in fixed.cascades]
    if method == "vq":
        return {"codebooks": [["vq", b.size] for b in books]}
    return {"codebooks": [["dl", b.size, b.nonzeros] for b in books],
            "atom_frac": [b.atom_frac for b in books], "code_frac": [b.code_frac for b in books],
            "decode_shift": [b.decode_shift for b in books],
            "code_sum_bits": [b.code_sum_bits for b in books]}
