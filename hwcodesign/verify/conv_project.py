"""Export and ``verify`` of fixed-point convolution projects (``kind: conv_hls``): the compiled
kernel against the emulator, bit for bit, and its multiplications against the reference's
formula.

Checks, each a row of the report (any failure makes ``hwcodesign verify`` exit non-zero):

- **csim**: the testbench, compiled here with g++, reproduces the emulator's outputs on every
  input of ``tb_data/`` exactly;
- **MACs = formula**: the multiplications the kernel counted (C simulation), the emulator's
  counter recorded at export and the formula recomputed from the layer's sizes
  (T_vq = m^2 N K_vq, T_dl = m^2 (N L + alpha S K), eqs. 10 and 12; T_0 for a direct kernel)
  are one number;
- **MACs**: within ``--mac-budget`` per input.

Also :class:`ConvKernelLibrary`, the kernel compiled into a shared library for timing.
"""

from __future__ import annotations

import ctypes
import hashlib
import re
from pathlib import Path

import numpy as np

from ..emit.hls_conv import KIND, c_driver, read_tensors
from ..errors import ExportError, VerifyError
from ..quantize.fixed_conv import ConvQuantSpec
from .csim import BASE_FLAGS, BUILD_DIR, _compile, execute_testbench, read_project

_MACS_LINE = re.compile(r"^MACS_PER_INPUT (\d+)\s*$", re.M)


def load_config(project_dir) -> tuple[Path, dict]:
    """(root, hwcodesign.yaml) of a conv project; VerifyError unless it is one."""
    root, config = read_project(project_dir, KIND, "a convolution HLS project")
    if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", config["identifier"]):
        raise VerifyError(f"{root / 'hwcodesign.yaml'}: not a convolution HLS project written "
                          f"by hwcodesign export (kind: {KIND})")
    return root, config


def compile_conv_testbench(project_dir, *, build_dir=None) -> Path:
    """Compile the kernel with its testbench into ``<build_dir>/<name>_tb`` (default
    ``<project>/gpp_build``); rebuilt only when a source or the command changed."""
    root, config = load_config(project_dir)
    name = config["identifier"]
    sources = [root / "firmware" / f"{name}.cpp", root / "tb" / f"{name}_tb.cpp"]
    out = Path(build_dir) if build_dir else root / BUILD_DIR
    return _compile(sources, out / f"{name}_tb", list(BASE_FLAGS), f"testbench of {root}")


def run_conv_testbench(project_dir, *, timeout_s: float = 600.0, build_dir=None) -> dict:
    """Run the testbench on ``tb_data/``; return ``passed``, ``mismatches``, ``values``,
    ``macs_per_input`` (None if it printed none), ``first`` (a few mismatches as text) and the
    ``output`` array.  A testbench that crashes or writes nothing is a VerifyError."""
    root, _ = load_config(project_dir)
    exe = compile_conv_testbench(root, build_dir=build_dir)
    proc, out_file = execute_testbench(exe, root / "tb_data", timeout_s)
    try:
        output = read_tensors(out_file)
        expected = read_tensors(root / "tb_data" / "expected.bin")
    except ExportError as exc:
        raise VerifyError(str(exc)) from None
    if output.shape != expected.shape:
        raise VerifyError(f"the kernel wrote {output.shape} values, the emulator expects "
                          f"{expected.shape}")
    got, want = output.reshape(len(output), -1), expected.reshape(len(expected), -1)
    diff = np.argwhere(got != want)
    count = len(diff)
    first = [f"input {int(i)} value {int(k)}: expected {int(want[i, k])}, got {int(got[i, k])}"
             for i, k in diff[:3]]
    match = _MACS_LINE.search(proc.stdout)
    return {"passed": count == 0 and proc.returncode == 0, "mismatches": count,
            "values": int(expected.size), "inputs": int(expected.shape[0]),
            "macs_per_input": int(match.group(1)) if match else None, "first": first,
            "returncode": proc.returncode, "output": output}


def formula_macs(layer: dict, structure: str) -> int:
    """Multiplications per input from the layer's sizes alone: T_vq / T_dl (eqs. 10, 12 with
    m^2 = H W) for a codebook kernel, HO WO P M N for a direct one."""
    from ..cnn.codebooks import macs_dl, macs_vq

    h, w = layer["input_size"]
    n, m = layer["in_channels"], layer["out_channels"]
    if structure == "direct":
        ho, wo = layer["output_size"]
        kh, kw = layer["kernel_size"]
        return ho * wo * kh * kw * m * n
    if layer["method"] == "vq":
        return macs_vq(h * w, n, layer["k"])
    return macs_dl(h * w, n, layer["subspace_dim"], layer["dict_size"], layer["alpha"],
                   layer["k"])


def verify_conv_project(project_dir, *, mac_budget: int | None = None,
                        latency_budget_ms: float | None = None, target: str | None = None):
    """Run every check on an exported conv project (see the module notes); a
    :class:`~hwcodesign.verify.ert_project.VerifyReport`.  Latency and resources come from
    :mod:`hwcodesign.cost.conv_estimate` for ``target`` (default: the one the export recorded);
    without a target, a latency budget is a failing check that says so, never ignored."""
    from .report import Check, VerifyReport

    root, config = load_config(project_dir)
    try:
        layer = config["layer"]
        structure = config["design"]["structure"]
        ConvQuantSpec.from_mapping(config["quant_spec"], f"{root}/hwcodesign.yaml")
        formula = int(formula_macs(layer, structure))
        recorded = (config.get("emulator_counts_per_input") or {}).get("macs")
    except (KeyError, TypeError, ValueError) as exc:
        raise VerifyError(f"{root}/hwcodesign.yaml: missing or malformed entry {exc}") from None
    report = VerifyReport(root)
    run = run_conv_testbench(root)
    if run["passed"]:
        detail = (f"PASS: {run['inputs']} inputs, {run['values']} output values bit-exact with "
                  "the emulator")
    else:
        detail = (f"FAIL: {run['mismatches']} of {run['values']} output values differ from the "
                  f"emulator (first: {'; '.join(run['first']) or 'exit status'} "
                  f"{'' if run['first'] else run['returncode']})")
    report.checks.append(Check("csim vs emulator", run["passed"], detail))
    kernel = run["macs_per_input"]
    name = "T_0" if structure == "direct" else f"T_{layer['method']}"
    ok = kernel == formula and recorded == formula
    report.checks.append(Check(
        "MACs = formula", ok,
        f"kernel {kernel if kernel is not None else 'n/a'}, emulator "
        f"{recorded if recorded is not None else 'n/a'}, {name} = {formula:,} per input"))
    ok = mac_budget is None or formula <= mac_budget
    budget = "no budget" if mac_budget is None else f"budget {mac_budget:,}"
    report.checks.append(Check("MACs", ok, f"{formula:,} per input, {budget}"))
    target = target or (config.get("target") or {}).get("name")
    if target is None:
        if latency_budget_ms is not None:
            report.checks.append(Check("latency", False, "the export recorded no target and "
                                       "none was given (--target): the budget cannot be checked"))
        return report
    from ..cost.conv_estimate import ConvDims, estimate_conv

    spec = ConvQuantSpec.from_mapping(config["quant_spec"], f"{root}/hwcodesign.yaml")
    clock = (config.get("target") or {}).get("clock_mhz")
    est = estimate_conv(ConvDims.from_layer(layer), spec, target, clock)
    ok = latency_budget_ms is None or est.latency_ms <= latency_budget_ms
    budget = "no budget" if latency_budget_ms is None else f"budget {latency_budget_ms:g} ms"
    report.checks.append(Check("latency", ok, f"{est.latency_ms:.4f} ms per input at "
                               f"{est.clock_mhz:g} MHz ({est.total_cycles:,} cycles), {budget}"))
    util = est.utilization()
    report.checks.append(Check(
        f"resources on {est.target}", not est.violations(),
        "; ".join(est.violations()) or ", ".join(f"{k} {100 * v:.1f}%" for k, v in util.items())))
    return report


class ConvKernelLibrary:
    """A conv project's kernel compiled with a small C driver into a shared library, callable
    from Python: :meth:`run` maps (B, N, H, W) integer inputs to (B, M, HO, WO) int32."""

    def __init__(self, project_dir, *, build_dir=None, opt_flags=("-O2",)):
        self.root, config = load_config(project_dir)
        name = config["identifier"]
        layer = config["layer"]
        self.in_shape = (layer["in_channels"], *layer["input_size"])
        self.out_shape = (layer["out_channels"], *layer["output_size"])
        out = Path(build_dir) if build_dir else self.root / BUILD_DIR
        out.mkdir(parents=True, exist_ok=True)
        driver = out / f"{name}_capi.cpp"
        text = c_driver(name)
        if not driver.is_file() or driver.read_text() != text:
            driver.write_text(text)
        flags = [f for f in BASE_FLAGS if f != "-O2"] + list(opt_flags) + [
            "-fPIC", "-shared", "-I", str(self.root / "firmware")]
        tag = hashlib.sha256(" ".join(flags).encode()).hexdigest()[:8]
        self.path = _compile([self.root / "firmware" / f"{name}.cpp", driver],
                             out / f"lib{name}_{tag}.so", flags, f"kernel library of {self.root}")
        self._lib = ctypes.CDLL(str(self.path))
        self._lib.hwc_conv.restype = ctypes.c_int
        self._lib.hwc_conv.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p]

    def run(self, x) -> np.ndarray:
        """The kernel's outputs for integer inputs (B, N, H, W) (within input_bits)."""
        a = np.ascontiguousarray(np.asarray(x), dtype=np.int32)
        if a.ndim == 3:
            a = a[None]
        if a.shape[1:] != self.in_shape:
            raise VerifyError(f"inputs must be (B, {', '.join(map(str, self.in_shape))}), got "
                              f"{a.shape}")
        out = np.empty((a.shape[0], *self.out_shape), np.int32)
        self._lib.hwc_conv(a.ctypes.data, a.shape[0], out.ctypes.data)
        return out
