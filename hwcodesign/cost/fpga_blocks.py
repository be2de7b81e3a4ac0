"""The UltraScale+ building blocks both HLS estimators count in (the ERT kernel's in
:mod:`.estimate`, the codebook convolution's in :mod:`.conv_estimate`): BRAM18 and UltraRAM
geometry, DSP48E2 multiplier tiles, pipeline latencies, DDR read latency, base logic, and the
FPGA target's capacity.  ``ESTIMATOR.md`` explains every figure."""

from __future__ import annotations

from ..errors import ConfigError
from .targets import FPGATarget, load_target

#: BRAM18 aspect ratios (width bits, depth): 1/2/4-bit modes hold 16 Kb, 9/18/36-bit modes
#: 18 Kb including the parity bits (36 is the simple-dual-port width, UG573).
BRAM18_CONFIGS = ((1, 16384), (2, 8192), (4, 4096), (9, 2048), (18, 1024), (36, 512))
BRAM18_BITS = 18432
#: UltraRAM: a fixed 4096 x 72 block (288 Kb), no other aspect ratio (UG573).
URAM_WIDTH, URAM_DEPTH = 72, 4096
URAM_BITS = URAM_WIDTH * URAM_DEPTH
#: DSP48E2 multiplier: 27 x 18 bits, signed (UG579).
DSP_A_BITS, DSP_B_BITS = 27, 18
#: Ports of one BRAM/URAM bank (true dual port).
PORTS_PER_BANK = 2
#: Pipeline latencies in cycles, assumed at 250-300 MHz on UltraScale+.
READ_LATENCY = 1        # BRAM/URAM read, Vitis HLS's default latency (data the next cycle)
MUL_LATENCY = 4         # a (possibly multi-DSP) fixed-point multiply, fully pipelined
ADD_LATENCY = 1         # an add, subtract, compare or saturate
MUX_LATENCY = 1         # selecting a landmark out of a register-partitioned shape
LOOP_OVERHEAD = 1       # entering/leaving one iteration of a loop that is not pipelined
#: First-word latency of a DDR read from the PL (AXI interconnect + controller + DRAM).
DDR_LATENCY_NS = 250.0
#: Reads an AXI master keeps in flight (Vitis HLS ``num_read_outstanding`` default).
DDR_OUTSTANDING = 16
#: Rough LUT/FF figures (see ESTIMATOR.md): control FSM + AXI-Lite + one AXI master (the
#: image and landmarks); one more AXI master when leaves are in DDR.
BASE_LUTS, BASE_FFS = 2500, 3000
M_AXI_LUTS, M_AXI_FFS = 1500, 2000


def bram18_for(depth: int, width: int) -> int:
    """BRAM18s for one memory bank of ``depth`` words of ``width`` bits: the best aspect ratio
    of :data:`BRAM18_CONFIGS`, ``ceil(width / w) * ceil(depth / d)`` (0 for an empty one)."""
    if depth <= 0 or width <= 0:
        return 0
    return min(-(-width // w) * -(-depth // d) for w, d in BRAM18_CONFIGS)


def uram_for(depth: int, width: int) -> int:
    """UltraRAMs for one bank: ``ceil(width / 72) * ceil(depth / 4096)``."""
    if depth <= 0 or width <= 0:
        return 0
    return -(-width // URAM_WIDTH) * -(-depth // URAM_DEPTH)


def dsp_for(a_bits: int, b_bits: int) -> int:
    """DSP48E2s for one signed ``a_bits`` x ``b_bits`` multiplier: 1 up to 27 x 18, else the
    partial products of 26- and 17-bit slices (plus sign), in the cheaper orientation."""

    def tiles(a, b):
        return max(1, -(-(a - 1) // (DSP_A_BITS - 1))) * max(1, -(-(b - 1) // (DSP_B_BITS - 1)))

    return min(tiles(a_bits, b_bits), tiles(b_bits, a_bits))


def capacity_of(t: FPGATarget) -> dict:
    """The resources of an FPGA target, by the estimators' names."""
    return {"bram18": t.bram18, "uram": t.uram, "dsps": t.dsps, "luts": t.luts, "ffs": t.ffs}


def fpga_target(target) -> FPGATarget:
    """``target`` (name, path or Target) loaded; ConfigError unless it is an FPGA."""
    t = load_target(target)
    if not isinstance(t, FPGATarget):
        raise ConfigError(f"target {t.name!r} is a {t.kind}; the HLS estimate needs an FPGA "
                          f"target (use roofline() for GPUs)")
    return t


# ----------------------------------------------------------------------------------------
# the shared-datapath ERT kernel's estimate (cost.ert_kernel); see ESTIMATOR.md

#: BRAM18 aspect ratios with two read/write ports (true dual port, and single port): at most
#: 18 bits wide; the 36-bit mode needs one read and one write port (ram_s2p, UG573).
BRAM18_TDP_CONFIGS = BRAM18_CONFIGS[:-1]
#: One loop entry and exit, and the start/done handshake of a module (an INLINE off call).
CALL_OVERHEAD = 2


def bram18_for_port(depth: int, width: int, port: str) -> int:
    """BRAM18s of one bank: :func:`bram18_for` for a ram_s2p (one read, one write port: up to
    36 bits wide), the 18-bit-wide aspect ratios for two read/write ports (ram_2p)."""
    if port == "ram_s2p":
        return bram18_for(depth, width)
    if depth <= 0 or width <= 0:
        return 0
    return min(-(-width // w) * -(-depth // d) for w, d in BRAM18_TDP_CONFIGS)
