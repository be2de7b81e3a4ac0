"""Compiled codebook-convolution kernel vs a compiled direct-convolution kernel of the same
fixed-point layer, on this CPU, in one run: the realized speed-up next to rho.

The layer: a Conv2d 64 -> 64, 3x3, padding 1, on 32 x 32 inputs (random weights, seeded),
accelerated with VQ and DL codebooks at rho = 10 (K_vq = round(p^2 M / rho); DL with c = 2,
alpha = 2, so that T_dl <= T_vq), quantized with the default ConvQuantSpec.  Both kernels are
exported with export_conv_hls (structure "codebook" and "direct": the direct one multiplies the
dense twin's weight W_hat at every tap), compiled with g++ into shared libraries, and checked
first: the codebook kernel against emulate_conv and the direct one against the dense fixed-point
reference emulate_dense, bit for bit.  Then both are timed on the same inputs, alternately
(best of --repeats each), built with the same flags (-O3 -march=native: both kernels'
inner loops vectorize).  Goal: realized speed-up >= 0.5 x rho at rho = 10.

    python benchmarks/conv_kernel_vs_direct.py [--repeats 10] [--subspace-dim 8 16] [--also-o2]
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np
import torch
from _common import best_of
from torch import nn

from hwcodesign.cnn.layers import CodebookConv2d
from hwcodesign.pipeline import export_verified_conv
from hwcodesign.quantize.fixed_conv import ConvQuantSpec, quantize_conv
from hwcodesign.verify.conv_emulator import emulate_conv, emulate_dense
from hwcodesign.verify.conv_project import ConvKernelLibrary

GOAL = 0.5


def interleaved(first, second, repeats: int) -> tuple[float, float]:
    """Best wall times of ``first`` and ``second``, measured alternately (the machine's load
    then affects both alike)."""
    best = [float("inf"), float("inf")]
    for _ in range(repeats):
        for i, fn in enumerate((first, second)):
            best[i] = min(best[i], best_of(fn, 1))
    return best[0], best[1]


def build(method: str, subspace_dim: int, ratio: float, channels: int, seed: int):
    torch.manual_seed(seed)
    dense = nn.Conv2d(channels, channels, 3, padding=1)
    extra = {"c": 2, "alpha": 2} if method == "dl" else {}
    layer = CodebookConv2d.from_dense(dense, method, ratio=ratio, subspace_dim=subspace_dim,
                                      seed=seed, n_init=1, max_iter=10, **extra)
    return layer, quantize_conv(layer, ConvQuantSpec())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--ratio", type=float, default=10.0)
    parser.add_argument("--channels", type=int, default=64)
    parser.add_argument("--size", type=int, default=32, help="input height = width")
    parser.add_argument("--batch", type=int, default=4, help="inputs per timed call")
    parser.add_argument("--subspace-dim", type=int, nargs="+", default=[8, 16])
    parser.add_argument("--methods", nargs="+", default=["vq", "dl"])
    parser.add_argument("--also-o2", action="store_true",
                        help="also time -O2 builds (the testbench's flags; GCC 12 vectorizes "
                        "little at -O2)")
    args = parser.parse_args()

    size = (args.size, args.size)
    rng = np.random.default_rng(0)
    spec = ConvQuantSpec()
    lo, hi = -(1 << (spec.input_bits - 1)), (1 << (spec.input_bits - 1)) - 1
    x = rng.integers(lo, hi + 1, (args.batch, args.channels, *size))
    builds = [("-O3", "-march=native")] + ([("-O2",)] if args.also_o2 else [])
    print(f"Conv2d {args.channels}->{args.channels} 3x3 pad 1 on {size[0]}x{size[1]}, "
          f"{args.batch} inputs per call, target rho = {args.ratio:g}; default ConvQuantSpec")
    print(f"{'layer':34s} {'flags':22s} {'rho':>6s} {'MAC ratio':>9s} {'direct ms':>9s} "
          f"{'codebook ms':>11s} {'speed-up':>8s} {'/ rho':>6s}  bit-exact")
    with tempfile.TemporaryDirectory() as tmp:
        for method in args.methods:
            for sub in args.subspace_dim:
                layer, fixed = build(method, sub, args.ratio, args.channels, seed=sub)
                rho = layer.params.rho
                root = Path(tmp) / f"{method}{sub}"
                book = export_verified_conv(fixed, root / "codebook", input_size=size,
                                            name=f"{method}_codebook")
                direct = export_verified_conv(fixed, root / "direct", input_size=size,
                                              structure="direct", name=f"{method}_direct")
                want_book, want_dense = emulate_conv(fixed, x), emulate_dense(fixed, x)
                macs = fixed.dense_macs(*size) / fixed.macs(*size)
                label = f"{method.upper()} N'={sub} K={fixed.k}" + (
                    f" L={fixed.dict_size}" if method == "dl" else "")
                for flags in builds:
                    lib_book = ConvKernelLibrary(book, opt_flags=flags)
                    lib_direct = ConvKernelLibrary(direct, opt_flags=flags)
                    exact = (np.array_equal(lib_book.run(x), want_book)
                             and np.array_equal(lib_direct.run(x), want_dense))
                    t_direct, t_book = interleaved(lambda: lib_direct.run(x),
                                                   lambda: lib_book.run(x), args.repeats)
                    t_direct, t_book = t_direct / args.batch, t_book / args.batch
                    speed = t_direct / t_book
                    print(f"{label:34s} {' '.join(flags):22s} {rho:6.2f} {macs:9.2f} "
                          f"{t_direct * 1e3:9.3f} {t_book * 1e3:11.3f} {speed:8.2f} "
                          f"{speed / rho:6.2f}  {'yes' if exact else 'NO'}")
    print(f"goal: speed-up >= {GOAL:g} x rho")


if __name__ == "__main__":
    main()
