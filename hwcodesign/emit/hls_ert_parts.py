"""What the files of one ERT HLS export are rendered from (:class:`ErtExport`), and the names,
types and sizes they share: the leaf kind, the storage and intermediate C types, the kernel's
reserved names and the operation counters' byte sizes.  :mod:`.hls_ert_files` renders the C++,
:mod:`.hls_ert_docs` the build script, README and ``hwcodesign.yaml``, :mod:`.hls_ert`
checks the arguments and writes the project."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import __version__
from ..bitwidth import byte_count, index_byte_count
from ..errors import ExportError
from ..quantize.fixed_ert import FixedERT
from .ert_layout import KernelLayout
from .hls_project import (
    ap_int_type,
    fill,
    int_type,
    template,
)
from .identifiers import c_comment, c_identifier, c_string_literal

LEAF_STORAGES = ("bram", "uram", "ddr")
FLOWS = ("vitis", "vivado")
DDR_PORT_BITS = (32, 64, 128, 256, 512)
DEFAULT_STEPS = ("csim", "csynth")
T = "ert"  # the template folder
#: Names the generated kernel, testbench and C driver define beside the top function: a top
#: function of one of these names would clash with them (c_identifier appends ``_id``).
KERNEL_NAMES = frozenset("""
    accumulate similarity features walk leaf_sums update predict load_model fetch_rows add_rows
    unpack_cascade unpack_mean unpack_fq unpack_pool unpack_split unpack_leaf_word
    unpack_dl_code Box beat_t counters counters_t Reader put_u32 fail same_counts print_counts
    leaf_rows free_leaf_rows HUGE_PAGE hwc_predict hwc_load hwc_set_leaves hwc_n_landmarks
    hwc_counters cascade_entry_t mean_t fq_pair_t pool_t split_t leaf_word_t dl_code_t
    leaf_beat_t read_file le to_device N_VALUES LAYOUT_ID COMMAND_PREDICT COMMAND_LOAD
    MODEL_NAME xrt xrt_stub hwc at
""".split())
MARKER_TEXT = ("This folder was written by hwcodesign.emit.export_hls; a new export to the same "
               "path replaces it.\n")
#: image reads an m_axi master keeps in flight (the image port's num_read_outstanding)
IMAGE_OUTSTANDING = 32
#: leaf-row reads in flight on the leaves port
ROW_OUTSTANDING = 16
#: first-word latency of a device-memory read, ns (the INTERFACE latency option)
DDR_LATENCY_NS = 250.0


def codebook_method(fixed: FixedERT) -> str | None:
    """``"vq"`` or ``"dl"`` when every cascade's leaves are codes of that kind, None for plain
    leaves (ExportError for a mix, which the kernel has no form of)."""
    methods = {None if c.codebook is None else c.codebook.method for c in fixed.cascades}
    if len(methods) > 1:
        raise ExportError("the cascades mix plain and codebook leaves; the kernel needs one "
                          "kind for all of them")
    return methods.pop()


def leaf_kind(fixed: FixedERT, leaf_storage: str) -> str:
    """How the kernel reads the leaves, the folder of ``hls_kernels/ert/leaves/`` its leaf
    stage comes from: ``"rom"`` (plain leaves in on-chip RAMs), ``"ddr"`` (plain leaves behind
    the ``leaves`` port), ``"vq"`` or ``"dl"`` (leaf codebooks, on chip)."""
    return codebook_method(fixed) or ("ddr" if leaf_storage == "ddr" else "rom")


# ---------------------------------------------------------------------------------------------
# types


TYPE_DOC = {
    "shape_t": "landmark coordinates, Q SHAPE_FRAC (mean shape, current shape)",
    "fq_t": "centred mean shape, Q MEAN_FRAC",
    "delta_t": "feature-pool offsets, Q DELTA_FRAC",
    "leaf_t": "leaf values, Q of each cascade's leaf fraction",
    "thresh_t": "split thresholds, integer pixel differences",
    "pool_idx_t": "index into a cascade's feature pool",
    "landmark_idx_t": "index of a landmark",
    "leaf_idx_t": "the leaf a tree reached",
    "count_t": "a size in the cascade table",
    "leaf_exp_t": "per-leaf left shift to the cascade's leaf fraction",
    "codeword_idx_t": "a VQ leaf: the index of its codeword",
    "atom_t": "DL dictionary entries, Q of each cascade's atom fraction",
    "atom_idx_t": "index of a DL atom in its cascade's dictionary",
    "ddr_leaf_t": "leaf values on the leaves port (whole bytes)",
}
LEAF_T_DOC = {"vq": "VQ codewords, Q of each cascade's codeword fraction",
               "dl": "DL leaf coefficients, Q of each cascade's code fraction"}
#: the datapath types: name -> (width attribute of DatapathWidths or a number, signed, doc)
_DATAPATH = (
    ("coord_t", 32, True, "the kernel's int arguments"),
    ("box_t", 33, True, "w = right - left, h = bottom - top"),
    ("coef_t", "coef", True, "similarity coefficients p, q, Q COEF_FRAC"),
    ("recip_t", "recip", True, "the reciprocal of sum |FQ|^2, Q RECIP_FRAC"),
    ("sim_product_t", "sim_product", True, "fq * shape"),
    ("sim_dot_t", "sim_dot", True, "dot_p, dot_q"),
    ("sim_room_t", "sim_room", True, "dp, dq: the dot >> MEAN_FRAC, clamped"),
    ("sim_scaled_t", "sim_scaled", True, "dp * recip"),
    ("rot_product_t", "rot_product", True, "p * dx"),
    ("rot_t", "rot", True, "p * dx - q * dy"),
    ("unit_t", "unit", True, "ux: rotated offset + anchor, Q SHAPE_FRAC"),
    ("box_product_t", "box_product", True, "w * ux"),
    ("scaled_t", "scaled", True, "(left << S) + w * ux + 2^(S-1)"),
    ("pixel_coord_t", "pixel", True, "px, py"),
    ("pixel_index_t", 31, False, "px, py inside the image"),
    ("address_t", 63, False, "py * width + px"),
    ("sum_t", "leaf_sum", True, "a cascade's exact leaf sum"),
    ("lam_t", "lam", True, "a DL L-vector entry"),
    ("step_t", "step", True, "a cascade's increment of a coordinate"),
    ("update_t", "update", True, "shape + increment, before the overflow rule"),
    ("dl_product_t", "dl_product", True, "atom * lam"),
    ("dl_dot_t", "dl_dot", True, "a coordinate's dictionary product"),
    ("dl_round_t", "dl_round", True, "the product + its rounding constant"),
    ("out_product_t", "out_product", True, "w * shape"),
    ("out_sum_t", "out_sum", True, "(left << S) + w * shape"),
    ("out_t", 32, True, "an output landmark value, Q OUT_FRAC"),
)


def datapath_types(lay: KernelLayout, spec) -> list[tuple[str, int, bool, str]]:
    """(name, bits, signed, doc) of the kernel's intermediate types for a layout."""
    w = lay.widths
    values = dict(w.to_dict(), coef=spec.coef_bits, recip=lay.recip_bits + 1)
    out = []
    for name, width, signed, doc in _DATAPATH:
        if name == "lam_t" and lay.kind != "dl" or name == "sum_t" and lay.kind == "dl":
            continue
        if name.startswith("dl_") and lay.kind != "dl":
            continue
        bits = width if isinstance(width, int) else values[width]
        out.append((name, bits, signed, doc))
    return out


def datapath_ctype(name: str, bits: int, signed: bool, ap_types: bool) -> str:
    if ap_types:
        return ap_int_type(bits, signed)
    if name in ("sum_t", "lam_t"):   # exact in their width: int32_t where it holds them
        return int_type(bits, True)
    return "int64_t"


def storage_ctype(lay: KernelLayout, name: str) -> str:
    bits, signed = lay.types[name]
    if lay.ap_types and name != "ddr_leaf_t":
        return ap_int_type(bits, signed)
    return int_type(bits, signed)


# ---------------------------------------------------------------------------------------------
# the export


@dataclass
class ErtExport:
    """Everything the files of one export are rendered from."""

    fixed: FixedERT
    ident: str
    name: str
    layout: KernelLayout
    flow: str
    part: str
    clock_mhz: float
    faces: list
    expected: np.ndarray

    @property
    def spec(self):
        return self.fixed.spec

    @property
    def kind(self) -> str:
        return self.layout.kind

    @property
    def ddr(self) -> bool:
        return self.kind == "ddr"

    @property
    def ns(self) -> str:
        return f"{self.ident}_model"

    @property
    def latency_cycles(self) -> int:
        return int(np.ceil(DDR_LATENCY_NS * self.clock_mhz / 1e3))

    def banner(self, prefix: str, title: str) -> str:
        lines = [title, f"Generated by hwcodesign {__version__}; model: "
                        f"{c_string_literal(self.name)}, {self.fixed.n_landmarks} landmarks, "
                        f"{self.fixed.n_cascades} cascades.",
                 "Do not edit: re-export instead (hwcodesign.emit.export_hls)."]
        return "\n".join(f"{prefix} {c_comment(line, 300)}" for line in lines)

    def common(self) -> dict:
        ddr = self.ddr
        return {"name": self.ident, "ns": self.ns, "guard": self.ident.upper(),
                "name_literal": c_string_literal(self.name),
                "acc_overflow": self.spec.acc_overflow,
                "leaves_param": fill(f"{T}/leaves_port/param.inc.tmpl") if ddr else "",
                "leaves_param_top": (fill(f"{T}/leaves_port/param_top.inc.tmpl",
                                          {"ns": self.ns}) if ddr else ""),
                "leaves_arg": fill(f"{T}/leaves_port/arg.inc.tmpl") if ddr else ""}


def kernel_identifier(name: str) -> str:
    """The top function's name for a user's ``name``: ``c_identifier`` with the generated
    project's own names reserved."""
    return c_identifier(name, reserved=KERNEL_NAMES)


def count_bytes(fixed: FixedERT, kind: str) -> dict[str, int]:
    """The byte sizes the kernel's operation counters use (those of the emulator's)."""
    spec = fixed.spec
    leaf_bits = {"vq": spec.codeword_bits, "dl": spec.code_bits}.get(kind, spec.leaf_bits)
    return {"COUNT_POOL_BYTES": index_byte_count(fixed.n_landmarks)
            + 2 * byte_count(spec.delta_bits),
            "COUNT_THRESH_BYTES": byte_count(spec.threshold_bits),
            "COUNT_LEAF_BYTES": byte_count(leaf_bits),
            "COUNT_EXP_BYTES": byte_count(spec.leaf_exponent_bits),
            "COUNT_ATOM_BYTES": byte_count(spec.atom_bits)}


def shared_header(name: str) -> str:
    """A header every ERT project copies unchanged into firmware/ (``fixed_point.h``,
    ``ert_ops.h``)."""
    return template(name if name == "fixed_point.h" else f"{T}/{name}")


