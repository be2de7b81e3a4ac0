"""How the HLS ERT kernel holds a model: its capacity, its memories and the model image that a
"load model" call copies into them.

The kernel (``hls_kernels/ert/``) runs every cascade through one datapath.  Its memories are
RAMs indexed by cascade, padded to the largest cascade (:class:`KernelLayout`), and hold no
initial contents: the host writes the model image (``tb_data/model.bin``, :func:`model_image`)
to device memory and calls the kernel once with ``command = LOAD``, which copies it into them.
A host may load another model of the same layout (the same ``layout_id``) the same way.  With
``leaf_storage='ddr'`` the leaves stay in device memory, as rows of port words
(``tb_data/leaves.bin``, :func:`leaf_rows`), read by the kernel once per tree and face.

Model image: 64-bit little-endian words.  Memory by memory in :attr:`KernelLayout.memories`
order, bank by bank (a memory copied per lane pair is stored once), element by element, each
element its fields' values at the kernel's storage widths concatenated from bit 0 (an array
field value by value) in ``ceil(bits / 64)`` words.  First come two words: the number of
cascades and the similarity reciprocal.  :func:`read_model_image` is the inverse (verify
rebuilds the model from it).

Trees of cascade c: tree t is tree ``t // L`` of lane ``t % L`` (L = trees_in_parallel); the
last group's missing trees are padding trees whose leaves are 0 (VQ: the zero codeword at
index K_c; DL: no coefficient).  Element indices in a lane's bank (G groups, D levels):
split ``(c G + g) (2^D - 1) + node``, leaf word ``((c G + g) 2^D + leaf) W + k``.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field, replace

import numpy as np

from ..bitwidth import container_bits, index_bits, signed_bits
from ..errors import ExportError
from ..quantize.ert_widths import DatapathWidths, fixed_datapath_widths
from ..quantize.fixed_ert import FixedERT
from ..quantize.leaf_codebooks import dl_preshift
from .tree_padding import lane_major

MODEL_MAGIC, ROWS_MAGIC = b"HWCMODL2", b"HWCROWS2"
#: a model memory of at most this many bits per bank is bound to LUTRAM (distributed RAM)
LUTRAM_MAX_BITS = 4096
#: the widest leaf word a URAM or BRAM row holds without a second block (URAM: 72 bits)
LEAF_WORD_BITS = 72
COUNT_BITS = 32
#: cascade table fields (all count_t; see cascade_table)
TABLE_FIELDS = ("trees", "groups", "depth", "pool", "shift", "size", "slots")


@dataclass(frozen=True)
class Field:
    """One field of a memory element: ``count`` values of type ``ctype``."""

    name: str
    ctype: str
    count: int = 1


@dataclass(frozen=True)
class Memory:
    """One memory of the kernel: ``banks`` banks of ``depth`` elements, one per tree lane when
    ``per_lane``; ``copies`` replicate one bank (``replicated``; the model image holds it once).
    ``storage`` is the BIND_STORAGE impl (bram, uram, lutram) or registers, ``port`` its type:
    ram_s2p (one read and one write port: a COMMAND_LOAD writes, a prediction reads) or ram_2p
    (two read ports: the lanes' pixel copies, a codebook copy shared by two lanes)."""

    name: str
    fields: tuple
    depth: int
    banks: int = 1
    copies: int = 1
    storage: str = "bram"
    port: str = "ram_s2p"
    model: bool = True        # part of the model image (else working memory)
    per_lane: bool = False
    replicated: bool = False


@dataclass
class KernelLayout:
    """The kernel's capacity (compile-time sizes) and memories for a model and design."""

    kind: str                 # rom, ddr, vq, dl (hls_ert.leaf_kind)
    leaf_storage: str         # bram, uram, ddr
    lanes: int
    n_landmarks: int
    n_cascades: int
    groups: int               # tree groups of the largest cascade: ceil(T / lanes)
    depth: int
    pool: int
    values_per_word: int      # V: leaf values in one leaf word (port word for ddr)
    ap_types: bool
    port_bits: int = 128      # ddr: width of the leaves port
    codewords: int = 0        # vq: the largest codebook + its zero codeword
    atoms: int = 0            # dl
    nonzeros: int = 0         # dl: coefficient slots per leaf
    dl_preshift: int = 0      # dl: left shift of every dictionary product (leaf_codebooks)
    types: dict = field(default_factory=dict)   # name -> (spec bits, signed)
    per_leaf: bool = False
    widths: DatapathWidths | None = None        # the intermediates' widths
    recip_bits: int = 0                         # the model's reciprocal (unsigned)

    def to_dict(self) -> dict:
        """The layout as plain data (hwcodesign.yaml's ``layout``; :meth:`from_dict` reads it)."""
        out = {f: getattr(self, f) for f in self.__dataclass_fields__ if f != "widths"}
        out["types"] = {k: [int(b), bool(s)] for k, (b, s) in self.types.items()}
        out["widths"] = self.widths.to_dict() if self.widths else None
        out["id"], out["model_words"] = self.layout_id, self.model_words
        return out

    @classmethod
    def from_dict(cls, data: dict) -> KernelLayout:
        """The layout :meth:`to_dict` wrote (ExportError when it is not one)."""
        try:
            values = {f: data[f] for f in cls.__dataclass_fields__ if f != "widths"}
            values["types"] = {k: (int(b), bool(s)) for k, (b, s) in data["types"].items()}
            lay = cls(**values, widths=DatapathWidths(**data["widths"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise ExportError(f"not a kernel layout ({exc})") from None
        if lay.layout_id != data.get("id"):
            raise ExportError("the kernel layout's id does not match its contents")
        return lay

    # -- sizes ------------------------------------------------------------------------------
    @property
    def n_values(self) -> int:
        return 2 * self.n_landmarks

    @property
    def words_per_row(self) -> int:
        """W: leaf words (port words for ddr) of one leaf row of 2N values."""
        return -(-self.n_values // self.values_per_word)

    @property
    def splits(self) -> int:
        return (1 << self.depth) - 1

    @property
    def leaves(self) -> int:
        return 1 << self.depth

    @property
    def codebook_copies(self) -> int:
        """VQ: copies of the codebook, one per two lanes (two read ports each)."""
        return -(-self.lanes // 2)

    def bits(self, ctype: str) -> int:
        """Storage bits of a kernel type: its width with ap_types, else its <cstdint>
        container's (``ddr_leaf_t`` is always a container: it is the leaves port's layout)."""
        if ctype == "uint8_t":
            return 8
        width = self.types[ctype][0]
        return width if self.ap_types and ctype != "ddr_leaf_t" else container_bits(width)

    def element_bits(self, memory: Memory) -> int:
        return sum(self.bits(f.ctype) * f.count for f in memory.fields)

    def image_words(self, memory: Memory) -> int:
        """Model-image words of one element."""
        return -(-self.element_bits(memory) // 64)

    @property
    def memories(self) -> list[Memory]:
        return _memories(self)

    @property
    def model_memories(self) -> list[Memory]:
        return [m for m in self.memories if m.model]

    @property
    def model_words(self) -> int:
        """Words of the model image: the two header words and every model memory's."""
        return 2 + sum(m.banks * m.depth * self.image_words(m) for m in self.model_memories)

    @property
    def layout_id(self) -> int:
        """A 32-bit id of everything a model image's layout depends on."""
        text = repr((self.kind, self.lanes, self.n_landmarks, self.n_cascades, self.groups,
                     self.depth, self.pool, self.values_per_word, self.ap_types,
                     self.port_bits, self.codewords, self.atoms, self.nonzeros,
                     self.recip_bits, sorted(self.types.items()),
                     sorted(self.widths.to_dict().items()) if self.widths else None,
                     [(m.name, m.fields, m.depth, m.banks) for m in self.model_memories]))
        return zlib.crc32(text.encode())


def _memories(lay: KernelLayout) -> list[Memory]:
    """Every memory, model memories first in model-image order, then working memories."""
    c, g, n = lay.n_cascades, lay.groups, lay.n_landmarks
    lanes, w = lay.lanes, lay.words_per_row
    per_leaf_rows = c * g * lay.leaves
    leaf_impl = lay.leaf_storage if lay.leaf_storage in ("bram", "uram") else "bram"
    mems = [
        Memory("CASCADE", tuple(Field(f, "count_t") for f in TABLE_FIELDS), c),
        Memory("MEAN", (Field("x", "shape_t"), Field("y", "shape_t")), n),
        Memory("FQ", (Field("x", "fq_t"), Field("y", "fq_t")), n),
        Memory("POOL", (Field("anchor", "landmark_idx_t"), Field("dx", "delta_t"),
                        Field("dy", "delta_t")), c * lay.pool),
        Memory("SPLIT", (Field("a", "pool_idx_t"), Field("b", "pool_idx_t"),
                         Field("t", "thresh_t")), c * g * lay.splits, banks=lanes,
               per_lane=True),
    ]
    word = (Field("v", "leaf_t", lay.values_per_word),)
    if lay.kind == "rom":
        mems.append(Memory("LEAF", word, per_leaf_rows * w, banks=lanes, storage=leaf_impl,
                           per_lane=True))
    if lay.kind in ("rom", "ddr") and lay.per_leaf:
        mems.append(Memory("LEAF_EXP", (Field("e", "leaf_exp_t"),), per_leaf_rows,
                           banks=lanes, per_lane=True))
    if lay.kind == "vq":
        copies = lay.codebook_copies
        mems.append(Memory("CODE", (Field("i", "codeword_idx_t"),), per_leaf_rows,
                           banks=lanes, storage=leaf_impl, per_lane=True))
        mems.append(Memory("CODEBOOK", word, c * lay.codewords * w, copies=copies,
                           storage=leaf_impl, port="ram_2p", replicated=True))
        if lay.per_leaf:
            mems.append(Memory("CODEWORD_EXP", (Field("e", "leaf_exp_t"),),
                               c * lay.codewords, copies=copies, port="ram_2p",
                               replicated=True))
    if lay.kind == "dl":
        mems.append(Memory("DL_CODE", (Field("c", "leaf_t", lay.nonzeros),
                                       Field("a", "atom_idx_t", lay.nonzeros)),
                           per_leaf_rows, banks=lanes, storage=leaf_impl, per_lane=True))
        mems.append(Memory("DICTIONARY", (Field("a", "atom_t"),),
                           c * lay.n_values * lay.atoms, storage=leaf_impl))
    mems += [
        Memory("cur_x", (Field("v", "shape_t"),), n, model=False),
        Memory("cur_y", (Field("v", "shape_t"),), n, model=False),
        Memory("pixel", (Field("v", "uint8_t"),), lay.pool, banks=lanes, port="ram_2p",
               model=False, per_lane=True),
        Memory("leaf_of", (Field("v", "leaf_idx_t"),), g, banks=lanes, model=False,
               per_lane=True),
    ]
    mems = [_bound(lay, m) for m in mems]
    if lay.kind == "dl":
        mems.append(Memory("lam", (Field("v", "lam_t"),), lay.atoms, storage="registers",
                           model=False))
    else:
        slots = w * lay.values_per_word
        mems.append(Memory("sum", (Field("v", "sum_t"),), slots, storage="registers",
                           model=False))
        if lay.kind == "ddr":
            mems.append(Memory("acc", (Field("v", "sum_t"),), slots, storage="registers",
                               model=False))
    return mems


def _bound(lay: KernelLayout, m: Memory) -> Memory:
    """``m`` with its storage: LUTRAM when a bank holds at most LUTRAM_MAX_BITS bits."""
    if m.depth * lay.element_bits(m) <= LUTRAM_MAX_BITS:
        return replace(m, storage="lutram")
    return m


# ---------------------------------------------------------------------------------------------
# the layout of a model


def default_values_per_word(n_landmarks: int, leaf_storage: str, bits: int,
                            port_bits: int = 128) -> int:
    """V when the design leaves it open: as many leaf values of ``bits`` storage bits as a
    72-bit URAM/BRAM word holds (four 16-bit leaves), at most 2N; for DDR leaves the port
    word's (``port_bits`` / container bits)."""
    if leaf_storage == "ddr":
        return max(1, port_bits // container_bits(bits))
    return max(1, min(2 * n_landmarks, LEAF_WORD_BITS // bits))


def layout_of(fixed: FixedERT, kind: str, leaf_storage: str, lanes: int, *,
              values_per_word: int | None = None, port_bits: int = 128,
              ap_types: bool = False) -> KernelLayout:
    """The :class:`KernelLayout` of ``fixed`` for a leaf ``kind`` (rom, ddr, vq, dl), a
    storage, ``lanes`` trees in parallel and the leaf word of ``values_per_word`` values
    (default :func:`default_values_per_word`)."""
    spec, cas = fixed.spec, fixed.cascades
    groups = max(-(-c.n_trees // lanes) for c in cas)
    depth = max(c.depth for c in cas)
    pool = max(c.feature_pool_size for c in cas)
    lay = KernelLayout(kind=kind, leaf_storage=leaf_storage, lanes=lanes,
                       n_landmarks=fixed.n_landmarks, n_cascades=len(cas), groups=groups,
                       depth=depth, pool=pool, values_per_word=1, ap_types=ap_types,
                       port_bits=port_bits, per_leaf=spec.leaf_exponent_bits > 0,
                       recip_bits=fixed.recip_bits)
    leaf_bits = {"vq": spec.codeword_bits, "dl": spec.code_bits}.get(kind, spec.leaf_bits)
    types = {"shape_t": (spec.shape_bits, True), "fq_t": (signed_bits(fixed.fq), True),
             "delta_t": (spec.delta_bits, True), "leaf_t": (leaf_bits, True),
             "thresh_t": (spec.threshold_bits, True), "pool_idx_t": (index_bits(pool), False),
             "landmark_idx_t": (index_bits(fixed.n_landmarks), False),
             "leaf_idx_t": (max(1, depth), False), "count_t": (COUNT_BITS, False)}
    if kind in ("rom", "ddr", "vq") and lay.per_leaf:
        types["leaf_exp_t"] = (spec.leaf_exponent_bits, False)
    if kind == "vq":
        lay.codewords = max(c.codebook.size for c in cas) + 1   # + the zero codeword
        types["codeword_idx_t"] = (index_bits(lay.codewords), False)
    if kind == "dl":
        lay.atoms = max(c.codebook.size for c in cas)
        lay.nonzeros = max(c.codebook.nonzeros for c in cas)
        lay.dl_preshift = dl_preshift([c.codebook for c in cas])
        types["atom_t"] = (spec.atom_bits, True)
        types["atom_idx_t"] = (index_bits(lay.atoms), False)
    if kind == "ddr":
        types["ddr_leaf_t"] = (spec.leaf_bits, True)
    lay.widths = fixed_datapath_widths(fixed)
    types["lam_t" if kind == "dl" else "sum_t"] = (
        lay.widths.lam if kind == "dl" else lay.widths.leaf_sum, True)
    lay.types = types
    storage_bits = lay.bits("ddr_leaf_t" if kind == "ddr" else "leaf_t")
    lay.values_per_word = values_per_word or default_values_per_word(
        fixed.n_landmarks, leaf_storage, storage_bits, port_bits)
    if kind == "ddr" and lay.values_per_word * storage_bits != port_bits:
        raise ExportError(f"leaves port of {port_bits} bits: it holds "
                          f"{port_bits // storage_bits} leaf values of {storage_bits} bits, "
                          f"not {lay.values_per_word}")
    return lay


# ---------------------------------------------------------------------------------------------
# memory contents


def cascade_table(lay: KernelLayout, fixed: FixedERT) -> np.ndarray:
    """(C, 7) the CASCADE table: trees, groups, depth, pool, shift, size and slots of each
    cascade (shift: leaf_shift, or DL's decode_shift + dl_preshift; size: VQ codewords K_c, DL
    atoms, DDR the first leaf row; slots: DL coefficients per leaf, else 0)."""
    rows, first = [], 0
    for c in fixed.cascades:
        book = c.codebook
        shift = book.decode_shift + lay.dl_preshift if lay.kind == "dl" else c.leaf_shift
        size = {"vq": book.size if book is not None else 0,
                "dl": book.size if book is not None else 0, "ddr": first}.get(lay.kind, 0)
        slots = book.nonzeros if lay.kind == "dl" else 0
        rows.append([c.n_trees, -(-c.n_trees // lay.lanes), c.depth, c.feature_pool_size,
                     shift, size, slots])
        first += c.n_trees * (1 << c.depth)
    return np.array(rows, dtype=np.int64)


def memory_contents(lay: KernelLayout, fixed: FixedERT) -> dict[str, dict[str, np.ndarray]]:
    """Model memory name -> field name -> int64 values (banks, depth, count)."""
    c_n, g, lanes = lay.n_cascades, lay.groups, lay.lanes
    lv, s = lay.leaves, lay.splits
    out = {"CASCADE": {f: cascade_table(lay, fixed)[None, :, i:i + 1]
                       for i, f in enumerate(TABLE_FIELDS)},
           "MEAN": {"x": fixed.mean_q[None, :, 0:1], "y": fixed.mean_q[None, :, 1:2]},
           "FQ": {"x": fixed.fq[None, :, 0:1], "y": fixed.fq[None, :, 1:2]}}
    pool = np.zeros((3, c_n, lay.pool), np.int64)
    split = np.zeros((3, lanes, c_n, g, s), np.int64)
    for ci, cas in enumerate(fixed.cascades):
        p, sc = cas.feature_pool_size, (1 << cas.depth) - 1
        pool[:, ci, :p] = [cas.anchor_idx, cas.deltas_q[:, 0], cas.deltas_q[:, 1]]
        for k, values in enumerate((cas.split_idx[:, :, 0], cas.split_idx[:, :, 1],
                                    cas.thresh_q)):
            split[k, :, ci, :, :sc] = lane_major(values, lanes, g)
    out["POOL"] = {f: pool[k].reshape(1, -1, 1) for k, f in enumerate(("anchor", "dx", "dy"))}
    out["SPLIT"] = {f: split[k].reshape(lanes, -1, 1) for k, f in enumerate("abt")}
    per_row = np.zeros((lanes, c_n, g, lv), np.int64)
    if lay.kind == "rom":
        words = np.zeros((lanes, c_n, g, lv, lay.words_per_row * lay.values_per_word), np.int64)
        for ci, cas in enumerate(fixed.cascades):
            words[:, ci, :, :1 << cas.depth, :lay.n_values] = lane_major(cas.leaves_q, lanes, g)
        out["LEAF"] = {"v": words.reshape(lanes, -1, lay.values_per_word)}
    if lay.kind in ("rom", "ddr") and lay.per_leaf:
        exps = per_row.copy()
        for ci, cas in enumerate(fixed.cascades):
            exps[:, ci, :, :1 << cas.depth] = lane_major(cas.leaf_exp, lanes, g)
        out["LEAF_EXP"] = {"e": exps.reshape(lanes, -1, 1)}
    if lay.kind == "vq":
        out.update(_vq_contents(lay, fixed))
    if lay.kind == "dl":
        out.update(_dl_contents(lay, fixed))
    return out


def _vq_contents(lay: KernelLayout, fixed: FixedERT) -> dict:
    lanes, g, k_max = lay.lanes, lay.groups, lay.codewords
    code = np.zeros((lanes, lay.n_cascades, g, lay.leaves), np.int64)
    book = np.zeros((lay.n_cascades, k_max, lay.words_per_row * lay.values_per_word), np.int64)
    exps = np.zeros((lay.n_cascades, k_max), np.int64)
    for ci, cas in enumerate(fixed.cascades):
        cb = cas.codebook
        code[:, ci, :, :1 << cas.depth] = lane_major(cb.index, lanes, g, fill=cb.size)
        book[ci, :cb.size, :lay.n_values] = cb.codebook_q
        if cb.codeword_exp is not None:
            exps[ci, :cb.size] = cb.codeword_exp
    out = {"CODE": {"i": code.reshape(lanes, -1, 1)},
           "CODEBOOK": {"v": book.reshape(1, -1, lay.values_per_word)}}
    if lay.per_leaf:
        out["CODEWORD_EXP"] = {"e": exps.reshape(1, -1, 1)}
    return out


def _dl_contents(lay: KernelLayout, fixed: FixedERT) -> dict:
    lanes, g, a = lay.lanes, lay.groups, lay.nonzeros
    coef = np.zeros((lanes, lay.n_cascades, g, lay.leaves, a), np.int64)
    atom = np.zeros_like(coef)
    dictionary = np.zeros((lay.n_cascades, lay.n_values, lay.atoms), np.int64)
    for ci, cas in enumerate(fixed.cascades):
        cb, lv = cas.codebook, 1 << cas.depth
        coef[:, ci, :, :lv, :cb.nonzeros] = lane_major(cb.codes_q, lanes, g)
        atom[:, ci, :, :lv, :cb.nonzeros] = lane_major(cb.atom_idx, lanes, g)
        dictionary[ci, :, :cb.size] = cb.atoms_q
    return {"DL_CODE": {"c": coef.reshape(lanes, -1, a), "a": atom.reshape(lanes, -1, a)},
            "DICTIONARY": {"a": dictionary.reshape(1, -1, 1)}}


# ---------------------------------------------------------------------------------------------
# the model image


def _slots(lay: KernelLayout, memory: Memory):
    """(field, index, bit offset, bits, signed) of every value of an element."""
    offset = 0
    for f in memory.fields:
        bits = lay.bits(f.ctype)
        signed = f.ctype != "uint8_t" and lay.types[f.ctype][1]
        for k in range(f.count):
            yield f.name, k, offset, bits, signed
            offset += bits


def pack_elements(lay: KernelLayout, memory: Memory, values: dict) -> np.ndarray:
    """The model-image words of ``values`` (field -> (n, count) int64) for n elements."""
    wpe = lay.image_words(memory)
    n = len(next(iter(values.values())))
    words = np.zeros(n * wpe, np.uint64)
    for name, k, off, bits, _ in _slots(lay, memory):
        v = values[name][:, k].astype(np.int64).view(np.uint64)
        if bits < 64:
            v = v & np.uint64((1 << bits) - 1)
        word, shift = off // 64, off % 64
        words[word::wpe] |= v << np.uint64(shift)
        if shift + bits > 64:
            words[word + 1::wpe] |= v >> np.uint64(64 - shift)
    return words


def unpack_elements(lay: KernelLayout, memory: Memory, words: np.ndarray) -> dict:
    """The inverse of :func:`pack_elements`: field -> (n, count) int64."""
    wpe = lay.image_words(memory)
    n = len(words) // wpe
    out = {f.name: np.zeros((n, f.count), np.int64) for f in memory.fields}
    for name, k, off, bits, signed in _slots(lay, memory):
        word, shift = off // 64, off % 64
        v = words[word::wpe] >> np.uint64(shift)
        if shift + bits > 64:
            v = v | (words[word + 1::wpe] << np.uint64(64 - shift))
        if bits < 64:
            v = v & np.uint64((1 << bits) - 1)
        value = v.astype(np.int64)
        if signed and bits < 64:
            value = np.where(value >= 1 << (bits - 1), value - (1 << bits), value)
        out[name][:, k] = value
    return out


def model_image(lay: KernelLayout, fixed: FixedERT) -> np.ndarray:
    """The model image (uint64 words) a LOAD call copies into the kernel's memories."""
    contents = memory_contents(lay, fixed)
    parts = [np.array([fixed.n_cascades, fixed.recip], np.int64).view(np.uint64)]
    for m in lay.model_memories:
        fields = contents[m.name]
        banks = next(iter(fields.values())).shape[0]
        for b in range(banks):
            parts.append(pack_elements(lay, m, {f: v[b] for f, v in fields.items()}))
    return np.concatenate(parts)


def model_file(lay: KernelLayout, image: np.ndarray) -> bytes:
    """``model.bin``: ``b"HWCMODL2"``, u32 layout id, u32 0, u64 word count, the words."""
    return (MODEL_MAGIC + struct.pack("<IIQ", lay.layout_id, 0, len(image))
            + image.astype("<u8").tobytes())


def read_model_file(data: bytes, where: str = "model.bin") -> tuple[int, np.ndarray]:
    """(layout id, words) of a ``model.bin``; ExportError when it is not one."""
    if len(data) < 24 or data[:8] != MODEL_MAGIC:
        raise ExportError(f"{where}: not a hwcodesign model image")
    layout_id, _, count = struct.unpack_from("<IIQ", data, 8)
    if len(data) != 24 + 8 * count:
        raise ExportError(f"{where}: truncated ({count} words announced)")
    return layout_id, np.frombuffer(data, "<u8", offset=24).astype(np.uint64)


def read_model_image(lay: KernelLayout, image: np.ndarray) -> dict:
    """Memory name -> field -> (banks, depth, count) int64, and ``header`` ->
    (n_cascades, recip), from a model image (ExportError when its size does not match)."""
    out = {"header": image[:2].view(np.int64)}
    pos = 2
    for m in lay.model_memories:
        wpe, banks = lay.image_words(m), m.banks
        size = banks * m.depth * wpe
        if pos + size > len(image):
            raise ExportError(f"the model image ends inside memory {m.name}")
        parts = [unpack_elements(lay, m, image[pos + b * m.depth * wpe:
                                                pos + (b + 1) * m.depth * wpe])
                 for b in range(banks)]
        out[m.name] = {f.name: np.stack([p[f.name] for p in parts]) for f in m.fields}
        pos += size
    if pos != len(image):
        raise ExportError(f"the model image has {len(image) - pos} words more than the layout")
    return out


# ---------------------------------------------------------------------------------------------
# DDR leaf rows


def leaf_rows(lay: KernelLayout, fixed: FixedERT) -> np.ndarray:
    """(rows, W * V) int64: every cascade's leaf rows, leaf-major (leaf l of every real tree,
    then leaf l + 1), each 2N values padded to whole port words; row ``size_c + l T_c + t``
    (size_c: the cascade's first row, its CASCADE table entry)."""
    width = lay.words_per_row * lay.values_per_word
    parts = []
    for cas in fixed.cascades:
        rows = np.zeros((cas.leaves_q.shape[1], cas.n_trees, width), np.int64)
        rows[:, :, :lay.n_values] = cas.leaves_q.transpose(1, 0, 2)
        parts.append(rows.reshape(-1, width))
    return np.concatenate(parts)


def rows_file(lay: KernelLayout, fixed: FixedERT) -> bytes:
    """``leaves.bin``: ``b"HWCROWS2"``, u32 bytes per value, u32 values per port word, u64
    port words, then the words (rows of :func:`leaf_rows`, little-endian values)."""
    size = lay.bits("ddr_leaf_t") // 8
    rows = leaf_rows(lay, fixed)
    words = rows.size // lay.values_per_word
    return (ROWS_MAGIC + struct.pack("<IIQ", size, lay.values_per_word, words)
            + rows.astype(f"<i{size}").tobytes())


def read_rows_file(data: bytes, where: str = "leaves.bin") -> tuple[int, int, np.ndarray]:
    """(bytes per value, values per word, int64 values) of a ``leaves.bin``."""
    if len(data) < 24 or data[:8] != ROWS_MAGIC:
        raise ExportError(f"{where}: not a hwcodesign leaf-row table")
    size, per_word, words = struct.unpack_from("<IIQ", data, 8)
    if size not in (1, 2, 4) or len(data) != 24 + size * per_word * words:
        raise ExportError(f"{where}: truncated or inconsistent")
    return size, per_word, np.frombuffer(data, f"<i{size}", offset=24).astype(np.int64)
